"""bench/bench_coarse_matches.py: how far the best matches lie from a true match, on hand-made
match files and ground truth written as the workflow writes them."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from vprscale.datasets.groundtruth import GroundTruth, frame_aligned, save_ground_truth
from vprscale.match.matchfile import Matches, save_matches

_PATH = Path(__file__).resolve().parents[1] / "bench" / "bench_coarse_matches.py"
_spec = importlib.util.spec_from_file_location("bench_coarse_matches", _PATH)
bcm = importlib.util.module_from_spec(_spec)
sys.modules["bench_coarse_matches"] = bcm
_spec.loader.exec_module(bcm)


def test_distance_to_the_nearest_true_match_by_hand():
    # 4 queries, 10 references, frame-aligned +-1 (query q matches q-1..q+1)
    gt = frame_aligned(4, 10, tolerance=1)
    best = np.array([1, 7, 2, 0])
    # q0: true {0, 1}, best 1 -> 0; q1: {0, 1, 2}, best 7 -> 5; q2: {1, 2, 3}, best 2 -> 0;
    # q3: {2, 3, 4}, best 0 -> 2
    assert bcm.distance_to_truth(best, gt.hard).tolist() == [0, 5, 0, 2]
    assert bcm.fractions_within(np.array([0, 5, 0, 2]), [0, 2, 5]) == [0.5, 0.75, 1.0]
    # a query without a true match (-1) is left out of the fractions
    none = GroundTruth(hard=frame_aligned(2, 1, tolerance=0).hard)
    assert bcm.distance_to_truth(np.array([0, 0]), none.hard).tolist() == [0, -1]
    assert bcm.fractions_within(np.array([0, -1]), [0]) == [1.0]


def test_a_soft_bands_references_are_not_best_matches():
    gt = frame_aligned(1, 6, tolerance=0, soft_tolerance=2)  # hard {0}, soft {0, 1, 2}
    sim = np.array([[0.5, 0.9, 0.8, 0.7, 0.1, 0.0]])
    assert bcm.best_matches(sim, gt.hard, gt.soft).tolist() == [3]  # 1 and 2 are ignored
    assert bcm.best_matches(sim, gt.hard).tolist() == [1]


def _run(tmp_path: Path) -> Path:
    """A run's results: two models on day -> night, 6 frames, +-0."""
    results = tmp_path / "results"
    save_ground_truth(results / "groundtruth/d/day/night.npz", frame_aligned(6, 6, tolerance=0))
    rows = {"good": [0, 1, 2, 3, 4, 5], "coarse": [1, 0, 3, 2, 5, 4]}
    for model, best in rows.items():
        sim = np.zeros((6, 6), np.float32)
        sim[np.arange(6), best] = 1.0
        out = results / f"matches/d/day/night/cnn/{model}/conv5/multiscale.npz"
        out.parent.mkdir(parents=True)
        save_matches(out, Matches(similarity=sim, meta={"method": "cnn"}))
    return results


def test_the_bench_prints_each_models_fractions(tmp_path, capsys):
    results = _run(tmp_path)
    assert bcm.main(["--dataset", "d", "--results", str(results), "--within", "0,1"]) == 0
    out = capsys.readouterr().out
    assert "coarse                       night         0.00  1.00" in out
    assert "good                         night         1.00  1.00" in out
    with pytest.raises(SystemExit, match="no such match file"):
        bcm.main(["--dataset", "d", "--results", str(results), "--models", "other"])
    with pytest.raises(SystemExit, match="--within 'x'"):
        bcm.main(["--dataset", "d", "--results", str(results), "--within", "x"])
    with pytest.raises(SystemExit, match="no match files"):
        bcm.main(["--dataset", "e", "--results", str(results)])


def test_a_query_without_a_candidate_is_never_near():
    gt = frame_aligned(2, 3, tolerance=0)
    distance = bcm.distance_to_truth(np.array([-1, 1]), gt.hard)
    assert distance.tolist() == [bcm.NO_CANDIDATE, 0]
    assert bcm.fractions_within(distance, [0, 10]) == [0.5, 0.5]
