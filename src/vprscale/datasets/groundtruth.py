"""Ground truth relating query frames to reference frames.

Conventions: every matrix is shaped ``(n_queries, n_references)``; ``hard[q, r]`` is True when
reference ``r`` shows the same place as query ``q``. ``soft`` (optional) is a superset of
``hard``: references close enough that matching them is not an error, but not required either.
Evaluation ignores soft-but-not-hard references (VPR_Tutorial's convention), see
:mod:`vprscale.eval.metrics`.

Three kinds of ground truth are supported:

- frame-index aligned traverses with a tolerance of +-k frames (Gardens Point, Nordland, the
  synthetic benchmark): ``|q - r| <= k``;
- explicit correspondences: a CSV of ``query,reference`` index pairs (0-based), or a
  VPR_Tutorial-style ``.npz`` holding ``GThard`` (and optionally ``GTsoft``) boolean matrices
  shaped ``(n_references, n_queries)``;
- positions (GPS/UTM, metres) with a distance threshold (St Lucia, Eynsham): ``||p_q - p_r|| <= d``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class GroundTruth:
    """Hard (and optional soft) ground truth: boolean CSR ``(n_queries, n_references)``."""

    hard: sp.csr_array
    soft: sp.csr_array | None = None
    description: str = ""

    def __post_init__(self):
        if self.soft is not None:
            if self.soft.shape != self.hard.shape:
                raise ValueError(
                    f"soft ground truth shape {self.soft.shape} != hard shape {self.hard.shape}"
                )
            # soft is a superset of hard by definition
            object.__setattr__(self, "soft", (self.soft + self.hard).astype(bool).tocsr())

    @property
    def shape(self) -> tuple[int, int]:
        return self.hard.shape

    def has_match(self) -> np.ndarray:
        """``(n_queries,)`` bool: whether each query has at least one hard match."""
        return np.diff(self.hard.indptr) > 0


def _bool_csr(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> sp.csr_array:
    data = np.ones(len(rows), dtype=bool)
    return sp.csr_array((data, (rows, cols)), shape=shape, dtype=bool)


def _hard_and_soft(build, value, soft_value, name: str, soft_name: str):
    """``build(value)``, and ``build(soft_value)`` when a soft value (>= ``value``) is given."""
    if soft_value is None:
        return build(value), None
    if soft_value < value:
        raise ValueError(f"{soft_name} ({soft_value}) must be >= {name} ({value})")
    return build(value), build(soft_value)


def _band(n_queries: int, n_references: int, k: int) -> sp.csr_array:
    if k < 0:
        raise ValueError(f"frame tolerance must be >= 0, got {k}")
    rows, cols = [], []
    for offset in range(-k, k + 1):
        q = np.arange(max(0, -offset), min(n_queries, n_references - offset))
        rows.append(q)
        cols.append(q + offset)
    return _bool_csr(np.concatenate(rows), np.concatenate(cols), (n_queries, n_references))


def frame_aligned(
    n_queries: int, n_references: int, tolerance: int, soft_tolerance: int | None = None
) -> GroundTruth:
    """Frame ``q`` of the query traverse is the place of frame ``q`` of the reference traverse.

    A reference ``r`` is a (hard) match of query ``q`` when ``|q - r| <= tolerance``; with
    ``soft_tolerance`` (>= tolerance) the soft band is ``|q - r| <= soft_tolerance``. Queries
    beyond the end of a shorter reference traverse have no match.
    """
    hard, soft = _hard_and_soft(
        lambda k: _band(n_queries, n_references, k),
        tolerance,
        soft_tolerance,
        "tolerance",
        "soft_tolerance",
    )
    desc = f"frame-aligned, +-{tolerance} frames" + (
        f" (soft +-{soft_tolerance})" if soft_tolerance is not None else ""
    )
    return GroundTruth(hard=hard, soft=soft, description=desc)


@dataclass(frozen=True)
class NameAlignment:
    """Frame-aligned ground truth by file name, and what the alignment found."""

    ground_truth: GroundTruth
    n_aligned: int  # query frames whose name occurs in the reference traverse
    missing_in_reference: list[str]  # query names without a reference frame of that name
    n_reference_unmatched: int  # reference frames whose name no query has


def frame_aligned_by_name(
    query_names: list[str],
    reference_names: list[str],
    tolerance: int,
    soft_tolerance: int | None = None,
) -> NameAlignment:
    """Query frame ``q`` is the place of the reference frame with the same name (Nordland).

    With ``r0`` the reference frame named like query ``q``, the hard matches of ``q`` are the
    references ``r`` with ``|r - r0| <= tolerance`` (soft: ``soft_tolerance``), counted in the
    reference traverse's frame order. A query whose name is not in the reference traverse has no
    match. Names must be unique within each traverse.
    """
    for what, names in (("query", query_names), ("reference", reference_names)):
        if len(set(names)) != len(names):
            dup = next(n for i, n in enumerate(names) if n in names[:i])
            raise ValueError(f"{what} traverse has two frames named {dup!r}: names must be unique")
    position = {n: i for i, n in enumerate(reference_names)}
    anchor = np.array([position.get(n, -1) for n in query_names], dtype=np.int64)
    n_q, n_r = len(query_names), len(reference_names)

    def build(k: int) -> sp.csr_array:
        if k < 0:
            raise ValueError(f"frame tolerance must be >= 0, got {k}")
        rows, cols = [], []
        valid = np.flatnonzero(anchor >= 0)
        for offset in range(-k, k + 1):
            c = anchor[valid] + offset
            ok = (c >= 0) & (c < n_r)
            rows.append(valid[ok])
            cols.append(c[ok])
        return _bool_csr(np.concatenate(rows), np.concatenate(cols), (n_q, n_r))

    hard, soft = _hard_and_soft(build, tolerance, soft_tolerance, "tolerance", "soft_tolerance")
    n_aligned = int((anchor >= 0).sum())
    desc = f"frame-aligned by file name ({n_aligned}/{n_q} query names found), +-{tolerance} frames"
    if soft_tolerance is not None:
        desc += f" (soft +-{soft_tolerance})"
    matched = set(query_names)
    return NameAlignment(
        ground_truth=GroundTruth(hard=hard, soft=soft, description=desc),
        n_aligned=n_aligned,
        missing_in_reference=[n for n, a in zip(query_names, anchor, strict=True) if a < 0],
        n_reference_unmatched=sum(1 for n in reference_names if n not in matched),
    )


def save_ground_truth(path: str | Path, truth: GroundTruth, meta: dict | None = None) -> None:
    """Write hard (and soft) ground truth as CSR arrays in an ``.npz``, atomically."""
    from vprscale.io import save_npz

    arrays = {
        "shape": np.array(truth.shape, dtype=np.int64),
        "hard_indptr": truth.hard.indptr,
        "hard_indices": truth.hard.indices,
        "description": np.array(truth.description),
        "meta": np.array(json.dumps(meta or {})),
    }
    if truth.soft is not None:
        arrays["soft_indptr"] = truth.soft.indptr
        arrays["soft_indices"] = truth.soft.indices
    save_npz(path, **arrays)


def load_ground_truth(path: str | Path) -> tuple[GroundTruth, dict]:
    """Read ground truth written by :func:`save_ground_truth`; returns it and its meta dict."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ground-truth file not found: {path}")
    with np.load(path) as data:
        if not {"shape", "hard_indptr", "hard_indices"} <= set(data.files):
            raise ValueError(f"{path}: not a ground-truth file written by save_ground_truth")
        shape = tuple(int(v) for v in data["shape"])

        def csr(prefix: str) -> sp.csr_array:
            indices, indptr = data[f"{prefix}_indices"], data[f"{prefix}_indptr"]
            ones = np.ones(len(indices), dtype=bool)
            return sp.csr_array((ones, indices, indptr), shape=shape)

        soft = csr("soft") if "soft_indptr" in data.files else None
        truth = GroundTruth(csr("hard"), soft, str(data["description"]))
        meta = json.loads(str(data["meta"])) if "meta" in data.files else {}
    return truth, meta


def _within(q_xy: np.ndarray, r_xy: np.ndarray, radius: float) -> sp.csr_array:
    tree = cKDTree(r_xy)
    neighbours = tree.query_ball_point(q_xy, r=radius)
    rows = np.repeat(np.arange(len(q_xy)), [len(n) for n in neighbours])
    cols = np.fromiter((c for n in neighbours for c in n), dtype=np.int64, count=rows.size)
    return _bool_csr(rows, cols, (len(q_xy), len(r_xy)))


def from_positions(
    query_xy: np.ndarray,
    reference_xy: np.ndarray,
    threshold_m: float,
    soft_threshold_m: float | None = None,
) -> GroundTruth:
    """Matches are references within ``threshold_m`` metres (Euclidean, e.g. UTM) of the query."""
    q = np.asarray(query_xy, dtype=np.float64)
    r = np.asarray(reference_xy, dtype=np.float64)
    for name, a in (("query", q), ("reference", r)):
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"{name} positions must have shape (n, 2) in metres, got {a.shape}")
    if threshold_m <= 0:
        raise ValueError(f"threshold_m must be > 0, got {threshold_m}")
    hard, soft = _hard_and_soft(
        lambda d: _within(q, r, d), threshold_m, soft_threshold_m, "threshold_m", "soft_threshold_m"
    )
    desc = f"positions within {threshold_m:g} m" + (
        f" (soft {soft_threshold_m:g} m)" if soft_threshold_m is not None else ""
    )
    return GroundTruth(hard=hard, soft=soft, description=desc)


def from_pairs(pairs: np.ndarray, n_queries: int, n_references: int) -> sp.csr_array:
    """Boolean CSR ``(n_queries, n_references)`` from an ``(n, 2)`` array of (query, reference)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    bad = (pairs[:, 0] < 0) | (pairs[:, 0] >= n_queries) | (pairs[:, 1] < 0)
    bad |= pairs[:, 1] >= n_references
    if bad.any():
        q, r = pairs[np.argmax(bad)]
        raise ValueError(
            f"correspondence ({q}, {r}) is out of range for {n_queries} queries x "
            f"{n_references} references"
        )
    return _bool_csr(pairs[:, 0], pairs[:, 1], (n_queries, n_references))


def read_correspondences(path: str | Path, n_queries: int, n_references: int) -> GroundTruth:
    """Explicit correspondences from a file.

    - ``.csv``: header ``query,reference`` (0-based indices), one pair per row, optionally a
      third column ``kind`` with ``hard`` (default) or ``soft``.
    - ``.npz``: VPR_Tutorial's format, ``GThard`` and optional ``GTsoft`` boolean matrices
      shaped ``(n_references, n_queries)`` (database rows); transposed here.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ground-truth file not found: {path}")
    if path.suffix == ".npz":
        with np.load(path) as data:
            if "GThard" not in data:
                raise ValueError(f"{path}: expected an array 'GThard' (references x queries)")
            mats = {k: np.asarray(data[k], dtype=bool).T for k in ("GThard", "GTsoft") if k in data}
        for key, mat in mats.items():
            if mat.shape != (n_queries, n_references):
                raise ValueError(
                    f"{path}: {key} has shape {mat.T.shape} (references x queries), expected "
                    f"({n_references}, {n_queries})"
                )
        soft = sp.csr_array(mats["GTsoft"]) if "GTsoft" in mats else None
        return GroundTruth(sp.csr_array(mats["GThard"]), soft, f"correspondences from {path.name}")
    if path.suffix != ".csv":
        raise ValueError(f"{path}: ground-truth files must be .csv or .npz")
    hard_pairs, soft_pairs = [], []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or not {"query", "reference"} <= set(reader.fieldnames):
            raise ValueError(f"{path}: expected a header with columns 'query,reference'")
        for line, row in enumerate(reader, start=2):
            kind = (row.get("kind") or "hard").strip()
            if kind not in ("hard", "soft"):
                raise ValueError(f"{path}:{line}: kind must be 'hard' or 'soft', got {kind!r}")
            try:
                pair = (int(row["query"]), int(row["reference"]))
            except (TypeError, ValueError):
                raise ValueError(f"{path}:{line}: query and reference must be integers") from None
            (hard_pairs if kind == "hard" else soft_pairs).append(pair)
    hard = from_pairs(np.array(hard_pairs).reshape(-1, 2), n_queries, n_references)
    soft = (
        from_pairs(np.array(soft_pairs).reshape(-1, 2), n_queries, n_references)
        if soft_pairs
        else None
    )
    return GroundTruth(hard, soft, f"correspondences from {path.name}")


def read_positions(path: str | Path) -> np.ndarray:
    """``(n, 2)`` positions in metres from a CSV with columns ``x_m,y_m`` or ``easting,northing``.

    Rows are in frame order (the order of the traverse's images).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"positions file not found: {path}")
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        fields = set(reader.fieldnames or [])
        for xk, yk in (("x_m", "y_m"), ("easting", "northing"), ("x", "y")):
            if {xk, yk} <= fields:
                break
        else:
            raise ValueError(
                f"{path}: expected columns x_m,y_m (or easting,northing), got {sorted(fields)}"
            )
        xy = []
        for line, row in enumerate(reader, start=2):
            try:
                x, y = float(row[xk]), float(row[yk])
            except (TypeError, ValueError):
                raise ValueError(
                    f"{path}:{line}: {xk},{yk} must be numbers, got {row[xk]!r},{row[yk]!r}"
                ) from None
            if not (np.isfinite(x) and np.isfinite(y)):
                raise ValueError(
                    f"{path}:{line}: {xk},{yk} must be finite numbers, got {row[xk]!r},{row[yk]!r}"
                )
            xy.append((x, y))
    return np.array(xy, dtype=np.float64).reshape(-1, 2)
