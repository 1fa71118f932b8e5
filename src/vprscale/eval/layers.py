"""The per-layer figure (the paper's Figures 7–10): AUC of every network at every layer, per pair.

One panel per (reference, query) pair of a dataset. The x axis is the paper's layer columns
(conv3 … conv6, fc7, fc8; CaffeNet/PlaceNet's fc6 sits in the conv6 column, as in the paper's
tables). Each network and weights is one bar per layer: trained (or pre-trained) weights solid in
the network's colour, its random-init control faint and hatched right beside it, so that what
training buys is read bar against bar. Error bars are the rows' bootstrap intervals; a network
with several controls (seeds) has one control bar, their median, whose error bar is their
min–max. The
baselines (SeqSLAM, SAD, bag-of-words) are horizontal lines across the panel. Conv layers use
``encoder`` (multiscale by default, the paper's pyramid max pooling), fc layers ``none``; rows of
other encoders are in the tables and the encoder figure.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from vprscale.eval.style import (
    CONTROL_ALPHA,
    baseline_style,
    column_key,
    column_name,
    is_control,
    is_pooled,
    metric_cell,
    network_colour,
    order_columns,
    pool_controls,
    subplots,
)
from vprscale.io import atomic_path

LAYER_COLUMNS = ("conv3", "conv4", "conv5", "conv6", "fc7", "fc8")
PAPER_COLUMN = {"fc6": "conv6"}  # CaffeNet/PlaceNet's fc6 is the paper's "Conv6" column
METRICS = ("auc", "auc_vprbench", "recall_at_1")


def layer_rows(rows: list[dict], encoder: str, metric: str) -> dict:
    """``{(reference, query): {"bars": {(network, weights, model): {column: (value, low,
    high)}}, "lines": {method: value}}}`` from a dataset table's rows: cnn rows of ``encoder`` at
    conv layers and ``none`` at fc layers, and every method without a network as a line. A
    network's two or more controls are one bar of their spread (median, min, max:
    :func:`~vprscale.eval.style.pool_controls`)."""
    out: dict = {}
    for r in rows:
        pair = out.setdefault((r["reference"], r["query"]), {"bars": {}, "lines": {}})
        cell = metric_cell(r, metric)
        if not r.get("network"):
            pair["lines"][r["method"]] = cell[0]
            continue
        if r["method"] != "cnn":
            continue
        layer = r["layer"]
        column = PAPER_COLUMN.get(layer, layer)
        wanted = "none" if layer.startswith("fc") else encoder
        if column not in LAYER_COLUMNS or r["encoder"] != wanted:
            continue
        bars = pair["bars"].setdefault(column_key(r), {})
        bars[column] = cell
    for pair in out.values():
        pair["bars"] = pool_controls(pair["bars"])
    return out


def draw_layer_figure(
    dataset: str, rows: list[dict], output, encoder: str = "multiscale", metric: str = "auc"
) -> dict:
    """Draw the figure of a dataset table's ``rows`` into ``output``, a path or a list of paths
    (each PNG or SVG by its suffix: one drawing, saved in each format); returns what it drew
    (:func:`layer_rows`)."""
    import numpy as np
    from matplotlib.patches import Patch

    if metric not in METRICS:
        raise ValueError(f"layer figure metric must be one of {', '.join(METRICS)}, got {metric!r}")
    data = layer_rows(rows, encoder, metric)
    pairs = [p for p, d in data.items() if d["bars"]] or list(data) or [("", "")]
    ncols = min(3, len(pairs))
    nrows = -(-len(pairs) // ncols)
    fig, axes = subplots(
        nrows, ncols, figsize=(5.2 * ncols, 3.4 * nrows + 1.1), dpi=110, squeeze=False
    )
    x = np.arange(len(LAYER_COLUMNS))
    legend: dict[str, object] = {}
    for ax, pair in zip(axes.flat, pairs, strict=False):
        d = data.get(pair, {"bars": {}, "lines": {}})
        keys = order_columns(d["bars"])
        width = 0.84 / max(len(keys), 1)
        for i, key in enumerate(keys):
            network, weights = key[0], key[1]
            cells = d["bars"][key]
            vals = np.array([cells.get(c, (math.nan,) * 3)[0] for c in LAYER_COLUMNS])
            low = np.array([cells.get(c, (math.nan,) * 3)[1] for c in LAYER_COLUMNS])
            high = np.array([cells.get(c, (math.nan,) * 3)[2] for c in LAYER_COLUMNS])
            control = is_control(weights)
            style = {
                "facecolor": network_colour(network),
                "alpha": CONTROL_ALPHA if control else 1.0,
                "hatch": "///" if control else None,
                "edgecolor": network_colour(network),
                "linewidth": 0.4,
            }
            pos = x + (i - (len(keys) - 1) / 2) * width
            has = ~np.isnan(vals)
            yerr = None
            if np.all(~np.isnan(low[has])) and np.all(~np.isnan(high[has])) and has.any():
                yerr = np.clip([vals[has] - low[has], high[has] - vals[has]], 0, None)
            ax.bar(
                pos[has],
                vals[has],
                width,
                yerr=yerr,
                error_kw={"elinewidth": 0.6, "capsize": 1.2, "ecolor": "0.25"},
                **style,
            )
            label = column_name(key)
            legend.setdefault(
                label, Patch(**{k: v for k, v in style.items() if k != "linewidth"}, label=label)
            )
        for method, value in d["lines"].items():
            if math.isnan(value):
                continue
            colour, dash = baseline_style(method)
            line = ax.axhline(value, color=colour, linestyle=dash, linewidth=1.1, label=method)
            legend.setdefault(method, line)
        ax.set_xticks(x)
        ax.set_xticklabels(LAYER_COLUMNS, fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.set_ylabel(metric, fontsize=8)
        ax.set_title(f"{pair[0]} (reference) vs {pair[1]} (query)", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    for ax in list(axes.flat)[len(pairs) :]:
        ax.axis("off")
    pooled = any(is_pooled(k) for d in data.values() for k in d["bars"])
    spread = "; n controls: their median, error bar min-max" if pooled else ""
    fig.suptitle(
        f"{dataset}: {metric} per layer (conv layers {encoder}, fc layers flat; faint hatched: "
        f"random-init control; error bars: bootstrap interval{spread}; lines: baselines)",
        fontsize=9,
        x=0.01,
        ha="left",
    )
    ncol = min(6, max(len(legend), 1))
    fig.legend(
        handles=list(legend.values()), loc="lower center", ncol=ncol, fontsize=7, frameon=False
    )
    height = 3.4 * nrows + 1.1
    bottom = (0.25 + 0.2 * -(-len(legend) // ncol)) / height  # the legend's rows
    fig.tight_layout(rect=(0, bottom, 1, 1 - 0.35 / height))
    for path in [output] if isinstance(output, str | Path) else output:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=Path(path).suffix.lstrip(".") or "png")
    return data


def layer_figure(conf: dict, inputs: dict, output: dict) -> dict:
    """Rule ``layer_figure``: ``conf``: ``dataset``, ``encoder`` (conv layers' encoder) and
    ``metric``; ``inputs``: ``table`` (the dataset's table CSV); ``output``: ``png`` and ``svg``."""
    with open(inputs["table"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    outputs = [output["png"], output["svg"]]
    return draw_layer_figure(conf["dataset"], rows, outputs, conf["encoder"], conf["metric"])
