"""Bootstrap confidence intervals over queries of the metrics of :mod:`vprscale.eval.metrics`.

:func:`bootstrap_ci` gives percentile intervals of ``auc``, ``auc_vprbench`` and
``recall_at_1`` from a bootstrap over queries: each resample draws ``n_queries`` queries with
replacement (a fixed seed), keeping each query's best match, score and correctness, and
recomputes the three metrics with the same definitions and conventions as the point
estimates (:func:`bootstrap_metrics`, vectorised over resamples as per-query
multiplicities). The references and the matching are not resampled.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from vprscale.eval.metrics import check_1d

__all__ = [
    "BOOTSTRAP_METRICS",
    "bootstrap_ci",
    "bootstrap_counts",
    "bootstrap_metrics",
    "ci_columns",
]

BOOTSTRAP_METRICS = ("auc", "auc_vprbench", "recall_at_1")
_BOOTSTRAP_BLOCK = 64  # resamples drawn and evaluated at a time (fixed: part of what a seed gives)


def bootstrap_metrics(
    scores: Any, correct: Any, has_match: Any, counts: Any
) -> dict[str, np.ndarray]:
    """``auc``, ``auc_vprbench`` and ``recall_at_1`` of resamples of the queries.

    Each resample is a row of per-query multiplicities (how often the query was drawn), so a
    resample's PR curve is the weighted version of :func:`~vprscale.eval.metrics.pr_curve` over
    one shared sort of the queries by score: the cumulative TP and accepted counts are weighted
    cumulative sums, read at the last position of each run of equal scores (tied queries are
    accepted together). All-ones multiplicities give exactly :func:`~vprscale.eval.metrics.auc`,
    :func:`~vprscale.eval.metrics.auc_vprbench` and Recall@1 of the queries.

    Args:
        scores, correct, has_match: ``(Q,)`` as in :func:`~vprscale.eval.metrics.pr_curve` (e.g.
            from :func:`~vprscale.eval.metrics.best_matches`; ``-inf`` = no candidate).
        counts: ``(B, Q)`` (or ``(Q,)``) non-negative multiplicities, one row per resample.

    Returns:
        ``{name: (B,) float64}`` for the names of ``BOOTSTRAP_METRICS``. The point estimates'
        conventions hold per resample: ``auc`` and ``recall_at_1`` are 0.0 when no drawn query
        has a true match, ``auc_vprbench`` is 0.0 when no drawn best match is correct (or none is
        a candidate); thresholds at which no drawn query is accepted add nothing to an area.
    """
    s, c, h = check_1d(
        [("scores", scores), ("correct", correct), ("has_match", has_match)],
        [np.float64, bool, bool],
    )
    if (c & ~h).any():
        raise ValueError("a query marked correct must also be marked has_match")
    w = np.asarray(counts, dtype=np.float64)
    if w.ndim == 1:
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != s.size:
        raise ValueError(f"counts must be (n_resamples, {s.size}); got shape {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("counts must be finite and non-negative")
    n_b = w.shape[0]
    n_pos = w @ h.astype(np.float64)
    n_correct = w @ c.astype(np.float64)
    out = {
        "recall_at_1": np.divide(n_correct, n_pos, out=np.zeros(n_b), where=n_pos > 0),
        "auc": np.zeros(n_b),
        "auc_vprbench": np.zeros(n_b),
    }
    cand = np.flatnonzero(~np.isneginf(s))
    if cand.size == 0 or n_b == 0:
        return out
    # sklearn's order (a stable ascending sort, reversed): the sums at the ends of runs of equal
    # scores do not depend on the order within a run, so pr_curve's curve is read off it as well
    order = cand[np.argsort(s[cand], kind="mergesort")[::-1]]
    s_sorted = s[order]
    wc = w[:, order]
    accepted = np.cumsum(wc, axis=1)
    tp = np.cumsum(wc * c[order], axis=1)
    # np.trapezoid sums each row pairwise like the 1-D point estimates only on C-ordered rows
    # (fancy indexing along axis 1 gives Fortran order), hence the curves are built in C arrays

    # auc: pr_curve's points, recall over the drawn queries with a true match
    ends = np.flatnonzero(np.append(s_sorted[1:] != s_sorted[:-1], True))
    tp_e, acc_e = tp[:, ends], accepted[:, ends]
    precision = np.ones((n_b, ends.size + 1))
    recall = np.zeros((n_b, ends.size + 1))
    np.divide(tp_e, acc_e, out=precision[:, 1:], where=acc_e > 0)
    np.divide(tp_e, n_pos[:, None], out=recall[:, 1:], where=n_pos[:, None] > 0)
    out["auc"] = np.trapezoid(precision, recall, axis=1)

    # auc_vprbench: _sklearn_precision_recall_curve's points, reversed, then (recall 0,
    # precision 1). Its runs end where np.diff is nonzero, and inf - inf is NaN: tied +inf
    # scores end a run at every position there, so they do here
    later = s_sorted[1:]
    ends = np.r_[np.flatnonzero((later != s_sorted[:-1]) | np.isposinf(later)), later.size]
    tps, ps = tp[:, ends[::-1]], accepted[:, ends[::-1]]
    total = tps[:, :1]
    precision = np.ones((n_b, ends.size + 1))
    recall = np.zeros((n_b, ends.size + 1))
    np.divide(tps, ps, out=precision[:, :-1], where=ps > 0)
    np.divide(tps, total, out=recall[:, :-1], where=total > 0)
    area = -np.trapezoid(precision, recall, axis=1)
    out["auc_vprbench"] = np.where(total[:, 0] > 0, area, 0.0)
    return out


def bootstrap_counts(n_queries: int, n_resamples: int, seed: int = 0) -> Iterator[np.ndarray]:
    """Multiplicities of ``n_resamples`` resamples of ``n_queries`` queries with replacement.

    Yields ``(b, n_queries)`` int64 blocks (``b <= 64``), each row summing to ``n_queries``;
    deterministic for a seed (``np.random.default_rng(seed)``).
    """
    rng = np.random.default_rng(seed)
    for start in range(0, n_resamples, _BOOTSTRAP_BLOCK):
        b = min(_BOOTSTRAP_BLOCK, n_resamples - start)
        if n_queries == 0:
            yield np.zeros((b, 0), dtype=np.int64)
            continue
        draws = rng.integers(0, n_queries, size=(b, n_queries))
        draws += n_queries * np.arange(b)[:, None]
        yield np.bincount(draws.ravel(), minlength=b * n_queries).reshape(b, n_queries)


def bootstrap_ci(
    scores: Any,
    correct: Any,
    has_match: Any,
    n_resamples: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> dict[str, tuple[float, float]]:
    """Percentile bootstrap intervals over queries of ``auc``, ``auc_vprbench``, ``recall_at_1``.

    Draws ``n_resamples`` resamples of the queries with replacement (:func:`bootstrap_counts`),
    evaluates each with :func:`bootstrap_metrics` and returns, per metric, the
    ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles of the resampled values (numpy's
    linear interpolation). Arguments as in :func:`~vprscale.eval.metrics.pr_curve`.

    Returns:
        ``{name: (low, high)}`` for the names of ``BOOTSTRAP_METRICS``.
    """
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"scores must be a 1-D (n_queries,) array; got shape {s.shape}")
    values: dict[str, list[np.ndarray]] = {m: [] for m in BOOTSTRAP_METRICS}
    for counts in bootstrap_counts(s.size, n_resamples, seed):
        for name, v in bootstrap_metrics(s, correct, has_match, counts).items():
            values[name].append(v)
    q = [(1.0 - level) / 2.0, (1.0 + level) / 2.0]
    out = {}
    for name in BOOTSTRAP_METRICS:
        low, high = np.quantile(np.concatenate(values[name]), q)
        out[name] = (float(low), float(high))
    return out


def ci_columns(name: str) -> tuple[str, str]:
    """The names of a metric's interval bounds in results and tables: ``<name>_ci_low/high``."""
    return f"{name}_ci_low", f"{name}_ci_high"
