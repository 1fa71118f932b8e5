"""What a training run writes besides its checkpoint and model file: ``history.csv``,
``curves.png``, ``config.yaml`` (as YAML of plain data), and the git revision it ran at."""

from __future__ import annotations

import csv
import math
import os
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vprscale.io import atomic_path, save_text
from vprscale.log import logger

HISTORY_COLUMNS = (
    "iteration",
    "epoch",
    "lr",
    "train_loss",
    "train_top1",
    "val_loss",
    "val_top1",
    "images_per_s",
)


def git_revision() -> dict:
    """``{"revision", "dirty"}`` of the git checkout holding this package (None outside git)."""
    here = str(Path(__file__).resolve().parent)
    try:
        rev = subprocess.run(
            ["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if rev.returncode != 0:
            return {"revision": None, "dirty": None}
        status = subprocess.run(
            ["git", "--no-optional-locks", "-C", here, "status", "--porcelain", "-uno"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
        return {"revision": rev.stdout.strip(), "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}


def history_columns(rows: list[dict]) -> list[str]:
    """HISTORY_COLUMNS, then any other columns of the rows (the held-out places'), in order."""
    extra = [k for row in rows for k in row if k not in HISTORY_COLUMNS and not k.startswith("_")]
    return [*HISTORY_COLUMNS, *dict.fromkeys(extra)]


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def write_history(path: Path, rows: list[dict]) -> None:
    """``history.csv``: HISTORY_COLUMNS (then the place columns, if any), floats in full
    precision, empty where NaN."""
    columns = history_columns(rows)
    lines = [",".join(columns)]
    for row in rows:
        lines.append(",".join(_cell(row.get(col, math.nan)) for col in columns))
    save_text(path, "\n".join(lines) + "\n")


PLACES_COLUMNS = ("iteration", "layer", "condition", "r1", "auc")


def write_places(path: Path, rows: list[dict]) -> None:
    """``places.csv``: one row per (validation pass, layer, condition) of the held-out places."""
    lines = [",".join(PLACES_COLUMNS)]
    lines += [",".join(_cell(row[c]) for c in PLACES_COLUMNS) for row in rows]
    save_text(path, "\n".join(lines) + "\n")


def read_places_csv(path: str | os.PathLike) -> list[dict]:
    """Rows of a ``places.csv`` (iteration int, r1/auc floats)."""
    with open(path, newline="") as fh:
        return [
            {
                "iteration": int(r["iteration"]),
                "layer": r["layer"],
                "condition": r["condition"],
                "r1": float(r["r1"]) if r["r1"] else math.nan,
                "auc": float(r["auc"]) if r["auc"] else math.nan,
            }
            for r in csv.DictReader(fh)
        ]


def read_history(path: str | os.PathLike) -> list[dict]:
    """Rows of a ``history.csv`` (ints for iteration and epoch, floats else, NaN where empty)."""
    with open(path, newline="") as fh:
        return [
            {
                k: (int(v) if k in ("iteration", "epoch") else (float(v) if v else math.nan))
                for k, v in row.items()
            }
            for row in csv.DictReader(fh)
        ]


def plot_curves(
    path: Path,
    rows: list[dict],
    title: str = "",
    places: list[dict] | None = None,
    place_layer: str | None = None,
    selected: int | None = None,
) -> None:
    """``curves.png``: loss and top-1 against iterations, train and val (matplotlib, Agg); with
    ``places`` (``places.csv`` rows), R@1 and AUC of the held-out places per condition at
    ``place_layer`` too, from iteration 0 (the initial weights: the random-init control).
    ``selected``: the iteration whose weights model.pt keeps (``train.select``), a dashed line."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n_panels = 4 if places else 2
    fig = Figure(figsize=(5 * n_panels, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n_panels)
    its = [r["iteration"] for r in rows]
    for ax, key, label in zip(axes[:2], ("loss", "top1"), ("loss", "top-1"), strict=True):
        for split, style in (("train", "-o"), ("val", "-s")):
            values = [r[f"{split}_{key}"] for r in rows]
            if any(not math.isnan(v) for v in values):
                ax.plot(its, values, style, markersize=3, label=split)
        ax.set_xlabel("iteration")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if ax.get_lines():
            ax.legend()
        else:  # no class scores (train.loss supcon): say so rather than draw an empty panel
            ax.text(0.5, 0.5, f"no {label} (loss without class scores)", ha="center",
                    va="center", transform=ax.transAxes, color="0.4")  # fmt: skip
        if key == "top1":
            ax.set_ylim(-0.02, 1.02)
    if places:
        chosen = [r for r in places if r["layer"] == place_layer]
        conditions = list(dict.fromkeys(r["condition"] for r in chosen))
        for ax, metric in zip(axes[2:], ("r1", "auc"), strict=True):
            for condition in conditions:
                pts = [(r["iteration"], r[metric]) for r in chosen if r["condition"] == condition]
                style = "--s" if condition.startswith("route_") else "-o"  # the held-out route
                ax.plot(*zip(*pts, strict=True), style, markersize=3, label=condition)
            ax.set_xlabel("iteration")
            ax.set_ylabel(f"held-out places {'R@1' if metric == 'r1' else 'AUC'} ({place_layer})")
            ax.set_ylim(-0.02, 1.02)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    if selected is not None:
        for ax in axes:
            ax.axvline(selected, color="0.4", linestyle="--", linewidth=1)
        axes[0].set_title(f"model.pt: iteration {selected}", fontsize=9, loc="left")
    if title:
        fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)


def yaml_text(obj: Any) -> str:
    import yaml

    return yaml.safe_dump(obj, sort_keys=False, default_flow_style=False)


class RankLog:
    """The package logger on rank 0, silent elsewhere."""

    def __init__(self, on: bool):
        self.on = on

    def __getattr__(self, name):
        return getattr(logger, name) if self.on else (lambda *a, **k: None)


def plain(obj: Any) -> Any:
    """``obj`` as plain YAML/torch-safe data (dicts, lists, str, numbers, None)."""
    if obj is None or type(obj) in (bool, int, float, str):
        return obj
    if isinstance(obj, str):  # str subclasses (torch.__version__)
        return str(obj)
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    return str(obj)
