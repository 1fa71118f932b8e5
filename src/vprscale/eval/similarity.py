"""Similarity matrices of one pair (rule ``similarity_figure``): each method's query x reference
matrix as an image, with the ground truth overlaid.

One panel per match file: the pixel methods (SeqSLAM's sequence scores, SAD, bag-of-words) and
every network at the figure rows (conv5, flat), trained and control alike. The ground truth's
hard matches are outlined in cyan, and each query's best reference is a dot: green where it is a
true match, red where it is not. A ``topk``-mode match file has no dense matrix: its panel shows
the K kept scores in place (blank elsewhere). Large matrices are shown block-max reduced to at
most ``max_side`` pixels a side (the title says so).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vprscale.io import atomic_path


def _dense(path: str | Path, n_refs: int) -> np.ndarray:
    from vprscale.match.matchfile import load_matches

    m = load_matches(path)
    if m.similarity is not None:
        return np.asarray(m.similarity, dtype=np.float32)
    dense = np.full((m.topk.indices.shape[0], n_refs), np.nan, np.float32)
    rows = np.repeat(np.arange(dense.shape[0]), m.topk.indices.shape[1])
    valid = m.topk.indices.ravel() >= 0
    dense[rows[valid], m.topk.indices.ravel()[valid]] = m.topk.scores.ravel()[valid]
    return dense


def _reduce(a: np.ndarray, max_side: int) -> tuple[np.ndarray, int]:
    """Block-max reduction to at most ``max_side`` per side; returns (image, factor)."""
    k = max(1, math.ceil(max(a.shape) / max_side))
    if k == 1:
        return a, 1
    h, w = (-(-a.shape[0] // k)) * k, (-(-a.shape[1] // k)) * k
    # nanmax without its all-NaN warning (no warnings filter: this may run in a thread beside
    # other jobs): NaN and the padding count as -inf, and a block with no number is NaN
    pad = np.full((h, w), -np.inf, np.float32)
    pad[: a.shape[0], : a.shape[1]] = np.where(np.isnan(a), -np.inf, a)
    valid = np.zeros((h, w), bool)
    valid[: a.shape[0], : a.shape[1]] = ~np.isnan(a)
    blocks = pad.reshape(h // k, k, w // k, k).max(axis=(1, 3))
    blocks[~valid.reshape(h // k, k, w // k, k).any(axis=(1, 3))] = np.nan
    return blocks, k


def panel_label(path: str | Path) -> str:
    """``sad``, or ``cnn amosnet conv5/none`` with the model folder's name (``amosnet_random``)."""
    parts = Path(path).with_suffix("").parts
    if "cnn" in parts or "cnn+seq" in parts:
        i = parts.index("cnn") if "cnn" in parts else parts.index("cnn+seq")
        method, model, layer, encoder = parts[i : i + 4]
        return f"{method} {model} {layer}/{encoder}"
    return parts[-1]


def similarity_figure(conf: dict, inputs: dict, output: str) -> dict:
    """Rule ``similarity_figure``: ``conf``: ``max_side``; ``inputs``: ``matches`` (match files)
    and ``ground_truth``; ``output``: the figure (PNG). Returns each panel's best-match accuracy
    (R@1 over queries with a true match)."""

    from vprscale.datasets.groundtruth import load_ground_truth
    from vprscale.eval.style import subplots

    truth, meta = load_ground_truth(inputs["ground_truth"])
    mask = truth.hard.toarray().astype(bool)
    has_match = mask.any(axis=1)
    max_side = int(conf.get("max_side", 600))
    gt, _ = _reduce(mask.astype(np.float32), max_side)  # the same outline on every panel
    paths = list(inputs["matches"])
    ncols = min(4, max(len(paths), 1))
    nrows = -(-max(len(paths), 1) // ncols)
    fig, axes = subplots(nrows, ncols, figsize=(3.1 * ncols, 3.2 * nrows), dpi=110, squeeze=False)
    scores = {}
    for ax, path in zip(axes.flat, paths, strict=False):
        sim = _dense(path, mask.shape[1])
        label = panel_label(path)
        if sim.shape != mask.shape:
            raise ValueError(
                f"{path}: similarity of shape {sim.shape}, but the ground truth "
                f"{inputs['ground_truth']} is {mask.shape}"
            )
        filled = np.where(np.isnan(sim), -np.inf, sim)
        best = filled.argmax(axis=1)
        correct = mask[np.arange(len(best)), best]
        scores[label] = float(correct[has_match].mean()) if has_match.any() else math.nan
        image, k = _reduce(sim, max_side)
        finite = image[np.isfinite(image)]
        lo, hi = np.percentile(finite, [2, 98]) if finite.size else (0.0, 1.0)
        ax.imshow(
            image,
            cmap="magma",
            vmin=lo,
            vmax=hi if hi > lo else lo + 1e-6,
            interpolation="nearest",
            aspect="auto",
        )
        ax.contour(gt > 0, levels=[0.5], colors="cyan", linewidths=0.5)
        q = np.arange(len(best))
        ax.scatter(best[correct] / k, q[correct] / k, s=5, c="#2ca02c", linewidths=0)
        ax.scatter(best[~correct] / k, q[~correct] / k, s=5, c="#d62728", linewidths=0)
        title = f"{label}\nR@1 {scores[label]:.2f}" + (f" (1:{k} block max)" if k > 1 else "")
        ax.set_title(title, fontsize=7)
        ax.set_xlabel("reference", fontsize=7)
        ax.set_ylabel("query", fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(paths) :]:
        ax.axis("off")
    fig.suptitle(
        f"{meta.get('dataset', '')}: {meta.get('reference', '')} (reference) vs "
        f"{meta.get('query', '')} (query) - similarity (bright = similar), ground truth in "
        "cyan, best matches green (true) / red (false)",
        fontsize=8,
        x=0.01,
        ha="left",
    )
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    with atomic_path(output) as tmp:
        fig.savefig(tmp, format="png")
    return scores
