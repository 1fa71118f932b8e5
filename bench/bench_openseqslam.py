"""Time OpenSeqSLAM-exact SeqSLAM beside the improved variant on a random 3576 x 3576 pair.

Usage::

    python bench/bench_openseqslam.py [--n 3576] [--threads T] [--repeat 1] [--no-cold-compile]

Both variants get the same random 64x32 frames (uint8 patch-normalised frames for
:mod:`vprscale.baselines.openseqslam`, the same values as float32 for
:mod:`vprscale.baselines.seqslam`; the run times do not depend on the values). Prints the
seconds of every step (difference matrix, contrast enhancement, sequence search including the
best match and its score) and the total of the three per variant; the targets on a 2-core
machine: the difference matrix within 0.5 s, each variant within 1.0 s. With ``--repeat`` each
step is run that many times and the fastest is reported.

Also printed:

- the uint8 SAD kernel (:mod:`vprscale.baselines.sadkernel`) alone, in G abs-diffs/s (``Q * R *
  n / seconds``), beside an estimated limit for this CPU: cores x bytes per packed-SAD
  instruction of the form the kernel is compiled in (64 with AVX-512BW, 32 with AVX2, 16 with
  SSE2: :func:`vprscale.baselines.sadkernel.instruction_set`, so NUMBA_CPU_FEATURES counts)
  x packed SADs per cycle (``vendor_id``, ``cpu family`` and ``model`` of /proc/cpuinfo: 2 on
  AMD Zen 2 and later, which have two ``vpsadbw`` pipes; 0.5 on Zen 1 (EPYC 7001), which runs a
  256-bit ``vpsadbw`` as two 128-bit halves, one per two cycles (measured); 1 otherwise, as on
  Intel's cores, which have one port for it) x clock (``cpuinfo_max_freq`` in sysfs where there
  is one, else ``cpu MHz`` of /proc/cpuinfo, a VM's nominal clock, below any boost, so that the
  ratio can overstate), and the ratio of the two; the same per CPU-second of this process
  against one core's limit (what a core does when it is not shared);
- the former faiss float32 L1 path of the OpenSeqSLAM difference matrix, timed in the same run,
  and whether both give the same matrix bit for bit;
- the kernel's first call in this process (numba compiles it, or loads it from its cache), and
  unless ``--no-cold-compile`` a compile from an empty cache in a subprocess, with the packed-SAD
  instructions of the compiled kernel;
- the improved variant's float32 L1 kernel (:mod:`vprscale.match.l1kernel`, the ``l1`` metric
  of :func:`~vprscale.match.similarity.similarity_matrix`) beside the faiss path it replaced
  (``_l1_similarity_faiss``), both timed in this run: on the improved variant's difference matrix
  (the frames above, integer-valued floats, where any summation order is exact) with that
  variant's total as it was with faiss, and on float32 z-scores of the same frames (the improved
  variant's kind of input, where the order matters), with whether every entry is bit-identical;
  and the kernel's first call in this process;
- a measurement only, not used by any method: a numba float32 L1 kernel with the same blocking
  as the uint8 kernel but fastmath, against faiss's L1 on the z-scores, and how many entries
  agree bit for bit (fastmath sums in another order than faiss's).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SRC = Path(__file__).resolve().parents[1] / "src"


def _timed(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _cpu_timed(fn, repeat: int) -> tuple[float, float]:
    """Fastest wall seconds and fastest CPU seconds (all threads of this process) of ``fn``: on
    a machine shared with other work the CPU time shows what the kernel gets done per core."""
    wall, cpu = float("inf"), float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return wall, cpu


def _sad_per_cycle(vendor: str, family: int | None, model: int | None) -> tuple[float, str]:
    """Packed SADs (``vpsadbw`` of the vector width) a core starts per cycle, and why: the
    reciprocal throughputs of uops.info and AMD's and Intel's optimisation manuals."""
    if vendor == "AuthenticAMD" and family is not None:
        if family == 23 and (model or 0) < 0x30:  # Zen 1 / Zen+ (EPYC 7001): two 128-bit halves
            return 0.5, "Zen 1 runs a 256-bit vpsadbw as two 128-bit halves: one per 2 cycles"
        if family >= 23:  # Zen 2 (family 23, model >= 0x30), Zen 3 / Zen 4 (25), Zen 5 (26)
            return 2.0, f"AMD family {family} (Zen 2 or later): two vpsadbw pipes, 2 per cycle"
    return 1.0, "one vpsadbw per cycle per core assumed (Intel cores: one port)"


def _cpu_limit(cores: int) -> tuple[float, str]:
    """abs-diffs/s at the core's packed-SAD rate (:func:`_sad_per_cycle`), and how it was
    estimated."""
    mhz, vendor, family, model = None, "", None, None
    with open("/proc/cpuinfo") as f:
        for line in f:
            key, _, value = line.partition(":")
            key = key.strip()
            if key == "cpu MHz" and mhz is None:
                mhz = float(value)
            elif key == "vendor_id" and not vendor:
                vendor = value.strip()
            elif key == "cpu family" and family is None:
                family = int(value)
            elif key == "model" and model is None:
                model = int(value)
    from vprscale.baselines import sadkernel as sk

    # the form the kernel is compiled in (the CPU's widest, unless NUMBA_CPU_FEATURES or
    # VPRSCALE_SAD_ISA say otherwise), not what /proc/cpuinfo's flags would allow
    isa = sk.instruction_set()
    width = sk.PSADBW[isa][0] if isa in sk.PSADBW else 32  # portable: 32-byte vectors
    per_cycle, why = _sad_per_cycle(vendor, family, model)
    sysfs = Path("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq")
    if sysfs.is_file():
        hz, clock = int(sysfs.read_text()) * 1e3, f"{sysfs} (max)"
    else:
        hz, clock = (
            (mhz or 0.0) * 1e6,
            '"cpu MHz" of /proc/cpuinfo (no cpufreq in sysfs: the nominal clock, below any boost)',
        )
    text = (
        f"{cores} cores x {width} B per packed SAD ({isa}) x {per_cycle:g} per cycle ({why}) x "
        f"{hz / 1e9:.3f} GHz from {clock}"
    )
    return cores * width * per_cycle * hz, text


_COLD = r"""
import json, re, sys, time
t0 = time.perf_counter()
import numpy as np
from vprscale.baselines import sadkernel as sk
t1 = time.perf_counter()
x = np.zeros((4, 64), dtype=np.uint8)
sk.sad_matrix(x, x)
t2 = time.perf_counter()
asm = sk._sad_tiles.inspect_asm(sk._sad_tiles.signatures[0])
sad = re.findall(r"\t(v?psadbw)\t[^\n]*%([xyz]mm)", asm)
import llvmlite.binding as ll
print(json.dumps({"import": t1 - t0, "compile": t2 - t1, "cpu": ll.get_host_cpu_name(),
                  "isa": sk.instruction_set(),
                  "sad": sorted({f"{a} {b}" for a, b in sad}), "n_sad": len(sad)}))
"""


def _cold_compile() -> dict:
    """Import and first call of the kernel in a subprocess with an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        env["NUMBA_CACHE_DIR"] = cache
        env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
        proc = subprocess.run(
            [sys.executable, "-c", _COLD], env=env, capture_output=True, text=True, check=True
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _float_l1_kernel():
    """numba float32 L1 with the uint8 kernel's blocking (tiles, 4 references per query row);
    fastmath lets LLVM vectorise the sums, in another order than faiss's."""
    import numba
    from numba import prange

    from vprscale.baselines import sadkernel as sk

    tq, tr = sk.TILE_QUERIES, sk.TILE_REFERENCES

    @numba.njit(parallel=True, fastmath=True, nogil=True)
    def l1_tiles(q, r, out):
        n_q, m = q.shape
        n_r = r.shape[0]
        tiles_r = (n_r + tr - 1) // tr
        for t in prange(((n_q + tq - 1) // tq) * tiles_r):
            i0 = (t // tiles_r) * tq
            i1 = min(n_q, i0 + tq)
            j0 = (t % tiles_r) * tr
            j1 = min(n_r, j0 + tr)
            j = j0
            while j + 4 <= j1:
                for i in range(i0, i1):
                    s0 = s1 = s2 = s3 = np.float32(0.0)
                    for k in range(m):
                        x = q[i, k]
                        s0 += abs(x - r[j, k])
                        s1 += abs(x - r[j + 1, k])
                        s2 += abs(x - r[j + 2, k])
                        s3 += abs(x - r[j + 3, k])
                    out[i, j], out[i, j + 1], out[i, j + 2], out[i, j + 3] = s0, s1, s2, s3
                j += 4
            while j < j1:
                for i in range(i0, i1):
                    s0 = np.float32(0.0)
                    for k in range(m):
                        s0 += abs(q[i, k] - r[j, k])
                    out[i, j] = s0
                j += 1

    def run(q, r, threads):
        out = np.empty((q.shape[0], r.shape[0]), dtype=np.float32)
        previous = numba.get_num_threads()
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        try:
            l1_tiles(q, r, out)
        finally:
            numba.set_num_threads(previous)
        return out

    return run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=3576, help="frames per traverse (Nordland: 3576)")
    parser.add_argument("--threads", type=int, default=None, help="threads (default: all cores)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per step; the fastest counts")
    parser.add_argument(
        "--no-cold-compile", action="store_true", help="skip the compile from an empty cache"
    )
    args = parser.parse_args(argv)

    import faiss
    import numba

    from vprscale.baselines import openseqslam as oss
    from vprscale.baselines import sadkernel as sk
    from vprscale.baselines import seqslam as ss
    from vprscale.match import l1kernel as lk
    from vprscale.match.similarity import _l1_similarity_faiss, similarity_matrix

    threads = args.threads or os.cpu_count() or 1
    faiss.omp_set_num_threads(threads)
    conf = ss.merge_conf(None)
    width, height = conf["image_size"]
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 256, (2 * args.n, height, width), dtype=np.uint8)
    frames = oss._patch_normalise_exact(grey, conf["patch_size"])
    query_u8, reference_u8 = frames[: args.n], frames[args.n :]
    query_f32, reference_f32 = query_u8.astype(np.float32), reference_u8.astype(np.float32)
    n_px = width * height

    # the kernel's first call compiles it (or loads numba's cache): timed apart from the steps
    t0 = time.perf_counter()
    sk.sad_matrix(query_u8[:4].reshape(4, -1), reference_u8[:4].reshape(4, -1), threads=threads)
    first_call = time.perf_counter() - t0
    cache_hits = sum(sk._sad_tiles.stats.cache_hits.values())
    t0 = time.perf_counter()
    lk.l1_distances(query_f32[:4].reshape(4, -1), reference_f32[:4].reshape(4, -1), threads)
    l1_first_call = time.perf_counter() - t0
    l1_cache_hits = sum(lk._l1_tiles.stats.cache_hits.values())
    cold = None if args.no_cold_compile else _cold_compile()

    results: dict[str, dict[str, float]] = {
        "OpenSeqSLAM-exact": {},
        "improved (vprscale.baselines.seqslam)": {},
    }
    times = results["OpenSeqSLAM-exact"]
    D, times["difference matrix"] = _timed(
        lambda: oss.difference_matrix_exact(
            query_u8, reference_u8, conf["chunk_size"], threads=threads
        ),
        args.repeat,
    )
    qp = sk.pad_rows(query_u8.reshape(args.n, -1))
    rp = sk.pad_rows(reference_u8.reshape(args.n, -1))
    t_kernel, cpu_kernel = _cpu_timed(lambda: sk.sad_matrix(qp, rp, threads=threads), args.repeat)
    D_faiss, t_faiss = _timed(
        lambda: oss._difference_matrix_faiss(query_u8, reference_u8, conf["chunk_size"]),
        args.repeat,
    )
    same_as_faiss = bool(np.array_equal(D.view(np.uint32), D_faiss.view(np.uint32)))
    del D_faiss
    DD, times["contrast enhancement"] = _timed(
        lambda: oss.enhance_contrast_exact(D, conf["enhance_window"], num_threads=threads),
        args.repeat,
    )
    exact, times["sequence search + match"] = _timed(
        lambda: oss.find_matches_exact(DD, conf, num_threads=threads), args.repeat
    )
    del D, DD

    times = results["improved (vprscale.baselines.seqslam)"]
    D, times["difference matrix"] = _timed(
        lambda: ss.difference_matrix(query_f32, reference_f32, conf["chunk_size"]), args.repeat
    )
    DD, times["contrast enhancement"] = _timed(
        lambda: ss.enhance_contrast(D, conf["enhance_window"], num_threads=threads),
        args.repeat,
    )

    def improved_search():
        costs = ss.sequence_costs(DD, conf, num_threads=threads)
        return ss.match_confidence(costs, conf["match_window"])

    (best, _), times["sequence search + match"] = _timed(improved_search, args.repeat)
    DD = None

    def improved_difference_faiss():  # ss.difference_matrix with the former faiss L1 path
        d = _l1_similarity_faiss(query_f32, reference_f32, conf["chunk_size"])
        d *= np.float32(-1.0 / n_px)
        return d

    D_faiss, t_improved_faiss = _timed(improved_difference_faiss, args.repeat)
    improved_same = bool(np.array_equal(D.view(np.uint32), D_faiss.view(np.uint32)))
    D = D_faiss = query_f32 = reference_f32 = None  # free the memory (the lambdas hold the names)

    # measurement only: a float32 L1 kernel on z-scores against faiss's
    zq = np.stack([ss._patch_normalise(g, conf["patch_size"]) for g in grey[: args.n]])
    zr = np.stack([ss._patch_normalise(g, conf["patch_size"]) for g in grey[args.n :]])
    zq, zr = zq.reshape(args.n, -1), zr.reshape(args.n, -1)
    L_kernel, t_l1_kernel = _timed(
        lambda: similarity_matrix(zq, zr, "l1", conf["chunk_size"], threads=threads), args.repeat
    )
    L_faiss, t_l1_faiss = _timed(
        lambda: _l1_similarity_faiss(zq, zr, conf["chunk_size"]), args.repeat
    )
    l1_same = int(np.sum(L_kernel.view(np.uint32) == L_faiss.view(np.uint32)))
    del L_kernel
    L_faiss = np.negative(L_faiss, out=L_faiss)  # the distances, for the fastmath kernel below
    float_l1 = _float_l1_kernel()
    t0 = time.perf_counter()
    float_l1(zq[:4], zr[:4], threads)
    float_compile = time.perf_counter() - t0
    L_numba, t_float_numba = _timed(lambda: float_l1(zq, zr, threads), args.repeat)
    float_same = int(np.sum(L_numba.view(np.uint32) == L_faiss.view(np.uint32)))
    float_rel = float(np.max(np.abs(L_numba - L_faiss) / np.maximum(L_faiss, 1e-30)))
    del L_numba, L_faiss

    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    work = args.n * args.n * n_px
    cores = min(threads, os.cpu_count() or 1)
    limit, limit_text = _cpu_limit(cores)
    rate = work / t_kernel
    t_exact = results["OpenSeqSLAM-exact"]["difference matrix"]
    print(
        f"random 64x32 frames: {args.n} queries x {args.n} references, {threads} threads "
        f"(numba threading layer: {numba.threading_layer()})"
    )
    label = max(len(k) for t in results.values() for k in t) + 2
    targets = {"difference matrix": 0.5}
    for name, steps in results.items():
        print(name)
        for key, val in steps.items():
            target = f"  (target <= {targets[key]} s)" if key in targets else ""
            print(f"  {key:<{label}} {val:8.3f} s{target}")
        print(f"  {'total':<{label}} {sum(steps.values()):8.3f} s  (target <= 1.0 s)")
    print(
        f"uint8 SAD kernel alone: {t_kernel:.3f} s = {rate / 1e9:.1f} G abs-diffs/s "
        f"({work / 1e9:.1f} G); estimated limit {limit / 1e9:.1f} G/s ({limit_text}); "
        f"ratio {rate / limit:.2f}"
    )
    print(
        f"  per CPU-second of this process: {work / cpu_kernel / 1e9:.1f} G/s ({cpu_kernel:.3f} "
        f"s of CPU); one core's limit {limit / cores / 1e9:.1f} G/s, ratio "
        f"{work / cpu_kernel / (limit / cores):.2f}"
    )
    print(
        f"former faiss float32 L1 path: {t_faiss:.3f} s ({t_faiss / t_exact:.1f}x the kernel's "
        f"difference matrix); matrices bit-identical: {same_as_faiss}"
    )
    origin = "loaded from numba's cache" if cache_hits else "compiled"
    print(f"kernel's first call in this process: {first_call:.2f} s ({origin})")
    if cold is not None:
        print(
            f"cold compile in a subprocess (empty cache): {cold['compile']:.2f} s after "
            f"{cold['import']:.2f} s of imports; host CPU {cold['cpu']}; form {cold['isa']}; "
            f"packed SADs in the kernel: {cold['n_sad']} ({', '.join(cold['sad']) or 'none'})"
        )
    improved = results["improved (vprscale.baselines.seqslam)"]
    improved_total = sum(improved.values())
    print(
        f"improved variant's difference matrix with the former faiss L1 path: "
        f"{t_improved_faiss:.3f} s (kernel {improved['difference matrix']:.3f} s); total "
        f"{improved_total - improved['difference matrix'] + t_improved_faiss:.3f} s with faiss, "
        f"{improved_total:.3f} s with the kernel; matrices bit-identical: {improved_same}"
    )
    l1_work = args.n * args.n * n_px
    l1_origin = "loaded from numba's cache" if l1_cache_hits else "compiled"
    print(
        f"float32 L1 on z-scores ({args.n} x {args.n} x {n_px}): kernel (l1kernel) "
        f"{t_l1_kernel:.3f} s = {l1_work / t_l1_kernel / 1e9:.1f} G abs-diffs/s, faiss "
        f"{t_l1_faiss:.3f} s ({t_l1_faiss / t_l1_kernel:.1f}x); bit-identical entries {l1_same} "
        f"of {args.n * args.n}: {l1_same == args.n * args.n}; faiss SIMD level "
        f"{faiss.SIMDConfig.get_level_name()} (the kernel reproduces faiss's AVX2 order; faiss "
        f"agrees with it bit for bit only at level AVX2, e.g. FAISS_SIMD_LEVEL=AVX2); kernel's "
        f"first call {l1_first_call:.2f} s "
        f"({l1_origin})"
    )
    print(
        f"float32 L1 (measurement only, z-scores): fastmath numba kernel {t_float_numba:.3f} s "
        f"(compile {float_compile:.2f} s), faiss {t_l1_faiss:.3f} s; bit-identical entries "
        f"{float_same} of {args.n * args.n} (max relative difference {float_rel:.1e})"
    )
    print(
        f"matched queries (exact): {int(exact['matched'].sum())}; best matches equal in both "
        f"variants: {int(np.sum(exact['best'] == best))}; peak RSS {peak_mib:.0f} MiB"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
