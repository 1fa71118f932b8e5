"""SeqSLAM exactly as OpenSeqSLAM's MATLAB code computes it (Suenderhauf, 2013), vectorised.

:mod:`vprscale.baselines.seqslam` is the "improved" variant, with deliberate departures (its
docstring,
(a)-(g)). This module reproduces ``openSeqSLAM.m`` with its ``defaultParameters.m``: the same
preprocessed uint8 images, the same difference matrix, the same contrast enhancement and the same
sequence search, down to the numeric types, the window borders, NaN/inf and ties.

Conventions at the API boundary are vprscale's: matrices are ``(n_queries, n_references)`` (rows
are query frames). OpenSeqSLAM stores them transposed (database rows, query columns); indices here
are 0-based where OpenSeqSLAM's are 1-based. Difference matrices: lower = better; ``similarity``:
higher = better; ``confidence``: higher = more confident.

What the MATLAB code does, step by step (``params`` are the defaults):

1. ``doPreprocessing``: ``imread``, ``rgb2gray`` (uint8: ``round(0.298936021293775 R +
   0.587043074451121 G + 0.114020904255103 B)``), no resizing (``DO_RESIZE = 0`` in
   ``defaultParameters``: the images must already have the target size), then ``patchNormalize``:
   per non-overlapping ``p x p`` patch, in double, ``z = (x - mean) / std`` (``std`` with
   ddof=1), stored into the uint8 image as ``127 + round(z)`` (MATLAB: round half away from zero,
   saturate to 0..255, NaN -> 0). A constant patch gives ``0/0 = NaN`` and so becomes **0**, 127
   below the normalised level. The uint8 images are then converted to ``single``.
2. ``doDifferenceMatrix``: ``D(i, :) = sum(abs(d)) / n`` in single precision, where ``n`` is the
   number of **database** images (not the number of pixels, as the code's ``n`` reads). The sum
   of at most 65793 absolute differences of integers is exact in single precision, so ``D`` is
   ``float32(SAD) / float32(n_references)``, correctly rounded; the integer SADs are computed
   here by a compiled uint8 kernel (:mod:`vprscale.baselines.sadkernel`).
3. ``doContrastEnhancement``: for every database index ``i`` the window ``max(1, i - R/2) ..
   min(n, i + R/2)`` along the database axis, ``DD = (D - mean(v)) ./ std(v)`` in single
   precision, then ``DD - min(min(DD))`` (NaN ignored by ``min``). ``std`` of a window of equal
   values is 0 and gives NaN (``0/0``) or +-inf; they are kept, as MATLAB keeps them.
4. ``doFindMatches`` / ``findSingleMatch``: ``ds`` is made even; queries ``N = ds/2 + 1 .. Q -
   ds/2`` are searched, the first and last ``ds/2`` get no match. The velocities are ``move / ds``
   for ``move = vmin*ds : vmax*ds`` (MATLAB colon, step 1): ``vskip`` is never used, the step is
   ``1/ds`` (0.1 with the defaults, as ``vskip``). The trajectory of start ``s`` visits query
   frames ``N - ds/2 + k`` and database frames ``s + floor(k * v)``, ``k = 0..ds``; a row of
   ``inf`` appended to ``DD`` replaces every point past the database's end, and the loop over
   ``s`` runs over ``1 .. n + 1`` (the appended row included, its score always inf). ``score(s) =
   min over v of sum over k`` (single precision; ``min`` ignores NaN). The match is ``min_idx +
   ds/2`` (the start plus ``ds/2``, not the frame the trajectory passes at the query's time) with
   ``min / min2``, ``min2`` the lowest score outside ``min_idx - Rwindow/2 .. min_idx +
   Rwindow/2`` (clipped to ``1 .. n + 1``). ``min`` returns the first index of a tie.

Numerics reproduced: sums in single precision are accumulated sequentially in MATLAB's order
(along the window, along the trajectory), every other operation is one IEEE operation in the
type MATLAB uses (double in the patch normalisation, single for ``D``, ``DD`` and the scores,
double for ``min / min2``). MATLAB's and Octave's internal summation order is not specified, so
``DD`` and the scores agree with theirs to float32 precision; integer sums (patches of the default
size, the difference matrix) are exact in any order.

Where this module has to decide what MATLAB leaves undefined (all outside the default
parameters):

- Images whose size differs from ``image_size`` are resized with ``cv2.INTER_LANCZOS4`` (closest
  to MATLAB's ``imresize(..., 'lanczos3')``, not bit-exact and not antialiased); OpenSeqSLAM's
  defaults would not resize them at all and fail. An image already of the target size is never
  resized (MATLAB's ``imresize`` to the same size is the identity too).
- A grey ``(H, W)`` image is taken as ``rgb2gray``'s result (MATLAB's ``rgb2gray`` rejects or
  passes it through, depending on the version).
- ``min2`` over an empty set (MATLAB would fail) is ``+inf``, so the ratio is 0.
- OpenSeqSLAM fails when there are more velocities than ``ds + 1`` (``repmat(v', 1,
  length(idx_add))``); here every velocity is searched.
- A searched query whose minimum score is not finite (no trajectory inside the database), or
  whose reported index ``min_idx + ds/2`` lies past the database's end (possible only for
  ``vmin < 0.5``), counts as unmatched here; MATLAB reports an index with a NaN ratio, or an
  index that does not exist.
"""

from __future__ import annotations

import functools
import math
import numbers
import os
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vprscale.baselines.sad import warn_short, write_difference, write_preprocessed
from vprscale.baselines.seqslam import merge_conf, read_frames, row_blocks, run_blocks
from vprscale.log import logger
from vprscale.match.matchfile import Matches, save_matches

# MATLAB's rgb2gray coefficients (the first row of inv([1 0.956 0.621; 1 -0.272 -0.647; 1 -1.106
# 1.703]), as rgb2gray.m hard-codes them)
RGB2GRAY = (0.298936021293775, 0.587043074451121, 0.114020904255103)

_MAX_EXACT_PIXELS = (1 << 24) // 255  # float32 sums of |a - b| <= 255 stay exact below 2**24


# --------------------------------------------------------------------------------------------
# MATLAB numerics


def _round_half_away(x: np.ndarray) -> np.ndarray:
    """MATLAB's ``round``: to the nearest integer, halves away from zero (NaN stays NaN).

    ``trunc`` and ``x - trunc(x)`` are exact, so a value just below a half (0.49999999999999994)
    is not rounded up, as ``floor(x + 0.5)`` would.
    """
    x = np.asarray(x, dtype=np.float64)
    whole = np.trunc(x)
    return whole + np.where(np.abs(x - whole) >= 0.5, np.sign(x), 0.0)


def _to_uint8(x: np.ndarray) -> np.ndarray:
    """MATLAB's conversion of double to uint8: round half away, saturate to 0..255, NaN -> 0."""
    y = _round_half_away(x)
    y = np.nan_to_num(y, nan=0.0, posinf=255.0, neginf=0.0)
    return np.clip(y, 0.0, 255.0).astype(np.uint8)


def _rgb2gray(img: np.ndarray) -> np.ndarray:
    """MATLAB's ``rgb2gray`` of a uint8 image (double weighted sum, rounded to uint8)."""
    rgb = img[..., :3].astype(np.float64)
    grey = RGB2GRAY[0] * rgb[..., 0] + RGB2GRAY[1] * rgb[..., 1] + RGB2GRAY[2] * rgb[..., 2]
    return _to_uint8(grey)


def _seq_sum(terms) -> np.ndarray:
    """Sequential sum of an iterable of equally shaped arrays, in their dtype (MATLAB's order)."""
    it = iter(terms)
    acc = np.array(next(it), copy=True)
    for term in it:
        acc += term
    return acc


# --------------------------------------------------------------------------------------------
# preprocessing


def _patch_normalise_exact(images: np.ndarray, patch_size: int) -> np.ndarray:
    """OpenSeqSLAM's ``patchNormalize`` (mode 1) of a ``(N, h, w)`` uint8 stack -> uint8."""
    n_img, h, w = images.shape
    p = patch_size
    if h % p or w % p:
        raise ValueError(
            f"image of {w}x{h} pixels is not divisible into {p}x{p} patches; expected width and "
            f"height to be multiples of {p}"
        )
    blocks = images.astype(np.float64).reshape(n_img, h // p, p, w // p, p)
    # MATLAB's pp = p(:) is column-major: column j, then row i; sums are sequential in that order
    # (exact anyway for integer pixels and p*p a power of two, e.g. the default p = 8)
    order = [(i, j) for j in range(p) for i in range(p)]
    n = p * p
    mean = _seq_sum(blocks[:, :, i, :, j] for i, j in order) / n
    dev = blocks - mean[:, :, None, :, None]
    ss = _seq_sum(dev[:, :, i, :, j] * dev[:, :, i, :, j] for i, j in order)
    std = np.sqrt(ss / max(n - 1, 1))  # MATLAB's std of one element is 0
    with np.errstate(invalid="ignore", divide="ignore"):
        z = dev / std[:, :, None, :, None]  # constant patch: 0/0 = NaN
    return _to_uint8(127.0 + _round_half_away(z)).reshape(n_img, h, w)


def _grey_resized(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """``rgb2gray`` and (only if the size differs) Lanczos resizing: ``(height, width)`` uint8."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(
            f"OpenSeqSLAM's exact preprocessing takes uint8 images (as imread gives them); "
            f"got {img.dtype}"
        )
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3 and img.shape[2] in (3, 4):  # imread returns RGB, the alpha separately
        img = _rgb2gray(img)
    elif img.ndim != 2:
        raise ValueError(f"expected a grey (H, W) or colour (H, W, 3) image; got shape {img.shape}")
    if img.shape[0] < 1 or img.shape[1] < 1:
        raise ValueError(f"empty image of shape {img.shape}")
    if img.shape != (height, width):
        # not bit-exact: MATLAB's imresize(img, [h w], 'lanczos3') antialiases, OpenCV does not
        img = cv2.resize(img, (width, height), interpolation=cv2.INTER_LANCZOS4)
    return img


def preprocess_image_exact(image: np.ndarray, conf: Mapping[str, Any] | None = None) -> np.ndarray:
    """OpenSeqSLAM's preprocessing of one image: ``rgb2gray`` and ``patchNormalize``.

    Args:
        image: ``(H, W, 3)`` RGB (``(H, W, 4)`` RGBA, alpha ignored) or ``(H, W)`` grey uint8.
        conf: SeqSLAM config; uses ``image_size`` (width, height) and ``patch_size``.

    Returns:
        ``(height, width)`` uint8: ``127 + round(z)`` per patch, 0 for a constant patch. An image
        of another size is resized first (``cv2.INTER_LANCZOS4``, not bit-exact; module docstring).
    """
    conf = merge_conf(conf)
    width, height = conf["image_size"]
    grey = _grey_resized(image, width, height)
    return _patch_normalise_exact(grey[None], conf["patch_size"])[0]


def preprocess_traverse_exact(
    paths: Sequence[str | os.PathLike],
    conf: Mapping[str, Any] | None = None,
    num_workers: int | None = None,
) -> np.ndarray:
    """Read and preprocess a traverse exactly as OpenSeqSLAM: ``(N, height, width)`` uint8.

    Files are read in colour with :func:`vprscale.io.read_image` (RGB, as MATLAB's ``imread``;
    it raises naming an unreadable file) in ``num_workers`` threads (default: up to 4), converted
    with ``rgb2gray``, then patch-normalised together. Order: that of ``paths``.
    """
    from vprscale.io import read_image

    conf = merge_conf(conf)
    paths = list(paths)
    width, height = conf["image_size"]
    grey = np.empty((len(paths), height, width), dtype=np.uint8)

    def load(path: str | os.PathLike) -> np.ndarray:
        return _grey_resized(read_image(path), width, height)

    read_frames(paths, load, grey, "OpenSeqSLAM preprocessing", num_workers)
    out = _patch_normalise_exact(grey, conf["patch_size"])
    logger.info("OpenSeqSLAM preprocessing: %d frames at %dx%d", len(paths), width, height)
    return out


# --------------------------------------------------------------------------------------------
# difference matrix and contrast enhancement


def _as_uint8_rows(x: np.ndarray, name: str) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype != np.uint8:
        raise ValueError(
            f"{name} images must be uint8 (OpenSeqSLAM's preprocessing); got {x.dtype}"
        )
    if x.ndim < 2 or x.shape[0] < 1:
        raise ValueError(f"{name} images must have shape (N, ...) with N >= 1; got {x.shape}")
    return x.reshape(x.shape[0], -1)


def difference_matrix_exact(
    query_u8: np.ndarray, reference_u8: np.ndarray, chunk_size: int = 1024, threads: int = 1
) -> np.ndarray:
    """OpenSeqSLAM's difference matrix: ``sum |query - reference| / n_references``, float32.

    Args:
        query_u8: ``(Q, h, w)`` (or ``(Q, n)``) uint8 preprocessed query frames.
        reference_u8: ``(R, h, w)`` uint8 preprocessed reference (database) frames.
        chunk_size: query rows per call of the SAD kernel: it bounds the integer matrix held at
            once to ``chunk_size x R`` (the results do not depend on it).
        threads: threads of the SAD kernel.

    Returns:
        ``(Q, R)`` float32 ``float32(SAD[q, r]) / float32(R)`` (lower = better); the division by
        the number of *reference frames* is OpenSeqSLAM's (module docstring, 2.). The SADs are
        exact integers (:func:`vprscale.baselines.sadkernel.sad_matrix`); up to 65793 pixels
        they are below ``2**24`` and so exact in float32, as MATLAB's single-precision sum is.
        Larger images: the integer goes to float32 through float64, as the float64 sum of
        exact float32 partial sums that this function used to compute did.
    """
    from vprscale.baselines.sadkernel import pad_rows, sad_matrix

    q = _as_uint8_rows(query_u8, "query")
    r = _as_uint8_rows(reference_u8, "reference")
    if q.shape[1] != r.shape[1]:
        raise ValueError(f"query and reference images differ in size: {q.shape[1]} vs {r.shape[1]}")
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    n_q, n_r, n_px = q.shape[0], r.shape[0], q.shape[1]
    q, r = pad_rows(q), pad_rows(r)  # once, not per chunk (zero columns add nothing)
    out = np.empty((n_q, n_r), dtype=np.float32)
    for start in range(0, n_q, chunk_size):
        sad = sad_matrix(q[start : start + chunk_size], r, threads=threads)
        if n_px > _MAX_EXACT_PIXELS:
            sad = sad.astype(np.float64)
        out[start : start + chunk_size] = sad  # to float32, rounded to nearest
    out /= np.float32(n_r)
    return out


def _difference_matrix_faiss(
    query_u8: np.ndarray, reference_u8: np.ndarray, chunk_size: int = 1024
) -> np.ndarray:
    """:func:`difference_matrix_exact` as it was computed before the SAD kernel, for the bench and
    the tests that compare the two: faiss's float32 L1 kernel on the integer-valued images (exact:
    every partial sum is an integer below ``2**24``), images of more than 65793 pixels summed in
    pixel spans in float64. Threads: faiss's OpenMP setting."""
    import faiss

    q = _as_uint8_rows(query_u8, "query")
    r = _as_uint8_rows(reference_u8, "reference")
    n_q, n_r, n_px = q.shape[0], r.shape[0], q.shape[1]
    cuts = list(range(0, n_px, _MAX_EXACT_PIXELS)) + [n_px]
    spans = list(zip(cuts[:-1], cuts[1:], strict=True))
    refs = [np.ascontiguousarray(r[:, a:b], dtype=np.float32) for a, b in spans]
    out = np.empty((n_q, n_r), dtype=np.float32)
    for start in range(0, n_q, chunk_size):
        block = q[start : start + chunk_size]
        sad = np.zeros((block.shape[0], n_r), dtype=np.float64 if len(spans) > 1 else np.float32)
        for (a, b), ref in zip(spans, refs, strict=True):
            sad += faiss.pairwise_distances(
                np.ascontiguousarray(block[:, a:b], dtype=np.float32), ref, metric=faiss.METRIC_L1
            )
        out[start : start + chunk_size] = sad
    out /= np.float32(n_r)
    return out


def enhance_contrast_exact(
    D: np.ndarray, window: int = 10, num_threads: int | None = None
) -> np.ndarray:
    """OpenSeqSLAM's ``doContrastEnhancement`` in single precision (lower = better).

    For every reference ``r`` (OpenSeqSLAM's database row ``i``) and query ``q``, with the window
    ``v = D[q, max(0, r - window/2) : min(R - 1, r + window/2) + 1]``::

        DD[q, r] = (D[q, r] - mean(v)) / std(v)      # std with ddof=1, 0 for one element

    in float32 with sequential window sums, then ``DD - nanmin(DD)``. NaN (``0/0``, a window of
    equal values) and inf are kept, as MATLAB keeps them.

    Returns:
        ``(Q, R)`` float32.
    """
    if (
        isinstance(window, bool)
        or not isinstance(window, numbers.Integral)
        or window < 0
        or window % 2
    ):
        raise ValueError(f"enhance_window must be an even integer >= 0; got {window!r}")
    D = np.ascontiguousarray(D, dtype=np.float32)
    if D.ndim != 2:
        raise ValueError(f"difference matrix must be 2-D (Q, R); got shape {D.shape}")
    n_q, n_r = D.shape
    out = np.empty((n_q, n_r), dtype=np.float32)
    if D.size == 0:
        return out
    half = int(window) // 2
    cols = np.arange(n_r)
    count = (np.minimum(cols + half, n_r - 1) - np.maximum(cols - half, 0) + 1).astype(np.float32)
    denom = np.maximum(count - 1, 1).astype(np.float32)  # MATLAB's var of one element is 0
    shifts = [t for t in range(-half, half + 1) if abs(t) < n_r]

    def block(b0: int, b1: int) -> None:
        x = D[b0:b1]
        acc = np.zeros_like(x)
        for t in shifts:  # window elements in MATLAB's order a..b; the first adds to 0 exactly
            lo, hi = max(0, -t), min(n_r, n_r - t)
            acc[:, lo:hi] += x[:, lo + t : hi + t]
        mean = acc / count
        acc.fill(0.0)
        for t in shifts:
            lo, hi = max(0, -t), min(n_r, n_r - t)
            dev = x[:, lo + t : hi + t] - mean[:, lo:hi]
            acc[:, lo:hi] += dev * dev
        std = np.sqrt(acc / denom)
        with np.errstate(invalid="ignore", divide="ignore"):
            np.divide(x - mean, std, out=out[b0:b1])

    run_blocks(block, row_blocks(n_q, n_r), num_threads)
    finite_or_inf = ~np.isnan(out)
    if finite_or_inf.any():
        out -= out[finite_or_inf].min()  # MATLAB's min ignores NaN
    else:
        out.fill(np.nan)
    return out


# --------------------------------------------------------------------------------------------
# sequence search


def _colon(a: float, b: float) -> np.ndarray:
    """MATLAB's ``a:b`` (step 1), with its tolerance on the element count."""
    if b < a:
        return np.empty(0)
    tol = 2.0 * np.finfo(np.float64).eps * max(abs(a), abs(b))
    return a + np.arange(math.floor(b - a + tol) + 1, dtype=np.float64)


def trajectory_offsets(conf: Mapping[str, Any] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """OpenSeqSLAM's velocities and reference offsets of a trajectory.

    ``ds`` = ``sequence_length`` made even; ``v = (vmin*ds : vmax*ds) / ds`` (MATLAB colon, step 1;
    ``v_step`` is not used, as in OpenSeqSLAM); ``offsets[j, k] = floor(k * v[j])``, ``k = 0..ds``,
    all in double as MATLAB computes them.

    Returns:
        ``v`` ``(n_v,)`` float64 and ``offsets`` ``(n_v, ds + 1)`` int64.
    """
    conf = merge_conf(conf)
    ds = conf["sequence_length"]
    ds += ds % 2
    v = _colon(conf["v_min"] * ds, conf["v_max"] * ds) / ds
    offsets = np.floor(np.arange(ds + 1, dtype=np.float64)[None, :] * v[:, None])
    return v, offsets.astype(np.int64)


def _fill_below(values: np.ndarray) -> np.float32:
    """A float32 strictly below every finite entry of ``values`` (-1 if there is none)."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return np.float32(-1.0)
    low = np.float32(finite.min())
    fill = np.float32(float(low) - 1.0)
    return fill if fill < low else np.nextafter(low, np.float32(-np.inf))


def find_matches_exact(
    DD: np.ndarray, conf: Mapping[str, Any] | None = None, num_threads: int | None = None
) -> dict[str, np.ndarray]:
    """OpenSeqSLAM's ``doFindMatches`` / ``findSingleMatch`` on a contrast-enhanced matrix.

    For a searched query ``q`` (``ds/2 <= q < Q - ds/2``) and trajectory start ``s = 0..R`` (``s =
    R`` is the appended inf row)::

        score[q, s] = nanmin over v of  sum_k DD[q - ds/2 + k, s + offsets[v, k]]   (float32)

    with ``+inf`` for points at or past ``R``. ``best = argmin_s + ds/2``; ``ratio = min / min2``
    (float64) with ``min2`` the lowest score outside ``|s - argmin| <= match_window / 2``. Rows
    are processed in cache-sized blocks shared by ``num_threads`` threads (default: CPU count).

    Args:
        DD: ``(Q, R)`` contrast-enhanced difference matrix (lower = better).
        conf: SeqSLAM config; uses ``sequence_length``, ``v_min``, ``v_max``, ``match_window``.
        num_threads: threads for the search.

    Returns:
        ``best``: ``(Q,)`` int64, the matched reference or -1 for an unmatched query (the first
        and last ``ds/2``, and those of the module docstring's last point).
        ``matched``: ``(Q,)`` bool, ``best >= 0``.
        ``ratio``: ``(Q,)`` float64 ``min / min2`` (OpenSeqSLAM's score, lower = better), NaN
        where unmatched (and where MATLAB's ratio is NaN, e.g. ``0/0``).
        ``confidence``: ``(Q,)`` float32 ``1 - ratio`` in [0, 1]; unmatched queries and a NaN ratio
        get 0, the lowest confidence, so they rank last in precision-recall.
        ``similarity``: ``(Q, R)`` float32, higher = better: ``similarity[q, s + ds/2] =
        -score[q, s]`` (the score of the trajectory that OpenSeqSLAM would report as that
        reference), so ``argmax`` of a matched row is ``best`` (first index on ties, as MATLAB's
        ``min``). Entries without a finite score (``r < ds/2``, trajectories leaving the reference
        traverse, NaN) and every entry of an unmatched row hold one fill value below all finite
        entries: an unmatched row is constant (its argmax, 0, means nothing; use ``best`` or
        ``confidence``).
    """
    conf = merge_conf(conf)
    DD = np.ascontiguousarray(DD, dtype=np.float32)
    if DD.ndim != 2:
        raise ValueError(f"difference matrix must be 2-D (Q, R); got shape {DD.shape}")
    n_q, n_r = DD.shape
    ds = conf["sequence_length"]
    ds += ds % 2
    half = ds // 2
    w_half = conf["match_window"] // 2
    _, offsets = trajectory_offsets(conf)
    patterns = np.unique(offsets, axis=0)  # equal trajectories give equal sums: search once

    best = np.full(n_q, -1, dtype=np.int64)
    ratio = np.full(n_q, np.nan, dtype=np.float64)
    similarity = np.full((n_q, n_r), -np.inf, dtype=np.float32)
    cols = np.arange(n_r + 1)

    def block(b0: int, b1: int) -> None:
        nb = b1 - b0
        score = np.empty((nb, n_r + 1), dtype=np.float32)
        acc = np.empty_like(score)
        for j, offs in enumerate(patterns.tolist()):
            acc.fill(0.0)
            for k, o in enumerate(offs):  # sequential over k, as MATLAB's sum(..., 2)
                if o < n_r:
                    acc[:, : n_r - o] += DD[b0 - half + k : b1 - half + k, o:]
                acc[:, max(n_r - o, 0) :] += np.inf  # the appended row of inf costs
            if j == 0:
                score[:] = acc
            else:
                np.fmin(score, acc, out=score)  # MATLAB's min ignores NaN
        nan = np.isnan(score)
        clean = np.where(nan, np.float32(np.inf), score)
        s = np.argmin(clean, axis=1)  # first index of the minimum, NaN ignored
        rows = np.arange(nb)
        low = clean[rows, s].astype(np.float64)
        lo = np.maximum(s - w_half, 0)[:, None]
        hi = np.minimum(s + w_half, n_r)[:, None]
        outside = (cols[None, :] < lo) | (cols[None, :] > hi)
        low2 = np.where(outside, clean, np.float32(np.inf)).min(axis=1).astype(np.float64)
        all_nan = outside.any(axis=1) & ~(outside & ~nan).any(axis=1)
        low2[all_nan] = np.nan  # min over only NaN is NaN; over nothing: inf (MATLAB fails)
        with np.errstate(invalid="ignore", divide="ignore"):
            rat = low / low2
        ok = np.isfinite(low) & (s + half < n_r)
        best[b0:b1] = np.where(ok, s + half, -1)
        ratio[b0:b1] = np.where(ok, rat, np.nan)
        view = similarity[b0:b1]
        if half < n_r:
            np.negative(score[:, : n_r - half], out=view[:, half:])
        view[~ok] = -np.inf

    if n_r and n_q >= ds + 1:
        run_blocks(block, row_blocks(n_q - ds, n_r + 1, start=half), num_threads)
    bad = ~np.isfinite(similarity)
    similarity[bad] = _fill_below(similarity)
    matched = best >= 0
    with np.errstate(invalid="ignore"):
        confidence = np.where(matched & ~np.isnan(ratio), 1.0 - ratio, 0.0)
    confidence = np.clip(confidence, 0.0, 1.0).astype(np.float32)
    return {
        "best": best,
        "matched": matched,
        "ratio": ratio,
        "confidence": confidence,
        "similarity": similarity,
    }


def openseqslam(
    D: np.ndarray, conf: Mapping[str, Any] | None = None, num_threads: int | None = None
) -> dict[str, np.ndarray]:
    """OpenSeqSLAM on a difference matrix: contrast enhancement and sequence search.

    Args:
        D: ``(Q, R)`` difference matrix from :func:`difference_matrix_exact` (lower = better).
        conf: SeqSLAM config (:data:`vprscale.baselines.seqslam.DEFAULT_CONF`; ``v_step`` and
            ``chunk_size`` are not used here).
        num_threads: threads for the contrast enhancement and the search.

    Returns:
        The dict of :func:`find_matches_exact`: ``best``, ``matched``, ``ratio``, ``confidence``,
        ``similarity``.
    """
    conf = merge_conf(conf)
    DD = enhance_contrast_exact(D, conf["enhance_window"], num_threads=num_threads)
    result = find_matches_exact(DD, conf, num_threads=num_threads)
    logger.info(
        "OpenSeqSLAM on %s: %d of %d queries matched",
        DD.shape,
        int(result["matched"].sum()),
        DD.shape[0],
    )
    return result


# ---- the stages of method seqslam ----------------------------------------------------------------
def openseqslam_preprocess(conf: dict, inputs: dict, output: str, threads: int = 1) -> np.ndarray:
    """Rule ``openseqslam_preprocess``: OpenSeqSLAM's preprocessing of one traverse, ``(N, h, w)``
    uint8 (rgb2gray, patches). conf: ``image_size``, ``patch_size``; inputs: ``index``."""
    return write_preprocessed(preprocess_traverse_exact, conf, inputs["index"], output, threads)


def openseqslam_difference(conf: dict, inputs: dict, output: str, threads: int = 1) -> np.ndarray:
    """Rule ``openseqslam_difference``: OpenSeqSLAM's difference matrix ``(Q, R)``, integer SAD /
    number of references. conf: ``chunk_size``; inputs: ``query``, ``reference``; ``threads``
    for the SAD kernel."""
    what = "OpenSeqSLAM difference matrix"
    difference = functools.partial(difference_matrix_exact, threads=threads)
    return write_difference(difference, conf, inputs, output, what)


def match_seqslam(conf: dict, inputs: dict, output: str, threads: int = 1):
    """Rule ``match_seqslam``: OpenSeqSLAM's contrast enhancement and search, exactly.

    conf: the merged SeqSLAM conf; inputs: ``difference``. The first and last ``ds/2`` queries
    get no match, as in OpenSeqSLAM: their similarity rows are ``-inf`` (no candidate: never
    accepted, not recalled at any K). Confidence = ``1 - min/min2``.
    """
    D = np.load(inputs["difference"])
    warn_short(D.shape[0], conf, inputs["difference"])
    t0 = time.perf_counter()
    result = openseqslam(D, conf, num_threads=threads)
    logger.info("OpenSeqSLAM on %s in %.2f s with %s", D.shape, time.perf_counter() - t0, conf)
    similarity = result["similarity"]
    similarity[~result["matched"]] = -np.inf
    matches = Matches(
        similarity=similarity,
        confidence=result["confidence"],
        meta={"method": "seqslam", "variant": "openseqslam-exact", "params": conf},
    )
    save_matches(output, matches)
    return matches
