"""Hand-computed checks of vprscale.eval.metrics and evaluate_matches (the arithmetic is spelled
out in the comments)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from sklearn.metrics import auc as sk_auc
from sklearn.metrics import precision_recall_curve

from vprscale.eval.evaluate import evaluate_matches
from vprscale.eval.metrics import (
    BestMatches,
    auc,
    auc_vprbench,
    best_matches,
    pr_curve,
    recall_at_100_precision,
    recall_at_k,
)
from vprscale.match.similarity import TopK, topk_from_similarity

T, F = True, False


def similarity_for(best_scores, best_refs, n_refs, low=0.0):
    """A (Q, n_refs) matrix whose row q has best_scores[q] at best_refs[q] and `low` elsewhere."""
    s = np.full((len(best_scores), n_refs), low)
    s[np.arange(len(best_scores)), best_refs] = best_scores
    return s


# --------------------------------------------------------------------------- the worked example


SCORES = np.array([0.9, 0.8, 0.7, 0.6])
CORRECT = np.array([T, F, T, T])
HAS = np.array([T, T, T, T])


def test_pr_curve_worked_example():
    # threshold 0.9: accept q0      TP=1 FP=0 -> R=1/4 P=1
    # threshold 0.8: accept q0,q1   TP=1 FP=1 -> R=1/4 P=1/2
    # threshold 0.7: + q2           TP=2 FP=1 -> R=2/4 P=2/3
    # threshold 0.6: + q3           TP=3 FP=1 -> R=3/4 P=3/4
    precision, recall, thresholds = pr_curve(SCORES, CORRECT, HAS)
    np.testing.assert_allclose(recall, [0, 1 / 4, 1 / 4, 2 / 4, 3 / 4])
    np.testing.assert_allclose(precision, [1, 1, 1 / 2, 2 / 3, 3 / 4])
    np.testing.assert_array_equal(thresholds, [np.inf, 0.9, 0.8, 0.7, 0.6])


def test_auc_worked_example():
    # trapezoids over recall: [0,1/4] (1+1)/2*1/4 = 24/96; [1/4,1/4] width 0;
    # [1/4,2/4] (1/2+2/3)/2*1/4 = 14/96; [2/4,3/4] (2/3+3/4)/2*1/4 = 17/96  -> 55/96
    assert auc(SCORES, CORRECT, HAS) == pytest.approx(55 / 96)


def test_auc_vprbench_worked_example():
    # positives = the 3 correct best matches, so recall = TP/3:
    # (R,P) = (0,1), (1/3,1), (1/3,1/2), (2/3,2/3), (1,3/4)
    # area = 1/3*1 + 0 + (1/2+2/3)/2*1/3 + (2/3+3/4)/2*1/3 = 24/72 + 14/72 + 17/72 = 55/72
    value = auc_vprbench(SCORES, CORRECT)
    assert value == pytest.approx(55 / 72)
    p, r, _ = precision_recall_curve(CORRECT.astype(int), SCORES)
    assert value == pytest.approx(sk_auc(r, p))


def test_recall_at_100p_worked_example():
    # precision is 1 only at threshold 0.9 (R=1/4); q1 (wrong) comes next
    assert recall_at_100_precision(SCORES, CORRECT, HAS) == pytest.approx(1 / 4)


def test_evaluate_matches_worked_example_from_a_matrix():
    # 4 queries x 5 references, query q's best reference is q (scores as above), gt: q1 -> ref 4
    sim = similarity_for(SCORES, [0, 1, 2, 3], 5)
    gt = np.zeros((4, 5), bool)
    gt[[0, 1, 2, 3], [0, 4, 2, 3]] = True
    res = evaluate_matches(sim, gt)
    assert res["auc"] == pytest.approx(55 / 96)
    assert res["auc_vprbench"] == pytest.approx(55 / 72)
    assert res["recall_at_100p"] == pytest.approx(1 / 4)
    assert res["recall_at_1"] == pytest.approx(3 / 4)
    # ref 4 of q1 scores 0.0 = tied with refs 0, 2, 3 at ranks 2-5; ties go to the lowest index,
    # so ref 4 is q1's 5th: recall@5 = 1 but not within the top 4
    assert res["recall_at_5"] == 1.0
    assert recall_at_k(best_matches(sim, gt, k=4).ranked, gt, ks=[4]) == {4: 3 / 4}
    assert res["n_queries"] == 4 and res["n_queries_with_match"] == 4
    np.testing.assert_allclose(res["recall"], [0, 1 / 4, 1 / 4, 2 / 4, 3 / 4])
    np.testing.assert_allclose(res["precision"], [1, 1, 1 / 2, 2 / 3, 3 / 4])


# --------------------------------------------------------------------------- queries without match


def test_query_without_match_counts_in_precision_not_recall():
    # q0 correct (0.9); q1 has no true match, best 0.8 is a false positive; q2 wrong (0.7)
    # recall denominator = 2 (q0, q2)
    # 0.9: TP=1 FP=0 -> (1/2, 1);  0.8: TP=1 FP=1 -> (1/2, 1/2);  0.7: TP=1 FP=2 -> (1/2, 1/3)
    scores = np.array([0.9, 0.8, 0.7])
    correct = np.array([T, F, F])
    has = np.array([T, F, T])
    precision, recall, _ = pr_curve(scores, correct, has)
    np.testing.assert_allclose(recall, [0, 1 / 2, 1 / 2, 1 / 2])
    np.testing.assert_allclose(precision, [1, 1, 1 / 2, 1 / 3])
    # auc: only [0, 1/2] has width: (1+1)/2 * 1/2 = 1/2
    assert auc(scores, correct, has) == pytest.approx(0.5)
    # VPR-Bench: one positive; recall is 1 from the first threshold on -> area 1
    assert auc_vprbench(scores, correct) == pytest.approx(1.0)

    sim = similarity_for(scores, [0, 1, 1], 3)
    gt = np.array([[T, F, F], [F, F, F], [F, F, T]])
    res = evaluate_matches(sim, gt, ks=(1, 2))
    assert res["n_queries"] == 3 and res["n_queries_with_match"] == 2
    assert res["auc"] == pytest.approx(0.5)
    assert res["recall_at_1"] == pytest.approx(1 / 2)
    # q2 ranking: ref 1 (0.7), then refs 0 and 2 tied at 0 -> ref 0 second: still a miss
    assert res["recall_at_2"] == pytest.approx(1 / 2)


def test_no_query_has_a_match():
    # every accepted match is a FP, recall is 0 everywhere
    scores = np.array([0.5, 0.4])
    res = pr_curve(scores, [F, F], [F, F])
    np.testing.assert_array_equal(res[1], [0, 0, 0])
    np.testing.assert_array_equal(res[0], [1, 0, 0])
    assert auc(scores, [F, F], [F, F]) == 0.0
    assert recall_at_k([[0], [1]], np.zeros((2, 2), bool), ks=[1]) == {1: 0.0}


def test_correct_without_match_is_rejected():
    with pytest.raises(ValueError, match="has_match"):
        pr_curve([0.5], [T], [F])


# --------------------------------------------------------------------------- ties


def test_tied_scores_are_accepted_together():
    # scores [0.9, 0.9, 0.5], correct [T, F, T]: the two 0.9 queries enter together
    # 0.9: TP=1 FP=1 -> (1/3, 1/2);  0.5: TP=2 FP=1 -> (2/3, 2/3)
    # auc = (1+1/2)/2*1/3 + (1/2+2/3)/2*1/3 = 1/4 + 7/36 = 4/9
    for order in ([0, 1, 2], [1, 0, 2], [2, 1, 0]):
        scores = np.array([0.9, 0.9, 0.5])[order]
        correct = np.array([T, F, T])[order]
        precision, recall, thresholds = pr_curve(scores, correct, [T, T, T])
        np.testing.assert_allclose(recall, [0, 1 / 3, 2 / 3])
        np.testing.assert_allclose(precision, [1, 1 / 2, 2 / 3])
        np.testing.assert_array_equal(thresholds, [np.inf, 0.9, 0.5])
        assert auc(scores, correct, [T, T, T]) == pytest.approx(4 / 9)
        # the wrong query is tied with the correct one at the top: precision 1 never reached
        assert recall_at_100_precision(scores, correct, [T, T, T]) == 0.0


def test_recall_at_100p_with_a_tie_below_the_top():
    # 0.95: TP=1 FP=0 -> P=1 R=1/3;  0.9 (q1 right, q2 wrong, together): TP=2 FP=1 -> P=2/3
    assert recall_at_100_precision([0.95, 0.9, 0.9], [T, T, F], [T, T, T]) == pytest.approx(1 / 3)
    # top-scored query wrong -> 0
    assert recall_at_100_precision([0.95, 0.9], [F, T], [T, T]) == 0.0


def test_tied_similarities_pick_the_lowest_reference():
    sim = np.array([[0.2, 0.7, 0.7, 0.1], [0.5, 0.5, 0.5, 0.5]])
    gt = np.array([[F, F, T, F], [T, F, F, F]])
    bm = best_matches(sim, gt, k=4)
    np.testing.assert_array_equal(bm.index, [1, 0])
    np.testing.assert_array_equal(bm.correct, [F, T])
    np.testing.assert_array_equal(bm.ranked, [[1, 2, 0, 3], [0, 1, 2, 3]])
    np.testing.assert_array_equal(bm.score, [0.7, 0.5])


def test_pr_curve_matches_a_threshold_loop():
    rng = np.random.default_rng(1)
    scores = rng.integers(0, 8, 200).astype(float)  # many ties
    has = rng.random(200) < 0.8
    correct = has & (rng.random(200) < 0.6)
    precision, recall, thresholds = pr_curve(scores, correct, has)
    for p, r, t in zip(precision[1:], recall[1:], thresholds[1:], strict=True):
        accepted = scores >= t
        tp = np.count_nonzero(accepted & correct)
        fp = np.count_nonzero(accepted & ~correct)
        assert p == pytest.approx(tp / (tp + fp))
        assert r == pytest.approx(tp / has.sum())
    assert np.all(np.diff(thresholds) < 0)
    assert auc(scores, correct, has) == pytest.approx(np.trapezoid(precision, recall))
    p, r, _ = precision_recall_curve(correct.astype(int), scores)
    assert auc_vprbench(scores, correct) == pytest.approx(sk_auc(r, p))


# --------------------------------------------------------------------------- soft ground truth


def test_soft_ground_truth_changes_the_best_match():
    # q0: ref 1 (0.9) is soft-not-hard -> ignored; next best ref 0 (0.6) is hard: correct, 0.6
    # q1: ref 1 (0.9) ignored; next best ref 2 (0.5) is not a match: wrong, 0.5
    sim = np.array([[0.6, 0.9, 0.1, 0.2], [0.1, 0.9, 0.5, 0.2]])
    hard = np.array([[T, F, F, F], [T, F, F, F]])
    soft = np.array([[T, T, F, F], [T, T, F, F]])
    without = best_matches(sim, hard)
    np.testing.assert_array_equal(without.index, [1, 1])
    np.testing.assert_array_equal(without.correct, [F, F])
    bm = best_matches(sim, hard, soft=soft, k=4)
    np.testing.assert_array_equal(bm.index, [0, 2])
    np.testing.assert_array_equal(bm.correct, [T, F])
    np.testing.assert_array_equal(bm.score, [0.6, 0.5])
    np.testing.assert_array_equal(bm.ranked, [[0, 3, 2, -1], [2, 3, 0, -1]])
    # same as VPR_Tutorial's S[GTsoft & ~GThard] = S.min() when nothing ties with the minimum
    s_tut = sim.copy()
    s_tut[soft & ~hard] = sim.min()
    np.testing.assert_array_equal(bm.index, s_tut.argmax(axis=1))
    # sparse inputs give the same
    bm_sp = best_matches(sim, sp.csr_matrix(hard), soft=sp.csr_array(soft), k=4)
    np.testing.assert_array_equal(bm_sp.ranked, bm.ranked)
    np.testing.assert_array_equal(bm_sp.correct, bm.correct)
    # evaluate_matches: q0 correct at 0.6, q1 wrong at 0.5 -> (1/2, 1), (1/2, 1/2); auc = 1/2
    res = evaluate_matches(sim, hard, soft=soft, ks=(1, 2, 3))
    assert res["auc"] == pytest.approx(0.5)
    # q1's hard ref 0 is third once ref 1 is dropped
    assert (res["recall_at_1"], res["recall_at_2"], res["recall_at_3"]) == (0.5, 0.5, 1.0)


def test_query_with_every_reference_ignored_has_no_candidate():
    # q1 has no hard match and all references soft: no candidate, never accepted
    sim = np.array([[0.9, 0.1], [0.95, 0.3]])
    hard = np.array([[T, F], [F, F]])
    soft = np.array([[T, F], [T, T]])
    bm = best_matches(sim, hard, soft=soft)
    np.testing.assert_array_equal(bm.index, [0, -1])
    assert bm.score[1] == -np.inf and not bm.correct[1]
    res = evaluate_matches(sim, hard, soft=soft, ks=(1,))
    # only q0 is ever accepted: (1, 1) -> auc 1
    np.testing.assert_allclose(res["precision"], [1, 1])
    assert res["auc"] == 1.0 and res["auc_vprbench"] == 1.0


# --------------------------------------------------------------------------- top-K input


def _banded_problem(n=40, seed=0):
    rng = np.random.default_rng(seed)
    idx = np.arange(n)
    diff = np.abs(idx[:, None] - idx[None, :])
    sim = rng.random((n, n)) + 0.5 * (diff <= 2) * rng.random((n, 1))
    sim[5] = 0.25  # a row of ties
    hard = diff <= 1
    hard[7] = False  # a query without a match
    soft = diff <= 3
    return sim.astype(np.float32), hard, soft


@pytest.mark.parametrize("use_soft", [False, True])
def test_topk_input_gives_the_same_results_as_the_full_matrix(use_soft):
    sim, hard, soft = _banded_problem()
    soft = soft if use_soft else None
    full = evaluate_matches(sim, hard, soft=soft)
    # at most 4 soft-not-hard references per row, so K = 16 leaves >= 12 after filtering
    top = topk_from_similarity(sim, 16)
    rng = np.random.default_rng(3)
    perm = np.argsort(rng.random(top.indices.shape), axis=1)  # unsorted rows must be fine
    shuffled = (
        np.concatenate([np.take_along_axis(top.indices, perm, 1), np.full((40, 2), -1)], 1),
        np.concatenate([np.take_along_axis(top.scores, perm, 1), np.full((40, 2), -np.inf)], 1),
    )
    for retrieval in (top, TopK(*shuffled), shuffled, topk_from_similarity(sim, 40)):
        res = evaluate_matches(retrieval, hard, soft=soft)
        for key in ("auc", "auc_vprbench", "recall_at_1", "recall_at_5", "recall_at_10"):
            assert res[key] == pytest.approx(full[key]), key
        for key in ("recall_at_100p", "n_queries", "n_queries_with_match"):
            assert res[key] == full[key], key
        np.testing.assert_allclose(res["precision"], full["precision"])
        np.testing.assert_allclose(res["recall"], full["recall"])
        bm_full = best_matches(sim, hard, soft=soft)
        bm_top = best_matches(retrieval, hard, soft=soft)
        np.testing.assert_array_equal(bm_top.index, bm_full.index)
        np.testing.assert_array_equal(bm_top.ranked, bm_full.ranked)


def test_topk_too_short_for_recall_at_k():
    sim, hard, _ = _banded_problem()
    with pytest.raises(ValueError, match="recall@10"):
        evaluate_matches(topk_from_similarity(sim, 5), hard)
    res = evaluate_matches(topk_from_similarity(sim, 5), hard, ks=(1, 5))
    assert res["recall_at_5"] == pytest.approx(evaluate_matches(sim, hard, ks=(5,))["recall_at_5"])


# --------------------------------------------------------------------------- recall@k


def test_recall_at_k_hand_ranking():
    ranked = np.array([[3, 1, 0], [2, 0, 1], [0, 1, 2], [1, 2, 3]])
    gt = np.zeros((4, 4), bool)
    gt[0, 0] = gt[1, 2] = gt[3, 3] = True  # q2 has no match -> denominator 3
    # q0 finds ref 0 at rank 3, q1 ref 2 at rank 1, q3 ref 3 at rank 3
    assert recall_at_k(ranked, gt, ks=(1, 2, 3)) == pytest.approx({1: 1 / 3, 2: 1 / 3, 3: 1.0})
    assert recall_at_k(ranked, sp.csr_matrix(gt), ks=(1, 2, 3)) == pytest.approx(
        {1: 1 / 3, 2: 1 / 3, 3: 1.0}
    )
    # soft ref 3 for q0 is dropped: q0's ranking becomes [1, 0, -1] -> hit at rank 2
    soft = gt.copy()
    soft[0, 3] = True
    assert recall_at_k(ranked, gt, ks=(1, 2, 3), soft=soft) == pytest.approx(
        {1: 1 / 3, 2: 2 / 3, 3: 1.0}
    )
    # 3 ranked of 4 references: recall@4 is not computable
    with pytest.raises(ValueError, match="recall@4"):
        recall_at_k(ranked, gt, ks=(4,))
    # but a ranking that covers every reference may be asked for any k: with 3 references,
    # q0 (ref 0) and q1 (ref 2) have matches and both are found among all 3
    ranked3 = np.array([[2, 1, 0], [2, 0, 1], [0, 1, 2], [1, 2, 0]])
    assert recall_at_k(ranked3, gt[:, :3], ks=(10,)) == {10: 1.0}


def test_recall_at_1_equals_fraction_of_correct_best_matches():
    sim, hard, soft = _banded_problem(seed=4)
    for s in (None, soft):
        bm = best_matches(sim, hard, soft=s)
        r1 = recall_at_k(bm.ranked, hard, ks=[1])[1]
        assert r1 == pytest.approx(bm.correct[bm.has_match].mean())
        assert evaluate_matches(sim, hard, soft=s)["recall_at_1"] == pytest.approx(r1)


# --------------------------------------------------------------------------- confidence (SeqSLAM)


def test_confidence_replaces_the_score_not_the_match():
    sim = similarity_for([0.9, 0.8, 0.7], [0, 1, 0], 3)
    gt = np.eye(3, dtype=bool)  # q0, q1 correct; q2 wrong
    # by similarity the wrong q2 comes last: (1/3,1), (2/3,1), (2/3,2/3) -> auc 2/3
    assert evaluate_matches(sim, gt)["auc"] == pytest.approx(2 / 3)
    # confidence puts the wrong q2 first: 0.3: TP=0 FP=1 -> (0, 0); 0.2: TP=1 FP=1 -> (1/3, 1/2);
    # 0.1: TP=2 FP=1 -> (2/3, 2/3).  auc = [0,0]: 0; [0,1/3]: (0+1/2)/2*1/3 = 3/36;
    # [1/3,2/3]: (1/2+2/3)/2*1/3 = 7/36  -> 10/36
    res = evaluate_matches(sim, gt, confidence=[0.2, 0.1, 0.3])
    np.testing.assert_allclose(res["recall"], [0, 0, 1 / 3, 2 / 3])
    np.testing.assert_allclose(res["precision"], [1, 0, 1 / 2, 2 / 3])
    assert res["auc"] == pytest.approx(10 / 36)
    assert res["recall_at_1"] == pytest.approx(2 / 3)  # the matches themselves are unchanged
    assert res["recall_at_100p"] == 0.0


# --------------------------------------------------------------------------- extremes


@pytest.mark.filterwarnings("error")
def test_perfect_matcher():
    rng = np.random.default_rng(0)
    sim = rng.random((12, 12)) + 2 * np.eye(12)
    res = evaluate_matches(sim, np.eye(12, dtype=bool))
    assert res["auc"] == pytest.approx(1.0)
    assert res["auc_vprbench"] == pytest.approx(1.0)
    for key in ("recall_at_1", "recall_at_5", "recall_at_10", "recall_at_100p"):
        assert res[key] == 1.0


@pytest.mark.filterwarnings("error")
def test_every_best_match_wrong():
    rng = np.random.default_rng(0)
    sim = rng.random((12, 12)) + 2 * np.eye(12)
    gt = np.roll(np.eye(12, dtype=bool), 1, axis=1)  # the true match is never the argmax
    res = evaluate_matches(sim, gt)
    assert res["auc"] == 0.0
    assert res["auc_vprbench"] == 0.0
    assert res["recall_at_1"] == 0.0 and res["recall_at_100p"] == 0.0
    assert auc_vprbench([], []) == 0.0
    # all correct: sklearn's value, precision 1 everywhere -> 1
    assert auc_vprbench([0.3, 0.2, 0.2], [T, T, T]) == pytest.approx(1.0)


# --------------------------------------------------------------------------- input checks


def test_shape_mismatch_errors_name_both_shapes():
    with pytest.raises(ValueError, match=r"\(3, 4\).*\(3, 5\)"):
        best_matches(np.zeros((3, 4)), np.zeros((3, 5), bool))
    with pytest.raises(ValueError, match=r"\(3, 5\).*\(3, 4\)"):
        evaluate_matches(np.zeros((3, 4)), np.zeros((3, 4), bool), soft=np.zeros((3, 5), bool))
    with pytest.raises(ValueError, match=r"\(2,\).*\(3,\)"):
        best_matches(np.zeros((3, 4)), np.zeros((3, 4), bool), confidence=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"\(2,\).*\(3,\)"):
        pr_curve([0.1, 0.2, 0.3], [T, F], [T, T, T])
    with pytest.raises(ValueError, match=r"\(4, 2\).*\(3, 4\)"):
        best_matches((np.zeros((4, 2), int), np.zeros((4, 2))), np.zeros((3, 4), bool))
    with pytest.raises(ValueError, match=r"\(4, 2\).*\(4, 3\)"):
        best_matches((np.zeros((4, 2), int), np.zeros((4, 3))), np.zeros((4, 4), bool))
    with pytest.raises(ValueError, match=r"\(2, 1\).*\(3, 4\)"):
        recall_at_k(np.zeros((2, 1), int), np.zeros((3, 4), bool))


def test_other_input_errors():
    gt = np.zeros((2, 3), bool)
    with pytest.raises(ValueError, match=r"\[-1, 3\)"):
        best_matches((np.array([[0], [3]]), np.zeros((2, 1))), gt)
    with pytest.raises(ValueError, match="NaN"):
        best_matches(np.array([[0.1, np.nan, 0.2], [0, 0, 0]]), gt)
    with pytest.raises(ValueError, match="boolean"):
        best_matches(np.zeros((2, 3)), np.full((2, 3), 0.5))
    with pytest.raises(ValueError, match="2-D"):
        best_matches(np.zeros(3), np.zeros(3, bool))
    with pytest.raises(ValueError, match="k must be"):
        best_matches(np.zeros((2, 3)), gt, k=0)
    assert isinstance(best_matches(np.zeros((2, 3)), gt), BestMatches)


def test_auc_vprbench_equals_sklearn_without_importing_it():
    """The in-house precision_recall_curve port gives sklearn's area on ties, floats and edges."""
    rng = np.random.default_rng(7)
    for trial in range(200):
        n = int(rng.integers(1, 60))
        if trial % 3 == 0:
            scores = rng.integers(0, 4, n).astype(float)  # heavy ties
        else:
            scores = rng.normal(size=n)
        correct = rng.random(n) < rng.uniform(0.05, 0.95)
        if not correct.any():
            assert auc_vprbench(scores, correct) == 0.0
            continue
        p, r, _ = precision_recall_curve(correct.astype(int), scores)
        assert auc_vprbench(scores, correct) == pytest.approx(sk_auc(r, p), rel=1e-12, abs=1e-15)


# --------------------------------------------------------------------------- fixed bugs


def test_recall_at_k_with_soft_refuses_a_ranking_too_short_to_decide():
    # q0: ref 0 is soft-not-hard, ref 1 hard (second best), ref 2 neither; the full matrix says
    # recall@1 = 1 (ref 0 is skipped, ref 1 is the best non-ignored reference)
    sim = np.array([[0.9, 0.8, 0.1]])
    hard = np.array([[F, T, F]])
    soft = np.array([[T, T, F]])
    assert evaluate_matches(sim, hard, soft=soft, ks=(1,))["recall_at_1"] == 1.0
    # a ranking longer than k: ref 1 moves up into the top 1 once ref 0 is dropped
    assert recall_at_k([[0, 1]], hard, ks=[1], soft=soft) == {1: 1.0}
    # a ranking exactly k = 1 long holds only the ignored ref 0: 0.0 was returned where 1 is
    # right; what follows ref 0 is unknown, so it is an error now
    with pytest.raises(ValueError, match=r"recall@1 cannot be decided.*query 0"):
        recall_at_k([[0]], hard, ks=[1], soft=soft)
    # the same through evaluate_matches with a top-1 retrieval
    with pytest.raises(ValueError, match="recall@1 cannot be decided"):
        evaluate_matches(topk_from_similarity(sim, 1), hard, soft=soft, ks=(1,))
    # decidable cases are unchanged: a hit among the kept references, a ranking that ends in
    # padding (no more candidates), or one that covers every reference
    assert recall_at_k([[1]], hard, ks=[1], soft=soft) == {1: 1.0}
    assert recall_at_k([[0, 2]], hard, ks=[1], soft=soft) == {1: 0.0}  # ref 2 is the best kept
    assert recall_at_k([[0, -1]], hard, ks=[1], soft=soft) == {1: 0.0}
    assert recall_at_k([[0, 2, 1]], hard, ks=[1, 2], soft=soft) == {1: 0.0, 2: 1.0}


def test_float64_scores_beyond_float32_are_still_candidates():
    # |similarity| > 3.4e38 overflows float32 (TopK.scores): a query whose every similarity is
    # a finite -1e39 must keep its best match, not become "no candidate"
    sim = np.array([[-1e39, -2e39, -np.inf], [0.5, 1e39, 0.1], [-np.inf, -1e39, -np.inf]])
    gt = np.eye(3, dtype=bool)
    gt[2] = [F, T, F]
    bm = best_matches(sim, gt, k=3)
    np.testing.assert_array_equal(bm.index, [0, 1, 1])
    np.testing.assert_array_equal(bm.score, [-1e39, 1e39, -1e39])
    np.testing.assert_array_equal(bm.correct, [T, T, T])
    # -inf is still "not a candidate": never ranked
    np.testing.assert_array_equal(bm.ranked, [[0, 1, -1], [1, 0, 2], [1, -1, -1]])
    res = evaluate_matches(sim, gt, ks=(1, 2))
    assert res["recall_at_1"] == 1.0 and res["auc"] == 1.0
    # an all -inf row has no candidate
    bm = best_matches(np.array([[-np.inf, -np.inf]]), np.array([[T, F]]))
    assert bm.index[0] == -1 and bm.score[0] == -np.inf
