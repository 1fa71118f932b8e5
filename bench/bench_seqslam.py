"""Time the vectorised SeqSLAM on Nordland summer (reference) vs winter (query) at 64x32.

Usage::

    python bench/bench_seqslam.py [--data ../shared/data/nordland_64x32] [--limit N] [--threads T]

Prints the time of every step, the total of difference matrix + contrast enhancement + sequence
search (target: under 15 s for the full 3576 x 3576 pair on a 2-core machine; OpenSeqSLAM under
Octave takes about 390 s for these three steps), the fraction of queries matched within +-2
frames by single-image SAD and by SeqSLAM, and the peak resident memory.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nordland_64x32"


def _paths(data: Path, limit: int | None) -> tuple[list[Path], list[Path]]:
    summer, winter = data / "summer", data / "winter"
    for folder in (summer, winter):
        if not folder.is_dir():
            sys.exit(f"Nordland folder not found: {folder}")
    names = sorted({p.name for p in summer.glob("*.png")} & {p.name for p in winter.glob("*.png")})
    if not names:
        sys.exit(f"no PNG frames common to {summer} and {winter}")
    if limit:
        names = names[:limit]
    return [summer / n for n in names], [winter / n for n in names]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="nordland_64x32 folder")
    parser.add_argument("--limit", type=int, default=None, help="use only the first N frames")
    parser.add_argument("--threads", type=int, default=None, help="threads (default: all cores)")
    args = parser.parse_args(argv)

    import faiss

    from vprscale.baselines import seqslam as ss

    threads = args.threads or os.cpu_count() or 1
    faiss.omp_set_num_threads(threads)
    conf = ss.merge_conf(None)

    ref_paths, qry_paths = _paths(args.data, args.limit)
    n = len(ref_paths)
    times: dict[str, float] = {}

    t0 = time.perf_counter()
    reference = ss.preprocess_traverse(ref_paths, conf, num_workers=threads)
    query = ss.preprocess_traverse(qry_paths, conf, num_workers=threads)
    times["preprocessing (read + normalise, both traverses)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    D = ss.difference_matrix(query, reference, conf["chunk_size"])
    times["difference matrix (SAD)"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    DD = ss.enhance_contrast(D, conf["enhance_window"])
    times["contrast enhancement"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    costs = ss.sequence_costs(DD, conf, num_threads=threads)
    times["sequence search"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    best, confidence = ss.match_confidence(costs, conf["match_window"])
    times["match confidence"] = time.perf_counter() - t0

    core = sum(
        times[k] for k in ("difference matrix (SAD)", "contrast enhancement", "sequence search")
    )
    truth = np.arange(n)
    sad_acc = float(np.mean(np.abs(np.argmin(D, axis=1) - truth) <= 2))
    seq_acc = float(np.mean(np.abs(best - truth) <= 2))
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux

    print(
        f"Nordland summer (reference) vs winter (query): {n} x {n} frames, 64x32, {threads} threads"
    )
    width = max(len(k) for k in times) + 2
    for key, val in times.items():
        print(f"  {key:<{width}} {val:8.3f} s")
    print(f"  {'total D + enhancement + sequence search':<{width}} {core:8.3f} s  (target < 15 s)")
    print(f"  accuracy within +-2 frames: SAD {sad_acc:.3f}, SeqSLAM {seq_acc:.3f}")
    print(f"  mean confidence {float(confidence.mean()):.3f}; peak RSS {peak_mib:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
