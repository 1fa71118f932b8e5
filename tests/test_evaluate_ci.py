"""Bootstrap confidence intervals over queries: eval.bootstrap and the evaluation records."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from vprscale.datasets.groundtruth import frame_aligned, save_ground_truth
from vprscale.eval.bootstrap import (
    BOOTSTRAP_METRICS,
    bootstrap_ci,
    bootstrap_counts,
    bootstrap_metrics,
    ci_columns,
)
from vprscale.eval.evaluate import (
    DEFAULT_CONF,
    evaluate,
    evaluate_cnn,
    evaluate_matches,
    evaluate_sequence,
    merge_conf,
)
from vprscale.eval.metrics import auc, auc_vprbench, best_matches
from vprscale.eval.tables import CI_COLUMNS, dataset_table
from vprscale.match.matchfile import Matches, save_matches

T, F = True, False


def point_estimates(scores, correct, has_match) -> dict[str, float]:
    """The three metrics from the point-estimate functions (Recall@1 as recall_at_k has it)."""
    s, c, h = np.asarray(scores, float), np.asarray(correct, bool), np.asarray(has_match, bool)
    return {
        "auc": auc(s, c, h),
        "auc_vprbench": auc_vprbench(s, c),
        "recall_at_1": float(c[h].mean()) if h.any() else 0.0,
    }


def random_queries(n: int, seed: int, ties: bool = False):
    """Best-match scores, correctness and has_match of ``n`` queries, correct ones scored higher."""
    rng = np.random.default_rng(seed)
    has = rng.random(n) < 0.9
    correct = has & (rng.random(n) < 0.6)
    scores = rng.normal(size=n) + correct
    if ties:
        scores = np.round(scores)
    return scores, correct, has


def banded_problem(n: int = 30, seed: int = 0):
    """A similarity matrix whose diagonal is boosted for most queries."""
    rng = np.random.default_rng(seed)
    sim = rng.random((n, n)).astype(np.float32)
    sim[np.arange(n), np.arange(n)] += (rng.random(n) < 0.7).astype(np.float32)
    return sim


# ---- the resample arithmetic ---------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_all_ones_multiplicities_give_the_point_estimates_exactly(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 400))
    scores, correct, has = random_queries(n, seed, ties=seed % 2 == 0)
    if seed == 3:  # no candidate for some queries, +inf and signed zeros among the scores
        scores[rng.random(n) < 0.2] = -np.inf
        scores[rng.random(n) < 0.05] = np.inf
        scores[rng.random(n) < 0.05] = -0.0
        scores[rng.random(n) < 0.05] = 0.0
    values = bootstrap_metrics(scores, correct, has, np.ones((3, n), dtype=int))
    with np.errstate(invalid="ignore"):  # sklearn's np.diff of tied +inf scores
        expected = point_estimates(scores, correct, has)
    for name in BOOTSTRAP_METRICS:
        assert values[name].tolist() == [expected[name]] * 3, name


def test_degenerate_resamples_follow_the_point_estimates():
    # no query with a true match, no correct best match, no candidate: every metric 0.0
    for scores, correct, has in [
        ([0.9, 0.5], [F, F], [F, F]),
        ([0.9, 0.5], [F, F], [T, T]),
        ([-np.inf, -np.inf], [F, F], [T, F]),
    ]:
        values = bootstrap_metrics(scores, correct, has, [[2, 0], [1, 1]])
        for name in BOOTSTRAP_METRICS:
            assert values[name].tolist() == [0.0, 0.0], name
    # a resample that draws only the query without a match: 0.0 although the other is correct
    values = bootstrap_metrics([0.9, 0.5], [T, F], [T, F], [[0, 2], [2, 0]])
    assert values["auc"].tolist() == [0.0, 1.0]
    assert values["auc_vprbench"].tolist() == [0.0, 1.0]
    assert values["recall_at_1"].tolist() == [0.0, 1.0]


def test_multiplicities_equal_explicit_resamples():
    rng = np.random.default_rng(11)
    for trial in range(40):
        n = int(rng.integers(1, 50))
        scores, correct, has = random_queries(n, trial, ties=trial % 2 == 0)
        scores[rng.random(n) < 0.1] = -np.inf
        draw = rng.integers(0, n, n)
        values = bootstrap_metrics(scores, correct, has, np.bincount(draw, minlength=n))
        expected = point_estimates(scores[draw], correct[draw], has[draw])
        for name in BOOTSTRAP_METRICS:
            assert values[name][0] == pytest.approx(expected[name], rel=1e-12, abs=1e-15), name


def test_counts_are_resamples_with_replacement_and_depend_on_the_seed_only():
    blocks = list(bootstrap_counts(7, 150, seed=4))
    counts = np.concatenate(blocks)
    assert counts.shape == (150, 7) and (counts.sum(axis=1) == 7).all()
    assert np.array_equal(counts, np.concatenate(list(bootstrap_counts(7, 150, seed=4))))
    assert not np.array_equal(counts, np.concatenate(list(bootstrap_counts(7, 150, seed=5))))
    # each query is drawn 7 * 1/7 = 1 time on average
    assert counts.mean() == pytest.approx(1.0, abs=0.1)


def test_four_queries_bootstrap_distribution_matches_the_enumeration():
    # every one of the 4^4 ordered draws of 4 queries is equally likely: the exact bootstrap
    # distribution of each metric; 20000 draws must reproduce its CDF
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    correct = np.array([T, F, T, F])
    has = np.array([T, T, T, F])
    exact = {name: [] for name in BOOTSTRAP_METRICS}
    for draw in itertools.product(range(4), repeat=4):
        idx = np.array(draw)
        for name, v in point_estimates(scores[idx], correct[idx], has[idx]).items():
            exact[name].append(v)
    sampled = {name: [] for name in BOOTSTRAP_METRICS}
    for counts in bootstrap_counts(4, 20000, seed=0):
        for name, v in bootstrap_metrics(scores, correct, has, counts).items():
            sampled[name].append(v)
    for name in BOOTSTRAP_METRICS:
        e = np.array(exact[name])
        s = np.concatenate(sampled[name])
        grid = np.unique(np.round(e, 12))
        cdf_e = (np.round(e, 12)[:, None] <= grid).mean(axis=0)
        cdf_s = (np.round(s, 12)[:, None] <= grid).mean(axis=0)
        # the sampling error of a CDF value from 20000 draws is at most 0.0035 (1 sd)
        assert np.abs(cdf_e - cdf_s).max() < 0.02, name
        # and the interval is the quantiles of that distribution
        low, high = bootstrap_ci(scores, correct, has, 20000, seed=0)[name]
        assert (low, high) == tuple(np.quantile(s, [0.025, 0.975])), name


# ---- properties of the intervals ---------------------------------------------------------------
def test_interval_contains_the_point_estimate_and_narrows_with_more_queries():
    widths = {}
    for n in (100, 1600):
        scores, correct, has = random_queries(n, seed=n)
        point = point_estimates(scores, correct, has)
        ci = bootstrap_ci(scores, correct, has, n_resamples=300, seed=1)
        for name in BOOTSTRAP_METRICS:
            low, high = ci[name]
            assert low <= point[name] <= high, (n, name)
        widths[n] = {name: ci[name][1] - ci[name][0] for name in BOOTSTRAP_METRICS}
    for name in BOOTSTRAP_METRICS:
        # 16 times as many queries: about a quarter of the width
        assert 0 < widths[1600][name] < 0.6 * widths[100][name], name


def test_interval_is_deterministic_for_a_seed_and_wider_at_a_higher_level():
    scores, correct, has = random_queries(200, seed=2)
    a = bootstrap_ci(scores, correct, has, 200, seed=7)
    assert a == bootstrap_ci(scores, correct, has, 200, seed=7)
    assert a != bootstrap_ci(scores, correct, has, 200, seed=8)
    narrow = bootstrap_ci(scores, correct, has, 200, seed=7, level=0.5)
    for name in BOOTSTRAP_METRICS:
        assert a[name][0] <= narrow[name][0] <= narrow[name][1] <= a[name][1]
    with pytest.raises(ValueError, match="level"):
        bootstrap_ci(scores, correct, has, 200, level=95)


def test_evaluate_matches_with_and_without_bootstrap():
    sim = banded_problem()
    gt = np.abs(np.subtract.outer(np.arange(30), np.arange(30))) <= 1
    off = evaluate_matches(sim, gt, ks=(1, 5))
    on = evaluate_matches(sim, gt, ks=(1, 5), bootstrap=200, bootstrap_seed=3, ci=0.9)
    for name in BOOTSTRAP_METRICS:
        assert on[name] == off[name]  # the point estimates do not change
        low, high = (on[c] for c in ci_columns(name))
        assert low <= on[name] <= high
        assert all(off[c] is None for c in ci_columns(name))
    bm = best_matches(sim, gt)
    expected = bootstrap_ci(bm.score, bm.correct, bm.has_match, 200, 3, 0.9)["auc"]
    assert (on["auc_ci_low"], on["auc_ci_high"]) == expected
    assert (on["bootstrap_resamples"], on["bootstrap_seed"], on["ci_level"]) == (200, 3, 0.9)
    assert off["bootstrap_resamples"] == 0
    scalars = [v for v in off.values() if isinstance(v, float)]
    assert not np.isnan(scalars).any()


# ---- the evaluation records and the tables -----------------------------------------------------
def write_pair(tmp_path, soft: bool = True):
    n = 30
    truth = frame_aligned(n, n, 1, soft_tolerance=3 if soft else None)
    gt_file = tmp_path / "gt.npz"
    save_ground_truth(gt_file, truth)
    match_file = tmp_path / "sad.npz"
    save_matches(match_file, Matches(similarity=banded_problem(n), meta={"method": "sad"}))
    return match_file, gt_file


def run_stage(tmp_path, evaluation: dict, name: str) -> tuple[dict, dict]:
    match_file, gt_file = write_pair(tmp_path)
    out = tmp_path / f"{name}.json"
    # the stage's conf as the plan resolves it: the evaluation section merged over its defaults
    conf = {
        "evaluation": merge_conf({"recall_ks": [1, 5], **evaluation}),
        "labels": {"dataset": "alpha", "reference": "day", "query": "night", "method": name},
    }
    record = evaluate(conf, {"matches": str(match_file), "ground_truth": str(gt_file)}, str(out))
    return record, json.loads(out.read_text())


def test_evaluation_record_has_the_intervals(tmp_path):
    # no bootstrap keys in the config: the defaults, 1000 resamples at 95%, seed 0
    record, saved = run_stage(tmp_path, {}, "sad")
    assert (saved["bootstrap_resamples"], saved["bootstrap_seed"], saved["ci_level"]) == (
        1000,
        0,
        0.95,
    )
    for name in BOOTSTRAP_METRICS:
        low, high = (saved[c] for c in ci_columns(name))
        assert isinstance(low, float) and low <= saved[name] <= high
    assert set(CI_COLUMNS) <= set(saved)
    assert saved == json.loads(json.dumps(record))
    # the seed is the config's: the same config gives the same record
    again, _ = run_stage(tmp_path, {"bootstrap_seed": 0}, "sad")
    assert again == record


def test_bootstrap_off_gives_null_bounds_and_blank_columns(tmp_path):
    _, off = run_stage(tmp_path, {"bootstrap": 0}, "sad")
    assert all(off[c] is None for c in CI_COLUMNS)
    _, on = run_stage(tmp_path, {"bootstrap": 100, "bootstrap_seed": 1, "ci": 0.9}, "seqslam")
    assert on["bootstrap_resamples"] == 100 and on["ci_level"] == 0.9
    paths = [tmp_path / "sad.json", tmp_path / "seqslam.json"]
    table = tmp_path / "alpha.csv"
    md, page = tmp_path / "alpha.md", tmp_path / "alpha.html"
    dataset_table(
        {"dataset": "alpha", "recall_ks": [1, 5]},
        {"records": [str(p) for p in paths]},
        {"table": str(table), "markdown": str(md), "html": str(page)},
    )
    with open(table, newline="") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert all(rows["sad"][c] == "" for c in CI_COLUMNS)
    assert all(rows["seqslam"][c] == f"{on[c]:.4f}" for c in CI_COLUMNS)
    text = md.read_text()
    assert f"{on['auc']:.3f} [{on['auc_ci_low']:.3f}, {on['auc_ci_high']:.3f}]" in text
    assert "90% percentile bootstrap interval over queries (100 resamples" in text
    assert "None" not in text and "nan" not in text.lower()
    assert "90% percentile bootstrap" in page.read_text()


def test_evaluate_cnn_writes_what_evaluate_writes_for_each_row(tmp_path):
    match_file, gt_file = write_pair(tmp_path)
    evaluation = merge_conf({"recall_ks": [1, 5], "bootstrap": 50})
    ids = {"dataset": "alpha", "reference": "day", "query": "night", "method": "cnn"}
    labels = [
        {
            **ids,
            "model": "amosnet",
            "network": "amosnet",
            "layer": layer,
            "encoder": "none",
            "weights": "places",
        }
        for layer in ("conv5", "conv6")
    ]
    inputs = {"matches": [str(match_file)] * 2, "ground_truth": str(gt_file)}
    outs = [str(tmp_path / f"{lab['layer']}.json") for lab in labels]
    records = evaluate_cnn({"evaluation": evaluation, "labels": labels}, inputs, outs)
    for lab, out, rec in zip(labels, outs, records, strict=True):
        single = tmp_path / "single.json"
        conf = {"evaluation": evaluation, "labels": lab}
        evaluate(conf, {"matches": str(match_file), "ground_truth": str(gt_file)}, str(single))
        assert Path(out).read_bytes() == single.read_bytes()
        assert list(rec)[:9] == [*ids, "model", "network", "layer", "encoder", "weights"]
        assert rec["layer"] == lab["layer"]
    # a group of one row: the rule's one output comes as a str
    one = evaluate_cnn(
        {"evaluation": evaluation, "labels": labels[:1]},
        {"matches": [str(match_file)], "ground_truth": str(gt_file)},
        outs[0],
    )
    assert one == records[:1]
    with pytest.raises(ValueError, match="2 match files, 1 outputs and 2 labels"):
        evaluate_cnn({"evaluation": evaluation, "labels": labels}, inputs, outs[:1])


def test_merge_conf_fills_the_defaults_and_refuses_unknown_keys():
    assert merge_conf({}) == DEFAULT_CONF
    assert merge_conf({"bootstrap": 0})["bootstrap"] == 0
    with pytest.raises(ValueError, match="'bootstraps'"):
        merge_conf({"bootstraps": 10})


def test_evaluate_sequence_is_evaluate_with_the_rows_labels(tmp_path):
    match_file, gt_file = write_pair(tmp_path)
    labels = {
        **{"dataset": "alpha", "reference": "day", "query": "night", "method": "cnn+seq"},
        **{"network": "amosnet", "layer": "conv6", "encoder": "none", "weights": "places"},
    }
    conf = {"evaluation": merge_conf({"bootstrap": 20}), "labels": labels}
    inputs = {"matches": str(match_file), "ground_truth": str(gt_file)}
    seq = evaluate_sequence(conf, inputs, str(tmp_path / "seq.json"))
    assert seq == evaluate(conf, inputs, str(tmp_path / "plain.json"))
    assert (tmp_path / "seq.json").read_bytes() == (tmp_path / "plain.json").read_bytes()
    assert {k: seq[k] for k in labels} == labels
