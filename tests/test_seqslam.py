"""SeqSLAM: each step against a plain loop implementation, known answers, and real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vprscale.baselines import seqslam as ss

GARDENS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gardens_point"


# ------------------------------------------------------------------ reference implementations


def loop_enhance_contrast(D: np.ndarray, window: int) -> np.ndarray:
    """OpenSeqSLAM's doContrastEnhancement loop, transposed to (queries, references)."""
    D = D.astype(np.float64)
    n_r = D.shape[1]
    DD = np.zeros_like(D)
    for i in range(n_r):
        a = max(0, i - window // 2)
        b = min(n_r - 1, i + window // 2)
        v = D[:, a : b + 1]
        DD[:, i] = (D[:, i] - v.mean(axis=1)) / v.std(axis=1, ddof=1)
    return DD - DD.min()


def brute_sequence_costs(DD: np.ndarray, ds: int, vels: list[float]) -> np.ndarray:
    """Every candidate, velocity and trajectory point one at a time (the documented rule)."""
    ds += ds % 2
    half = ds // 2
    n_q, n_r = DD.shape
    n_pts = min(ds + 1, n_q)
    min_valid = min(half + 1, n_pts)
    out = np.full((n_q, n_r), np.inf)
    for q in range(n_q):
        if half <= q < n_q - half and n_q >= ds + 1:
            offsets = range(-half, half + 1)
        else:
            start = min(max(q - half, 0), n_q - n_pts)
            offsets = range(start - q, start - q + n_pts)
        for r in range(n_r):
            for v in vels:
                vals = []
                for d in offsets:
                    rr = r + round(round(d * v, 6))  # Python's round: half to even
                    if 0 <= rr < n_r:
                        vals.append(DD[q + d, rr])
                if len(vals) >= min_valid:
                    out[q, r] = min(out[q, r], float(np.mean(vals)))
    return out


# ------------------------------------------------------------------ configuration


def test_bad_config_key_is_named():
    with pytest.raises(ValueError, match="sequence_lenght"):
        ss.merge_conf({"sequence_lenght": 10})


@pytest.mark.parametrize(
    "conf, key",
    [
        ({"v_min": 1.3}, "v_min"),
        ({"patch_size": 0}, "patch_size"),
        ({"image_size": [60, 32]}, "image_size"),
        ({"enhance_window": 5}, "enhance_window"),
        ({"match_window": 3}, "match_window"),
        ({"v_step": -0.1}, "v_step"),
        ({"chunk_size": 1.5}, "chunk_size"),
    ],
)
def test_bad_config_values_are_named(conf, key):
    with pytest.raises(ValueError, match=key):
        ss.merge_conf(conf)


def test_velocities_inclusive():
    np.testing.assert_allclose(ss.velocities(), [0.8, 0.9, 1.0, 1.1, 1.2])
    np.testing.assert_allclose(ss.velocities({"v_min": 1.0, "v_max": 1.0}), [1.0])


# ------------------------------------------------------------------ preprocessing


def test_patch_normalisation_hand_made():
    img = np.zeros((8, 16), dtype=np.uint8)
    img[:, :8] = np.arange(64, dtype=np.uint8).reshape(8, 8) * 3  # textured patch
    img[:, 8:] = 77  # constant patch
    out = ss.preprocess_image(img, {"image_size": [16, 8], "patch_size": 8})
    assert out.shape == (8, 16) and out.dtype == np.float32
    left = out[:, :8].astype(np.float64)
    assert abs(left.mean()) < 1e-6
    assert abs(left.std() - 1.0) < 1e-5
    assert np.all(out[:, 8:] == 0.0)
    # brightness and contrast changes are removed
    again = ss.preprocess_image(img.astype(np.float32) * 0.5 + 20, {"image_size": [16, 8]})
    np.testing.assert_allclose(again, out, atol=1e-5)


def test_preprocess_rgb_resize_and_bad_size():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, size=(96, 160, 3), dtype=np.uint8)
    out = ss.preprocess_image(rgb)
    assert out.shape == (32, 64)
    blocks = out.reshape(4, 8, 8, 8).astype(np.float64)
    np.testing.assert_allclose(blocks.mean(axis=(1, 3)), 0.0, atol=1e-5)
    np.testing.assert_allclose(blocks.std(axis=(1, 3)), 1.0, atol=1e-4)
    with pytest.raises(ValueError, match="patch"):
        ss._patch_normalise(np.zeros((10, 16), np.float32), 8)


def test_preprocess_traverse_names_unreadable_file(tmp_path):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not an image")
    with pytest.raises(ValueError, match="broken.png"):
        ss.preprocess_traverse([bad])


# ------------------------------------------------------------------ difference matrix, enhancement


def test_difference_matrix_is_mean_abs_difference():
    rng = np.random.default_rng(2)
    q = rng.standard_normal((5, 4, 8)).astype(np.float32)
    r = rng.standard_normal((7, 4, 8)).astype(np.float32)
    expected = np.abs(q[:, None] - r[None]).reshape(5, 7, -1).mean(axis=2)
    D = ss.difference_matrix(q, r, chunk_size=2)
    assert D.shape == (5, 7) and D.dtype == np.float32
    np.testing.assert_allclose(D, expected, rtol=1e-5)
    np.testing.assert_allclose(ss.sad_similarity(D), -D)


def test_enhance_contrast_matches_loop():
    rng = np.random.default_rng(3)
    D = rng.random((30, 40)).astype(np.float32) * 3 + 1
    out = ss.enhance_contrast(D, 10)
    assert out.shape == (30, 40) and out.dtype == np.float32
    np.testing.assert_allclose(out, loop_enhance_contrast(D, 10), rtol=1e-5, atol=1e-5)
    assert out.min() == 0.0


def test_enhance_contrast_numpy_threads_and_blocks_do_not_change_a_bit(monkeypatch):
    rng = np.random.default_rng(4)
    D = (rng.random((97, 300)) * 50).astype(np.float32)
    one = ss._enhance_contrast_numpy(D, 10, num_threads=1)
    monkeypatch.setattr(ss, "_BLOCK_ELEMENTS", 900)  # 3 rows per block: 33 blocks
    assert len(ss.row_blocks(97, 300)) == 33
    for threads in (1, 2, 5, None):
        out = ss._enhance_contrast_numpy(D, 10, num_threads=threads)
        assert np.array_equal(out.view(np.uint32), one.view(np.uint32)), threads


def _bits(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x).view(np.uint32)


@pytest.mark.parametrize(
    "shape, window",
    [
        ((1, 1), 10),
        ((3, 5), 10),
        ((7, 8), 2),
        ((40, 127), 10),
        ((33, 129), 4),
        ((5, 1000), 0),
        ((64, 3576), 10),
        ((3, 20001), 20),
    ],
)
def test_enhance_contrast_kernel_is_the_numpy_code_bit_for_bit(shape, window):
    """The compiled kernel against the numpy code it replaced: every float32 bit equal, on
    values of many magnitudes, whatever the threads (pairwise row means above 128 and 1024
    references, numpy's split of odd lengths, one-element windows)."""
    rng = np.random.default_rng(shape[1] * 31 + window)
    scale = 10.0 ** rng.uniform(-3, 4, size=(shape[0], 1))
    D = (rng.standard_normal(shape) * scale + 3 * scale).astype(np.float32)
    expected = ss._enhance_contrast_numpy(D, window)
    for threads in (1, 2, 3):
        got = ss.enhance_contrast(D, window, num_threads=threads)
        assert got.dtype == np.float32 and got.shape == shape
        assert np.array_equal(_bits(got), _bits(expected)), (shape, window, threads)


def test_enhance_contrast_kernel_flat_windows_nan_and_other_dtypes():
    rng = np.random.default_rng(5)
    D = rng.integers(0, 4, size=(20, 60)).astype(np.float32)  # many flat windows
    D[3] = 7.0  # a constant row
    D[5, 10:30] = 2.5  # a flat stretch
    D[8, 4] = 1e9  # a huge value next to small ones
    for x in (D, D.astype(np.float64), D.astype(np.int32), np.asfortranarray(D)):
        assert np.array_equal(
            _bits(ss.enhance_contrast(x, 10, num_threads=2)),
            _bits(ss._enhance_contrast_numpy(x, 10)),
        ), x.dtype
    N = D.copy()
    N[2, 7] = np.nan
    got, expected = ss.enhance_contrast(N, 6), ss._enhance_contrast_numpy(N, 6)
    assert np.array_equal(np.isnan(got), np.isnan(expected))
    assert np.isnan(got).any()


def test_enhance_contrast_constant_window_is_zero():
    D = np.ones((3, 12), dtype=np.float32)
    D[1, 6] = 0.0
    out = ss.enhance_contrast(D, 4)
    assert np.all(np.isfinite(out))
    # rows 0 and 2 have constant windows -> 0 before the min shift
    assert np.all(out[0] == out[0, 0]) and np.all(out[2] == out[0, 0])


# ------------------------------------------------------------------ sequence search


@pytest.mark.parametrize("ds", [6, 10, 5])
def test_sequence_costs_match_brute_force(ds):
    rng = np.random.default_rng(ds)
    DD = rng.random((25, 30)).astype(np.float32)
    conf = {"sequence_length": ds}
    got = ss.sequence_costs(DD, conf)
    expected = brute_sequence_costs(DD, ds, list(ss.velocities(conf)))
    assert got.shape == (25, 30) and got.dtype == np.float32
    assert np.array_equal(np.isinf(got), np.isinf(expected))
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    # threads give the same answer
    np.testing.assert_array_equal(ss.sequence_costs(DD, conf, num_threads=3), got)


@pytest.mark.parametrize("shape", [(7, 30), (30, 4), (1, 5)])
def test_sequence_costs_short_traverses(shape):
    rng = np.random.default_rng(4)
    DD = rng.random(shape).astype(np.float32)
    got = ss.sequence_costs(DD, {"sequence_length": 10})
    expected = brute_sequence_costs(DD, 10, list(ss.velocities()))
    assert np.array_equal(np.isinf(got), np.isinf(expected))
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("slope", [1.0, 1.1])
def test_sequence_costs_recover_diagonal(slope):
    rng = np.random.default_rng(5)
    n_q = 40
    n_r = int(round(slope * (n_q - 1))) + 1
    DD = rng.random((n_q, n_r)).astype(np.float32) + 0.5
    truth = np.rint(slope * np.arange(n_q)).astype(int)
    DD[np.arange(n_q), truth] = 0.0
    costs = ss.sequence_costs(DD, {"sequence_length": 10})
    best, confidence = ss.match_confidence(costs, 10)
    if slope == 1.0:
        np.testing.assert_array_equal(best, truth)
    else:
        # a straight trajectory through an integer (q, r) cannot follow rint(1.1 q) exactly:
        # the best candidate may sit one frame off the rounded diagonal
        assert np.all(np.abs(best - truth) <= 1)
        assert np.mean(best == truth) >= 0.9
    assert np.all(confidence > 0.3)


# ------------------------------------------------------------------ matching


def test_match_confidence_hand_checked():
    costs = np.array([[5, 1, 2, 9, 9, 9, 9, 9, 9, 3]], dtype=np.float32)
    best, conf = ss.match_confidence(costs, 2)  # excludes 0..2 around best = 1
    assert best.tolist() == [1] and best.dtype == np.int64
    np.testing.assert_allclose(conf, [1 - 1 / 3], rtol=1e-6)
    best, conf = ss.match_confidence(costs, 0)  # only the best itself is excluded: min2 = 2
    np.testing.assert_allclose(conf, [0.5], rtol=1e-6)


def test_match_confidence_special_cases():
    inf = np.inf
    costs = np.array(
        [
            [2.0, 1.0, 1.0, 4.0],  # tie -> lowest index; 0..2 excluded, min2 = 4
            [inf, inf, inf, inf],  # impossible row -> 0
            [0.0, 0.0, 5.0, 0.0],  # min = min2 = 0 -> 0
            [3.0, 1.0, inf, inf],  # window covers all finite entries -> 1 (no competitor)
            [0.0, 9.0, 9.0, 2.0],  # min = 0 -> 1
        ],
        dtype=np.float32,
    )
    with np.errstate(all="raise"):
        best, conf = ss.match_confidence(costs, 2)
    assert best.tolist() == [1, 0, 0, 1, 0]
    np.testing.assert_allclose(conf, [0.75, 0.0, 0.0, 1.0, 1.0])
    assert conf.dtype == np.float32


def test_seqslam_similarity_is_finite_and_consistent():
    rng = np.random.default_rng(6)
    D = rng.random((20, 25)).astype(np.float32)
    out = ss.seqslam(D, {"sequence_length": 6})
    sim = out["similarity"]
    assert sim.shape == (20, 25) and sim.dtype == np.float32
    assert np.all(np.isfinite(sim))
    np.testing.assert_array_equal(np.argmax(sim, axis=1), out["best"])
    assert np.all((out["confidence"] >= 0) & (out["confidence"] <= 1))


# ------------------------------------------------------------------ end to end


def test_seqslam_beats_sad_on_noisy_synthetic_sequence():
    import cv2

    rng = np.random.default_rng(7)
    n = 60
    refs, queries = [], []
    for _ in range(n):
        tex = cv2.GaussianBlur(rng.random((32, 64)).astype(np.float32), (0, 0), 1.5)
        tex = (tex - tex.min()) / (tex.max() - tex.min()) * 200 + 20
        refs.append(tex)
        # darker, lower contrast and very noisy: single frames are often confused
        queries.append((0.5 * tex + 60 + rng.normal(0, 200, tex.shape)).astype(np.float32))
    ref = np.stack([ss.preprocess_image(im) for im in refs])
    qry = np.stack([ss.preprocess_image(im) for im in queries])
    D = ss.difference_matrix(qry, ref)
    truth = np.arange(n)
    sad_acc = np.mean(np.abs(np.argmax(ss.sad_similarity(D), axis=1) - truth) <= 2)
    out = ss.seqslam(D)
    seq_acc = np.mean(np.abs(out["best"] - truth) <= 2)
    assert sad_acc < 0.8
    assert seq_acc > sad_acc and seq_acc > 0.9


@pytest.mark.parametrize(
    "reference, query, minimum",
    [
        # lateral viewpoint change (left vs right side of the path) plus day -> night: hard for
        # SeqSLAM on 64x32 thumbnails; measured 0.070 (single-image SAD 0.065, chance ~0.025)
        ("day_left", "night_right", 0.05),
        # same side of the path, day -> night only: measured 0.290 (SAD 0.270)
        ("day_right", "night_right", 0.2),
    ],
)
def test_gardens_point(reference, query, minimum):
    if not GARDENS.is_dir():
        pytest.skip(f"Gardens Point data not found at {GARDENS}")
    names = [f"Image{i:03d}.jpg" for i in range(200)]
    ref = ss.preprocess_traverse([GARDENS / reference / n for n in names])
    qry = ss.preprocess_traverse([GARDENS / query / n for n in names])
    out = ss.seqslam(ss.difference_matrix(qry, ref))
    acc = np.mean(np.abs(out["best"] - np.arange(200)) <= 2)
    print(f"Gardens Point {reference} vs {query}: SeqSLAM accuracy (+-2 frames) {acc:.3f}")
    assert acc >= minimum


def test_degenerate_inputs_are_warned_about(tmp_path, caplog):
    """Issue 13 (smaller): a black frame and a pair shorter than the sequence length gave
    numbers with no warning."""
    import logging

    from conftest import write_images

    from vprscale.baselines.sad import seqslam_preprocess, warn_short
    from vprscale.datasets.index import TraverseIndex, save_index
    from vprscale.io import write_image

    paths = write_images(tmp_path / "t", 3, size=(64, 32))
    write_image(paths[1], np.zeros((32, 64, 3), np.uint8))
    save_index(tmp_path / "t.json", TraverseIndex.from_paths("d", "t", tmp_path, paths, "listing"))
    conf = {"image_size": [32, 16], "patch_size": 8}
    with caplog.at_level(logging.WARNING, logger="vprscale"):
        seqslam_preprocess(conf, {"index": str(tmp_path / "t.json")}, str(tmp_path / "x.npy"))
        warn_short(3, {"sequence_length": 10}, "pair d/a/b")
    text = caplog.text
    assert "d/t: 1 frame(s) are one constant image after preprocessing" in text and "img1" in text
    assert "pair d/a/b: 3 queries, fewer than sequence_length 10" in text
