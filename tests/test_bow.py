"""SIFT bag-of-words: tf-idf by hand, empty frames, vocabulary errors and determinism,
geometric verification on synthetic images, and a small end-to-end run on Gardens Point."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vprscale.baselines import bow
from vprscale.baselines.bow import sift, tfidf, verify, vocabulary
from vprscale.datasets.index import TraverseIndex, save_index
from vprscale.eval.evaluate import evaluate_matches
from vprscale.io import write_image
from vprscale.match.matchfile import Matches, load_matches, save_matches

GARDENS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gardens_point"
FULL = {"mode": "full", "k": 100, "chunk_size": 1024}
TOPK = {"mode": "topk", "k": 3, "chunk_size": 1024}


def texture(seed: int, size=(320, 240)) -> np.ndarray:
    """A grey uint8 image with structure at several scales (blurred noise plus shapes)."""
    import cv2

    rng = np.random.default_rng(seed)
    w, h = size
    img = np.zeros((h, w), np.float32)
    for cells in (8, 24, 64):
        noise = rng.uniform(0, 1, (cells * h // w + 1, cells)).astype(np.float32)
        img += cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    img = img / img.max() * 160
    for _ in range(25):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        r = int(rng.integers(4, 20))
        cv2.circle(img, (x, y), r, float(rng.uniform(0, 255)), -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def warp(img: np.ndarray) -> np.ndarray:
    """A rotated, scaled and shifted copy (a different view of the same place)."""
    import cv2

    h, w = img.shape
    m = cv2.getRotationMatrix2D((w / 2, h / 2), 6.0, 0.93)
    m[:, 2] += (12, -7)
    return cv2.warpAffine(img, m, (w, h), borderMode=cv2.BORDER_REFLECT)


def stage_conf(module, conf=None) -> dict:
    """What the plan gives a stage of ``module``: the merged bow conf cut to its ``CONF_KEYS``."""
    merged = bow.merge_bow_conf(conf)
    return {k: merged[k] for k in module.CONF_KEYS}


def files(**paths) -> dict[str, str]:
    """A stage's ``inputs``: names to ``str`` paths."""
    return {k: str(v) for k, v in paths.items()}


def write_frames(folder: Path, images: list[np.ndarray]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, img in enumerate(images):
        paths.append(folder / f"{i:03d}.png")
        write_image(paths[-1], img)
    return paths


# --------------------------------------------------------------------------- config


def test_merge_conf_names_bad_key_and_value():
    assert bow.merge_bow_conf(None) == bow.DEFAULT_BOW_CONF
    with pytest.raises(ValueError, match="vocab_size"):
        bow.merge_bow_conf({"vocab_size": 10})
    with pytest.raises(ValueError, match="geometry.*fundamental, homography.*'affine'"):
        bow.merge_bow_conf({"geometry": "affine"})
    with pytest.raises(ValueError, match="extractor.*opencv, pycolmap.*'vlfeat'"):
        bow.merge_bow_conf({"extractor": "vlfeat"})
    with pytest.raises(ValueError, match="ratio"):
        bow.merge_bow_conf({"ratio": 1.5})
    with pytest.raises(ValueError, match="vocabulary_size"):
        bow.merge_bow_conf({"vocabulary_size": 12.5})
    with pytest.raises(ValueError, match="rootsift"):
        bow.merge_bow_conf({"rootsift": "yes"})


def test_each_bow_key_is_read_by_one_step():
    """The steps' CONF_KEYS split the bow config: a change reruns only the jobs that read it."""
    steps = (sift, vocabulary, tfidf, verify)
    keys = [k for step in steps for k in step.CONF_KEYS]
    assert len(keys) == len(set(keys)) and set(keys) == set(bow.DEFAULT_BOW_CONF)
    assert tfidf.CONF_KEYS == ()  # encoding has no knobs; match_bow reads conf["matching"] only


# --------------------------------------------------------------------------- pure steps


def test_rootsift_unit_norm_and_zero():
    d = np.array([[1, 3, 0, 0] + [0] * 124, [0] * 128], np.float32)
    r = sift.rootsift(d)
    np.testing.assert_allclose(r[0, :2], [0.5, math.sqrt(0.75)], rtol=1e-6)
    assert np.linalg.norm(r[0]) == pytest.approx(1.0)
    assert not r[1].any()


def test_tfidf_by_hand():
    counts = np.array([[2, 1, 0, 0], [0, 1, 1, 0], [1, 0, 0, 0], [0, 0, 0, 0]])
    idf, df = tfidf.compute_idf(counts)
    # N = 4 frames; word 0 in 2 frames, word 1 in 2, word 2 in 1, word 3 in none (idf 0)
    np.testing.assert_array_equal(df, [2, 2, 1, 0])
    a, b = math.log(2), math.log(4)
    np.testing.assert_allclose(idf, [a, a, b, 0.0], rtol=1e-6)
    v = tfidf.tfidf(counts, idf)
    assert v.dtype == np.float32
    expected = np.array(
        [
            [2 / math.sqrt(5), 1 / math.sqrt(5), 0, 0],
            [0, a / math.hypot(a, b), b / math.hypot(a, b), 0],
            [1, 0, 0, 0],
            [0, 0, 0, 0],  # no words: stays zero, no NaN
        ]
    )
    np.testing.assert_allclose(v, expected, rtol=1e-6, atol=1e-7)


def test_assign_words_nearest_centroid():
    centroids = np.zeros((3, 128), np.float32)
    centroids[1, 0], centroids[2, 1] = 1.0, 1.0
    d = np.zeros((4, 128), np.float32)
    d[0, 0], d[1, 1], d[2, 0], d[3, 2] = 0.9, 0.8, 0.2, 0.1
    np.testing.assert_array_equal(tfidf.assign_words(d, centroids), [1, 2, 0, 0])
    assert tfidf.assign_words(np.zeros((0, 128)), centroids).shape == (0,)


# --------------------------------------------------------------------------- stages


@pytest.fixture
def small_traverse(tmp_path):
    """Reference: 3 textures; query: warped copies + a black frame. Extracted, vocab K=128."""
    textures = [texture(s) for s in (1, 2, 3)]
    ref = write_frames(tmp_path / "ref", textures)
    qry = write_frames(
        tmp_path / "qry", [warp(textures[0]), np.zeros((240, 320), np.uint8), warp(textures[2])]
    )
    conf = {"vocabulary_size": 128, "max_keypoints": 300}
    extract = stage_conf(sift, conf)
    counts_r = sift.write_sift(ref, tmp_path / "ref.h5", extract, images=["a", "b", "c"])
    counts_q = sift.write_sift(qry, tmp_path / "qry.h5", extract, threads=2)
    vocabulary.bow_vocabulary(
        stage_conf(vocabulary, {**conf, "seed": 3}),
        files(sift=tmp_path / "ref.h5"),
        str(tmp_path / "voc.npz"),
    )
    encode(tmp_path, "ref")
    encode(tmp_path, "qry", idf=tmp_path / "ref.npz")
    return tmp_path, conf, counts_r, counts_q


def encode(tmp: Path, traverse: str, vocab: str = "voc.npz", idf=None, output=None):
    """bow_encode of ``tmp/<traverse>.h5`` with ``tmp/<vocab>`` (and a query's ``idf`` file)."""
    inputs = files(sift=tmp / f"{traverse}.h5", vocabulary=tmp / vocab)
    if idf is not None:
        inputs["idf"] = str(idf)
    return tfidf.bow_encode(stage_conf(tfidf), inputs, str(output or tmp / f"{traverse}.npz"))


def test_sift_features_stage_reads_the_index(tmp_path):
    """The rule's stage: the frames of a traverse index, its image names stored in the file."""
    paths = write_frames(tmp_path / "frames", [texture(4), texture(5)])
    save_index(tmp_path / "t.json", TraverseIndex.from_paths("d", "t", tmp_path, paths, "listing"))
    conf = stage_conf(sift, {"max_keypoints": 100})
    counts = sift.sift_features(conf, files(index=tmp_path / "t.json"), str(tmp_path / "s.h5"))
    assert counts == sift.write_sift(paths, tmp_path / "w.h5", conf)
    s = sift.load_sift(tmp_path / "s.h5")
    assert s.images == ["frames/000.png", "frames/001.png"]
    np.testing.assert_array_equal(
        s.descriptors[1], sift.load_sift(tmp_path / "w.h5").descriptors[1]
    )


def test_descriptor_file_layout(small_traverse):
    import h5py

    tmp, conf, counts_r, counts_q = small_traverse
    assert counts_q[1] == 0 and min(counts_r) > 50 and max(counts_r) <= 300
    with h5py.File(tmp / "ref.h5") as h5:
        assert json.loads(h5.attrs["images"]) == ["a", "b", "c"]
        assert h5.attrs["descriptor"] == "rootsift" and h5.attrs["n_images"] == 3
        g = h5["0"]
        assert g["keypoints"].shape == (counts_r[0], 2) and g["keypoints"].dtype == np.float32
        assert g["descriptors"].shape == (counts_r[0], 128) and g["descriptors"].dtype == np.float16
        assert np.all(np.diff(g["responses"][:]) <= 0)  # strongest first
        assert list(g.attrs["image_size"]) == [320, 240] and g.attrs["scale"] == 1.0
    with h5py.File(tmp / "qry.h5") as h5:
        assert h5["1"]["keypoints"].shape == (0, 2)
        assert h5["1"]["descriptors"].shape == (0, 128)


def test_resize_never_upsamples_and_caps_long_side():
    small, s = sift.resize_grey(np.zeros((100, 200), np.uint8), 640)
    assert small.shape == (100, 200) and s == 1.0
    big, s = sift.resize_grey(np.zeros((540, 960), np.uint8), 640)
    assert big.shape == (360, 640) and s == pytest.approx(2 / 3)


def test_black_frame_zero_vector_finite_lowest_score(small_traverse):
    tmp, conf, _, _ = small_traverse
    q, r = tfidf.load_bow(tmp / "qry.npz"), tfidf.load_bow(tmp / "ref.npz")
    assert q.n_keypoints[1] == 0 and not q.vectors[1].any()
    assert q.vectors[0].any() and np.linalg.norm(q.vectors[0]) == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_array_equal(q.idf, r.idf)  # the query's idf is the reference's
    assert r.meta["role"] == "reference" and q.meta["role"] == "query"
    m = tfidf.match_bow(
        {"matching": FULL},
        files(query=tmp / "qry.npz", reference=tmp / "ref.npz"),
        str(tmp / "bow.npz"),
    )
    assert np.isfinite(m.similarity).all() and m.meta["method"] == "bow"
    np.testing.assert_array_equal(m.similarity[1], 0.0)
    assert m.similarity.min() >= 0.0  # 0 is the lowest score: the black frame's is lowest
    top = tfidf.bow_match(q.vectors, r.vectors, TOPK)
    assert np.isfinite(top.topk.scores).all()
    np.testing.assert_array_equal(top.topk.scores[1], 0.0)


def test_query_idf_must_come_from_reference(small_traverse):
    tmp, conf, _, _ = small_traverse
    with pytest.raises(ValueError, match="not a reference"):
        encode(tmp, "ref", idf=tmp / "qry.npz", output=tmp / "x.npz")


def test_unreadable_image_names_the_file(tmp_path):
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"not a jpeg")
    with pytest.raises(ValueError, match="broken.jpg"):
        sift.write_sift([bad], tmp_path / "x.h5", stage_conf(sift))
    assert not (tmp_path / "x.h5").exists()


def test_too_few_descriptors_names_both_numbers(small_traverse):
    tmp, _, counts_r, _ = small_traverse
    with pytest.raises(ValueError, match=rf"{sum(counts_r)} descriptors.*ref\.h5.*5000"):
        vocabulary.bow_vocabulary(
            stage_conf(vocabulary, {"vocabulary_size": 5000, "seed": 0}),
            {"sift": [str(tmp / "ref.h5")]},
            str(tmp / "v.npz"),
        )


def test_vocabulary_deterministic_with_seed(small_traverse):
    tmp, conf, counts_r, _ = small_traverse
    conf = {**conf, "max_descriptors": sum(counts_r) // 2}  # sampling matters too
    a, b, c = (
        vocabulary.bow_vocabulary(
            stage_conf(vocabulary, {**conf, "seed": seed}),
            files(sift=tmp / "ref.h5"),
            str(tmp / f"{name}.npz"),
        )
        for name, seed in (("a", 7), ("b", 7), ("c", 8))
    )
    assert a.shape == (128, 128) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    centroids, meta = vocabulary.load_vocabulary(tmp / "a.npz")
    np.testing.assert_array_equal(centroids, a)
    assert meta["n_descriptors"] == sum(counts_r) // 2 and meta["seed"] == 7


def test_few_matches_give_zero_inliers():
    conf = bow.merge_bow_conf(None)
    kp = np.random.default_rng(0).uniform(0, 100, (10, 2)).astype(np.float32)
    m = np.array([[0, 0], [1, 1], [2, 2]])
    assert verify.count_inliers(kp, kp, m, conf) == 0
    assert verify.count_inliers(kp, kp, m, {**conf, "geometry": "homography"}) == 0
    # identical points: degenerate, never an exception
    same = np.zeros((20, 2), np.float32)
    pairs = np.stack([np.arange(20), np.arange(20)], 1)
    assert verify.count_inliers(same, same, pairs, conf) >= 0
    assert len(verify.ratio_matches(np.ones((5, 128)), np.ones((1, 128)), 0.8)) == 0


@pytest.mark.parametrize("geometry", ["fundamental", "homography"])
def test_verification_ranks_true_pair_above_wrong(small_traverse, geometry):
    tmp, conf, _, _ = small_traverse
    conf = {**conf, "geometry": geometry, "verify_top_k": 2}
    q, r = sift.load_sift(tmp / "qry.h5"), sift.load_sift(tmp / "ref.h5")
    full = bow.merge_bow_conf(conf)
    true = verify.verify_pair(
        q.keypoints[0], q.descriptors[0], r.keypoints[0], r.descriptors[0], full
    )
    wrong = verify.verify_pair(
        q.keypoints[0], q.descriptors[0], r.keypoints[1], r.descriptors[1], full
    )
    assert true > 30 and true > 3 * wrong
    # a bow match file that prefers the wrong reference; verification fixes the ranking
    sim = np.array([[0.5, 0.9, 0.2], [0.0, 0.0, 0.0], [0.1, 0.8, 0.3]], np.float32)
    save_matches(tmp / "m.npz", Matches(similarity=sim, meta={"method": "bow", "metric": "cosine"}))
    v = verify.verify_bow(
        stage_conf(verify, conf),
        files(matches=tmp / "m.npz", query=tmp / "qry.h5", reference=tmp / "ref.h5"),
        str(tmp / "v.npz"),
        threads=2,
    )
    assert v.meta["method"] == "bow_verified"
    # the true pairs now rank first
    assert v.similarity.argmax(axis=1)[0] == 0 and v.similarity.argmax(axis=1)[2] == 2
    assert np.isfinite(v.similarity).all()
    # verified candidates (top 2 by bow) lie above every unverified score
    assert v.similarity[0, 2] == pytest.approx(0.2) and v.similarity[0, [0, 1]].min() > 1.5
    # the black query: all verified with 0 inliers, ordered by bow (ties by index)
    np.testing.assert_allclose(v.similarity[1, :2], 2.0)
    reread = load_matches(tmp / "v.npz")
    np.testing.assert_array_equal(reread.similarity, v.similarity)
    ev = evaluate_matches(reread.similarity, np.eye(3, dtype=bool))
    assert ev["recall_at_1"] >= 2 / 3


def test_verification_topk_mode(small_traverse):
    tmp, conf, _, _ = small_traverse
    m = tfidf.match_bow(
        {"matching": TOPK},
        files(query=tmp / "qry.npz", reference=tmp / "ref.npz"),
        str(tmp / "bowk.npz"),
    )
    v = verify.verify_bow(
        stage_conf(verify, {**conf, "verify_top_k": 3}),
        files(matches=tmp / "bowk.npz", query=tmp / "qry.h5", reference=tmp / "ref.h5"),
        str(tmp / "vk.npz"),
    )
    assert v.topk is not None and v.topk.indices.shape == m.topk.indices.shape
    assert np.all(np.diff(v.topk.scores, axis=1) <= 0)
    assert v.topk.indices[0, 0] == 0 and v.topk.indices[2, 0] == 2
    assert sorted(v.topk.indices[0]) == sorted(m.topk.indices[0])


@pytest.mark.parametrize("rootsift", [True, False])
def test_pycolmap_extractor_verifies_the_warped_copy(tmp_path, rootsift):
    """COLMAP's SIFT (pycolmap) in the same file layout: the warped copy of a texture verifies
    against its original, not against another texture."""
    pytest.importorskip("pycolmap")
    textures = [texture(s) for s in (1, 2)]
    ref = write_frames(tmp_path / "ref", textures)
    qry = write_frames(tmp_path / "qry", [warp(textures[0]), np.zeros((240, 320), np.uint8)])
    conf = {"extractor": "pycolmap", "max_keypoints": 300, "rootsift": rootsift}
    counts = sift.write_sift(ref, tmp_path / "ref.h5", stage_conf(sift, conf))
    assert sift.write_sift(qry, tmp_path / "qry.h5", stage_conf(sift, conf))[1] == 0  # black
    assert all(0 < c <= 300 for c in counts)
    q, r = sift.load_sift(tmp_path / "qry.h5"), sift.load_sift(tmp_path / "ref.h5")
    full = bow.merge_bow_conf(conf)
    true = verify.verify_pair(
        q.keypoints[0], q.descriptors[0], r.keypoints[0], r.descriptors[0], full
    )
    wrong = verify.verify_pair(
        q.keypoints[0], q.descriptors[0], r.keypoints[1], r.descriptors[1], full
    )
    assert true > 30 and true > 3 * wrong


def test_mismatched_vocabulary_refused(small_traverse):
    tmp, conf, _, _ = small_traverse
    vocabulary.bow_vocabulary(
        stage_conf(vocabulary, {**conf, "vocabulary_size": 8, "seed": 0}),
        files(sift=tmp / "ref.h5"),
        str(tmp / "v8.npz"),
    )
    with pytest.raises(ValueError, match="another vocabulary"):
        encode(tmp, "qry", vocab="v8.npz", idf=tmp / "ref.npz", output=tmp / "x.npz")


# --------------------------------------------------------------------------- real data


def recall_at_1(similarity: np.ndarray, tolerance: int = 2) -> float:
    best = np.asarray(similarity).argmax(axis=1)
    return float(np.mean(np.abs(best - np.arange(len(best))) <= tolerance))


def test_gardens_point_day_left_vs_day_right(tmp_path):
    if not (GARDENS / "day_left").is_dir() or not (GARDENS / "day_right").is_dir():
        pytest.skip(f"Gardens Point not found at {GARDENS}")
    n = 20
    ref = [GARDENS / "day_left" / f"Image{i:03d}.jpg" for i in range(n)]
    qry = [GARDENS / "day_right" / f"Image{i:03d}.jpg" for i in range(n)]
    conf = {"vocabulary_size": 64, "max_keypoints": 1000, "verify_top_k": 5}
    sift.write_sift(ref, tmp_path / "ref.h5", stage_conf(sift, conf), threads=2)
    sift.write_sift(qry, tmp_path / "qry.h5", stage_conf(sift, conf), threads=2)
    vocabulary.bow_vocabulary(
        stage_conf(vocabulary, {**conf, "seed": 0}),
        files(sift=tmp_path / "ref.h5"),
        str(tmp_path / "voc.npz"),
    )
    encode(tmp_path, "ref")
    encode(tmp_path, "qry", idf=tmp_path / "ref.npz")
    m = tfidf.match_bow(
        {"matching": FULL},
        files(query=tmp_path / "qry.npz", reference=tmp_path / "ref.npz"),
        str(tmp_path / "b.npz"),
    )
    v = verify.verify_bow(
        stage_conf(verify, conf),
        files(matches=tmp_path / "b.npz", query=tmp_path / "qry.h5", reference=tmp_path / "ref.h5"),
        str(tmp_path / "v.npz"),
        threads=2,
    )
    idx = np.arange(n)
    gt = np.abs(idx[:, None] - idx[None, :]) <= 2  # frame i = frame i, +-2 frames
    r_bow, r_ver = recall_at_1(m.similarity, 2), recall_at_1(v.similarity, 2)
    chance = gt.mean()  # a random best match: 0.235
    assert r_bow >= 2 * chance, (r_bow, r_ver, chance)  # 0.60 here
    assert r_ver >= r_bow, (r_bow, r_ver)  # 0.95 here
    assert evaluate_matches(v.similarity, gt)["recall_at_1"] == pytest.approx(r_ver)
