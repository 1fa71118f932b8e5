"""OpenSeqSLAM-exact SeqSLAM: every step against a literal port of the MATLAB code.

The ``ml_*`` functions below are deliberately slow ports of OpenSeqSLAM's MATLAB functions
(patchNormalize, rgb2gray, doDifferenceMatrix, doContrastEnhancement, doFindMatches,
findSingleMatch): 1-based indices, MATLAB's array layout (database rows, query columns), its loops
and its types (double in the patch normalisation, single elsewhere, sums accumulated one term at
a time). The vectorised module must agree with them element by element.
"""

from __future__ import annotations

import math
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import numpy as np
import pytest

from vprscale.baselines import openseqslam as oss
from vprscale.baselines import seqslam as ss

NORDLAND = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nordland_64x32"
F32 = np.float32


# ------------------------------------------------------------------ MATLAB, ported literally


def ml_round(x: float) -> float:
    """MATLAB ``round``: halves away from zero (``x - floor(x)`` is exact)."""
    if math.isnan(x) or math.isinf(x):
        return x
    a = abs(x)
    f = math.floor(a)
    r = f + 1 if a - f >= 0.5 else f
    return math.copysign(r, x)


def ml_uint8(x: float) -> int:
    """MATLAB ``uint8(x)`` of a double: NaN -> 0, round half away, saturate."""
    if math.isnan(x):
        return 0
    return int(min(255.0, max(0.0, ml_round(x))))


def ml_div(a: float, b: float) -> float:
    """IEEE division as MATLAB does it (x/0 = +-inf, 0/0 = NaN)."""
    if b == 0:
        return math.nan if a == 0 or math.isnan(a) else math.copysign(math.inf, a)
    return a / b


def ml_rgb2gray(img: np.ndarray) -> np.ndarray:
    c = oss.RGB2GRAY
    rows = img.tolist()
    return np.array(
        [[ml_uint8(c[0] * r + c[1] * g + c[2] * b) for r, g, b in row] for row in rows],
        dtype=np.uint8,
    )


def ml_patch_normalize(img: np.ndarray, s: int) -> np.ndarray:
    img = img.copy()
    n = list(range(1, img.shape[0] + 2, s))  # 1:s:size(img,1)+1
    m = list(range(1, img.shape[1] + 2, s))
    for i in range(len(n) - 1):
        for j in range(len(m) - 1):
            p = img[n[i] - 1 : n[i + 1] - 1, m[j] - 1 : m[j + 1] - 1]
            pp = [float(x) for x in p.flatten(order="F")]  # pp = double(p(:))
            mu = 0.0
            for x in pp:
                mu += x
            mu /= len(pp)
            sq = 0.0
            for x in pp:
                sq += (x - mu) * (x - mu)
            sd = math.sqrt(sq / max(len(pp) - 1, 1))
            vals = [ml_uint8(127 + ml_round(ml_div(x - mu, sd))) for x in pp]
            img[n[i] - 1 : n[i + 1] - 1, m[j] - 1 : m[j + 1] - 1] = np.array(
                vals, dtype=np.uint8
            ).reshape(s, s, order="F")
    return img


def ml_preprocess(img_rgb: np.ndarray, s: int = 8) -> np.ndarray:
    return ml_patch_normalize(ml_rgb2gray(img_rgb), s)


def ml_difference_matrix(database: np.ndarray, query: np.ndarray) -> np.ndarray:
    """doDifferenceMatrix: images as single columns; returns MATLAB's D (database x query)."""
    db = database.reshape(database.shape[0], -1).T.astype(F32)  # (pixels, n)
    qq = query.reshape(query.shape[0], -1).T.astype(F32)  # (pixels, m)
    n, m = db.shape[1], qq.shape[1]
    D = np.zeros((n, m), dtype=F32)
    for i in range(1, n + 1):
        d = qq - np.repeat(db[:, i - 1 : i], m, axis=1)
        D[i - 1, :] = np.abs(d).sum(axis=0, dtype=F32) / F32(n)
    return D


def ml_sum_rows(v: np.ndarray) -> np.ndarray:
    """MATLAB ``sum(v)`` of a single matrix (along dim 1), one row at a time."""
    acc = np.zeros(v.shape[1], dtype=F32)
    for row in v:
        acc += row
    return acc


def ml_contrast_enhancement(D: np.ndarray, R: int) -> np.ndarray:
    """doContrastEnhancement on MATLAB's D (database x query)."""
    DD = np.zeros(D.shape, dtype=F32)
    n = D.shape[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        for i in range(1, n + 1):
            a = max(1, i - R // 2)
            b = min(n, i + R // 2)
            v = D[a - 1 : b, :]
            cnt = b - a + 1
            mu = ml_sum_rows(v) / F32(cnt)
            sd = np.sqrt(ml_sum_rows(np.abs(v - mu) ** 2) / F32(max(cnt - 1, 1)))
            DD[i - 1, :] = (D[i - 1, :] - mu) / sd
    low = [x for x in DD.ravel().tolist() if not math.isnan(x)]  # min(min(DD)) ignores NaN
    return DD - F32(min(low)) if low else DD * F32(np.nan)


def ml_min(x) -> tuple[float, int]:
    """``[m, i] = min(x)``: NaN ignored, first index (1-based); all NaN -> (NaN, 1)."""
    best, idx = math.nan, 1
    for i, val in enumerate(x, start=1):
        if not math.isnan(val) and (math.isnan(best) or val < best):
            best, idx = val, i
    return best, idx


def ml_colon(a: float, b: float) -> list[float]:
    out, k = [], 0
    while a + k <= b + 1e-9:
        out.append(a + k)
        k += 1
    return out


def ml_find_single_match(DD: np.ndarray, N: int, ds: int, vmin, vmax, Rwindow):
    """findSingleMatch; returns ([min_idx + ds/2, ratio], score)."""
    move = ml_colon(vmin * ds, vmax * ds)
    v = [mv / ds for mv in move]
    idx_add = np.array([[math.floor(k * vv) for k in range(ds + 1)] for vv in v])
    n_start = N - ds // 2
    x = np.array([list(range(n_start, n_start + ds + 1))] * len(v))
    DD = np.vstack([DD, np.full((1, DD.shape[1]), np.inf, dtype=F32)])
    flat = DD.ravel(order="F")  # MATLAB's linear indexing
    y_max = DD.shape[0]
    xx = (x - 1) * y_max
    score = []
    for s in range(1, DD.shape[0] + 1):  # size(DD,1) after the inf row was appended
        y = np.minimum(idx_add + s, y_max)
        vals = flat[xx + y - 1]
        sums = vals[:, 0].copy()
        for k in range(1, vals.shape[1]):  # sum(DD(idx), 2), one term at a time
            sums += vals[:, k]
        score.append(ml_min(sums.tolist())[0])
    min_value, min_idx = ml_min(score)
    window = range(max(1, min_idx - Rwindow // 2), min(len(score), min_idx + Rwindow // 2) + 1)
    not_window = [i for i in range(1, len(score) + 1) if i not in window]
    rest = [score[i - 1] for i in not_window]
    min2 = ml_min(rest)[0] if rest else math.inf  # MATLAB fails on an empty set
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = float(np.float64(min_value) / np.float64(min2))
    return [min_idx + ds // 2, ratio], score


def ml_find_matches(DD: np.ndarray, ds=10, vmin=0.8, vmax=1.2, Rwindow=10):
    """doFindMatches on MATLAB's DD; returns matches (m x 2, NaN rows) and the scores."""
    ds = ds + ds % 2
    m = DD.shape[1]
    matches = np.full((m, 2), np.nan)
    scores = {}
    for N in range(ds // 2 + 1, m - ds // 2 + 1):
        match, scores[N] = ml_find_single_match(DD, N, ds, vmin, vmax, Rwindow)
        matches[N - 1, :] = match
    return matches, scores


def to_vprscale(matches: np.ndarray, scores: dict, n_ref: int):
    """MATLAB's matches -> 0-based best (-1 unmatched) and ratio, as the module documents."""
    best = np.full(matches.shape[0], -1)
    ratio = np.full(matches.shape[0], np.nan)
    for N, score in scores.items():
        idx, rat = matches[N - 1]
        min_value = ml_min(score)[0]
        if math.isfinite(min_value) and idx <= n_ref:
            best[N - 1] = int(idx) - 1
            ratio[N - 1] = rat
    return best, ratio


def conf_of(ds=10, vmin=0.8, vmax=1.2, Rwindow=10, R=10) -> dict:
    return {
        "sequence_length": ds,
        "v_min": vmin,
        "v_max": vmax,
        "match_window": Rwindow,
        "enhance_window": R,
    }


def check_matches(DD_qr: np.ndarray, **params) -> dict:
    """Fast search on (Q, R) against the MATLAB port on the transpose; returns the fast result."""
    res = oss.find_matches_exact(DD_qr, conf_of(**params), num_threads=2)
    matches, scores = ml_find_matches(DD_qr.T.copy(), **{k: params[k] for k in params if k != "R"})
    best, ratio = to_vprscale(matches, scores, DD_qr.shape[1])
    np.testing.assert_array_equal(res["best"], best)
    np.testing.assert_array_equal(res["ratio"], ratio)  # NaN == NaN here
    np.testing.assert_array_equal(res["matched"], best >= 0)
    ds = params.get("ds", 10)
    half = (ds + ds % 2) // 2
    sim = res["similarity"]
    assert sim.dtype == np.float32 and np.isfinite(sim).all()
    fill = sim.min()
    for N, score in scores.items():
        q = N - 1
        row = np.full(DD_qr.shape[1], fill, dtype=F32)
        if best[q] >= 0:
            for s, val in enumerate(score[: DD_qr.shape[1] - half]):
                if math.isfinite(val):
                    row[s + half] = -F32(val)
            assert int(np.argmax(sim[q])) == best[q]
        np.testing.assert_array_equal(sim[q], row)
    unmatched = ~res["matched"]
    assert (sim[unmatched] == fill).all()
    assert (res["confidence"][unmatched] == 0).all()
    ok = res["matched"] & ~np.isnan(res["ratio"])
    np.testing.assert_allclose(res["confidence"][ok], 1 - res["ratio"][ok], atol=1e-7)
    assert ((res["confidence"] >= 0) & (res["confidence"] <= 1)).all()
    return res


def random_traverse(rng, n, size=(32, 64), constant_patches=3):
    """Random RGB frames with planted constant 8x8 patches."""
    imgs = rng.integers(0, 256, (n, *size, 3), dtype=np.uint8)
    for img in imgs:
        for _ in range(constant_patches):
            i, j = rng.integers(0, size[0] // 8), rng.integers(0, size[1] // 8)
            img[8 * i : 8 * i + 8, 8 * j : 8 * j + 8] = rng.integers(0, 256, 3)
    return imgs


# ------------------------------------------------------------------ MATLAB numerics


def test_round_half_away_from_zero():
    x = np.array([0.5, 1.5, 2.5, -0.5, -1.5, -2.5, 0.49999999999999994, -0.49999999999999994, 3.0])
    np.testing.assert_array_equal(oss._round_half_away(x), [1, 2, 3, -1, -2, -3, 0, 0, 3])
    assert np.isnan(oss._round_half_away(np.array([np.nan])))[0]
    for val in x:  # the port agrees with decimal arithmetic (ROUND_HALF_UP is away from zero)
        exact = float(Decimal(float(val)).quantize(Decimal(1), rounding=ROUND_HALF_UP))
        assert ml_round(float(val)) == exact
    # 127 + round(2.5) = 130; NaN -> 0; saturation
    np.testing.assert_array_equal(
        oss._to_uint8(np.array([127 + 2.5, np.nan, 300.0, -3.0, 254.5])), [130, 0, 255, 0, 255]
    )


def test_rgb2gray_known_values():
    img = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [200, 200, 200], [0, 0, 0]]], np.uint8)
    np.testing.assert_array_equal(oss._rgb2gray(img), [[76, 150, 29, 200, 0]])
    rng = np.random.default_rng(1)
    rand = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    np.testing.assert_array_equal(oss._rgb2gray(rand), ml_rgb2gray(rand))


# ------------------------------------------------------------------ preprocessing


def test_constant_patch_becomes_zero():
    rng = np.random.default_rng(2)
    grey = rng.integers(0, 256, (32, 64), dtype=np.uint8)
    grey[8:16, 16:24] = 77
    out = oss.preprocess_image_exact(grey)
    assert out.dtype == np.uint8 and out.shape == (32, 64)
    assert (out[8:16, 16:24] == 0).all()
    rest = np.ones_like(out, dtype=bool)
    rest[8:16, 16:24] = False
    assert ((out[rest] >= 119) & (out[rest] <= 135)).all()  # |z| <= 63/8 for 64 pixels
    np.testing.assert_array_equal(out, ml_patch_normalize(grey, 8))


@pytest.mark.parametrize(
    ("counts", "levels", "expected"),
    [
        # 51 pixels at 5, 1 at 1, 12 at 0: z(5) = 0.5 exactly -> 128 (half to even would give 127)
        ((51, 1, 12), (5, 1, 0), {5: 128}),
        # 19 at 5, 33 at 1, 12 at 0: z(1) = -0.5 exactly -> 126; z(5) = 1.5 -> 129
        ((19, 33, 12), (5, 1, 0), {1: 126, 5: 129}),
        # 14 at 2, 36 at 1, 14 at 0: z = 1.5, 0, -1.5 -> 129, 127, 125
        ((14, 36, 14), (2, 1, 0), {2: 129, 1: 127, 0: 125}),
    ],
)
def test_exact_halves_round_away_from_zero(counts, levels, expected):
    values = np.repeat(np.array(levels, dtype=np.uint8), counts)
    patch = np.random.default_rng(sum(counts)).permutation(values).reshape(8, 8)
    pp = patch.astype(np.float64)
    z = (pp - pp.mean()) / pp.std(ddof=1)
    halves = np.abs(z - np.trunc(z)) == 0.5
    assert halves.any()  # the planted case really is an exact half
    grey = np.tile(patch, (4, 8))
    out = oss.preprocess_image_exact(grey)
    for level, val in expected.items():
        assert (out[grey == level] == val).all()
    np.testing.assert_array_equal(out, ml_patch_normalize(grey, 8))


def test_preprocess_matches_loop_on_random_images():
    rng = np.random.default_rng(3)
    imgs = random_traverse(rng, 6)
    for img in imgs:
        np.testing.assert_array_equal(oss.preprocess_image_exact(img), ml_preprocess(img))
    # other patch sizes / image sizes given in the config (width, height)
    conf = {"image_size": [24, 12], "patch_size": 4}
    grey = rng.integers(0, 256, (12, 24), dtype=np.uint8)
    grey[4:8, 0:4] = 9
    np.testing.assert_array_equal(
        oss.preprocess_image_exact(grey, conf), ml_patch_normalize(grey, 4)
    )


def test_preprocess_resizes_other_sizes_and_rejects_bad_input():
    rng = np.random.default_rng(4)
    big = rng.integers(0, 256, (64, 128, 3), dtype=np.uint8)
    out = oss.preprocess_image_exact(big)
    assert out.shape == (32, 64) and out.dtype == np.uint8
    rgba = np.concatenate([big[:32, :64], np.zeros((32, 64, 1), np.uint8)], axis=2)
    np.testing.assert_array_equal(
        oss.preprocess_image_exact(rgba), oss.preprocess_image_exact(rgba[..., :3])
    )
    with pytest.raises(ValueError, match="uint8"):
        oss.preprocess_image_exact(big.astype(np.float32))
    with pytest.raises(ValueError, match="image"):
        oss.preprocess_image_exact(np.zeros((32, 64, 2), np.uint8))


def test_preprocess_traverse_reads_rgb(tmp_path):
    from vprscale.io import read_image, write_image

    rng = np.random.default_rng(5)
    paths = []
    for i, img in enumerate(random_traverse(rng, 5)):
        paths.append(tmp_path / f"f{i}.png")
        write_image(paths[-1], img)
    out = oss.preprocess_traverse_exact(paths, None, num_workers=2)
    assert out.shape == (5, 32, 64) and out.dtype == np.uint8
    for i, path in enumerate(paths):
        np.testing.assert_array_equal(out[i], ml_preprocess(read_image(path)))


# ------------------------------------------------------------------ difference matrix


def test_difference_matrix_matches_loop():
    rng = np.random.default_rng(6)
    q = rng.integers(0, 256, (37, 32, 64), dtype=np.uint8)
    r = rng.integers(0, 256, (29, 32, 64), dtype=np.uint8)
    r[3] = q[5]  # an exact match: 0
    D = oss.difference_matrix_exact(q, r, chunk_size=8)
    assert D.dtype == np.float32 and D.shape == (37, 29)
    np.testing.assert_array_equal(D, ml_difference_matrix(r, q).T)
    sad = np.abs(q.reshape(37, -1).astype(np.int64)[:, None] - r.reshape(29, -1)[None]).sum(-1)
    np.testing.assert_array_equal(D, sad.astype(F32) / F32(29))
    assert D[5, 3] == 0


def test_difference_matrix_large_images_and_errors():
    rng = np.random.default_rng(7)
    q = rng.integers(0, 256, (3, 70_000), dtype=np.uint8)  # sums beyond 2**24
    r = rng.integers(0, 256, (4, 70_000), dtype=np.uint8)
    sad = np.abs(q.astype(np.int64)[:, None] - r[None]).sum(-1)
    np.testing.assert_array_equal(oss.difference_matrix_exact(q, r), sad.astype(F32) / F32(4))
    with pytest.raises(ValueError, match="uint8"):
        oss.difference_matrix_exact(q.astype(np.float32), r)
    with pytest.raises(ValueError, match="differ"):
        oss.difference_matrix_exact(q[:, :10], r)


# ------------------------------------------------------------------ contrast enhancement


@pytest.mark.parametrize(
    ("n_q", "n_r", "window"), [(13, 40, 10), (5, 7, 10), (4, 1, 10), (6, 30, 4)]
)
def test_enhance_contrast_matches_loop(n_q, n_r, window):
    rng = np.random.default_rng(n_q * 100 + n_r)
    D = rng.random((n_q, n_r), dtype=F32) * 50
    if n_r >= 20:
        D[2, 3:16] = 7.25  # a window of equal values: std 0 -> NaN
        D[3, :] = rng.integers(0, 3, n_r)  # ties
    DD = oss.enhance_contrast_exact(D, window, num_threads=2)
    ref = ml_contrast_enhancement(D.T.copy(), window).T
    np.testing.assert_array_equal(DD, ref)
    assert DD.dtype == np.float32
    if n_r >= 20:
        assert np.isnan(DD[2, 8:11]).all()
    if n_r > 1:
        assert np.nanmin(DD) == 0


# ------------------------------------------------------------------ sequence search


def test_velocities_and_offsets_ignore_v_step():
    v, offs = oss.trajectory_offsets()
    np.testing.assert_array_equal(v, [0.8, 0.9, 1.0, 1.1, 1.2])
    np.testing.assert_array_equal(offs[3], [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 11])  # floor(k*1.1)
    np.testing.assert_array_equal(offs[0], [0, 0, 1, 2, 3, 4, 4, 5, 6, 7, 8])  # floor(k*0.8)
    v2, offs2 = oss.trajectory_offsets({"v_step": 0.05})  # OpenSeqSLAM never reads vskip
    np.testing.assert_array_equal(v2, v)
    v3, _ = oss.trajectory_offsets({"v_min": 0.85, "sequence_length": 9})  # ds -> 10
    np.testing.assert_allclose(v3, [0.85, 0.95, 1.05, 1.15])


def test_hand_checked_diagonal():
    # a perfect diagonal: query q is reference q; every trajectory off it costs >= 1
    DD = (1 - np.eye(30, dtype=F32)) * 3
    res = oss.find_matches_exact(DD)
    q = np.arange(30)
    inner = (q >= 5) & (q < 25)
    np.testing.assert_array_equal(res["best"][inner], q[inner])
    np.testing.assert_array_equal(res["best"][~inner], -1)  # first and last ds/2 unmatched
    np.testing.assert_array_equal(res["ratio"][inner], 0.0)  # 0 / min2
    assert np.isnan(res["ratio"][~inner]).all()
    np.testing.assert_array_equal(res["confidence"], inner.astype(F32))
    # shifted diagonal with velocity 1: query q is reference q + 3, reported as start + ds/2
    DD2 = np.ones((30, 40), dtype=F32)
    DD2[q, q + 3] = 0
    np.testing.assert_array_equal(oss.find_matches_exact(DD2)["best"][inner], q[inner] + 3)
    check_matches(DD)
    check_matches(DD2)


@pytest.mark.parametrize(
    ("n_q", "n_r", "params", "plant"),
    [
        (40, 50, {}, None),
        (40, 50, {}, "flat_rows"),  # 0/0 ratios and all-NaN scores
        (40, 50, {"ds": 9, "vmin": 0.85, "vmax": 1.2}, None),  # odd ds made even, moves 8.5..
        (30, 25, {"ds": 6, "vmin": 0.3, "vmax": 0.6, "Rwindow": 0}, "zero_end"),  # best past end
        (25, 12, {}, None),  # short reference: most trajectories run off its end
        (25, 11, {"Rwindow": 20}, None),  # empty not_window (MATLAB fails; min2 = inf)
        (25, 7, {}, None),  # shorter than any trajectory: nothing matched
        (11, 30, {}, None),  # exactly ds + 1 queries: one searched
        (9, 30, {}, None),  # fewer than ds + 1 queries: none
        (30, 40, {"ds": 4, "vmin": 1.0, "vmax": 3.0}, None),  # more velocities than ds + 1
    ],
)
def test_find_matches_matches_loop(n_q, n_r, params, plant):
    rng = np.random.default_rng(n_q * 1000 + n_r)
    DD = rng.integers(0, 4, (n_q, n_r)).astype(F32)  # small integers: many exact ties
    DD[rng.random((n_q, n_r)) < 0.3] += rng.random(1, dtype=F32)[0]
    if n_r > 20:
        DD[7, 2:9] = np.nan  # NaN from flat enhancement windows
        DD[:, -3:] = np.where(np.arange(n_q)[:, None] % 2, np.nan, DD[:, -3:])
    if plant == "flat_rows":
        DD[14:25, :] = 0  # query 19: every score 0 -> ratio 0/0 = NaN, confidence 0
        DD[30:33, :] = np.nan  # queries 25..37: every score NaN or inf -> unmatched
    if plant == "zero_end":
        DD[:, -2:] = 0  # the minimum starts 2 before the end: reported index past the end
    res = check_matches(DD, **params)
    assert res["best"].dtype == np.int64 and res["ratio"].dtype == np.float64
    if n_q < 11 or n_r < 9:
        assert not res["matched"].any()
    if plant == "flat_rows":
        assert res["matched"][19] and np.isnan(res["ratio"][19]) and res["confidence"][19] == 0
        assert not res["matched"][25:35].any()
    if plant == "zero_end":
        assert not res["matched"].any()


def test_pipeline_matches_loop_on_random_traverses():
    rng = np.random.default_rng(8)
    base = random_traverse(rng, 45)
    noise = rng.integers(-40, 41, base.shape)
    query = np.clip(base.astype(int) + noise, 0, 255).astype(np.uint8)[3:43]  # 40 queries
    q8 = np.stack([oss.preprocess_image_exact(x) for x in query])
    r8 = np.stack([oss.preprocess_image_exact(x) for x in base])
    np.testing.assert_array_equal(q8[:4], np.stack([ml_preprocess(x) for x in query[:4]]))
    D = oss.difference_matrix_exact(q8, r8, chunk_size=16)
    np.testing.assert_array_equal(D, ml_difference_matrix(r8, q8).T)
    DD = oss.enhance_contrast_exact(D, 10)
    np.testing.assert_array_equal(DD, ml_contrast_enhancement(D.T.copy(), 10).T)
    res = oss.openseqslam(D, num_threads=2)
    ref = check_matches(DD)
    for key in ("best", "ratio", "confidence", "similarity"):
        np.testing.assert_array_equal(res[key], ref[key])
    matched = res["matched"]
    assert matched.sum() == 30
    assert np.mean(res["best"][matched] == np.arange(40)[matched] + 3) >= 0.8


# ------------------------------------------------------------------ real data


def test_nordland_slice_matches_loop():
    if not NORDLAND.is_dir():
        pytest.skip(f"Nordland data not found at {NORDLAND}")
    from vprscale.io import read_image

    n = 300
    names = sorted(p.name for p in (NORDLAND / "summer").glob("*.png"))[:n]
    ref_paths = [NORDLAND / "summer" / name for name in names]
    qry_paths = [NORDLAND / "winter" / name for name in names]
    conf = ss.merge_conf(None)
    reference = oss.preprocess_traverse_exact(ref_paths, conf, num_workers=2)
    query = oss.preprocess_traverse_exact(qry_paths, conf, num_workers=2)
    for i in (0, 57, 299):  # the port is slow; a few frames of each traverse
        np.testing.assert_array_equal(reference[i], ml_preprocess(read_image(ref_paths[i])))
        np.testing.assert_array_equal(query[i], ml_preprocess(read_image(qry_paths[i])))
    assert (reference == 0).any()  # Nordland has constant patches (e.g. sky, snow)
    D = oss.difference_matrix_exact(query, reference, conf["chunk_size"])
    np.testing.assert_array_equal(D, ml_difference_matrix(reference, query).T)
    DD = oss.enhance_contrast_exact(D, conf["enhance_window"])
    np.testing.assert_array_equal(DD, ml_contrast_enhancement(D.T.copy(), 10).T)
    res = oss.openseqslam(D, conf)
    matches, scores = ml_find_matches(DD.T.copy())
    best, ratio = to_vprscale(matches, scores, n)
    np.testing.assert_array_equal(res["best"], best)
    np.testing.assert_array_equal(res["ratio"], ratio)
    assert res["matched"].sum() == n - 10
    correct = np.abs(res["best"] - np.arange(n)) <= 2
    assert correct[res["matched"]].mean() > 0.2
