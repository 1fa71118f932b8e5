"""The float32 L1 kernel: faiss's L1 distances bit for bit, on every code path.

Paths: the 2x4, 1x4, 2x1 and 1x1 micro-kernels (odd row counts), rows summed span by span
(``d`` around multiples of :data:`~vprscale.match.l1kernel.SPAN`), faiss's tails (``d % 8`` below
4, from 4 on, and ``d < 8``), several tiles, threads, empty inputs; and
:func:`vprscale.match.similarity.similarity_matrix`'s ``l1`` metric against its former faiss path.
Every comparison is of the float32 bit patterns, not approximate.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import threading
from pathlib import Path

import faiss
import numpy as np
import pytest

from vprscale.match import l1kernel as lk
from vprscale.match.similarity import _l1_similarity_faiss, similarity_matrix

SRC = Path(lk.__file__).resolve().parents[2]
DIMS = [1, 2, 3, 4, 5, 7, 8, 9, 11, 12, 13, 15, 16, 17, 20, 63, 64, 65, 767, 768, 769, 1540]
SHAPES = [(1, 1), (1, 9), (5, 1), (3, 4), (2, 5), (7, 13)]


@pytest.fixture(scope="module", autouse=True)
def faiss_avx2():
    """faiss's AVX2 code path, the one the kernel reproduces (the module docstring of
    :mod:`vprscale.match.l1kernel`): already the auto-detected one on AVX2 machines; chosen for
    these tests on AVX-512 ones, where faiss would otherwise sum in 16 lanes."""
    level = faiss.SIMDConfig.get_level()
    if level != faiss.SIMDLevel_AVX2:
        if not faiss.SIMDConfig.is_simd_level_available(faiss.SIMDLevel_AVX2):
            pytest.skip(
                f"faiss has no AVX2 code path here (level {faiss.SIMDConfig.get_level_name()})"
            )
        faiss.SIMDConfig.set_level(faiss.SIMDLevel_AVX2)
    yield
    faiss.SIMDConfig.set_level(level)


def bits(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float32).view(np.uint32)


def assert_bits_equal(a: np.ndarray, b: np.ndarray) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype == np.float32
    same = bits(a) == bits(b)
    assert same.all(), f"{int((~same).sum())} of {same.size} entries differ"


def faiss_l1(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    if q.shape[1] == 0:  # faiss's fvec_L1 of zero-length rows is 0 (the wrapper needs d >= 1)
        return np.zeros((q.shape[0], r.shape[0]), dtype=np.float32)
    return faiss.pairwise_distances(q, r, metric=faiss.METRIC_L1)


def ordered_l1(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """numpy float32 L1 in the documented order (steps 1-5 of the module docstring), every pair at
    once: an independent statement of the order the kernel and faiss follow."""
    d = q.shape[1]
    x = np.repeat(q, r.shape[0], axis=0)
    y = np.tile(r, (q.shape[0], 1))
    n8 = d // 8
    acc = np.zeros((x.shape[0], 8), dtype=np.float32)
    for b in range(n8):
        acc = acc + np.abs(x[:, 8 * b : 8 * b + 8] - y[:, 8 * b : 8 * b + 8])
    h = acc[:, :4] + acc[:, 4:]
    k = 8 * n8
    if d - k >= 4:
        h = h + np.abs(x[:, k : k + 4] - y[:, k : k + 4])
        k += 4
    s = (h[:, 0] + h[:, 2]) + (h[:, 1] + h[:, 3])
    for c in range(k, d):
        s = s + np.abs(x[:, c] - y[:, c])
    return s.reshape(q.shape[0], r.shape[0])


def rows(rng, n: int, d: int, kind: str) -> np.ndarray:
    if kind == "normal":
        return rng.standard_normal((n, d)).astype(np.float32)
    if kind == "zscore":  # patch-normalised grey levels, as the improved SeqSLAM variant's
        x = rng.integers(0, 256, (n, d)).astype(np.float32)
        return ((x - x.mean(axis=1, keepdims=True)) / (x.std(axis=1, keepdims=True) + 1e-6)).astype(
            np.float32
        )
    if kind == "wide":  # magnitudes from subnormal to 1e30: roundings everywhere
        scale = np.float32(10.0) ** rng.integers(-42, 31, (n, d)).astype(np.float32)
        return (rng.standard_normal((n, d)).astype(np.float32) * scale).astype(np.float32)
    if kind == "special":  # signed zeros, ties, infinities
        x = rng.choice(np.array([0.0, -0.0, 1.0, -1.0, 0.5, 3e38, -3e38], np.float32), (n, d))
        x[rng.random((n, d)) < 0.01] = np.inf
        return x.astype(np.float32)
    raise ValueError(kind)


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize(("n_q", "n_r"), SHAPES)
def test_bit_identical_to_faiss(n_q, n_r, d):
    rng = np.random.default_rng(n_q * 100_000 + n_r * 1000 + d)
    for kind in ("normal", "zscore", "wide"):
        q, r = rows(rng, n_q, d, kind), rows(rng, n_r, d, kind)
        expected = faiss_l1(q, r)
        assert_bits_equal(lk.l1_distances(q, r, threads=2), expected)
        assert_bits_equal(ordered_l1(q, r), expected)


@pytest.mark.parametrize("d", [2047, 2048, 2049, 4100])
def test_long_rows_and_tiles(d):
    rng = np.random.default_rng(d)
    q, r = rows(rng, 67, d, "zscore"), rows(rng, 131, d, "zscore")  # 2 x 3 tiles, odd rows
    r[-1] = q[0]  # an exact match: 0
    expected = faiss_l1(q, r)
    got = lk.l1_distances(q, r, threads=2)
    assert_bits_equal(got, expected)
    assert got[0, -1] == 0
    # the order matters at this length: a plain left-to-right float32 sum differs
    naive = np.zeros(got.shape, dtype=np.float32)
    for c in range(d):
        naive += np.abs(q[:, None, c] - r[None, :, c])
    assert (bits(naive) != bits(expected)).any()


def test_special_values():
    rng = np.random.default_rng(7)
    for d in (3, 8, 13, 100):
        q, r = rows(rng, 5, d, "special"), rows(rng, 6, d, "special")
        expected = faiss_l1(q, r)
        got = lk.l1_distances(q, r)
        nan = np.isnan(expected)
        np.testing.assert_array_equal(np.isnan(got), nan)  # NaN (inf - inf), payload aside
        assert_bits_equal(np.where(nan, 0, got).astype(np.float32), np.where(nan, 0, expected))


def test_negate_and_out():
    rng = np.random.default_rng(8)
    q, r = rows(rng, 9, 70, "normal"), rows(rng, 11, 70, "normal")
    expected = faiss_l1(q, r)
    out = np.full((9, 11), np.nan, dtype=np.float32)
    assert lk.l1_distances(q, r, out=out, negate=True) is out
    assert_bits_equal(out, -expected)
    for bad in (np.empty((9, 10), np.float32), np.empty((9, 11)), np.empty((11, 9), np.float32).T):
        with pytest.raises(ValueError, match="out"):
            lk.l1_distances(q, r, out=bad)


def test_threads_give_identical_results():
    rng = np.random.default_rng(9)
    q, r = rows(rng, 150, 300, "zscore"), rows(rng, 300, 300, "zscore")  # 3 x 5 tiles
    one = lk.l1_distances(q, r, threads=1)
    assert_bits_equal(lk.l1_distances(q, r, threads=2), one)
    assert_bits_equal(lk.l1_distances(q, r, threads=64), one)  # clamped
    assert_bits_equal(one, faiss_l1(q, r))


def test_concurrent_calls_from_threads():
    rng = np.random.default_rng(10)
    pairs = [(rows(rng, 40, 200, "normal"), rows(rng, 70, 200, "normal")) for _ in range(3)]
    results = [None] * len(pairs)

    def run(k):
        results[k] = lk.l1_distances(*pairs[k], threads=2)

    workers = [threading.Thread(target=run, args=(k,)) for k in range(len(pairs))]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    for (q, r), res in zip(pairs, results, strict=True):
        assert_bits_equal(res, faiss_l1(q, r))


def test_empty_layouts_and_errors():
    rng = np.random.default_rng(11)
    q, r = rows(rng, 6, 40, "normal"), rows(rng, 9, 40, "normal")
    assert lk.l1_distances(q[:0], r).shape == (0, 9)
    assert lk.l1_distances(q, r[:0]).shape == (6, 0)
    zero = lk.l1_distances(q[:, :0], r[:, :0])
    assert zero.shape == (6, 9) and not zero.any()
    # strided and float64 rows are converted as faiss's wrapper converts them
    assert_bits_equal(
        lk.l1_distances(q[:, ::2], r[:, ::2]), faiss_l1(q[:, ::2].copy(), r[:, ::2].copy())
    )
    assert_bits_equal(lk.l1_distances(q.astype(np.float64), r), faiss_l1(q, r))
    with pytest.raises(ValueError, match="2-D"):
        lk.l1_distances(q[0], r)
    with pytest.raises(ValueError, match="differ"):
        lk.l1_distances(q[:, :10], r)
    for bad in (0, -1, True, 1.5):
        with pytest.raises(ValueError, match="threads"):
            lk.l1_distances(q, r, threads=bad)


@pytest.mark.parametrize("chunk_size", [1, 4, 1024])
def test_similarity_matrix_l1_equals_former_faiss_path(chunk_size):
    rng = np.random.default_rng(12)
    q = rows(rng, 13, 2048, "zscore").reshape(13, 64, 32)  # frames, flattened by the function
    r = rows(rng, 21, 2048, "zscore").reshape(21, 64, 32)
    sim = similarity_matrix(q, r, "l1", chunk_size=chunk_size, threads=2)
    assert_bits_equal(sim, _l1_similarity_faiss(q, r, chunk_size))
    assert_bits_equal(similarity_matrix(q, r, "l1", chunk_size=chunk_size), sim)  # faiss's threads
    assert_bits_equal(sim, -faiss_l1(q.reshape(13, -1), r.reshape(21, -1)))
    with pytest.raises(ValueError, match="threads"):
        similarity_matrix(q, r, "l1", threads=0)


# ------------------------------------------------------------------ instruction sets

_CHILD = r"""
import json, re, sys
import numpy as np
from vprscale.match import l1kernel as lk
q, r = np.load(sys.argv[1]), np.load(sys.argv[2])
np.save(sys.argv[3], lk.l1_distances(q, r, threads=2))
asm = lk._l1_tiles.inspect_asm(lk._l1_tiles.signatures[0])
import numba, llvmlite.binding as ll
print(json.dumps({
    "cpu": numba.config.CPU_NAME or ll.get_host_cpu_name(),
    "ymm": len(re.findall(r"%ymm", asm)),
}))
"""


def _host_features() -> set[str]:
    import llvmlite.binding as ll

    return {f[1:] for f in ll.get_host_cpu_features().flatten().split(",") if f.startswith("+")}


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="x86 only")
@pytest.mark.parametrize("cpu", ["haswell", "sandybridge", "generic", "skylake-avx512"])
def test_instruction_sets_give_identical_bits(cpu, tmp_path):
    """Compiled in a subprocess for AVX2 (``haswell``), AVX (``sandybridge``), the x86-64
    baseline (``generic``: SSE2, two 4-lane halves per accumulator) and AVX-512 where the CPU
    has it: the same bits as faiss's AVX2 path."""
    needed = {
        "haswell": {"avx2"},
        "sandybridge": {"avx"},
        "generic": set(),
        "skylake-avx512": {"avx512f", "avx512bw"},
    }
    features = _host_features()
    if not needed[cpu] <= features:
        pytest.skip(f"this CPU lacks {sorted(needed[cpu] - features)} for NUMBA_CPU_NAME={cpu}")
    rng = np.random.default_rng(13)
    q, r = rows(rng, 37, 2049, "zscore"), rows(rng, 70, 2049, "wide")
    for name, x in (("q", q), ("r", r)):
        np.save(tmp_path / f"{name}.npy", x)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba_cache")  # a fresh compile, inspectable
    env["NUMBA_CPU_NAME"] = cpu
    args = [str(tmp_path / f) for f in ("q.npy", "r.npy", "l1.npy")]
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, *args], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    assert info["cpu"] == cpu
    assert_bits_equal(np.load(tmp_path / "l1.npy"), faiss_l1(q, r))
    assert (info["ymm"] > 0) == (cpu != "generic")
