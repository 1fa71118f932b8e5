"""Time the SIFT bag-of-words baseline, stage by stage, on Gardens Point.

Usage::

    python bench/bench_bow.py [--data ../shared/data/gardens_point] [--reference day_left]
        [--query night_right] [--limit N] [--threads T] [--vocabulary-size K] [--top-k K]

Runs every step of :mod:`vprscale.baselines.bow` with the default config (overridable vocabulary
size and verification depth) on the reference traverse (default day_left) and the query traverse
(default night_right), 200 frames each, in a temporary folder: SIFT extraction (images/s),
vocabulary (k-means on the reference only; then faiss.Kmeans alone on the same sample, same K,
iterations, seed and threads, and the ratio of the two), encoding (images/s), bow matching, and
geometric verification (pairs/s). Prints R@1 within +-2 frames (frame i shows the place of frame
i) and the ``auc`` (and ``auc_vprbench``) of :func:`vprscale.eval.evaluate.evaluate_matches` for
``bow`` and ``bow_verified``, and the peak resident memory.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULT_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gardens_point"


def _paths(data: Path, traverse: str, limit: int | None) -> list[Path]:
    folder = data / traverse
    if not folder.is_dir():
        sys.exit(f"Gardens Point traverse not found: {folder}")
    paths = sorted(folder.glob("Image*.jpg"))
    if not paths:
        sys.exit(f"no Image*.jpg frames in {folder}")
    return paths[:limit] if limit else paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="gardens_point folder")
    parser.add_argument("--reference", default="day_left", help="reference traverse")
    parser.add_argument("--query", default="night_right", help="query traverse")
    parser.add_argument("--limit", type=int, default=None, help="use only the first N frames")
    parser.add_argument("--threads", type=int, default=None, help="threads (default: all cores)")
    parser.add_argument("--vocabulary-size", type=int, default=None, help="default: the config's")
    parser.add_argument("--top-k", type=int, default=None, help="verify_top_k (default: config)")
    parser.add_argument("--seed", type=int, default=0, help="vocabulary seed")
    args = parser.parse_args(argv)

    import faiss

    from vprscale.baselines import bow
    from vprscale.baselines.bow import sift, tfidf, verify, vocabulary
    from vprscale.eval.evaluate import evaluate_matches

    threads = args.threads or os.cpu_count() or 1
    faiss.omp_set_num_threads(threads)
    overrides = {}
    if args.vocabulary_size:
        overrides["vocabulary_size"] = args.vocabulary_size
    if args.top_k:
        overrides["verify_top_k"] = args.top_k
    overrides["seed"] = args.seed
    conf = bow.merge_bow_conf(overrides)
    matching = {"mode": "full", "k": 100, "chunk_size": 1024}

    def step_conf(module) -> dict:  # what the plan gives a step's stage
        return {k: conf[k] for k in module.CONF_KEYS}

    ref_paths = _paths(args.data, args.reference, args.limit)
    qry_paths = _paths(args.data, args.query, args.limit)
    n_r, n_q = len(ref_paths), len(qry_paths)
    rows: list[tuple[str, float, str]] = []

    with tempfile.TemporaryDirectory(prefix="bench_bow.") as tmp_name:
        tmp = Path(tmp_name)

        def timed(label: str, func, *a, rate=None, **kw):
            t0 = time.perf_counter()
            out = func(*a, **kw)
            dt = time.perf_counter() - t0
            extra = f"{rate[0] / dt:8.1f} {rate[1]}/s" if rate else ""
            rows.append((label, dt, extra))
            return out

        counts_r = timed(
            f"SIFT extraction, reference ({n_r} images)",
            sift.write_sift,
            ref_paths,
            tmp / "ref.h5",
            step_conf(sift),
            threads=threads,
            rate=(n_r, "images"),
        )
        counts_q = timed(
            f"SIFT extraction, query ({n_q} images)",
            sift.write_sift,
            qry_paths,
            tmp / "qry.h5",
            step_conf(sift),
            threads=threads,
            rate=(n_q, "images"),
        )
        timed(
            f"vocabulary (k-means, K={conf['vocabulary_size']}, reference only)",
            vocabulary.bow_vocabulary,
            step_conf(vocabulary),
            {"sift": str(tmp / "ref.h5")},
            str(tmp / "voc.npz"),
        )
        # the same k-means with nothing around it: faiss.Kmeans on the very sample the stage
        # drew (same descriptors, K, iterations, seed and threads), read outside the timing
        files = [tmp / "ref.h5"]
        _, sizes = vocabulary.count_descriptors(files)
        total = sum(s[2] for s in sizes)
        n_sample = min(total, conf["max_descriptors"])
        rng = np.random.default_rng(conf["seed"])
        chosen = np.sort(rng.choice(total, size=n_sample, replace=False))
        sample = vocabulary.sample_descriptors(files, sizes, chosen)
        km = faiss.Kmeans(
            sample.shape[1], conf["vocabulary_size"], niter=conf["kmeans_niter"], seed=conf["seed"]
        )
        timed(f"  faiss.Kmeans alone on the same {n_sample} descriptors", km.train, sample)
        with np.load(tmp / "voc.npz") as voc:
            same = np.array_equal(voc["centroids"], km.centroids)
        rows.append((f"  (same centroids as the stage: {same})", float("nan"), ""))
        timed(
            "encoding, reference (idf fitted here)",
            tfidf.bow_encode,
            step_conf(tfidf),
            {"sift": str(tmp / "ref.h5"), "vocabulary": str(tmp / "voc.npz")},
            str(tmp / "ref.npz"),
            rate=(n_r, "images"),
        )
        timed(
            "encoding, query (reference idf)",
            tfidf.bow_encode,
            step_conf(tfidf),
            {
                "sift": str(tmp / "qry.h5"),
                "vocabulary": str(tmp / "voc.npz"),
                "idf": str(tmp / "ref.npz"),
            },
            str(tmp / "qry.npz"),
            rate=(n_q, "images"),
        )
        matches = timed(
            "bow matching (cosine, full matrix)",
            tfidf.match_bow,
            {"matching": matching},
            {"query": str(tmp / "qry.npz"), "reference": str(tmp / "ref.npz")},
            str(tmp / "bow.npz"),
        )
        n_pairs = n_q * min(conf["verify_top_k"], n_r)
        verified = timed(
            f"verification ({n_pairs} pairs, {conf['geometry']}, top {conf['verify_top_k']})",
            verify.verify_bow,
            step_conf(verify),
            {
                "matches": str(tmp / "bow.npz"),
                "query": str(tmp / "qry.h5"),
                "reference": str(tmp / "ref.h5"),
            },
            str(tmp / "verified.npz"),
            threads=threads,
            rate=(n_pairs, "pairs"),
        )

    q_idx, r_idx = np.arange(n_q), np.arange(n_r)
    gt = np.abs(q_idx[:, None] - r_idx[None, :]) <= 2
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux

    print(
        f"Gardens Point {args.reference} (reference, {n_r}) vs {args.query} (query, {n_q}), "
        f"{threads} threads; SIFT {'RootSIFT' if conf['rootsift'] else 'SIFT'}, "
        f"resize_max {conf['resize_max']}, max_keypoints {conf['max_keypoints']}"
    )
    print(
        f"  keypoints per frame: reference {np.mean(counts_r):.0f}, query {np.mean(counts_q):.0f}"
    )
    width = max(len(r[0]) for r in rows) + 2
    for label, dt, extra in rows:
        print(f"  {label:<{width}} {dt:8.2f} s  {extra}" if dt == dt else f"  {label}")
    stage = next(dt for label, dt, _ in rows if label.startswith("vocabulary"))
    alone = next(dt for label, dt, _ in rows if "faiss.Kmeans alone" in label)
    print(f"  vocabulary stage / faiss.Kmeans alone: {stage / alone:.2f}x (target <= 1.2x)")
    for name, m in (("bow", matches), ("bow_verified", verified)):
        ev = evaluate_matches(m.similarity, gt)
        r1 = float(np.mean(np.abs(m.similarity.argmax(axis=1) - q_idx) <= 2))
        print(
            f"  {name:<13} R@1 (+-2 frames) {r1:.3f}  R@5 {ev['recall_at_5']:.3f}  "
            f"auc {ev['auc']:.3f}  auc_vprbench {ev['auc_vprbench']:.3f}"
        )
    print(f"  peak RSS {peak_mib:.0f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
