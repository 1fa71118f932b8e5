"""Time OpenSeqSLAM-exact SeqSLAM beside the improved variant on a random 3576 x 3576 pair.

Usage::

    python bench/bench_openseqslam.py [--n 3576] [--threads T] [--repeat 1]

Both variants get the same random 64x32 frames (uint8 patch-normalised frames for
:mod:`vprscale.baselines.openseqslam`, the same values as float32 for
:mod:`vprscale.baselines.seqslam`; the run times
do not depend on the values). Prints the seconds of every step (difference matrix, contrast
enhancement, sequence search including the best match and its score) and the total of the three
per variant; the target is under 2 s for each on a 2-core machine. With ``--repeat`` each step
is run that many times and the fastest is reported.
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np


def _timed(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=3576, help="frames per traverse (Nordland: 3576)")
    parser.add_argument("--threads", type=int, default=None, help="threads (default: all cores)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per step; the fastest counts")
    args = parser.parse_args(argv)

    import faiss

    from vprscale.baselines import openseqslam as oss
    from vprscale.baselines import seqslam as ss

    threads = args.threads or os.cpu_count() or 1
    faiss.omp_set_num_threads(threads)
    conf = ss.merge_conf(None)
    width, height = conf["image_size"]
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 256, (2 * args.n, height, width), dtype=np.uint8)
    frames = oss._patch_normalise_exact(grey, conf["patch_size"])
    query_u8, reference_u8 = frames[: args.n], frames[args.n :]
    query_f32, reference_f32 = query_u8.astype(np.float32), reference_u8.astype(np.float32)

    results: dict[str, dict[str, float]] = {
        "OpenSeqSLAM-exact": {},
        "improved (vprscale.baselines.seqslam)": {},
    }
    times = results["OpenSeqSLAM-exact"]
    D, times["difference matrix"] = _timed(
        lambda: oss.difference_matrix_exact(query_u8, reference_u8, conf["chunk_size"]), args.repeat
    )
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
        lambda: ss.enhance_contrast(D, conf["enhance_window"]), args.repeat
    )

    def improved_search():
        costs = ss.sequence_costs(DD, conf, num_threads=threads)
        return ss.match_confidence(costs, conf["match_window"])

    (best, _), times["sequence search + match"] = _timed(improved_search, args.repeat)

    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(f"random 64x32 frames: {args.n} queries x {args.n} references, {threads} threads")
    width = max(len(k) for t in results.values() for k in t) + 2
    for name, steps in results.items():
        print(name)
        for key, val in steps.items():
            print(f"  {key:<{width}} {val:8.3f} s")
        print(f"  {'total':<{width}} {sum(steps.values()):8.3f} s  (target < 2 s)")
    print(
        f"matched queries (exact): {int(exact['matched'].sum())}; best matches equal in both "
        f"variants: {int(np.sum(exact['best'] == best))}; peak RSS {peak_mib:.0f} MiB"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
