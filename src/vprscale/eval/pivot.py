"""The paper's AUC tables as a reader wants them (rule ``pivot_table``): per dataset, pair and
encoder, the layers (rows) against the networks (columns), each network's trained weights beside
its random-init control, and the baselines as a footer row.

A trained cell is marked ``▲`` when the low end of its bootstrap interval lies above its
control's value at that layer, ``▼`` when the high end lies below it (the measured gain or loss of
training is outside the trained row's interval), and nothing otherwise. Conv layers appear under
each encoder they were encoded with; fc layers (always flat) under ``none``; cross-layer labels
(``conv5+conv6``) under ``crosslayer``. Markdown and HTML, one file each per dataset.
"""

from __future__ import annotations

import csv
import html
import math

from vprscale.eval.style import (
    CONTROL_WEIGHTS,
    interval_text,
    is_control,
    metric_cell,
    order_columns,
    short_weights,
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
    """``{(reference, query): {"encoders": {encoder: {"columns": [(network, weights)],
    "layers": [layer], "cells": {(layer, (network, weights)): (value, low, high, mark)}}},
    "baselines": [(method, value, low, high)]}}`` of a dataset table's rows."""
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
        column = (r["network"], r["weights"])
        if column not in enc["columns"]:
            enc["columns"].append(column)
        if r["layer"] not in enc["layers"]:
            enc["layers"].append(r["layer"])
        enc["cells"][(r["layer"], column)] = [*cell, ""]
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
            enc["columns"] = order_columns(enc["columns"])
            enc["layers"].sort(key=_layer_key)
            _mark(enc)
    return out


def _mark(enc: dict) -> None:
    """▲ / ▼ on each trained cell whose interval lies wholly above / below its control."""
    for layer in enc["layers"]:
        for network, weights in enc["columns"]:
            if is_control(weights):
                continue
            cell = enc["cells"].get((layer, (network, weights)))
            control = enc["cells"].get((layer, (network, CONTROL_WEIGHTS)))
            if cell is None or control is None or math.isnan(control[0]):
                continue
            if cell[1] > control[0]:
                cell[3] = UP
            elif cell[2] < control[0]:
                cell[3] = DOWN


def _fmt(value: float, low: float, high: float, mark: str = "") -> str:
    return f"{interval_text(value, low, high)} {mark}".rstrip() if not math.isnan(value) else ""


def _header(column: tuple[str, str]) -> str:
    network, weights = column
    return f"{network} ({short_weights(weights)})"


def _caption(metric: str) -> str:
    return (
        f"Values: `{metric}` [95% bootstrap interval over queries]. Each network's trained "
        f"weights stand beside its random-init control: {UP} the trained row's interval lies "
        f"above the control's value at that layer, {DOWN} below it. Baselines in the last row."
    )


def markdown_pivot(dataset: str, data: dict, metric: str = "auc") -> str:
    lines = [f"# {dataset}: {metric} per layer and network", "", _caption(metric), ""]
    for (reference, query), pair in data.items():
        for encoder, enc in pair["encoders"].items():
            lines += [f"## {reference} (reference) vs {query} (query), encoder `{encoder}`", ""]
            cols = enc["columns"]
            lines.append("| layer | " + " | ".join(_header(c) for c in cols) + " |")
            lines.append("|---|" + "---|" * len(cols))
            for layer in enc["layers"]:
                cells = [_fmt(*enc["cells"].get((layer, c), [math.nan] * 4)) for c in cols]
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
                parts.append(f"<th{cls}>{esc(_header(c))}</th>")
            parts.append("</tr>")
            for layer in enc["layers"]:
                parts.append(f"<tr><td class='l'>{esc(layer)}</td>")
                for c in cols:
                    cls = " class='c'" if is_control(c[1]) else ""
                    text = _fmt(*enc["cells"].get((layer, c), [math.nan] * 4))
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
