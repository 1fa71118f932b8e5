"""SeqSLAM and SAD on the real Gardens Point Walking benchmark (../shared/data/gardens_point)."""

import numpy as np
import pytest

from vprscale.baselines import seqslam as sq
from vprscale.datasets import load_dataset
from vprscale.eval.evaluate import evaluate_matches


@pytest.fixture(scope="module")
def gardens_point(request):
    from conftest import SHARED_DATA

    root = SHARED_DATA / "gardens_point"
    if not root.is_dir():
        pytest.skip(f"real data not found at {root}")
    ds = load_dataset("gardens_point", {"kind": "gardens_point", "root": str(root)})
    conf = sq.merge_conf({})
    frames = {t: sq.preprocess_traverse(ds.images(t), conf) for t in ("day_left", "night_right")}
    return ds, conf, frames


def chance_auc(gt, n_references: int, trials: int = 20) -> float:
    """Mean ``auc`` of a matcher that returns random similarities."""
    rng = np.random.default_rng(0)
    aucs = [
        evaluate_matches(rng.random((gt.shape[0], n_references)), gt.hard)["auc"]
        for _ in range(trials)
    ]
    return float(np.mean(aucs))


def test_seqslam_day_left_vs_night_right_is_far_above_chance(gardens_point):
    ds, conf, frames = gardens_point
    gt = ds.ground_truth("day_left", "night_right")  # +-2 frames
    D = sq.difference_matrix(frames["night_right"], frames["day_left"], chunk_size=1024)
    result = sq.seqslam(D, conf)
    seq = evaluate_matches(result["similarity"], gt.hard, confidence=result["confidence"])
    chance = chance_auc(gt, D.shape[1])
    # measured: seqslam auc 0.007, recall@1 0.070; chance auc ~0.0007, recall@1 ~0.025
    assert chance < 0.002
    assert seq["auc"] > 5 * chance
    assert seq["recall_at_1"] > 2 * (5 / 200)
    assert seq["n_queries"] == 200 and seq["n_queries_with_match"] == 200
