"""Benchmark of vprscale.match.similarity at conv3-sized AlexNet descriptors (13 x 13 x 256 =
43,264 dims).

    python bench/bench_matching.py [--n 5000] [--dim 43264] [--chunk 1024] [--threads 2] [--quick]

Random float32 features, ``n`` queries x ``n`` references. For each metric (cosine, l2) it prints
the wall time of ``similarity_matrix``, the achieved GFLOP/s (``2 Q R D / time``), the same for a
plain ``q @ r.T`` numpy GEMM on a smaller problem (the ratio shows the overhead of chunking and
of the metric's extra passes), and the memory used beyond the inputs and the output:

* ``traced``: peak of numpy's allocations during the call (tracemalloc), minus the output;
* ``rss``: the process's peak resident set during the call (VmHWM, reset before each step via
  /proc/self/clear_refs where allowed, else ``ru_maxrss``) minus the resident set before the
  call, minus the output. It includes BLAS work buffers and, for faiss, its copy of the database.

It also times ``topk_faiss`` (k=100) on the same data and checks that its best matches equal the
argmax of the full matrix.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=5000, help="queries = references (default 5000)")
    p.add_argument("--dim", type=int, default=43264, help="descriptor dimension (default 43264)")
    p.add_argument("--chunk", type=int, default=1024, help="similarity_matrix chunk_size")
    p.add_argument("--threads", type=int, default=2, help="BLAS / OpenMP threads")
    p.add_argument("--k", type=int, default=100, help="k of topk_faiss")
    p.add_argument("--metrics", default="cosine,l2", help="comma-separated (cosine,l2,l1)")
    p.add_argument("--baseline-n", type=int, default=2000, help="size of the plain GEMM baseline")
    p.add_argument("--quick", action="store_true", help="small run: n=1000, dim=8192")
    p.add_argument("--no-faiss", action="store_true", help="skip topk_faiss")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.quick:
        args.n, args.dim, args.baseline_n = 1000, 8192, 1000
    return args


ARGS = parse_args()
# Fallback thread limits, effective only if set before numpy / faiss load their BLAS.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ.setdefault(_var, str(ARGS.threads))

import resource  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from vprscale.match.similarity import similarity_matrix, topk_faiss  # noqa: E402

MiB = 1024.0**2


def _status_kib(field: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak_rss() -> bool:
    """Reset the kernel's peak-RSS counter (VmHWM) of this process; False if not permitted."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _maxrss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


class Memory:
    """Peak memory of one step: traced numpy allocations and process RSS."""

    def __enter__(self):
        self.hwm_reset = _reset_peak_rss()
        rss = _status_kib("VmRSS")
        self.rss_before = rss * 1024 if rss is not None else _maxrss_bytes()
        tracemalloc.reset_peak()
        self.traced_before = tracemalloc.get_traced_memory()[0]
        return self

    def __exit__(self, *exc):
        self.traced_peak = tracemalloc.get_traced_memory()[1] - self.traced_before
        hwm = _status_kib("VmHWM") if self.hwm_reset else None
        self.rss_peak = hwm * 1024 if hwm is not None else _maxrss_bytes()
        return False

    def extra(self, output_bytes: int) -> tuple[float, float]:
        """(traced, rss) MiB beyond the inputs and an output of ``output_bytes``."""
        return (
            (self.traced_peak - output_bytes) / MiB,
            (self.rss_peak - self.rss_before - output_bytes) / MiB,
        )


def _limit_threads(n: int):
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return None, "environment variables"
    return threadpool_limits(limits=n), "threadpoolctl"


def _gflops(q: int, r: int, d: int, seconds: float) -> float:
    return 2.0 * q * r * d / seconds / 1e9


def main() -> int:
    args = ARGS
    import faiss

    faiss.omp_set_num_threads(args.threads)
    limiter, how = _limit_threads(args.threads)
    n, d = args.n, args.dim
    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    print(
        f"matching benchmark: {n} queries x {n} references x {d} dims (float32), "
        f"chunk {args.chunk}, {args.threads} threads "
        f"({how}; faiss omp {faiss.omp_get_max_threads()})"
    )
    tracemalloc.start()
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    q = rng.standard_normal((n, d), dtype=np.float32)
    r = rng.standard_normal((n, d), dtype=np.float32)
    in_bytes = q.nbytes + r.nbytes
    out_bytes = n * n * 4
    print(
        f"inputs {in_bytes / MiB:.0f} MiB (generated in {time.perf_counter() - t0:.1f} s), "
        f"output {out_bytes / MiB:.0f} MiB"
    )

    # Plain GEMM baseline on a smaller problem, run before the first step and after every step:
    # each step's ratio uses the mean of the baselines on either side of it, since the
    # throughput of a shared (virtual) machine drifts over a run of minutes.
    nb = min(args.baseline_n, n)
    gemm_out = np.empty((nb, nb), dtype=np.float32)
    np.matmul(q[:64], r[:64].T, out=gemm_out[:64, :64])  # warm-up: threads, page faults

    def baseline() -> float:
        t0 = time.perf_counter()
        np.matmul(q[:nb], r[:nb].T, out=gemm_out)
        return _gflops(nb, nb, d, time.perf_counter() - t0)

    baselines = [baseline()]
    print(f"plain GEMM baseline: np.matmul(q[:{nb}], r[:{nb}].T), timed around every step")
    print(
        f"{'step':<28}{'time s':>9}{'GFLOP/s':>9}{'GEMM GF/s':>11}{'ratio':>7}"
        f"{'traced MiB':>12}{'rss MiB':>10}"
    )

    def report(name: str, elapsed: float, mem: Memory, output_bytes: int) -> None:
        baselines.append(baseline())
        g = _gflops(n, n, d, elapsed)
        ref = 0.5 * (baselines[-2] + baselines[-1])
        traced, rss = mem.extra(output_bytes)
        print(
            f"{name:<28}{elapsed:>9.2f}{g:>9.1f}{ref:>11.1f}{g / ref:>7.2f}"
            f"{traced:>12.1f}{rss:>10.1f}",
            flush=True,
        )

    argmax = {}
    for metric in metrics:
        with Memory() as mem:
            t0 = time.perf_counter()
            sim = similarity_matrix(q, r, metric=metric, chunk_size=args.chunk)
            elapsed = time.perf_counter() - t0
        report(f"similarity_matrix {metric}", elapsed, mem, out_bytes)
        argmax[metric] = sim.argmax(axis=1)
        best = sim[np.arange(n), argmax[metric]]
        second = np.partition(sim, n - 2, axis=1)[:, n - 2] if n > 1 else best
        argmax[metric + "_gap"] = float(np.min(best - second))
        del sim

    faiss_checks = []
    if not args.no_faiss:
        for metric in metrics:
            with Memory() as mem:
                t0 = time.perf_counter()
                top = topk_faiss(q, r, metric=metric, k=args.k)
                elapsed = time.perf_counter() - t0
            report(f"topk_faiss {metric} k={args.k}", elapsed, mem, top.indices.nbytes * 3 // 2)
            same = int(np.count_nonzero(top.indices[:, 0] == argmax[metric]))
            faiss_checks.append((metric, same))
            del top

    print(
        f"plain GEMM baselines: {', '.join(f'{b:.0f}' for b in baselines)} GFLOP/s "
        f"(min {min(baselines):.0f}, max {max(baselines):.0f})"
    )
    print(
        f"memory columns: beyond inputs ({in_bytes / MiB:.0f} MiB) and output; for scale, a chunk "
        f"of {args.chunk} query rows is {args.chunk * d * 4 / MiB:.0f} MiB of descriptors and "
        f"{args.chunk * n * 4 / MiB:.0f} MiB of similarities, the reference set "
        f"{r.nbytes / MiB:.0f} MiB"
    )
    ok = True
    for metric, same in faiss_checks:
        gap = argmax[metric + "_gap"]
        status = "OK" if same == n else "MISMATCH"
        ok &= same == n
        print(
            f"topk_faiss {metric}: best match == argmax of the full matrix for {same}/{n} "
            f"queries [{status}] (smallest best-vs-second gap {gap:.2e})"
        )
    print(f"peak RSS of the process (ru_maxrss): {_maxrss_bytes() / MiB:.0f} MiB")
    if limiter is not None:
        limiter.restore_original_limits()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
