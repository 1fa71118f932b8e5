"""vprscale.match.similarity against direct numpy formulas."""

from __future__ import annotations

import numpy as np
import pytest

from vprscale.match.similarity import (
    METRICS,
    TopK,
    similarity_matrix,
    topk_faiss,
    topk_from_similarity,
)


def _data(n_q=7, n_r=11, dim=16, seed=0):
    rng = np.random.default_rng(seed)
    return (
        rng.standard_normal((n_q, dim)).astype(np.float32),
        rng.standard_normal((n_r, dim)).astype(np.float32),
    )


def _reference_formula(q, r, metric):
    q = q.astype(np.float64)
    r = r.astype(np.float64)
    if metric == "cosine":
        qn = q / np.linalg.norm(q, axis=1, keepdims=True)
        rn = r / np.linalg.norm(r, axis=1, keepdims=True)
        return qn @ rn.T
    diff = q[:, None, :] - r[None, :, :]
    if metric == "l2":
        return -np.sqrt((diff**2).sum(-1))
    return -np.abs(diff).sum(-1)


@pytest.mark.parametrize("metric", METRICS)
@pytest.mark.parametrize("chunk_size", [1, 3, 7, 1000])
def test_similarity_matrix_matches_numpy(metric, chunk_size):
    q, r = _data()
    sim = similarity_matrix(q, r, metric=metric, chunk_size=chunk_size)
    assert sim.shape == (7, 11) and sim.dtype == np.float32
    np.testing.assert_allclose(sim, _reference_formula(q, r, metric), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("metric", METRICS)
def test_descriptors_are_flattened(metric):
    rng = np.random.default_rng(2)
    q = rng.random((4, 3, 2, 5)).astype(np.float32)
    r = rng.random((6, 3, 2, 5))  # float64 input is converted
    np.testing.assert_allclose(
        similarity_matrix(q, r, metric),
        _reference_formula(q.reshape(4, -1), r.reshape(6, -1), metric),
        rtol=1e-5,
        atol=1e-5,
    )


@pytest.mark.parametrize("metric", METRICS)
def test_identical_vectors_are_the_argmax(metric):
    q, r = _data(n_q=9, n_r=9, dim=32, seed=5)
    perm = np.random.default_rng(1).permutation(9)
    reference = q[perm]  # reference[j] == q[perm[j]]
    sim = similarity_matrix(q, reference, metric, chunk_size=4)
    np.testing.assert_array_equal(sim.argmax(axis=1), np.argsort(perm))
    if metric == "l1":
        # negated distance: identical vectors score 0, the maximum possible
        np.testing.assert_array_equal(sim.max(axis=1), 0.0)
    elif metric == "l2":
        # |q|^2 + |r|^2 - 2 q.r in float32 leaves ~1e-6 |q|^2 of rounding under the square root
        # (|q|^2 ~ 32 here): about 2e-3, against typical distances of ~8
        np.testing.assert_allclose(sim.max(axis=1), 0.0, atol=1e-2)
    else:
        np.testing.assert_allclose(sim.max(axis=1), 1.0, atol=1e-5)


def test_cosine_of_zero_vector_is_finite():
    q = np.zeros((1, 4), np.float32)
    r = np.ones((2, 4), np.float32)
    assert np.all(similarity_matrix(q, r, "cosine") == 0.0)


@pytest.mark.parametrize("k", [1, 2, 5, 11, 30])
def test_topk_from_similarity_matches_stable_argsort(k):
    rng = np.random.default_rng(k)
    sim = rng.integers(0, 4, size=(25, 11)).astype(np.float32)  # lots of ties
    top = topk_from_similarity(sim, k, block_rows=4)
    expected = np.argsort(-sim, axis=1, kind="stable")[:, :k]
    assert isinstance(top, TopK)
    assert top.indices.dtype == np.int64 and top.scores.dtype == np.float32
    np.testing.assert_array_equal(top.indices, expected)
    np.testing.assert_array_equal(top.scores, np.take_along_axis(sim, expected, axis=1))
    np.testing.assert_array_equal(top.indices[:, 0], sim.argmax(axis=1))


def test_topk_from_similarity_tie_at_the_cut():
    # refs 0..3 tie behind ref 4; k=3 must keep refs 0 and 1 (argpartition alone kept 0 and 2)
    sim = np.array([[0.0, 0.0, 0.0, 0.0, 1.0]] * 3)
    top = topk_from_similarity(sim, 3)
    np.testing.assert_array_equal(top.indices, [[4, 0, 1]] * 3)
    sim = np.array([[0.1, 0.5, 0.5, 0.5, 0.5, 0.9]] * 3)
    np.testing.assert_array_equal(topk_from_similarity(sim, 2).indices, [[5, 1]] * 3)


def test_topk_from_random_similarity():
    sim = np.random.default_rng(0).random((40, 300))
    top = topk_from_similarity(sim, 10, block_rows=7)
    np.testing.assert_array_equal(top.indices, np.argsort(-sim, axis=1)[:, :10])


@pytest.mark.parametrize("chunk_size", [1024, 7])
@pytest.mark.parametrize("metric", METRICS)
def test_topk_faiss_agrees_with_the_full_matrix(metric, chunk_size):
    q, r = _data(n_q=30, n_r=50, dim=24, seed=3)
    sim = similarity_matrix(q, r, metric)
    top = topk_faiss(q, r, metric, k=5, chunk_size=chunk_size)
    assert top.indices.shape == (30, 5) and top.indices.dtype == np.int64
    np.testing.assert_array_equal(top.indices[:, 0], sim.argmax(axis=1))
    np.testing.assert_array_equal(top.indices, topk_from_similarity(sim, 5).indices)
    np.testing.assert_allclose(
        top.scores, np.take_along_axis(sim, top.indices, axis=1), rtol=1e-4, atol=1e-4
    )
    assert np.all(np.diff(top.scores, axis=1) <= 0)


def test_topk_faiss_k_is_clamped():
    q, r = _data(n_q=3, n_r=4)
    assert topk_faiss(q, r, "cosine", k=100).indices.shape == (3, 4)


def test_errors():
    q, r = _data()
    with pytest.raises(ValueError, match="dimension: 16 vs 8"):
        similarity_matrix(q, r[:, :8])
    with pytest.raises(ValueError, match="dimension"):
        topk_faiss(q, r[:, :8])
    with pytest.raises(ValueError, match="unknown metric 'cos'"):
        similarity_matrix(q, r, metric="cos")
    with pytest.raises(ValueError, match="unknown metric"):
        topk_faiss(q, r, metric="hamming")
    with pytest.raises(ValueError, match="chunk_size"):
        similarity_matrix(q, r, chunk_size=0)
    with pytest.raises(ValueError, match="shape"):
        similarity_matrix(q[0], r)
    with pytest.raises(ValueError, match="k must be"):
        topk_from_similarity(np.zeros((2, 3)), 0)
    with pytest.raises(ValueError, match="k must be"):
        topk_faiss(q, r, k=0)
    with pytest.raises(ValueError, match="2-D"):
        topk_from_similarity(np.zeros(3), 1)


@pytest.mark.filterwarnings("error")
def test_topk_scores_beyond_float32_are_clipped_not_infinite():
    f32 = np.finfo(np.float32)
    sim = np.array([[-1e39, -2e39, -np.inf], [1e39, 0.5, np.inf]])
    top = topk_from_similarity(sim, 3)
    np.testing.assert_array_equal(top.indices, [[0, 1, 2], [2, 0, 1]])
    expected = np.array([[f32.min, f32.min, -np.inf], [np.inf, f32.max, 0.5]], np.float32)
    np.testing.assert_array_equal(top.scores, expected)
