"""The per-condition summary of a dataset (rule ``summary``): across its pairs, the best row of
each method family, as one chart and one table, and the end-of-run summary on the terminal.

Families: ``pixel`` (SAD), ``bag-of-words`` (bow, bow_verified), ``SeqSLAM`` (seqslam,
seqslam_improved), ``CNN trained`` (cnn rows of trained or pre-trained weights), ``CNN control``
(cnn rows of random-init weights, so that a network that learnt nothing is never shown alone),
``CNN + sequence`` (cnn+seq). The best row of a family on a pair is the one with the highest
``metric``; its label (method, network, layer, encoder, weights) is in the table.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from vprscale.eval.style import (
    baseline_style,
    interval_text,
    is_control,
    metric_cell,
    model_label,
    number,
    short_weights,
    subplots,
)
from vprscale.io import atomic_path, save_text

FAMILIES = ("pixel", "bag-of-words", "SeqSLAM", "CNN trained", "CNN control", "CNN + sequence")
FAMILY_COLOURS = {
    "pixel": baseline_style("sad")[0],
    "bag-of-words": baseline_style("bow")[0],
    "SeqSLAM": baseline_style("seqslam")[0],
    "CNN trained": "#1f77b4",
    "CNN control": "#aec7e8",
    "CNN + sequence": "#17becf",
}
_METHOD_FAMILY = {
    "sad": "pixel",
    "bow": "bag-of-words",
    "bow_verified": "bag-of-words",
    "seqslam": "SeqSLAM",
    "seqslam_improved": "SeqSLAM",
    "cnn+seq": "CNN + sequence",
}


def family(row: dict) -> str | None:
    if row["method"] == "cnn":
        return "CNN control" if is_control(row.get("weights", "")) else "CNN trained"
    return _METHOD_FAMILY.get(row["method"])


def _cnn_name(row: dict) -> str:
    """``cnn amosnet_random conv5/none``: method, model (:func:`model_label`), layer/encoder."""
    model = model_label(row.get("model", ""), row["network"])
    return f"{row['method']} {model} {row['layer']}/{row['encoder']}"


def row_label(row: dict) -> str:
    if not row.get("network"):
        return row["method"]
    return f"{_cnn_name(row)} [{short_weights(row.get('weights', ''))}]"


def labelled_row(row: dict) -> str:
    """A row's label with its weights and what they are, for text a reader meets first (the
    terminal summary, the report's headline): ``cnn amosnet conv5/none, weights
    tr:synthetic_amos (trained)``, ``cnn amosnet_random conv5/none, weights random (random-init
    control)``; a method without weights is its name."""
    if not row.get("network"):
        return row["method"]
    role = "random-init control" if is_control(row.get("weights", "")) else "trained"
    return f"{_cnn_name(row)}, weights {short_weights(row.get('weights', ''))} ({role})"


def best_rows(rows: list[dict], metric: str = "auc") -> dict:
    """``{(reference, query): {family: row}}``: each family's best row on each pair."""
    out: dict = {}
    for r in rows:
        fam = family(r)
        value = number(r.get(metric))
        if fam is None or math.isnan(value):
            continue
        pair = out.setdefault((r["reference"], r["query"]), {})
        if fam not in pair or value > number(pair[fam].get(metric)):
            pair[fam] = r
    return out


def _cell(row: dict | None, metric: str) -> str:
    return "" if row is None else interval_text(*metric_cell(row, metric))


def markdown_summary(dataset: str, best: dict, metric: str = "auc") -> str:
    families = [f for f in FAMILIES if any(f in p for p in best.values())]
    lines = [
        f"# {dataset}: the best row of each method family per pair ({metric})",
        "",
        f"Values: `{metric}` [95% bootstrap interval over queries] of each family's best row; "
        "the rows are named below the table. `CNN control` is the best random-init network (over "
        "every control, each seed's included). A "
        "family's best is the maximum over its rows, so a family of many rows (CNN: every "
        "network, layer and encoder) is favoured: a summary at a glance, not a model selection.",
        "",
        "| pair | " + " | ".join(families) + " |",
        "|---|" + "---|" * len(families),
    ]
    for (reference, query), per in best.items():
        cells = [_cell(per.get(f), metric) for f in families]
        lines.append(f"| {reference} → {query} | " + " | ".join(cells) + " |")
    lines += ["", "Best rows:", ""]
    for (reference, query), per in best.items():
        named = "; ".join(f"{f}: {row_label(per[f])}" for f in families if f in per)
        lines.append(f"- {reference} → {query}: {named}")
    return "\n".join(lines)


def draw_summary(dataset: str, best: dict, output, metric: str = "auc") -> None:
    """Grouped bars: one group per pair, one bar per family (its best row), error bars."""
    import numpy as np

    pairs = list(best) or [("", "")]
    families = [f for f in FAMILIES if any(f in p for p in best.values())] or list(FAMILIES)
    fig, ax = subplots(figsize=(1.6 + 1.35 * len(pairs), 3.8), dpi=110)
    width = 0.84 / len(families)
    x = np.arange(len(pairs))
    for i, fam in enumerate(families):
        rows = [best.get(p, {}).get(fam) for p in pairs]
        vals = np.array([number(r[metric]) if r else math.nan for r in rows])
        low = np.array([number(r.get(f"{metric}_ci_low")) if r else math.nan for r in rows])
        high = np.array([number(r.get(f"{metric}_ci_high")) if r else math.nan for r in rows])
        has = ~np.isnan(vals)
        yerr = None
        if has.any() and not np.isnan(low[has]).any() and not np.isnan(high[has]).any():
            yerr = np.clip([vals[has] - low[has], high[has] - vals[has]], 0, None)
        ax.bar(
            (x + (i - (len(families) - 1) / 2) * width)[has],
            vals[has],
            width,
            yerr=yerr,
            color=FAMILY_COLOURS[fam],
            label=fam,
            hatch="///" if fam == "CNN control" else None,
            error_kw={"elinewidth": 0.6, "capsize": 1.2, "ecolor": "0.25"},
        )
    ax.set_xticks(x)
    ax.set_xticklabels([f"{r}\n→ {q}" for r, q in pairs], fontsize=8)
    ax.set_ylim(0, 1.02)
    ax.set_ylabel(metric)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(
        f"{dataset}: best row of each method family\n({metric}, 95% bootstrap intervals)",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    with atomic_path(output) as tmp:  # tight: a long title or dataset name is never cut off
        fig.savefig(tmp, format=Path(output).suffix.lstrip(".") or "png", bbox_inches="tight")


def summary(conf: dict, inputs: dict, output: dict) -> dict:
    """Rule ``summary``: ``conf``: ``dataset``, ``metric``; ``inputs``: ``table``; ``output``:
    ``figure`` (PNG) and ``markdown``."""
    with open(inputs["table"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    metric = conf.get("metric", "auc")
    best = best_rows(rows, metric)
    draw_summary(conf["dataset"], best, output["figure"], metric)
    save_text(output["markdown"], markdown_summary(conf["dataset"], best, metric) + "\n")
    return best


def terminal_summary(tables: list[str | Path], metric: str = "auc") -> str:
    """The end-of-run lines, one per pair of each dataset table: the best row overall with its
    weights (a random-init control is named as one), its value and interval, and the best
    trained CNN beside the best control."""
    lines = []
    for path in tables:
        path = Path(path)
        if not path.is_file():
            continue
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        lines.append(f"{path.stem}:")
        for (reference, query), per in best_rows(rows, metric).items():
            top = max(per.values(), key=lambda r: number(r[metric]))
            text = f"  {reference} -> {query}: best {labelled_row(top)} {_cell(top, metric)}"
            if "CNN trained" in per and "CNN control" in per:
                text += (
                    f"; CNN trained {number(per['CNN trained'][metric]):.3f} vs "
                    f"control {number(per['CNN control'][metric]):.3f}"
                )
            lines.append(text)
    return "\n".join(lines)
