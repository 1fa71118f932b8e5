"""Sequence matching over any method's similarity matrix (vprscale.match.sequence)."""

import numpy as np
import pytest

from vprscale.match.matchfile import Matches, TopK, load_matches, save_matches
from vprscale.match.sequence import match_sequence, sequence_conf, sequence_runs

CONFIG = {
    "seqslam": {"sequence_length": 10, "enhance_window": 10, "v_min": 0.8, "v_max": 1.2},
    "matching": {"mode": "full", "chunk_size": 64},
    "methods": ["cnn"],
    "models": {"m": {"network": "amosnet"}},
    "cnn": {"layers": ["conv5"]},
}


def _noisy_diagonal(n=60, noise=1.0, seed=0):
    """A similarity matrix whose true match is the diagonal, drowned in per-entry noise."""
    rng = np.random.default_rng(seed)
    return (1.5 * np.eye(n) + noise * rng.standard_normal((n, n))).astype(np.float32)


def test_sequences_recover_a_diagonal_that_single_frames_miss(tmp_path):
    S = _noisy_diagonal()
    src, out = tmp_path / "cnn.npz", tmp_path / "seq.npz"
    save_matches(src, Matches(similarity=S, meta={"method": "cnn", "layer": "conv5"}))
    match_sequence(sequence_conf(CONFIG), {"matches": src}, out)
    seq = load_matches(out)
    single = np.mean(S.argmax(1) == np.arange(60))
    sequenced = np.mean(np.abs(seq.similarity.argmax(1) - np.arange(60)) <= 1)
    assert single < 0.3 and sequenced > 0.9
    assert seq.meta["method"] == "cnn+seq" and seq.meta["layer"] == "conv5"
    assert seq.meta["sequence"]["sequence_length"] == 10
    assert seq.confidence.shape == (60,) and np.all((seq.confidence >= 0) & (seq.confidence <= 1))


def test_an_increasing_affine_map_of_the_similarity_gives_the_same_matches(tmp_path):
    S = _noisy_diagonal(seed=1)
    outs = []
    for i, T in enumerate((S, 3 * S + 7)):
        src, out = tmp_path / f"s{i}.npz", tmp_path / f"o{i}.npz"
        save_matches(src, Matches(similarity=T, meta={"method": "cnn"}))
        match_sequence(sequence_conf(CONFIG), {"matches": src}, out)
        outs.append(load_matches(out))
    np.testing.assert_array_equal(outs[0].similarity.argmax(1), outs[1].similarity.argmax(1))
    np.testing.assert_allclose(outs[0].confidence, outs[1].confidence, atol=1e-5)


def test_topk_matches_and_bad_runs_are_refused(tmp_path):
    src = tmp_path / "topk.npz"
    save_matches(src, Matches(topk=TopK(np.zeros((3, 2), np.int64), np.zeros((3, 2), np.float32))))
    with pytest.raises(ValueError, match="full similarity matrix"):
        match_sequence(sequence_conf(CONFIG), {"matches": src}, tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()
    run = {"model": "m", "layer": "conv5", "encoder": "none"}
    assert sequence_runs({**CONFIG, "sequence": {"runs": [run]}}, {}) == [run]
    with pytest.raises(ValueError, match=r"sequence\.runs\[0\]: m has no cnn row .*conv6"):
        sequence_runs({**CONFIG, "sequence": {"runs": [{**run, "layer": "conv6"}]}}, {})
    with pytest.raises(ValueError, match=r"sequence\.runs\[0\]: model 'x'"):
        sequence_runs({**CONFIG, "sequence": {"runs": [{**run, "model": "x"}]}}, {})
    topk = {**CONFIG, "matching": {"mode": "topk", "chunk_size": 64}, "sequence": {"runs": [run]}}
    with pytest.raises(ValueError, match="matching.mode is topk"):
        sequence_runs(topk, {})
    with pytest.raises(ValueError, match=r"sequence\.conf: unknown key\(s\) ds"):
        sequence_conf({**CONFIG, "sequence": {"conf": {"ds": 3}}})
    assert (
        sequence_conf({**CONFIG, "sequence": {"conf": {"sequence_length": 4}}})["sequence_length"]
        == 4
    )
