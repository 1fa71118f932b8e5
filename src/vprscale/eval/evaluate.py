"""Evaluation of one run: :func:`evaluate_matches` (every metric of a similarity matrix or a top-K
retrieval against a ground truth) and the rules' stages, :func:`evaluate`,
:func:`evaluate_sequence` and :func:`evaluate_cnn` (a match file + the pair's ground truth -> a
JSON record).

Records are collected into the tables by :mod:`vprscale.eval.tables`. Both AUC definitions are
reported (see :mod:`vprscale.eval.metrics`):

- ``auc``: recall over all queries that have a true match (SeqSLAM; VPR_Tutorial's
  ``createPR(..., matching='single')`` at every distinct score);
- ``auc_vprbench``: scikit-learn's precision_recall_curve over best-match correctness (VPR-Bench).

Each of ``auc``, ``auc_vprbench`` and ``recall_at_1`` comes with a percentile bootstrap interval
over queries (``<metric>_ci_low``, ``<metric>_ci_high``; :mod:`vprscale.eval.bootstrap`), set by
the config's ``evaluation`` section (:data:`DEFAULT_CONF`, merged by :func:`merge_conf`):
``recall_ks``, the Recall@K cut-offs (default 1, 5, 10; K = 1 is always reported),
``bootstrap`` resamples (default 1000; 0 = none, the bounds are then null), ``bootstrap_seed``
(default 0) and ``ci``, the interval's level (default 0.95).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vprscale.datasets.groundtruth import load_ground_truth
from vprscale.defaults import merge_defaults
from vprscale.eval.bootstrap import BOOTSTRAP_METRICS, bootstrap_ci, ci_columns
from vprscale.eval.metrics import (
    DEFAULT_KS,
    auc_vprbench,
    best_matches,
    pr_area,
    pr_curve,
    ranked_retrieval,
    recall_at_k,
)
from vprscale.io import save_json
from vprscale.log import logger
from vprscale.match.matchfile import Matches, load_matches

DEFAULT_CONF: dict[str, Any] = {
    "recall_ks": [1, 5, 10],
    "bootstrap": 1000,
    "bootstrap_seed": 0,
    "ci": 0.95,
}

_IDS = ("dataset", "reference", "query", "method")  # a record's first keys, from its labels
_LABELS = ("model", "network", "layer", "encoder", "weights")  # then these, empty without one
_CURVES = ("precision", "recall", "thresholds")  # evaluate_matches' arrays, not record fields


def merge_conf(conf: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The config's ``evaluation`` section over :data:`DEFAULT_CONF` (unknown keys raise)."""
    return merge_defaults(DEFAULT_CONF, conf, "evaluation")


def evaluate_matches(
    similarity: Any,
    gt: Any,
    soft: Any = None,
    confidence: Any = None,
    ks: Iterable[int] = DEFAULT_KS,
    bootstrap: int = 0,
    bootstrap_seed: int = 0,
    ci: float = 0.95,
) -> dict[str, Any]:
    """All metrics of one run, from a full similarity matrix or a top-K retrieval.

    Arguments as in :func:`~vprscale.eval.metrics.best_matches` (in a full matrix ``-inf`` = not
    a candidate); ``ks`` are the Recall@K cut-offs (a top-K input needs ``K >= max(ks)`` unless it
    covers all references, and with ``soft`` enough places left once the ignored references are
    dropped: see :func:`~vprscale.eval.metrics.recall_at_k`). ``bootstrap`` resamples of the
    queries (0 = none) with seed ``bootstrap_seed`` give ``ci``-level intervals
    (:func:`~vprscale.eval.bootstrap.bootstrap_ci`).

    Returns:
        A dict with the floats ``auc`` (:func:`~vprscale.eval.metrics.auc`), ``auc_vprbench``,
        ``recall_at_<k>`` for each ``k`` in ``ks`` (by default ``recall_at_1``, ``recall_at_5``,
        ``recall_at_10``), ``recall_at_100p``; the interval bounds ``auc_ci_low``,
        ``auc_ci_high``, ``auc_vprbench_ci_low``, ``auc_vprbench_ci_high``,
        ``recall_at_1_ci_low``, ``recall_at_1_ci_high`` (None when ``bootstrap`` is 0) and the
        settings ``bootstrap_resamples``, ``bootstrap_seed``, ``ci_level``; the ints
        ``n_queries``, ``n_queries_with_match``; and the curve arrays ``precision``, ``recall``,
        ``thresholds`` of :func:`~vprscale.eval.metrics.pr_curve` for plotting.
    """
    ks = [int(k) for k in ks]
    if not ks:
        raise ValueError("ks must name at least one cut-off")
    if bootstrap < 0:
        raise ValueError(f"bootstrap must be >= 0 resamples, got {bootstrap}")
    bm = best_matches(similarity, gt, soft=soft, confidence=confidence, k=max(max(ks), 1))
    precision, recall, thresholds = pr_curve(bm.score, bm.correct, bm.has_match)
    ranking = ranked_retrieval(similarity) if soft is not None else None
    if ranking is None:
        # bm.ranked lists every candidate's place: soft-not-hard references are already out
        recalls = recall_at_k(bm.ranked, gt, ks)
    else:
        # a top-K list: drop the soft-not-hard references here, where recall_at_k can tell
        # whether the list is long enough for each cut-off
        recalls = recall_at_k(ranking, gt, ks, soft=soft)
    result: dict[str, Any] = {
        "auc": pr_area(precision, recall),
        "auc_vprbench": auc_vprbench(bm.score, bm.correct),
    }
    for k in ks:
        result[f"recall_at_{k}"] = recalls[k]
    result["recall_at_100p"] = float(recall[precision == 1.0].max())
    intervals = (
        bootstrap_ci(bm.score, bm.correct, bm.has_match, bootstrap, bootstrap_seed, ci)
        if bootstrap
        else {}
    )
    for name in BOOTSTRAP_METRICS:
        low, high = intervals.get(name, (None, None))
        result.update(zip(ci_columns(name), (low, high), strict=True))
    result.update(
        bootstrap_resamples=int(bootstrap),
        bootstrap_seed=int(bootstrap_seed),
        ci_level=float(ci),
        n_queries=bm.n_queries,
        n_queries_with_match=int(bm.has_match.sum()),
        precision=precision,
        recall=recall,
        thresholds=thresholds,
    )
    return result


def check_matches_fit(matches: Matches, shape: tuple[int, int], match_file, gt_file) -> None:
    """Raise naming both files when a match file does not fit the ground truth's frames."""
    n_q, n_r = shape
    problem = None
    if matches.n_queries != n_q:
        problem = f"{matches.n_queries} queries, but the ground truth {gt_file} has {n_q}"
    elif matches.similarity is not None and matches.similarity.shape[1] != n_r:
        problem = (
            f"{matches.similarity.shape[1]} references, but the ground truth {gt_file} has {n_r}"
        )
    elif matches.topk is not None and matches.topk.indices.size:
        top = int(np.max(matches.topk.indices))
        if top >= n_r:
            problem = f"reference index {top}, but the ground truth {gt_file} has {n_r} references"
    if problem:
        raise ValueError(
            f"match file {match_file} has {problem}: it was computed from other frames than the "
            f"current image lists (out of date, or written outside the workflow). Rerun the "
            f"method's rule, e.g. `snakemake --cores all --forcerun {match_file}`"
        )


def _with_ci(record: dict, name: str) -> str:
    """``0.412 [0.371, 0.455]``, or ``0.412`` without an interval."""
    low, high = (record.get(c) for c in ci_columns(name))
    text = f"{record[name]:.3f}"
    return text if low is None else f"{text} [{low:.3f}, {high:.3f}]"


def evaluation_record(
    match_file: str | Path,
    ground_truth_file: str | Path,
    evaluation: Mapping[str, Any],
    labels: Mapping[str, Any],
) -> dict:
    """The evaluation record of one match file against the pair's ground truth (``.npz``).

    ``evaluation`` is the merged ``evaluation`` section (:func:`merge_conf`); Recall@K is
    reported for every K of its ``recall_ks``, and always for K = 1. ``labels`` name the row:
    ``dataset``, ``reference``, ``query``, ``method`` and, for a network's rows, ``network``,
    ``layer``, ``encoder``, ``weights`` (empty when absent). The record holds, in this order, the
    labels, the fields of :func:`evaluate_matches` but the curve arrays (the bootstrap intervals
    as ``<metric>_ci_low``/``_ci_high``, null when ``bootstrap`` is 0), the ground truth's
    description and the PR curve.
    """
    gt, _ = load_ground_truth(ground_truth_file)
    matches = load_matches(match_file)
    check_matches_fit(matches, gt.shape, match_file, ground_truth_file)
    ks = tuple(sorted({1, *evaluation["recall_ks"]}))
    result = evaluate_matches(
        matches.similarity if matches.similarity is not None else matches.topk,
        gt=gt.hard,
        soft=gt.soft,
        confidence=matches.confidence,
        ks=ks,
        bootstrap=int(evaluation["bootstrap"]),
        bootstrap_seed=int(evaluation["bootstrap_seed"]),
        ci=float(evaluation["ci"]),
    )
    names = {
        **{k: labels[k] for k in _IDS},
        **dict.fromkeys(_LABELS, ""),
        **{k: v for k, v in labels.items() if k not in _IDS},
    }
    record = {
        **names,
        **{k: v for k, v in result.items() if k not in _CURVES},
        "ground_truth": gt.description,
        "curve": {
            "precision": list(map(float, result["precision"])),
            "recall": list(map(float, result["recall"])),
        },
    }
    logger.info(
        "%s %s->%s %s: auc %s, auc_vprbench %s, R@1 %s",
        *(record[k] for k in _IDS),
        *(_with_ci(record, name) for name in BOOTSTRAP_METRICS),
    )
    return record


def evaluate(conf: dict, inputs: dict, output: str) -> dict:
    """Rule ``evaluate`` (and :func:`evaluate_sequence`): evaluate one match file; write its record.

    Args:
        conf: ``evaluation``, the config's ``evaluation`` section merged by :func:`merge_conf`
            (``recall_ks``, ``bootstrap``, ``bootstrap_seed``, ``ci``); ``labels``, the record's
            ``dataset``, ``reference``, ``query``, ``method`` (and for ``cnn+seq`` its
            ``network``, ``layer``, ``encoder``, ``weights``).
        inputs: ``matches``, the match file (``.npz``); ``ground_truth``, the pair's (``.npz``).
        output: the record (``.json``) of :func:`evaluation_record`.
    """
    record = evaluation_record(
        inputs["matches"], inputs["ground_truth"], conf["evaluation"], conf["labels"]
    )
    save_json(output, record)
    return record


def evaluate_sequence(conf: dict, inputs: dict, output: str) -> dict:
    """Rule ``evaluate_sequence``: :func:`evaluate` of a sequence-matched cnn row (method
    ``cnn+seq``); ``conf``, ``inputs`` and ``output`` as there, the labels with the row's
    ``network``, ``layer``, ``encoder`` and ``weights``."""
    return evaluate(conf, inputs, output)


def _as_list(files: str | list[str]) -> list[str]:
    return [files] if isinstance(files, str) else list(files)


def evaluate_cnn(conf: dict, inputs: dict, output: str | list[str]) -> list[dict]:
    """Rules ``evaluate_cnn_<group>``: :func:`evaluate` for every row of one model on one pair.

    Args:
        conf: ``evaluation`` as in :func:`evaluate`; ``labels``, one dict per output file
            (``dataset``, ``reference``, ``query``, ``method`` = ``cnn``, ``network``, ``layer``,
            ``encoder``, ``weights``).
        inputs: ``matches``, the match files, in the order of ``output``; ``ground_truth``.
        output: the records (``.json``), one per match file (a ``str`` when there is one).
    """
    match_files, outputs, labels = _as_list(inputs["matches"]), _as_list(output), conf["labels"]
    if not len(match_files) == len(outputs) == len(labels):
        raise ValueError(
            f"{len(match_files)} match files, {len(outputs)} outputs and {len(labels)} labels"
        )
    records = []
    for match_file, out, lab in zip(match_files, outputs, labels, strict=True):
        record = evaluation_record(match_file, inputs["ground_truth"], conf["evaluation"], lab)
        save_json(out, record)
        records.append(record)
    return records
