"""SeqSLAM (Milford & Wyeth, ICRA 2012) following OpenSeqSLAM (Suenderhauf), vectorised.

Pipeline: :func:`preprocess_traverse` (grey, downsample, patch normalisation) ->
:func:`difference_matrix` (mean absolute difference per pixel, OpenSeqSLAM's ``sum(abs(d))/n``) ->
:func:`enhance_contrast` (local contrast enhancement along the reference axis) ->
:func:`sequence_costs` (best straight trajectory through every candidate) ->
:func:`match_confidence` (best match and a distinctiveness score). :func:`seqslam` runs the
last three steps on a difference matrix.

Conventions (as everywhere in vprscale):

- All matrices are shaped ``(n_queries, n_references)``: rows are query frames, columns are
  reference (database) frames. OpenSeqSLAM stores them transposed (database rows, query columns).
- Difference and cost matrices (``D``, ``DD``, sequence costs): lower = better.
- Similarities (:func:`seqslam`'s ``similarity``, :func:`sad_similarity`): higher = better; they
  are the negated costs, so that ``argmax`` over a row is the best match.
- Confidences: in [0, 1], higher = more confident.

Departures from OpenSeqSLAM, all deliberate:

(a) Centred trajectories. For a candidate (query ``q``, reference ``r``) and velocity ``v`` the
    trajectory visits query frames ``q + d`` and reference frames ``r + rint(d * v)`` for offsets
    ``d = -ds/2 .. ds/2``. OpenSeqSLAM anchors the trajectory at its start (``n_start + k`` and
    ``s + floor(k * v)``) and reports ``s + ds/2``, which for ``v != 1`` is not the reference frame
    that the trajectory passes at the query's own time. ``rint`` rounds half to even (numpy's and
    Python's rule); ``d * v`` is evaluated exactly (velocities are held in integer units of 1e-6)
    so that an exact half such as ``5 * 1.1 = 5.5`` is treated as a half, not as 5.4999... or
    5.5000...1.
(b) Traverse ends. OpenSeqSLAM gives the first and last ``ds/2`` query frames no match. Here their
    window is shifted to stay inside the query traverse (the ``ds + 1`` query frames nearest to
    ``q``, e.g. ``d = -q .. ds - q`` at the start); a query traverse shorter than ``ds + 1``
    frames uses all its frames.
(c) Running off the reference traverse. OpenSeqSLAM appends a row of ``inf`` costs, which makes
    every trajectory that leaves the reference traverse impossible (the last ``~ds*v_max``
    reference frames can then only be matched at low velocities). Here trajectory points whose
    reference index falls outside ``[0, R)`` are skipped and the cost is the mean over the valid
    points; a candidate with fewer than ``ds/2 + 1`` valid points (or fewer than all the points,
    when the query traverse itself is shorter than that) costs ``+inf``.
(d) Ties between equal costs go to the lowest reference index (``argmin``), deterministically.
(e) Patch-normalised images are kept as float z-scores; OpenSeqSLAM stores ``127 + round(z)`` in
    uint8, which quantises the z-scores to integers. The patch standard deviation uses ddof=0
    (MATLAB's ``std`` uses ddof=1): this scales every z-score by the same constant
    ``sqrt((p*p-1)/(p*p))``, which the contrast enhancement removes again. A constant patch
    (standard deviation 0) becomes z = 0. OpenSeqSLAM computes ``0/0 = NaN`` for it, and storing
    NaN into its uint8 image gives 0: 127 below the normalised level, an extreme outlier in every
    difference with that patch. This is the largest single cause of the difference between the
    two variants (R@1 within +-2 frames on the Nordland summer/winter pair: 0.50 with
    OpenSeqSLAM's behaviour, 0.72 with z = 0); :mod:`vprscale.baselines.openseqslam` reproduces
    OpenSeqSLAM.
(f) Downsampling uses ``cv2.resize(..., interpolation=cv2.INTER_AREA)`` (antialiased) on float32
    grey values, so any image size works. OpenSeqSLAM's defaults do not resize at all
    (``DO_RESIZE = 0``: its images must already have the target size); its optional resize is
    MATLAB's ``imresize`` with ``lanczos3`` on uint8.
(g) Confidence = ``1 - min / min2``, where ``min2`` is the lowest cost outside the window
    ``|r - best| <= match_window / 2``; OpenSeqSLAM reports the ratio ``min / min2`` itself
    (lower = better). The conversion happens at this boundary so that higher = more confident.

For interior candidates (trajectory inside both traverses) the cost here is OpenSeqSLAM's sum of
``ds + 1`` enhanced differences divided by ``ds + 1`` (the mean); the division changes neither the
best match nor the ``min / min2`` ratio. The contrast enhancement guards a zero standard
deviation (window with identical values) by setting those entries to 0 instead of NaN/inf.
"""

from __future__ import annotations

import math
import numbers
import os
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vprscale.defaults import merge_defaults
from vprscale.log import job_threads, logger
from vprscale.match.matchfile import Matches, save_matches

DEFAULT_CONF: dict[str, Any] = {
    "image_size": [64, 32],  # width, height (OpenSeqSLAM: [32 64] as rows, columns)
    "patch_size": 8,
    "enhance_window": 10,
    "sequence_length": 10,
    "v_min": 0.8,
    "v_max": 1.2,
    "v_step": 0.1,
    "match_window": 10,
    "chunk_size": 1024,
}

_VELOCITY_UNIT = 1_000_000  # velocities are held as integers in units of 1e-6
_BLOCK_ELEMENTS = 1 << 17  # elements per row block (~0.5 MiB float32): keeps blocks in cache
_PROGRESS_EVERY = 500


# --------------------------------------------------------------------------------------------
# configuration


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def merge_conf(conf: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Defaults overlaid with ``conf``, validated.

    Raises:
        ValueError: for an unknown key (naming it) or a bad value (naming the key and what is
            expected).
    """
    merged = merge_defaults(DEFAULT_CONF, conf, "SeqSLAM")

    size = merged["image_size"]
    if (
        isinstance(size, str | bytes)
        or not isinstance(size, Sequence | np.ndarray)
        or len(size) != 2
        or not all(_is_int(s) and s > 0 for s in size)
    ):
        raise ValueError(
            "SeqSLAM config image_size must be [width, height], two positive integers; "
            f"got {size!r}"
        )
    merged["image_size"] = [int(size[0]), int(size[1])]

    def positive_int(key: str) -> None:
        if not _is_int(merged[key]) or merged[key] < 1:
            raise ValueError(
                f"SeqSLAM config {key} must be a positive integer; got {merged[key]!r}"
            )
        merged[key] = int(merged[key])

    for key in ("patch_size", "sequence_length", "chunk_size"):
        positive_int(key)

    p = merged["patch_size"]
    width, height = merged["image_size"]
    if width % p or height % p:
        raise ValueError(
            f"SeqSLAM config image_size {merged['image_size']} must be divisible by patch_size "
            f"{p} (non-overlapping patches); expected multiples of {p}"
        )

    ew = merged["enhance_window"]
    if not _is_int(ew) or ew < 2 or ew % 2:
        raise ValueError(
            f"SeqSLAM config enhance_window must be an even integer >= 2 (the window is "
            f"r - window/2 .. r + window/2); got {ew!r}"
        )
    merged["enhance_window"] = int(ew)
    mw = merged["match_window"]
    if not _is_int(mw) or mw < 0 or mw % 2:
        raise ValueError(
            f"SeqSLAM config match_window must be an even integer >= 0 (the excluded window is "
            f"best - window/2 .. best + window/2); got {mw!r}"
        )
    merged["match_window"] = int(mw)

    for key in ("v_min", "v_max", "v_step"):
        if not _is_real(merged[key]) or merged[key] <= 0:
            raise ValueError(f"SeqSLAM config {key} must be a positive number; got {merged[key]!r}")
        merged[key] = float(merged[key])
    if merged["v_min"] > merged["v_max"]:
        raise ValueError(
            f"SeqSLAM config v_min ({merged['v_min']}) must be <= v_max ({merged['v_max']})"
        )
    return merged


def velocities(conf: Mapping[str, Any] | None = None) -> np.ndarray:
    """The searched velocities ``v_min, v_min + v_step, ..., v_max`` (inclusive), rounded to 1e-6.

    The count is computed with a small tolerance, so that e.g. 0.8..1.2 step 0.1 gives exactly
    five velocities despite binary floating point.
    """
    conf = merge_conf(conf)
    v_min, v_max, v_step = conf["v_min"], conf["v_max"], conf["v_step"]
    count = int(math.floor((v_max - v_min) / v_step + 1e-9)) + 1
    return np.round(v_min + v_step * np.arange(count), 6)


def _offsets(d: np.ndarray, v_micro: np.ndarray) -> np.ndarray:
    """Reference offsets ``rint(d * v)`` for query offsets ``d``: shape ``(len(v), len(d))``.

    ``d * v`` is exact (integers in units of 1e-6, then one correctly rounded division), so that
    exact halves are rounded half to even as halves.
    """
    prod = d[None, :].astype(np.int64) * v_micro[:, None]
    return np.rint(prod / _VELOCITY_UNIT).astype(np.int64)


# --------------------------------------------------------------------------------------------
# preprocessing


def _patch_normalise(img: np.ndarray, patch_size: int) -> np.ndarray:
    h, w = img.shape
    p = patch_size
    if h % p or w % p:
        raise ValueError(
            f"image of {w}x{h} pixels is not divisible into {p}x{p} patches; expected width and "
            f"height to be multiples of {p}"
        )
    blocks = img.astype(np.float64).reshape(h // p, p, w // p, p)
    mean = blocks.mean(axis=(1, 3), keepdims=True)
    std = blocks.std(axis=(1, 3), keepdims=True)  # ddof=0
    # a (numerically) constant patch carries no structure: map it to 0 instead of NaN
    flat = std <= 1e-6 * np.maximum(np.abs(mean), 1.0)
    z = (blocks - mean) / np.where(flat, 1.0, std)
    z = np.where(flat, 0.0, z)
    return z.reshape(h, w).astype(np.float32)


def preprocess_image(image: np.ndarray, conf: Mapping[str, Any] | None = None) -> np.ndarray:
    """Grey, downsample to ``image_size`` and patch-normalise one image.

    Args:
        image: ``(H, W)`` grey or ``(H, W, 3)`` RGB (``(H, W, 4)`` RGBA) image, any real dtype.
        conf: SeqSLAM config (see :data:`DEFAULT_CONF`); ``image_size`` is width, height.

    Returns:
        ``(height, width)`` float32 z-scores: every non-overlapping ``patch_size`` square has mean
        0 and standard deviation 1 (ddof=0), or is all 0 if it was constant. Downsampling uses
        ``cv2.INTER_AREA`` (antialiased) on float32 values (see the module docstring, (e), (f)).

    Raises:
        ValueError: for an image that is not 2-D grey / 3- or 4-channel colour, or a size not
            divisible into patches.
    """
    import cv2

    conf = merge_conf(conf)
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    img = img.astype(np.float32, copy=False)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2GRAY)
    elif img.ndim != 2:
        raise ValueError(f"expected a grey (H, W) or colour (H, W, 3) image; got shape {img.shape}")
    if img.shape[0] < 1 or img.shape[1] < 1:
        raise ValueError(f"empty image of shape {img.shape}")
    width, height = conf["image_size"]
    if img.shape != (height, width):
        img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    return _patch_normalise(img, conf["patch_size"])


def preprocess_traverse(
    paths: Sequence[str | os.PathLike],
    conf: Mapping[str, Any] | None = None,
    num_workers: int | None = None,
) -> np.ndarray:
    """Read and preprocess a traverse: ``(N, height, width)`` float32, in the order of ``paths``.

    Each file is read with :func:`vprscale.io.read_image` (grayscale), which raises naming an
    unreadable file. Decoding runs in ``num_workers`` threads (default: up to 4; OpenCV releases
    the GIL); progress is logged every 500 frames.
    """
    from vprscale.io import read_image

    conf = merge_conf(conf)
    paths = list(paths)
    width, height = conf["image_size"]
    out = np.empty((len(paths), height, width), dtype=np.float32)

    def load(path: str | os.PathLike) -> np.ndarray:
        return preprocess_image(read_image(path, grayscale=True), conf)

    read_frames(paths, load, out, "SeqSLAM preprocessing", num_workers)
    logger.info("SeqSLAM preprocessing: %d frames at %dx%d", len(paths), width, height)
    return out


def read_frames(
    paths: Sequence[str | os.PathLike],
    load,
    out: np.ndarray,
    what: str,
    num_workers: int | None = None,
) -> np.ndarray:
    """``out[i] = load(paths[i])`` for every frame, decoded in ``num_workers`` threads (default:
    up to 4; OpenCV releases the GIL), in order; ``what`` names the progress logged every 500."""
    if num_workers is None:
        num_workers = min(4, os.cpu_count() or 1)
    with job_threads(num_workers) as pool:
        for i, img in enumerate(pool.map(load, paths)):
            out[i] = img
            if (i + 1) % _PROGRESS_EVERY == 0 and i + 1 < len(paths):
                logger.info("%s: %d / %d frames", what, i + 1, len(paths))
    return out


# --------------------------------------------------------------------------------------------
# difference matrix and contrast enhancement


def difference_matrix(
    query: np.ndarray, reference: np.ndarray, chunk_size: int = 1024
) -> np.ndarray:
    """Mean absolute difference per pixel between preprocessed frames (lower = better).

    Args:
        query: ``(Q, h, w)`` (or ``(Q, n)``) preprocessed query frames.
        reference: ``(R, h, w)`` preprocessed reference frames of the same size.
        chunk_size: query rows per block of the L1 computation.

    Returns:
        ``(Q, R)`` float32 ``D[q, r] = sum |query[q] - reference[r]| / n_pixels``.
    """
    from vprscale.match.similarity import similarity_matrix

    query = np.asarray(query)
    reference = np.asarray(reference)
    n_pixels = int(np.prod(query.shape[1:])) if query.ndim > 1 else 0
    if n_pixels < 1:
        raise ValueError(f"query frames must have shape (Q, ...) with pixels; got {query.shape}")
    d = similarity_matrix(query, reference, metric="l1", chunk_size=chunk_size)
    d *= np.float32(-1.0 / n_pixels)
    return d


def row_blocks(n_rows: int, n_cols: int, start: int = 0) -> list[tuple[int, int]]:
    step = max(1, _BLOCK_ELEMENTS // max(1, n_cols))
    return [(b, min(b + step, start + n_rows)) for b in range(start, start + n_rows, step)]


def run_blocks(fn, blocks: list[tuple[int, int]], num_threads: int | None) -> None:
    """``fn(b0, b1)`` for every row block, in up to ``num_threads`` threads (numpy releases the
    GIL); in this thread when one is enough."""
    threads = max(1, min(num_threads or os.cpu_count() or 1, len(blocks)))
    if threads == 1:
        for b in blocks:
            fn(*b)
    else:
        with job_threads(threads) as pool:
            list(pool.map(lambda b: fn(*b), blocks))


def _contrast_windows(n_r: int, window: int):
    """The windows of every reference index: bounds ``lo``, ``hi`` and ``1 / count``,
    ``1 / (count - 1)`` (0 for one element)."""
    half = window // 2
    cols = np.arange(n_r)
    lo = np.maximum(cols - half, 0)
    hi = np.minimum(cols + half, n_r - 1) + 1
    count = (hi - lo).astype(np.float64)
    inv_count = 1.0 / count
    inv_dof = np.where(count > 1, 1.0 / np.maximum(count - 1, 1), 0.0)
    return lo, hi, inv_count, inv_dof


def _enhance(D: np.ndarray, window: int, fill) -> np.ndarray:
    """The contrast enhancement's frame: the checks, ``fill(D, out, windows)`` (the enhanced
    rows into ``out``, ``windows`` from :func:`_contrast_windows`), the shift by the minimum."""
    if not _is_int(window) or window < 0 or window % 2:
        raise ValueError(f"enhance_window must be an even integer >= 0; got {window!r}")
    D = np.asarray(D)
    if D.ndim != 2:
        raise ValueError(f"difference matrix must be 2-D (Q, R); got shape {D.shape}")
    n_q, n_r = D.shape
    out = np.empty((n_q, n_r), dtype=np.float32)
    if D.size == 0:
        return out
    fill(D, out, _contrast_windows(n_r, window))
    out -= out.min()
    return out


def enhance_contrast(D: np.ndarray, window: int = 10, num_threads: int | None = 1) -> np.ndarray:
    """OpenSeqSLAM's local contrast enhancement of a difference matrix (lower = better).

    For every reference index ``r`` and query row ``q``::

        win = D[q, max(0, r - window/2) : min(R - 1, r + window/2) + 1]
        DD[q, r] = (D[q, r] - mean(win)) / std(win, ddof=1)

    then ``DD -= DD.min()`` so that the minimum is 0. A window with zero standard deviation (or a
    single element) gives 0. Window sums come from float64 running sums along the reference axis
    of the row-centred values. Computed by the compiled kernel
    (:func:`vprscale.baselines.contrastkernel.enhance_rows`) in up to ``num_threads`` threads
    (None: one per core), bit for bit what :func:`_enhance_contrast_numpy` computes with numpy
    whatever the threads.

    Returns:
        ``(Q, R)`` float32.
    """

    def fill(D: np.ndarray, out: np.ndarray, windows) -> None:
        from vprscale.baselines.contrastkernel import enhance_rows

        threads = num_threads or os.cpu_count() or 1
        enhance_rows(np.ascontiguousarray(D), *windows, out, threads)

    return _enhance(D, window, fill)


def _enhance_contrast_numpy(
    D: np.ndarray, window: int = 10, num_threads: int | None = 1
) -> np.ndarray:
    """:func:`enhance_contrast` in numpy (the reference the compiled kernel is checked against):
    row blocks (no loop over ``r``) in up to ``num_threads`` threads; every row is computed
    alone, in the same operations whatever the blocks or threads."""

    def fill(D: np.ndarray, out: np.ndarray, windows) -> None:
        lo, hi, inv_count, inv_dof = windows
        n_q, n_r = D.shape

        def block(b0: int, b1: int) -> None:
            x = D[b0:b1].astype(np.float64)
            x -= x.mean(axis=1, keepdims=True)  # shift invariance: fewer cancellation errors
            c1 = np.zeros((b1 - b0, n_r + 1))
            c2 = np.zeros((b1 - b0, n_r + 1))
            np.cumsum(x, axis=1, out=c1[:, 1:])
            np.cumsum(x * x, axis=1, out=c2[:, 1:])
            s1 = c1[:, hi] - c1[:, lo]
            s2 = c2[:, hi] - c2[:, lo]
            mean = s1 * inv_count
            var = (s2 - s1 * mean) * inv_dof
            # relative guard: a window of (numerically) identical values has no contrast
            flat = var <= 1e-12 * (s2 * inv_count) + 1e-300
            std = np.sqrt(np.where(flat, 1.0, var))
            z = (x - mean) / std
            z[flat] = 0.0
            out[b0:b1] = z

        run_blocks(block, row_blocks(n_q, n_r), num_threads)

    return _enhance(D, window, fill)


# --------------------------------------------------------------------------------------------
# sequence search


def _interior_block(
    DD: np.ndarray,
    out: np.ndarray,
    b0: int,
    b1: int,
    d: np.ndarray,
    patterns: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> None:
    """Sequence costs of interior rows ``b0:b1`` (centred window fully inside the queries)."""
    n_r = DD.shape[1]
    best = out[b0:b1]
    acc = np.empty((b1 - b0, n_r), dtype=np.float32)
    for offs, inv_count, invalid in patterns:
        acc.fill(0.0)
        for dk, ok in zip(d.tolist(), offs.tolist(), strict=True):
            lo, hi = max(0, -ok), min(n_r, n_r - ok)
            if lo < hi:
                acc[:, lo:hi] += DD[b0 + dk : b1 + dk, lo + ok : hi + ok]
        acc *= inv_count
        if invalid.size:
            acc[:, invalid] = np.inf
        np.minimum(best, acc, out=best)


def _edge_row(
    DD: np.ndarray, q: int, d: np.ndarray, v_micro: np.ndarray, min_valid: int
) -> np.ndarray:
    """Sequence costs of one query row with an arbitrary set of query offsets ``d``."""
    n_r = DD.shape[1]
    cols = np.arange(n_r)
    rows = (q + d)[:, None]
    best = np.full(n_r, np.inf)
    for offs in np.unique(_offsets(d, v_micro), axis=0):
        rr = cols[None, :] + offs[:, None]
        valid = (rr >= 0) & (rr < n_r)
        vals = np.where(valid, DD[rows, np.clip(rr, 0, n_r - 1)], 0.0)
        count = valid.sum(axis=0)
        cost = np.where(
            count >= min_valid, vals.sum(axis=0, dtype=np.float64) / np.maximum(count, 1), np.inf
        )
        np.minimum(best, cost, out=best)
    return best


def sequence_costs(
    DD: np.ndarray, conf: Mapping[str, Any] | None = None, num_threads: int | None = None
) -> np.ndarray:
    """Best straight-trajectory cost through every candidate (lower = better).

    ``cost[q, r] = min over v of mean_k DD[q + d_k, r + rint(d_k * v)]`` for the velocities of
    :func:`velocities` and the query offsets ``d_k = -ds/2 .. ds/2`` (``ds = sequence_length``,
    made even as in OpenSeqSLAM), shifted at the ends of the query traverse; points outside the
    reference traverse are skipped, and a candidate with too few valid points costs ``+inf`` (see
    the module docstring, (a)-(c)).

    Interior rows are computed by shifted-slice accumulation over the velocities and the ``ds + 1``
    offsets, in row blocks that ``num_threads`` threads share (default: the CPU count; numpy
    releases the GIL); the at most ``ds`` edge rows are computed one by one. Memory: the output
    plus one block per thread.

    Args:
        DD: ``(Q, R)`` contrast-enhanced difference matrix (lower = better).
        conf: SeqSLAM config; uses ``sequence_length``, ``v_min``, ``v_max``, ``v_step``.
        num_threads: threads for the interior rows.

    Returns:
        ``(Q, R)`` float32 costs, ``+inf`` where no trajectory has enough valid points.
    """
    conf = merge_conf(conf)
    DD = np.ascontiguousarray(DD, dtype=np.float32)
    if DD.ndim != 2:
        raise ValueError(f"difference matrix must be 2-D (Q, R); got shape {DD.shape}")
    n_q, n_r = DD.shape
    out = np.full((n_q, n_r), np.inf, dtype=np.float32)
    if DD.size == 0:
        return out
    ds = conf["sequence_length"]
    ds += ds % 2
    half = ds // 2
    n_pts = min(ds + 1, n_q)
    min_valid = min(half + 1, n_pts)
    v_micro = np.round(velocities(conf) * _VELOCITY_UNIT).astype(np.int64)

    interior = range(half, n_q - half) if n_q >= ds + 1 else range(0)
    if len(interior):
        d = np.arange(-half, half + 1)
        cols = np.arange(n_r)
        patterns = []
        for offs in np.unique(_offsets(d, v_micro), axis=0):
            rr = cols[None, :] + offs[:, None]
            count = ((rr >= 0) & (rr < n_r)).sum(axis=0)
            ok = count >= min_valid
            inv_count = np.where(ok, 1.0 / np.maximum(count, 1), 0.0).astype(np.float32)
            patterns.append((offs, inv_count, np.flatnonzero(~ok)))
        run_blocks(
            lambda b0, b1: _interior_block(DD, out, b0, b1, d, patterns),
            row_blocks(len(interior), n_r, start=interior.start),
            num_threads,
        )

    for q in range(n_q):
        if q in interior:
            continue
        start = min(max(q - half, 0), n_q - n_pts)
        d = np.arange(start - q, start - q + n_pts)
        out[q] = _edge_row(DD, q, d, v_micro, min_valid)
    return out


# --------------------------------------------------------------------------------------------
# matching


def match_confidence(costs: np.ndarray, match_window: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Best reference per query and OpenSeqSLAM's distinctiveness, as a confidence.

    ``best = argmin`` over references (ties -> lowest index). ``min2`` is the lowest cost outside
    ``|r - best| <= match_window / 2``. ``confidence = 1 - min / min2`` clipped to [0, 1]
    (OpenSeqSLAM reports ``min / min2``, lower = better). Special cases: ``min2 = inf`` with a
    finite ``min`` (no competitor) -> 1; ``min = min2 = 0`` -> 0; a row of all ``inf`` -> 0.
    Costs are expected to be non-negative (as sequence costs are).

    Returns:
        ``best`` ``(Q,)`` int64 and ``confidence`` ``(Q,)`` float32.
    """
    if not _is_int(match_window) or match_window < 0 or match_window % 2:
        raise ValueError(f"match_window must be an even integer >= 0; got {match_window!r}")
    costs = np.asarray(costs)
    if costs.ndim != 2 or costs.shape[1] < 1:
        raise ValueError(f"costs must be 2-D (Q, R) with R >= 1; got shape {costs.shape}")
    n_q, n_r = costs.shape
    half = match_window // 2
    best = np.argmin(costs, axis=1).astype(np.int64)
    min1 = costs[np.arange(n_q), best].astype(np.float64)
    min2 = np.empty(n_q, dtype=np.float64)
    cols = np.arange(n_r)
    for b0, b1 in row_blocks(n_q, n_r):
        inside = np.abs(cols[None, :] - best[b0:b1, None]) <= half
        min2[b0:b1] = np.where(inside, np.inf, costs[b0:b1]).min(axis=1, initial=np.inf)
    ratio = np.ones(n_q)
    finite = np.isfinite(min1)
    ratio[finite & np.isinf(min2)] = 0.0
    regular = finite & np.isfinite(min2) & (min2 > 0)
    ratio[regular] = min1[regular] / min2[regular]
    confidence = np.clip(1.0 - ratio, 0.0, 1.0).astype(np.float32)
    return best, confidence


def sad_similarity(D: np.ndarray) -> np.ndarray:
    """Single-image matching score: ``-D`` as float32 (higher = more similar)."""
    return np.negative(np.asarray(D, dtype=np.float32))


def seqslam(
    D: np.ndarray, conf: Mapping[str, Any] | None = None, num_threads: int | None = None
) -> dict[str, np.ndarray]:
    """SeqSLAM on a difference matrix: contrast enhancement, sequence search and matching.

    Args:
        D: ``(Q, R)`` difference matrix from :func:`difference_matrix` (lower = better).
        conf: SeqSLAM config (see :data:`DEFAULT_CONF`).
        num_threads: threads for the contrast enhancement and the sequence search.

    Returns:
        ``similarity``: ``(Q, R)`` float32 negated sequence costs (higher = better); impossible
        candidates (cost ``+inf``) get ``finite minimum - 1`` (or -1 if none is finite), so that
        argmax and sorting work downstream and they rank below every possible candidate.
        ``best``: ``(Q,)`` int64 best reference per query. ``confidence``: ``(Q,)`` float32 in
        [0, 1], higher = more confident (module docstring, (g)).
    """
    conf = merge_conf(conf)
    DD = enhance_contrast(D, conf["enhance_window"], num_threads=num_threads)
    costs = sequence_costs(DD, conf, num_threads=num_threads)
    del DD
    best, confidence = match_confidence(costs, conf["match_window"])
    similarity = np.negative(costs, out=costs)
    impossible = np.isinf(similarity)
    if impossible.any():
        finite = similarity[~impossible]
        fill = float(finite.min()) - 1.0 if finite.size else -1.0
        similarity[impossible] = fill
    return {"similarity": similarity, "best": best, "confidence": confidence}


def match_seqslam_improved(conf: dict, inputs: dict, output: str, threads: int = 1):
    """Rule ``match_seqslam_improved``: vprscale's SeqSLAM over the SAD difference matrix of float
    z-scores. conf: the merged SeqSLAM conf; inputs: ``difference``; the sequence search runs in
    ``threads`` threads."""
    from vprscale.baselines.sad import warn_short  # sad imports this module

    D = np.load(inputs["difference"])
    warn_short(D.shape[0], conf, inputs["difference"])
    t0 = time.perf_counter()
    result = seqslam(D, conf, num_threads=threads)
    logger.info("SeqSLAM on %s in %.2f s with %s", D.shape, time.perf_counter() - t0, conf)
    matches = Matches(
        similarity=result["similarity"],
        confidence=result["confidence"],
        meta={"method": "seqslam_improved", "params": conf},
    )
    save_matches(output, matches)
    return matches
