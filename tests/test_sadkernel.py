"""The compiled uint8 SAD kernel: exact integers against numpy, on every code path.

Paths: the 4-reference micro-kernel and the 1-reference one for the last ``R % 4`` references of
a tile, padded pixel tails, several tiles, 32-bit spans summed into int64, threads, and the
instruction sets this machine can run (AVX-512BW, AVX2, the SSE2 baseline and the generic
vector form, compiled in subprocesses), and the once-per-process check against numpy.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import threading
from pathlib import Path

import numba
import numpy as np
import pytest

from vprscale.baselines import sadkernel as sk

SRC = Path(sk.__file__).resolve().parents[2]


def reference_sad(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """numpy int64 SADs, one pair at a time (bounded memory for long rows)."""
    out = np.empty((q.shape[0], r.shape[0]), dtype=np.int64)
    for i in range(q.shape[0]):
        for j in range(r.shape[0]):
            out[i, j] = np.abs(q[i].astype(np.int16) - r[j].astype(np.int16)).sum(dtype=np.int64)
    return out


def random_rows(rng, n_rows: int, n: int) -> np.ndarray:
    x = rng.integers(0, 256, (n_rows, n), dtype=np.uint8)
    x[:, ::5] = 255  # the extremes, often
    x[:, 1::7] = 0
    return x


def test_hand_checked():
    q = np.array([[0, 10, 255], [1, 1, 1]], dtype=np.uint8)
    r = np.array([[0, 0, 0], [255, 255, 255], [0, 10, 255]], dtype=np.uint8)
    sad = sk.sad_matrix(q, r)
    assert sad.dtype == np.int32 and sad.shape == (2, 3)
    np.testing.assert_array_equal(sad, [[265, 500, 0], [3, 762, 264]])
    np.testing.assert_array_equal(sk.sad_matrix(r, q), sad.T)


@pytest.mark.parametrize("n", [1, 7, 31, 32, 33, 2048, 2049])
@pytest.mark.parametrize(("n_q", "n_r"), [(1, 1), (1, 9), (5, 1), (3, 4), (70, 131)])
def test_random_matches_numpy(n_q, n_r, n):
    rng = np.random.default_rng(n_q * 1000 + n_r * 10 + n)
    q, r = random_rows(rng, n_q, n), random_rows(rng, n_r, n)
    r[-1] = q[0]  # an exact match
    sad = sk.sad_matrix(q, r, threads=2)
    assert sad.dtype == np.int32
    np.testing.assert_array_equal(sad, reference_sad(q, r))
    assert sad[0, -1] == 0


def test_extremes_and_long_rows_int32():
    n = 70_000  # beyond 65793 pixels: SADs beyond 2**24, still int32
    q = np.zeros((2, n), dtype=np.uint8)
    q[1] = 255
    rng = np.random.default_rng(1)
    r = np.concatenate([q, random_rows(rng, 5, n)])
    sad = sk.sad_matrix(q, r)
    assert sad.dtype == np.int32
    assert sad[0, 1] == sad[1, 0] == 255 * n
    np.testing.assert_array_equal(sad, reference_sad(q, r))


def test_int64_beyond_int32():
    n = sk._INT32_MAX_PIXELS + 1  # 255 * n > 2**31 - 1; two 32-bit spans
    assert n > sk.SPAN
    q = np.zeros((2, n), dtype=np.uint8)
    q[1, ::3] = 255
    r = np.full((5, n), 255, dtype=np.uint8)  # 5: the one-reference path sums spans too
    r[1] = 0
    r[2, ::2] = 7
    sad = sk.sad_matrix(q, r, threads=2)
    assert sad.dtype == np.int64
    assert sad[0, 0] == 255 * n > np.iinfo(np.int32).max
    np.testing.assert_array_equal(sad, reference_sad(q, r))


def test_threads_give_identical_results():
    rng = np.random.default_rng(2)
    q, r = random_rows(rng, 150, 2048), random_rows(rng, 300, 2048)
    one = sk.sad_matrix(q, r, threads=1)
    np.testing.assert_array_equal(sk.sad_matrix(q, r, threads=2), one)
    np.testing.assert_array_equal(sk.sad_matrix(q, r, threads=64), one)  # clamped
    np.testing.assert_array_equal(one[:7], reference_sad(q[:7], r))


def test_thread_count_is_per_calling_thread():
    main_before = numba.get_num_threads()
    rng = np.random.default_rng(3)
    q, r = random_rows(rng, 130, 256), random_rows(rng, 260, 256)
    expected = reference_sad(q[:3], r)
    seen = {}

    def worker():
        numba.set_num_threads(1)
        seen["set"] = numba.get_num_threads()
        res = sk.sad_matrix(q, r, threads=2)
        seen["after"] = numba.get_num_threads()  # the call restores the caller's count
        seen["ok"] = bool((res[:3] == expected).all())

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen == {"set": 1, "after": 1, "ok": True}
    assert numba.get_num_threads() == main_before  # set_num_threads in the thread: no effect
    sk.sad_matrix(q, r, threads=1)
    assert numba.get_num_threads() == main_before


def test_concurrent_calls_from_threads():
    rng = np.random.default_rng(4)
    pairs = [(random_rows(rng, 90, 600), random_rows(rng, 140, 600)) for _ in range(4)]
    results = [None] * len(pairs)

    def run(k):
        results[k] = sk.sad_matrix(*pairs[k], threads=2)

    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(pairs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for (q, r), res in zip(pairs, results, strict=True):
        np.testing.assert_array_equal(res[:5], reference_sad(q[:5], r))
        np.testing.assert_array_equal(res[:, -3:], reference_sad(q, r[-3:]))


def test_layouts_empty_and_errors():
    rng = np.random.default_rng(5)
    q = rng.integers(0, 256, (6, 80), dtype=np.uint8)
    r = rng.integers(0, 256, (80, 9), dtype=np.uint8).T  # Fortran-ordered rows
    np.testing.assert_array_equal(
        sk.sad_matrix(q[:, ::2], r[:, ::2]), reference_sad(q[:, ::2], r[:, ::2])
    )
    assert sk.sad_matrix(q[:0], r).shape == (0, 9)
    empty = sk.sad_matrix(q[:, :0], r[:, :0])
    assert empty.shape == (6, 9) and not empty.any()
    with pytest.raises(ValueError, match="uint8"):
        sk.sad_matrix(q.astype(np.int16), r)
    with pytest.raises(ValueError, match="uint8"):
        sk.sad_matrix(q[0], r)
    with pytest.raises(ValueError, match="differ"):
        sk.sad_matrix(q[:, :10], r)
    for bad in (0, -1, True, 1.5):
        with pytest.raises(ValueError, match="threads"):
            sk.sad_matrix(q, r, threads=bad)


def test_pad_rows():
    x = np.arange(2 * 64, dtype=np.uint8).reshape(2, 64)
    assert sk.pad_rows(x) is x
    y = sk.pad_rows(x[:, :33])
    assert y.shape == (2, 64) and y.flags.c_contiguous
    np.testing.assert_array_equal(y[:, :33], x[:, :33])
    assert not y[:, 33:].any()


# ------------------------------------------------------------------ instruction sets, cache

_CHILD = r"""
import json, re, sys
import numpy as np
from vprscale.baselines import sadkernel as sk
q, r = np.load(sys.argv[1]), np.load(sys.argv[2])
np.save(sys.argv[3], sk.sad_matrix(q, r, threads=2))
asm = sk._sad_tiles.inspect_asm(sk._sad_tiles.signatures[0])
import numba, llvmlite.binding as ll
print(json.dumps({
    "cpu": numba.config.CPU_NAME or ll.get_host_cpu_name(),
    "isa": sk.instruction_set(),
    "vpsadbw": len(re.findall(r"\bvpsadbw\b", asm)),
    "psadbw": len(re.findall(r"\tpsadbw\b", asm)),
    "ymm": len(re.findall(r"%ymm", asm)),
    "zmm": len(re.findall(r"%zmm", asm)),
    "cache": type(sk._sad_tiles._cache).__name__,
}))
"""


def _host_features() -> set[str]:
    import llvmlite.binding as ll

    return {f[1:] for f in ll.get_host_cpu_features().flatten().split(",") if f.startswith("+")}


def _run_child(tmp_path: Path, env_extra: dict) -> tuple[dict, np.ndarray]:
    rng = np.random.default_rng(6)
    q, r = random_rows(rng, 67, 2049), random_rows(rng, 133, 2049)
    for name, x in (("q", q), ("r", r)):
        np.save(tmp_path / f"{name}.npy", x)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba_cache")  # a fresh compile, inspectable
    env.update(env_extra)
    args = [str(tmp_path / f) for f in ("q.npy", "r.npy", "sad.npy")]
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    sad = np.load(tmp_path / "sad.npy")
    np.testing.assert_array_equal(sad, reference_sad(q, r))
    return info, sad


X86 = platform.machine().lower() in ("x86_64", "amd64")


def _features_without_avx512() -> str:
    import llvmlite.binding as ll

    feats = ll.get_host_cpu_features().flatten().split(",")
    return ",".join("-" + f[1:] if f[1:].startswith("avx512") else f for f in feats)


@pytest.mark.skipif(not X86, reason="x86 only")
@pytest.mark.parametrize("isa", ["avx512bw", "avx2", "sse2", "portable"])
def test_instruction_sets_give_identical_integers(isa, tmp_path):
    """Each form of the micro-kernel, compiled in a subprocess for a target that has it, gives
    numpy's integers: AVX-512BW (``vpsadbw`` on zmm, where the CPU has it), AVX2 (the host's
    features less AVX-512, as on an AVX2-only CPU: ymm, no zmm), the x86-64 baseline
    (``NUMBA_CPU_NAME=generic``: ``psadbw`` on xmm) and the generic vector form on that
    baseline."""
    features = _host_features()
    needed = {"avx512bw": {"avx512bw"}, "avx2": {"avx2"}, "sse2": set(), "portable": set()}
    if not needed[isa] <= features:
        pytest.skip(f"this CPU lacks {sorted(needed[isa] - features)} for the {isa} form")
    env = {sk.ISA_ENV: isa}
    if isa == "avx2":
        env["NUMBA_CPU_FEATURES"] = _features_without_avx512()
    elif isa in ("sse2", "portable"):
        env["NUMBA_CPU_NAME"] = "generic"
    info, _ = _run_child(tmp_path, env)
    assert info["isa"] == isa
    if isa == "avx512bw":
        assert info["vpsadbw"] >= 2 and info["zmm"] > 0
    elif isa == "avx2":
        assert info["vpsadbw"] >= 2 and info["ymm"] > 0 and info["zmm"] == 0
    else:  # SSE2: no VEX encoding, no ymm
        assert info["vpsadbw"] == 0 and info["ymm"] == 0
        if isa == "sse2":
            assert info["psadbw"] >= 2


@pytest.mark.skipif(not X86, reason="x86 only")
def test_host_form_is_the_widest_the_cpu_has(tmp_path):
    """Unforced, the kernel uses the widest packed SAD of this CPU, and numba's cache holds it."""
    features = _host_features()
    widest = "avx512bw" if "avx512bw" in features else "avx2" if "avx2" in features else "sse2"
    info, _ = _run_child(tmp_path, {})
    assert info["isa"] == widest and info["cache"] != "NullCache"


def test_forced_form_is_checked():
    assert sk.instruction_set("+avx2,-avx512bw", "x86_64") == "avx2"
    assert sk.instruction_set("+avx2,+avx512bw", "x86_64") == "avx512bw"
    assert sk.instruction_set("", "x86_64") == "sse2"
    assert sk.instruction_set("+neon", "aarch64") == "portable"
    env = dict(os.environ)
    try:
        os.environ[sk.ISA_ENV] = "avx2"
        assert sk.instruction_set("+avx2", "x86_64") == "avx2"
        with pytest.raises(ValueError, match="offers only sse2, portable"):
            sk.instruction_set("-avx2", "x86_64")
        os.environ[sk.ISA_ENV] = "avx1024"
        with pytest.raises(ValueError, match="VPRSCALE_SAD_ISA='avx1024': expected one of"):
            sk.instruction_set()
    finally:
        os.environ.clear()
        os.environ.update(env)


def test_a_wrong_kernel_raises_instead_of_answering(monkeypatch):
    """The once-per-process check compares the compiled kernel with numpy: a kernel that gets
    one sum wrong (as LLVM 22's generic form did on AVX-512) stops the first call, for each
    result dtype's specialisation."""
    real = sk._sad_tiles

    def off_by_one(q, r, out, span):
        real(q, r, out, span)
        out[1, 5] += 1

    monkeypatch.setattr(sk, "_sad_tiles", off_by_one)
    monkeypatch.setattr(sk, "_checked", set())
    q = np.zeros((2, 8), dtype=np.uint8)
    with pytest.raises(RuntimeError, match=r"gives wrong integers on this machine: 1 of \d+"):
        sk.sad_matrix(q, q)
    with pytest.raises(RuntimeError, match=r"1 of \d+ sums differ from numpy's \(int64"):
        sk.check_kernel(np.int64)  # long rows' specialisation: checked on its own
    monkeypatch.setattr(sk, "_sad_tiles", real)
    np.testing.assert_array_equal(sk.sad_matrix(q, q), np.zeros((2, 2)))  # checked, then used
    assert sk._checked == {"int32"}  # int64 is checked when a call first needs it


def test_no_writable_cache_still_works(tmp_path):
    """Where numba finds no cache directory (a read-only install without a user cache) it raises
    at decoration; the kernel compiles uncached instead. Simulated with the one locator that
    declines every file outside IPython."""
    info, _ = _run_child(tmp_path, {"NUMBA_CACHE_LOCATOR_CLASSES": "IPythonCacheLocator"})
    assert info["cache"] == "NullCache"


# ------------------------------------------------------------------ OpenSeqSLAM's difference matrix


@pytest.mark.parametrize(("n_q", "n_r", "n", "chunk"), [(37, 29, 2048, 8), (5, 6, 70_000, 2)])
def test_difference_matrix_bit_identical_to_faiss_path(n_q, n_r, n, chunk):
    """The kernel's integers, cast and divided, are the former faiss path's floats bit for bit
    (below and beyond 65793 pixels, where that path summed float64 spans)."""
    from vprscale.baselines import openseqslam as oss

    rng = np.random.default_rng(n)
    q, r = random_rows(rng, n_q, n), random_rows(rng, n_r, n)
    D = oss.difference_matrix_exact(q, r, chunk_size=chunk, threads=2)
    old = oss._difference_matrix_faiss(q, r, chunk_size=chunk)
    assert D.dtype == old.dtype == np.float32
    np.testing.assert_array_equal(D.view(np.uint32), old.view(np.uint32))
    np.testing.assert_array_equal(oss.difference_matrix_exact(q, r, chunk_size=1000), D)


def test_difference_stages_pass_threads(tmp_path):
    from vprscale.baselines import openseqslam as oss
    from vprscale.baselines import sad

    rng = np.random.default_rng(7)
    q, r = random_rows(rng, 9, 64), random_rows(rng, 11, 64)
    np.save(tmp_path / "q.npy", q.reshape(9, 4, 16))
    np.save(tmp_path / "r.npy", r.reshape(11, 4, 16))
    inputs = {"query": str(tmp_path / "q.npy"), "reference": str(tmp_path / "r.npy")}
    D = oss.openseqslam_difference({"chunk_size": 4}, inputs, str(tmp_path / "D.npy"), threads=2)
    np.testing.assert_array_equal(np.load(tmp_path / "D.npy"), D)
    np.testing.assert_array_equal(D, reference_sad(q, r).astype(np.float32) / np.float32(11))
    calls = []

    def without_threads(query, reference, chunk_size):  # write_difference passes no threads
        calls.append(chunk_size)
        return np.zeros((len(query), len(reference)), dtype=np.float32)

    sad.write_difference(without_threads, {"chunk_size": 3}, inputs, tmp_path / "Z.npy", "z")
    assert calls == [3]


def test_workqueue_layer_serialises_concurrent_calls(tmp_path):
    """numba's workqueue layer aborts the process when two threads launch at once; the kernel's
    launches under it are serialised, so concurrent callers still get their results."""
    child = r"""
import threading, numba, numpy as np
from vprscale.baselines import sadkernel as sk
rng = np.random.default_rng(0)
pairs = [(rng.integers(0, 256, (70, 300), dtype=np.uint8),
          rng.integers(0, 256, (150, 300), dtype=np.uint8)) for _ in range(4)]
out = [None] * 4
def run(k):
    for _ in range(5):
        out[k] = sk.sad_matrix(*pairs[k], threads=2)
ts = [threading.Thread(target=run, args=(k,)) for k in range(4)]
[t.start() for t in ts]
[t.join() for t in ts]
for (q, r), s in zip(pairs, out):
    ref = np.abs(q.astype(np.int64)[:, None] - r[None]).sum(-1)
    assert (s == ref).all()
print(numba.threading_layer())
"""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    env["NUMBA_THREADING_LAYER"] = "workqueue"
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba_cache")
    proc = subprocess.run(
        [sys.executable, "-c", child], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split() == ["workqueue"]
