"""The paper's AUC tables as a reader wants them (rule ``pivot_table``): per dataset, pair and
encoder, the layers (rows) against the networks (columns), each network's trained weights beside
its random-init control, and the baselines as a footer row.

A trained cell is marked ``▲`` when the low end of its bootstrap interval lies above its
control's value at that layer, ``▼`` when the high end lies below it (the measured gain or loss of
training is outside the trained row's interval), and nothing otherwise. A network with several
controls (random-init models of several seeds) shows them as one column of their spread, and a
mark then needs the interval clear of every control. Conv layers appear under
each encoder they were encoded with; fc layers (always flat) under ``none``; cross-layer labels
(``conv5+conv6``) under ``crosslayer``. Markdown and HTML, one file each per dataset.
"""

from __future__ import annotations

import csv
import html
import math

from vprscale.eval.style import (
    column_key,
    column_name,
    interval_text,
    is_control,
    metric_cell,
    order_columns,
    pool_controls,
)
from vprscale.io import save_text

LAYER_ORDER = ("conv3", "conv4", "conv5", "conv6", "fc6", "fc7", "fc8")
BASELINE_ORDER = ("seqslam", "seqslam_improved", "sad", "bow", "bow_verified")
ENCODER_ORDER = ("none", "multiscale", "holistic", "crosslayer")
UP, DOWN = "▲", "▼"


def _layer_key(layer: str) -> tuple[int, str]:
    first = layer.split("+")[0]
    return (LAYER_ORDER.index(first) if first in LAYER_ORDER else len(LAYER_ORDER), layer)


def pivot(rows: list[dict], metric: str = "auc") -> dict:
    """``{(reference, query): {"encoders": {encoder: {"columns": [column], "layers": [layer],
    "cells": {(layer, column): [value, low, high, mark, n]}}}, "baselines": [(method, value,
    low, high)]}}`` of a dataset table's rows. A column is ``(network, weights, model)``
    (:func:`~vprscale.eval.style.column_key`); ``n`` is None in a model's own cell.

    A network with two or more random-init models (controls of several seeds, say) has them as
    one column, ``(network, "random-init", "<network>: <k> controls")``, whose cell at a layer
    is the median, minimum and maximum over the controls that have the layer, and their count
    ``n``: the spread of what an untrained network of that architecture gets, which one seed
    alone does not show. Each control's own row stays in the dataset table."""
    out: dict = {}
    for r in rows:
        pair = out.setdefault((r["reference"], r["query"]), {"encoders": {}, "baselines": []})
        cell = metric_cell(r, metric)
        if not r.get("network"):
            pair["baselines"].append((r["method"], *cell))
            continue
        if r["method"] != "cnn":
            continue
        enc = pair["encoders"].setdefault(r["encoder"], {"columns": [], "layers": [], "cells": {}})
        column = column_key(r)
        if column not in enc["columns"]:
            enc["columns"].append(column)
        if r["layer"] not in enc["layers"]:
            enc["layers"].append(r["layer"])
        enc["cells"][(r["layer"], column)] = [*cell, "", None]
    for pair in out.values():
        pair["encoders"] = dict(
            sorted(
                pair["encoders"].items(),
                key=lambda e: ENCODER_ORDER.index(e[0]) if e[0] in ENCODER_ORDER else 99,
            )
        )
        pair["baselines"].sort(
            key=lambda b: BASELINE_ORDER.index(b[0]) if b[0] in BASELINE_ORDER else 99
        )
        for enc in pair["encoders"].values():
            _pool_controls(enc)
            enc["columns"] = order_columns(enc["columns"])
            enc["layers"].sort(key=_layer_key)
            _mark(enc)
    return out


def _pool_controls(enc: dict) -> None:
    """Each network's two or more control columns -> one column of their spread
    (:func:`~vprscale.eval.style.pool_controls`)."""
    by_column = {c: {} for c in enc["columns"]}
    for (layer, column), cell in enc["cells"].items():
        by_column[column][layer] = cell
    pooled = pool_controls(by_column)
    enc["columns"] = list(pooled)
    enc["cells"] = {
        (layer, column): cell if column in by_column else [*cell[:3], "", cell[3]]
        for column, cells in pooled.items()
        for layer, cell in cells.items()
    }


def _mark(enc: dict) -> None:
    """▲ / ▼ on each trained cell whose interval lies wholly above / below its control: the
    control's value, or with several controls of the network, all of them (above the highest,
    below the lowest)."""
    for layer in enc["layers"]:
        for column in enc["columns"]:
            network, weights = column[0], column[1]
            if is_control(weights):
                continue
            cell = enc["cells"].get((layer, column))
            control = next(
                (
                    enc["cells"][(layer, c)]
                    for c in enc["columns"]
                    if c[0] == network and is_control(c[1]) and (layer, c) in enc["cells"]
                ),
                None,
            )
            if cell is None or control is None or math.isnan(control[0]):
                continue
            high, low = (control[2], control[1]) if control[4] else (control[0], control[0])
            if cell[1] > high:
                cell[3] = UP
            elif cell[2] < low:
                cell[3] = DOWN


def _fmt(value: float, low: float, high: float, mark: str = "", n: int | None = None) -> str:
    """A cell: ``0.452 [0.361, 0.543] ▲`` (value, bootstrap interval, mark); a pooled control
    cell ``0.250 (0.106–0.403, n=10)`` (median, min–max over the controls, their number)."""
    if math.isnan(value):
        return ""
    if n:
        return f"{value:.3f} ({low:.3f}–{high:.3f}, n={n})"
    return f"{interval_text(value, low, high)} {mark}".rstrip()


def _caption(metric: str) -> str:
    return (
        f"Values: `{metric}` [95% bootstrap interval over queries]. Each network's trained "
        f"weights stand beside its random-init control: {UP} the trained row's interval lies "
        f"above the control's value at that layer, {DOWN} below it. A network with several "
        "controls (seeds) has them in one column, median (min–max, n = controls), and its marks "
        "compare with all of them: above the highest, below the lowest. Baselines in the last "
        "row."
    )


def markdown_pivot(dataset: str, data: dict, metric: str = "auc") -> str:
    lines = [f"# {dataset}: {metric} per layer and network", "", _caption(metric), ""]
    for (reference, query), pair in data.items():
        for encoder, enc in pair["encoders"].items():
            lines += [f"## {reference} (reference) vs {query} (query), encoder `{encoder}`", ""]
            cols = enc["columns"]
            lines.append("| layer | " + " | ".join(column_name(c) for c in cols) + " |")
            lines.append("|---|" + "---|" * len(cols))
            for layer in enc["layers"]:
                cells = [_fmt(*enc["cells"].get((layer, c), [math.nan] * 3)) for c in cols]
                lines.append(f"| {layer} | " + " | ".join(cells) + " |")
            if pair["baselines"]:
                text = " · ".join(f"{m} {_fmt(v, lo, hi)}" for m, v, lo, hi in pair["baselines"])
                lines.append("| *baselines* | " + text + " |" + " |" * (len(cols) - 1))
            lines.append("")
    return "\n".join(lines)


def html_pivot(dataset: str, data: dict, metric: str = "auc") -> str:
    esc = html.escape
    parts = [
        "<!DOCTYPE html>",
        f"<html><head><meta charset='utf-8'><title>{esc(dataset)}: {esc(metric)} per layer</title>",
        "<style>body{font-family:sans-serif;font-size:13px}table{border-collapse:collapse;"
        "margin-bottom:1.5em}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
        "th{background:#f3f3f3}td.l{text-align:left}th.c,td.c{color:#888}"
        "tr.base td{text-align:left;background:#fafafa}</style></head><body>",
        f"<h1>{esc(dataset)}: {esc(metric)} per layer and network</h1>",
        f"<p>{esc(_caption(metric)).replace('`', '')}</p>",
    ]
    for (reference, query), pair in data.items():
        for encoder, enc in pair["encoders"].items():
            cols = enc["columns"]
            parts.append(
                f"<h2>{esc(reference)} (reference) vs {esc(query)} (query), encoder "
                f"<code>{esc(encoder)}</code></h2><table><tr><th>layer</th>"
            )
            for c in cols:
                cls = " class='c'" if is_control(c[1]) else ""
                parts.append(f"<th{cls}>{esc(column_name(c))}</th>")
            parts.append("</tr>")
            for layer in enc["layers"]:
                parts.append(f"<tr><td class='l'>{esc(layer)}</td>")
                for c in cols:
                    cls = " class='c'" if is_control(c[1]) else ""
                    text = _fmt(*enc["cells"].get((layer, c), [math.nan] * 3))
                    parts.append(f"<td{cls}>{esc(text)}</td>")
                parts.append("</tr>")
            if pair["baselines"]:
                text = " · ".join(f"{m} {_fmt(v, lo, hi)}" for m, v, lo, hi in pair["baselines"])
                parts.append(
                    f"<tr class='base'><td class='l'><i>baselines</i></td>"
                    f"<td colspan='{len(cols)}'>{esc(text)}</td></tr>"
                )
            parts.append("</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def pivot_table(conf: dict, inputs: dict, output: dict) -> dict:
    """Rule ``pivot_table``: ``conf``: ``dataset``, ``metric``; ``inputs``: ``table`` (the
    dataset's table CSV); ``output``: ``markdown``, ``html``."""
    with open(inputs["table"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    metric = conf.get("metric", "auc")
    data = pivot(rows, metric)
    save_text(output["markdown"], markdown_pivot(conf["dataset"], data, metric) + "\n")
    save_text(output["html"], html_pivot(conf["dataset"], data, metric) + "\n")
    return data
