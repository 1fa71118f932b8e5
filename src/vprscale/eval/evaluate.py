"""Evaluation stage: a match file + the pair's ground truth -> metrics (a JSON record).

Records are collected into the tables by :mod:`vprscale.eval.tables`. Both AUC definitions are
reported (see :mod:`vprscale.eval.metrics`):

- ``auc``: recall over all queries that have a true match (SeqSLAM; VPR_Tutorial's
  ``createPR(..., matching='single')`` at every distinct score);
- ``auc_vprbench``: scikit-learn's precision_recall_curve over best-match correctness (VPR-Bench).

Each of ``auc``, ``auc_vprbench`` and ``recall_at_1`` comes with a percentile bootstrap interval
over queries (``<metric>_ci_low``, ``<metric>_ci_high``), set by the config's ``evaluation``
section: ``bootstrap`` resamples (default 1000; 0 = none, the bounds are then null),
``bootstrap_seed`` (default 0) and ``ci``, the interval's level (default 0.95).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vprscale.datasets.groundtruth import load_ground_truth
from vprscale.eval import metrics
from vprscale.io import save_json
from vprscale.log import logger
from vprscale.match.matchfile import Matches, load_matches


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
    low, high = (record.get(c) for c in metrics.ci_columns(name))
    text = f"{record[name]:.3f}"
    return text if low is None else f"{text} [{low:.3f}, {high:.3f}]"


def evaluate_stage(
    config: dict,
    dataset: str,
    reference: str,
    query: str,
    method: str,
    match_file: str | Path,
    ground_truth_file: str | Path,
    output: str | Path,
    labels: dict | None = None,
) -> dict:
    """Evaluate one match file against the pair's ground truth (``.npz``); write a JSON record.

    Recall@K is reported for every K of ``evaluation.recall_ks``, and always for K = 1. The
    record holds the fields of :func:`vprscale.eval.metrics.evaluate` but the curve arrays (the
    bootstrap intervals as ``<metric>_ci_low``/``_ci_high``, null when ``evaluation.bootstrap``
    is 0), the labels, the ground truth's description and the PR curve.
    """
    gt, _ = load_ground_truth(ground_truth_file)
    matches = load_matches(match_file)
    check_matches_fit(matches, gt.shape, match_file, ground_truth_file)
    conf = config["evaluation"]
    ks = tuple(sorted({1, *conf["recall_ks"]}))
    result = metrics.evaluate(
        matches.similarity if matches.similarity is not None else matches.topk,
        gt=gt.hard,
        soft=gt.soft,
        confidence=matches.confidence,
        ks=ks,
        bootstrap=int(conf.get("bootstrap", 1000)),
        bootstrap_seed=int(conf.get("bootstrap_seed", 0)),
        ci=float(conf.get("ci", 0.95)),
    )
    labels = {"network": "", "layer": "", "encoder": "", "weights": "", **(labels or {})}
    record = {
        "dataset": dataset,
        "reference": reference,
        "query": query,
        "method": method,
        **labels,
        **{k: v for k, v in result.items() if k not in ("precision", "recall", "thresholds")},
        "ground_truth": gt.description,
        "curve": {
            "precision": list(map(float, result["precision"])),
            "recall": list(map(float, result["recall"])),
        },
    }
    logger.info(
        "%s %s->%s %s: auc %s, auc_vprbench %s, R@1 %s",
        dataset,
        reference,
        query,
        method,
        *(_with_ci(record, name) for name in metrics.BOOTSTRAP_METRICS),
    )
    save_json(output, record)
    return record


def evaluate_many_stage(
    config: dict,
    dataset: str,
    reference: str,
    query: str,
    method: str,
    match_files: list[str | Path],
    ground_truth_file: str | Path,
    outputs: list[str | Path],
    labels: list[dict],
) -> list[dict]:
    """:func:`evaluate_stage` for several match files of one pair (e.g. every layer of a model)."""
    if not len(match_files) == len(outputs) == len(labels):
        raise ValueError(
            f"{len(match_files)} match files, {len(outputs)} outputs and {len(labels)} labels"
        )
    return [
        evaluate_stage(config, dataset, reference, query, method, m, ground_truth_file, out, lab)
        for m, out, lab in zip(match_files, outputs, labels, strict=True)
    ]
