"""Pooling encoders of one conv map: ``multiscale`` (the paper's) and ``holistic`` (SPoC / MAC).

``multiscale`` (Chen et al. 2017, Section III-B): each feature map is divided into an S x S grid
for every S of ``levels`` (the paper: 1, 2, 3, 4 -> 1 + 4 + 9 + 16 = 30 cells) and each cell is
max-pooled; the values are concatenated over maps, channel-major (``(C, cells)`` flattened: 256 x
30 = 7680 for a 256-map conv5). How the cell borders are drawn is ``cells``:

- ``adaptive`` (default): overlapping adaptive bins, as spatial pyramid pooling and
  ``torch.nn.functional.adaptive_max_pool2d`` draw them: cell ``i`` of ``S`` over ``H`` rows is
  rows ``floor(i H / S) .. ceil((i + 1) H / S) - 1``. Every row is in a cell; neighbouring cells
  share a row when ``S`` does not divide ``H`` (13 rows, S = 2: rows 0-6 and 6-12).
- ``split``: a non-overlapping split, rows ``floor(i H / S) .. floor((i + 1) H / S) - 1`` (13 rows,
  S = 2: rows 0-5 and 6-12); needs ``H >= S``.
- ``vprbench``: VPR-Bench's AMOSNet/HybridNet code (``VPR_Techniques/AMOSNet.py``), which pools
  fixed slices of the 13 x 13 conv5 map that leave out some rows and columns: cell ``i`` is rows
  ``i w + (i > 0) .. (i + 1) w - 1`` with ``w = floor(H / S)`` (13 rows, S = 2: ``0:6`` and
  ``7:12``, leaving out rows 6 and 12; S = 4: ``0:3, 4:6, 7:9, 10:12``). On a 13 x 13 map these
  are exactly VPR-Bench's slices (``tests/test_encoders.py`` checks them against the literal
  list); other map sizes follow the same formula and need ``H >= 2 S``. VPR-Bench compares these
  descriptors with L1 (``1 - sum |q - r| / 256^2``, the same ranking as ``metric: l1``), so set
  ``metric: l1`` and ``normalise: none`` to set numbers beside VPR-Bench's.

``holistic``: one global pooling of the whole map per channel: ``sum`` (SPoC, Babenko &
Lempitsky, ICCV 2015; the default) or ``max`` (MAC). The default is sum pooling because max
pooling of the whole map is already the S = 1 level of ``multiscale``, so sum pooling is the
holistic encoder that adds information to the comparison; SPoC's PCA whitening (fitted on the
reference traverse, never on queries) is ``whiten: <dimensions>`` (0 = off, the default: the
synthetic reference traverses have fewer images than conv5 has channels, too few to estimate a
whitening). SPoC's centring prior is not applied. Both L2-normalise by default (``normalise``).

All pooling is vectorised over images and maps: numpy reductions over the whole chunk
``(n, C, H, W)``, a few per pyramid cell.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence

import numpy as np

from vprscale.encoders import (
    NORMALISE,
    check_choice,
    check_int,
    check_maps,
    normalise,
    register_encoder,
)
from vprscale.encoders.pca import StreamingPCA, project

CELLS = ("adaptive", "split", "vprbench")


def cell_bounds(size: int, s: int, cells: str = "adaptive") -> list[tuple[int, int]]:
    """The ``[start, end)`` ranges of the ``s`` cells along an axis of ``size`` positions."""
    if s < 1:
        raise ValueError(f"pyramid level must be >= 1, got {s}")
    if cells == "adaptive":
        return [((i * size) // s, math.ceil((i + 1) * size / s)) for i in range(s)]
    if cells == "split":
        if size < s:
            raise ValueError(
                f"cells: split needs at least {s} rows/columns for level {s}, the map has {size} "
                "(use cells: adaptive)"
            )
        return [((i * size) // s, ((i + 1) * size) // s) for i in range(s)]
    if cells == "vprbench":
        w = size // s
        bounds = [(i * w + (1 if i else 0), (i + 1) * w) for i in range(s)]
        if any(end <= start for start, end in bounds):
            raise ValueError(
                f"cells: vprbench needs at least {2 * s} rows/columns for level {s} (VPR-Bench's "
                f"slices are drawn for 13 x 13 maps); the map has {size} (use cells: adaptive)"
            )
        return bounds
    raise ValueError(f"cells must be one of {', '.join(CELLS)}; got {cells!r}")


def pyramid_cells(
    height: int, width: int, levels: Sequence[int], cells: str
) -> list[tuple[int, int, int, int]]:
    """Every cell ``(r0, r1, c0, c1)`` of the pyramid, level by level, row-major within a level."""
    out = []
    for s in levels:
        rows, cols = cell_bounds(height, s, cells), cell_bounds(width, s, cells)
        out += [(r0, r1, c0, c1) for r0, r1 in rows for c0, c1 in cols]
    return out


def multiscale_pool(x: np.ndarray, levels: Sequence[int] = (1, 2, 3, 4), cells="adaptive"):
    """``(n, C, H, W)`` -> ``(n, C * n_cells)``: the max of every pyramid cell, channel-major
    (cells level by level, row-major within a level).

    Separable and contiguous: the chunk is laid out ``(H, W, n, C)`` once, then a cell's max is an
    elementwise maximum over its rows (whole ``(W, n, C)`` slabs) followed by one over its
    columns, so every reduction runs over contiguous memory (about 5x numpy's strided
    ``max(axis=(2, 3))`` and faster than torch's ``adaptive_max_pool2d`` here).
    """
    n, c, h, w = x.shape
    xt = np.ascontiguousarray(np.asarray(x, dtype=np.float32).transpose(2, 3, 0, 1))
    out = np.empty((n, c, sum(s * s for s in levels)), dtype=np.float32)
    k = 0
    for s in levels:
        cols = cell_bounds(w, s, cells)
        for r0, r1 in cell_bounds(h, s, cells):
            rows = xt[r0:r1].max(axis=0)  # (W, n, C)
            for c0, c1 in cols:
                out[:, :, k] = rows[c0:c1].max(axis=0)
                k += 1
    return out.reshape(n, -1)


def _check_multiscale(conf: dict, channels: list[int]) -> None:
    levels = conf["levels"]
    if not isinstance(levels, list) or not levels:
        raise ValueError(f"levels must be a non-empty list of grid sizes S, got {levels!r}")
    for i, s in enumerate(levels):
        if isinstance(s, bool) or not isinstance(s, int) or s < 1:
            raise ValueError(f"levels[{i}] must be an integer S >= 1 (S x S cells), got {s!r}")
    check_choice(conf, "cells", CELLS)
    check_choice(conf, "normalise", NORMALISE)


def _check_holistic(conf: dict, channels: list[int]) -> None:
    check_choice(conf, "pooling", ("sum", "max"))
    check_choice(conf, "normalise", NORMALISE)
    check_int(conf, "whiten", 0, channels[0], f", the {channels[0]} channels of the layer")


@register_encoder(
    "multiscale",
    default_conf={
        "levels": [1, 2, 3, 4],
        "cells": "adaptive",
        "normalise": "l2",
        "metric": "cosine",
    },
    check=_check_multiscale,
)
def multiscale(maps: Sequence[np.ndarray], conf: dict, state: dict | None = None) -> np.ndarray:
    check_maps(maps, 1, "multiscale")
    levels = [int(s) for s in conf["levels"]]
    return normalise(multiscale_pool(maps[0], levels, conf["cells"]), conf["normalise"])


def _global_pool(x: np.ndarray, pooling: str) -> np.ndarray:
    if pooling == "sum":
        return x.sum(axis=(2, 3), dtype=np.float32)
    if pooling == "max":
        return x.max(axis=(2, 3)).astype(np.float32, copy=False)
    raise ValueError(f"holistic pooling must be sum or max; got {pooling!r}")


def _fit_holistic(chunks: Callable[[], Iterator[Sequence[np.ndarray]]], conf: dict) -> dict:
    pca = None
    for maps in chunks():
        pooled = normalise(_global_pool(maps[0], conf["pooling"]), "l2")
        if pca is None:
            pca = StreamingPCA(pooled.shape[1])
        pca.update(pooled)
    if pca is None:
        raise ValueError("holistic whitening: the reference traverse has no images")
    return pca.result(int(conf["whiten"]), whiten=True, what="holistic whiten")


@register_encoder(
    "holistic",
    default_conf={"pooling": "sum", "whiten": 0, "normalise": "l2", "metric": "cosine"},
    fit=_fit_holistic,
    needs_fit=lambda conf: int(conf["whiten"]) > 0,
    check=_check_holistic,
)
def holistic(maps: Sequence[np.ndarray], conf: dict, state: dict | None = None) -> np.ndarray:
    check_maps(maps, 1, "holistic")
    pooled = _global_pool(maps[0], conf["pooling"])
    if int(conf["whiten"]) > 0:
        if state is None:
            raise ValueError("holistic with whiten > 0 needs its fitted state (the PCA)")
        pooled = project(normalise(pooled, "l2"), state)
    return normalise(pooled, conf["normalise"])
