"""The scaling study: does a network learn condition invariance from *more places*?

The paper's thesis is in its title: place features learnt at scale (2,543 webcams). The config's
``scaling:`` section reruns one trained model's recipe on nested subsets of its archive's
cameras, at one fixed budget, and measures each on what does not depend on the cameras trained:
the held-out places (:mod:`vprscale.deep.train.places`) and the benchmark pairs.

``scaling: {model: amosnet, cameras: [16, 64], train: {iterations: 600}}`` makes, at DAG build
(:func:`expand_scaling`, called by :func:`vprscale.plan.resolve`):

- stores ``<archive>_c16``, ``<archive>_c64``: the curated store of ``amosnet``'s archive
  restricted to 16 and 64 cameras (rule ``subset_store``; a seeded permutation's prefix, so 16 of
  them are among the 64), images hard-linked; and ``<archive>_call``, all of them (so that every
  point's weights label, ``trained:<store>``, differs from the model's own);
- models ``amosnet_c16``, ``amosnet_c64`` and ``amosnet_call`` (every camera): copies of the
  ``amosnet`` entry trained on those stores with ``scaling.train`` over its train conf; the
  held-out places of the archive validate each;
- their cnn rows only at ``scaling.rows`` (default conv5 multiscale), on every pair;
- ``results/tables/scaling.csv/.md`` and ``results/figures/scaling.png`` (rule
  ``scaling_table``): per model its store's camera and image counts, its final validation top-1
  beside chance (1 / cameras, and a binomial test of the two: a point at chance learnt nothing),
  the held-out places' R@1 and AUC per condition at its ``place_layer`` at the end of training
  and at iteration 0 (the initial weights), and the auc (with its interval) of every pair at each
  row; its last line is the random-init control's auc on every pair
  (:func:`vprscale.plan.scaling_control`: the untrained twin of the study's model), drawn as a
  dashed line in the figure, so that no point is read alone.
"""

from __future__ import annotations

import copy
import csv
import math
from pathlib import Path
from typing import Any

from vprscale.deep.store import read_store, subset_cameras, write_subset_store
from vprscale.io import atomic_path, read_json, save_text
from vprscale.log import logger

ALL = "all"


def scaling_models(config: dict) -> dict[str, dict]:
    """``{model name: {"cameras": K or "all", "store": its store name}}`` of the study."""
    sc = config.get("scaling") or {}
    if not sc.get("model"):
        return {}
    base = sc["model"]
    archive = (config.get("models", {}).get(base) or {}).get("train_on")
    out = {f"{base}_c{k}": {"cameras": int(k), "store": f"{archive}_c{k}"} for k in sc["cameras"]}
    out[f"{base}_call"] = {"cameras": ALL, "store": f"{archive}_call"}
    return out


def expand_scaling(config: dict) -> dict[str, dict]:
    """Add the study's models to ``config["models"]`` (in place); return its subset stores,
    ``{store name: {"archive", "n_cameras", "seed"}}``. ``ValueError`` naming the key for a
    model that is not trained on a webcam archive, a repeated count, or a name in use."""
    sc = config.get("scaling") or {}
    if not sc.get("model"):
        if sc.get("cameras"):
            raise ValueError("config key scaling.model: name the trained model to scale")
        return {}
    base, models = sc["model"], config.get("models", {})
    if base not in models:
        raise ValueError(
            f"config key scaling.model: unknown model {base!r}; expected one of "
            f"{', '.join(models) or '(none configured)'}"
        )
    archive = models[base].get("train_on")
    if archive not in config.get("webcams", {}):
        raise ValueError(
            f"config key scaling.model: {base!r} is not trained on a webcam archive (train_on "
            f"{archive!r}); the study subsamples an archive's cameras"
        )
    counts = [int(k) for k in sc["cameras"]]
    if len(set(counts)) != len(counts):
        raise ValueError(f"config key scaling.cameras: repeated counts in {counts}")
    subsets = {}
    for name, point in scaling_models(config).items():
        if name in models:
            raise ValueError(
                f"config key scaling: the study's model name {name!r} is already a model"
            )
        entry = copy.deepcopy(models[base])
        entry["train_on"] = point["store"]
        entry["train"] = {**entry.get("train", {}), **copy.deepcopy(sc["train"])}
        models[name] = entry
        subsets[point["store"]] = {
            "archive": archive,
            "n_cameras": point["cameras"],
            "seed": int(sc["seed"]),
        }
    cnn = config.get("cnn") or {}
    if cnn.get("models"):  # an explicit list: the study's models are evaluated too
        cnn["models"] = [
            *cnn["models"],
            *(m for m in scaling_models(config) if m not in cnn["models"]),
        ]
    clash = sorted(
        set(subsets) & (set(config.get("webcams", {})) | set(config.get("fractals", {})))
    )
    if clash:
        raise ValueError(f"config key scaling: store name {clash[0]!r} is already an archive")
    return subsets


def subset_store(conf: dict, inputs: dict, output: str) -> dict:
    """Rule ``subset_store``: ``conf`` ``{archive, n_cameras, seed}``; ``inputs``: ``store`` (the
    archive's ``store.json``); ``output``: the subset's ``store.json`` (written last)."""
    store = read_store(Path(inputs["store"]).parent)
    if conf["n_cameras"] == ALL:
        cameras = list(store.cameras)
    elif conf["n_cameras"] >= store.n_classes:
        raise ValueError(
            f"scaling.cameras: {conf['n_cameras']} cameras is not a subset of {store.root}, "
            f"which has {store.n_classes} (curation kept them); use counts below that"
        )
    else:
        cameras = subset_cameras(store, conf["n_cameras"], conf["seed"])
    meta = write_subset_store(
        store,
        cameras,
        Path(output).parent,
        {"seed": conf["seed"], "n_cameras": conf["n_cameras"]},
    )
    logger.info(
        "subset store %s: %d of %d cameras, %d train / %d val images",
        Path(output).parent,
        meta["n_classes"],
        store.n_classes,
        meta["n_train"],
        meta["n_val"],
    )
    return meta


# ---- the table -------------------------------------------------------------------------------
def _read_places(path: str | Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _place_cells(rows: list[dict], iteration: int, layer: str) -> dict[str, float]:
    return {
        f"{r['condition']}_{m}": float(r[m]) if r[m] else math.nan
        for r in rows
        if int(r["iteration"]) == iteration and r["layer"] == layer
        for m in ("r1", "auc")
    }


def _final_val_top1(path: str | Path) -> float:
    """The validation top-1 of a training run's last row of ``history.csv`` (nan if none)."""
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("val_top1")]
    return float(rows[-1]["val_top1"]) if rows else math.nan


def above_chance(top1: float, n_val: int, classes: int, alpha: float = 0.05) -> bool | None:
    """Whether a validation top-1 of ``top1`` on ``n_val`` images is above chance (1 /
    ``classes``): the one-sided binomial test at ``alpha`` (None without a value). A network
    still at chance learnt nothing its rows could show."""
    if math.isnan(top1) or n_val < 1 or classes < 2:
        return None
    from scipy.stats import binom

    correct = round(top1 * n_val)
    return bool(binom.sf(correct - 1, n_val, 1.0 / classes) < alpha)


def _pair_cells(
    auc_rows: list[dict], model: str, weights: str, rows: list[dict], exact: bool = False
) -> dict:
    """``{dataset:query@layer/encoder: auc, ..._low, ..._high}`` of ``model``'s cnn rows; a
    row without a model (tables of old versions) counts unless ``exact`` (a control's weights,
    random-init, are every control's)."""
    names = (model,) if exact else (model, "")
    cells: dict[str, float] = {}
    for row in rows:
        for r in auc_rows:
            if (
                r.get("method") == "cnn"
                and r.get("model", "") in names
                and r.get("weights") == weights
                and r.get("layer") == row["layer"]
                and r.get("encoder") == row["encoder"]
            ):
                key = f"{r['dataset']}:{r['query']}@{row['layer']}/{row['encoder']}"
                cells[key] = float(r["auc"])
                for side in ("low", "high"):
                    col = f"auc_ci_{side}"
                    if r.get(col):
                        cells[f"{key}_{side}"] = float(r[col])
    return cells


def scaling_table(conf: dict, inputs: dict, output: dict) -> list[dict]:
    """Rule ``scaling_table``: ``conf``: ``points`` (model -> cameras, store, weights label,
    place_layer, iterations), ``rows`` (layer, encoder), ``control`` (the random-init model
    whose rows are the last line, :func:`vprscale.plan.scaling_control`, or None), ``datasets``
    (the config's: rows of other datasets in the merged table are ignored); ``inputs``:
    ``places`` (each model's places.csv), ``histories`` (each model's history.csv), ``stores``
    (each model's store.json), ``table`` (the merged auc table, or absent); ``output``:
    ``csv``, ``md``, ``figure``.

    Each point has its final validation top-1 beside chance (1 / cameras) and whether it is
    above it (:func:`above_chance`); the control's line has its auc on every pair, so that a
    point is read against the untrained network, never alone."""
    auc_rows = []
    if inputs.get("table"):
        with open(inputs["table"], newline="") as fh:
            auc_rows = list(csv.DictReader(fh))
    if conf.get("datasets") is not None:  # this config's datasets only, never a stale table's
        auc_rows = [r for r in auc_rows if r.get("dataset") in conf["datasets"]]
    places = dict(zip(conf["points"], inputs["places"], strict=True))
    stores = dict(zip(conf["points"], inputs["stores"], strict=True))
    histories = dict(zip(conf["points"], inputs["histories"], strict=True))
    records = []
    for model, point in conf["points"].items():
        rows = _read_places(places[model])
        store = read_json(stores[model], "; rerun the subset's curation")
        final = max((int(r["iteration"]) for r in rows), default=0)
        top1 = _final_val_top1(histories[model])
        n_classes, n_val = int(store["n_classes"]), int(store["n_val"])
        record: dict[str, Any] = {
            "model": model,
            "role": "trained",
            "cameras": n_classes,
            "train_images": store["n_train"],
            "iterations": point["iterations"],
            "place_layer": point["place_layer"],
            "val_top1": top1,
            "chance": 1.0 / n_classes,
            "above_chance": above_chance(top1, n_val, n_classes),
        }
        record.update(
            {f"heldout_{k}": v for k, v in _place_cells(rows, final, point["place_layer"]).items()}
        )
        record.update(
            {f"init_{k}": v for k, v in _place_cells(rows, 0, point["place_layer"]).items()}
        )
        record.update(_pair_cells(auc_rows, model, point["weights"], conf["rows"]))
        records.append(record)
    records.sort(key=lambda r: r["cameras"])
    control = conf.get("control")
    if control:
        records.append(
            {"model": control, "role": "control", "iterations": 0}
            | _pair_cells(auc_rows, control, "random-init", conf["rows"], exact=True)
        )
    columns = list(dict.fromkeys(k for r in records for k in r))
    with atomic_path(output["csv"]) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, columns, lineterminator="\n")
        writer.writeheader()
        for r in records:
            writer.writerow({k: _fmt(r.get(k)) for k in columns})
    save_text(output["md"], _markdown(records))
    _figure(records, output["figure"])
    return records


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def _conditions(records: list[dict]) -> list[str]:
    keys = dict.fromkeys(k for r in records for k in r)
    held = [k for k in keys if k.startswith("heldout_") and k.endswith("_r1")]
    return [k[len("heldout_") : -len("_r1")] for k in held]


def _pairs(records: list[dict]) -> list[str]:
    keys = dict.fromkeys(k for r in records for k in r)
    return [k for k in keys if "@" in k and not k.endswith(("_low", "_high"))]


def _top1_cell(r: dict) -> str:
    top1 = r.get("val_top1", math.nan)
    if top1 is None or math.isnan(top1):
        return ""
    verdict = {True: "", False: ", **at chance**", None: ""}[r.get("above_chance")]
    return f"{top1:.3f} ({r['chance']:.3f}{verdict})"


def _markdown(records: list[dict]) -> str:
    if not records:
        return "(no scaling points)\n"
    conditions, pairs = _conditions(records), _pairs(records)
    head = ["model", "cameras", "train images", "iterations", "val top-1 (chance)"]
    head += [f"held-out {c} R@1 / AUC (init)" for c in conditions]
    head += [f"{p} auc [95%]" for p in pairs]
    lines = [
        "Scaling: the same recipe and budget on more training cameras. Val top-1: the final "
        "validation top-1, in brackets chance (1 / cameras), **at chance** where a one-sided "
        "binomial test (5%) cannot tell it from chance: such a point learnt nothing. Held-out "
        "places: R@1 / AUC at the place layer at the end of training, in brackets at iteration "
        "0 (the initial weights). Pairs: auc with its 95% bootstrap interval; the last line is "
        "the random-init control's (untrained), the value every point is read against.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in records:
        control = r.get("role") == "control"
        cells = [
            f"{r['model']} (control)" if control else r["model"],
            "untrained" if control else str(r["cameras"]),
            "" if control else str(r["train_images"]),
            str(r["iterations"]),
            _top1_cell(r),
        ]
        for c in conditions:
            if control:
                cells.append("")
                continue
            cells.append(
                f"{r[f'heldout_{c}_r1']:.3f} / {r[f'heldout_{c}_auc']:.3f} "
                f"({r.get(f'init_{c}_r1', math.nan):.3f} / {r.get(f'init_{c}_auc', math.nan):.3f})"
            )
        for p in pairs:
            if p in r:
                low, high = r.get(f"{p}_low"), r.get(f"{p}_high")
                ci = f" [{low:.3f}, {high:.3f}]" if low is not None and high is not None else ""
                cells.append(f"{r[p]:.3f}{ci}")
            else:
                cells.append("")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _figure(records: list[dict], path: str | Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    control = next((r for r in records if r.get("role") == "control"), None)
    records = [r for r in records if r.get("role") != "control"]
    cams = [r["cameras"] for r in records]
    if records:
        for c in _conditions(records):
            ax1.plot(cams, [r[f"heldout_{c}_r1"] for r in records], "-o", label=c)
        for p in _pairs(records):
            ys = [r.get(p, math.nan) for r in records]
            lows = [r.get(f"{p}_low", y) for r, y in zip(records, ys, strict=True)]
            highs = [r.get(f"{p}_high", y) for r, y in zip(records, ys, strict=True)]
            err = [
                [y - lo for y, lo in zip(ys, lows, strict=True)],
                [hi - y for y, hi in zip(ys, highs, strict=True)],
            ]
            line = ax2.errorbar(cams, ys, yerr=err, fmt="-o", capsize=3, label=p.split("@")[0])
            if control and p in control:  # the untrained network: the value to beat
                colour = line.lines[0].get_color()
                ax2.axhline(control[p], color=colour, linestyle="--", linewidth=1)
        if control:
            ax2.plot([], [], "k--", linewidth=1, label=f"{control['model']} (control)")
    for ax, label in ((ax1, "held-out places R@1 (place layer)"), (ax2, "benchmark auc")):
        ax.set_xscale("log")
        if cams:  # the points' counts as ticks (log scale's minor labels overlap)
            ax.set_xticks(cams, [str(c) for c in cams])
            ax.minorticks_off()
        ax.set_xlabel("training cameras")
        ax.set_ylabel(label)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("scaling: one recipe and budget, more training places")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
