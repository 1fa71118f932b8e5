"""How far off the wrong best matches are: coarse (the right stretch of the route) or lost.

    python bench/bench_coarse_matches.py [--dataset synthetic] [--reference day]
                                         [--layer conv5] [--encoder multiscale]
                                         [--within 0,3,8,18] [--models a,b]

Run it in a finished run's directory (it reads ``results/matches`` and ``results/groundtruth``).
For every cnn model with a match file at ``--layer``/``--encoder`` on each pair of the dataset
with reference ``--reference``, it takes each query's best match (the highest similarity, the
evaluation's best match) and its distance, in reference frames, to the nearest true match of
that query, and prints, per model and query traverse, the fraction of the queries with a true
match whose best match lies within each distance of ``--within``. Distance 0 is the table's R@1.
On the default route (a true match is +-2 frames) distances 3, 8 and 18 are the best match
within +-5, +-10 and +-20 frames of the query's own.

A network that learnt condition invariance only coarsely finds the right stretch of street but
not the frame: its fractions climb with the distance much faster than its control's (issue 14:
``config/scale.yaml``'s ``amosnet_supcon`` on the route's night, 0.21 at 0 and 0.55 at 8,
against 0.12 and 0.23 for the random-init control). The table's AUC and R@1 score the frame alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))


NO_CANDIDATE = np.iinfo(np.int64).max  # a query whose every reference was ignored: never near


def distance_to_truth(best: np.ndarray, hard) -> np.ndarray:
    """Per query, ``|best[i] - j|`` for the nearest ``j`` with ``hard[i, j]`` true (reference
    frames); -1 for a query without a true match, :data:`NO_CANDIDATE` for one with a true match
    but no best match (``best[i] == -1``). ``hard``: a (Q, R) boolean array or sparse matrix."""
    import scipy.sparse as sp

    hard = sp.csr_array(hard)
    out = np.full(len(best), -1, dtype=np.int64)
    for i in range(hard.shape[0]):
        true = hard.indices[hard.indptr[i] : hard.indptr[i + 1]]
        if len(true):
            near = np.abs(true.astype(np.int64) - int(best[i])).min()
            out[i] = int(near) if best[i] >= 0 else NO_CANDIDATE
    return out


def best_matches(similarity: np.ndarray, hard, soft=None) -> np.ndarray:
    """Each query's best reference as the evaluation picks it
    (:func:`vprscale.eval.metrics.best_matches`: the highest similarity, ties to the lowest index,
    a soft band's references outside the hard tolerance left out; -1 without a candidate)."""
    from vprscale.eval.metrics import best_matches as evaluation_best

    return evaluation_best(similarity, hard, soft=soft, k=1).index


def fractions_within(distance: np.ndarray, within: list[int]) -> list[float]:
    """The fraction of queries with a true match (distance >= 0) within each of ``within``."""
    has = distance >= 0
    if not has.any():
        return [float("nan")] * len(within)
    return [float((distance[has] <= t).mean()) for t in within]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", default="synthetic")
    ap.add_argument("--reference", default="day")
    ap.add_argument("--layer", default="conv5")
    ap.add_argument("--encoder", default="multiscale")
    ap.add_argument("--within", default="0,3,8,18", help="distances in reference frames")
    ap.add_argument("--models", default="", help="comma-separated (default: every model found)")
    ap.add_argument("--results", default="results", help="the run's results folder")
    args = ap.parse_args(argv)

    from vprscale.datasets.groundtruth import load_ground_truth
    from vprscale.match.matchfile import load_matches

    try:
        within = [int(t) for t in args.within.split(",")]
    except ValueError:
        sys.exit(f"error: --within {args.within!r}: expected comma-separated integers")
    if not within or min(within) < 0:
        sys.exit(f"error: --within {args.within!r}: expected distances >= 0")
    root = Path(args.results) / "matches" / args.dataset / args.reference
    if not root.is_dir():
        sys.exit(f"error: {root}: no match files (run it in a finished run's directory)")
    wanted = [m for m in args.models.split(",") if m]
    header = f"{'model':28s} {'query':12s} " + " ".join(f"<={t:<4d}" for t in within)
    print(
        f"{args.dataset}, reference {args.reference}, {args.layer}/{args.encoder}: fraction of "
        "queries whose best match lies within d reference frames of a true match"
    )
    print(header)
    printed = 0
    for query_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        gt_file = Path(args.results) / "groundtruth" / args.dataset / args.reference
        gt_file = gt_file / f"{query_dir.name}.npz"
        models = sorted(p.name for p in (query_dir / "cnn").glob("*") if p.is_dir())
        for model in wanted or models:
            match_file = query_dir / "cnn" / model / args.layer / f"{args.encoder}.npz"
            if not match_file.is_file():
                if wanted:
                    sys.exit(f"error: {match_file}: no such match file")
                continue
            matches = load_matches(match_file)
            if matches.similarity is None:
                sys.exit(f"error: {match_file}: top-K matches only; this needs the full matrix")
            gt, _ = load_ground_truth(gt_file)
            best = best_matches(matches.similarity, gt.hard, gt.soft)
            fractions = fractions_within(distance_to_truth(best, gt.hard), within)
            print(f"{model:28s} {query_dir.name:12s} " + " ".join(f"{f:5.2f}" for f in fractions))
            printed += 1
    if not printed:
        sys.exit(f"error: no cnn match files at {args.layer}/{args.encoder} under {root}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
