"""Benchmark of the SPED-scale offline archive: rendering and curation throughput.

    python bench/bench_render.py [--cameras 64] [--per 6] [--holdout 16] [--workers 1,2]
                                 [--size 256x192] [--store-size 137]

Renders a synthetic webcam archive (:func:`vprscale.synthetic.webcams.generate_webcam_archive`)
of ``--cameras`` x ``--per`` images plus ``--holdout`` held-out cameras x 5 conditions, once per
worker count of ``--workers`` (per-camera processes), and prints images/s of each and the speed-up
over one worker (the archives must be byte-identical: it is checked). Then curates the last one
(:func:`vprscale.deep.curate.curate_archive`, ``num_workers`` = the last worker count) and prints
images/s. From these the cost of a 2,543-camera archive (config/scale.yaml) is extrapolated.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from pathlib import Path

from vprscale.deep.curate import curate_archive, resolve_curate_conf
from vprscale.synthetic.webcams import HOLDOUT_CONDITIONS, generate_webcam_archive


def tree_digest(root: Path) -> str:
    digest = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            digest.update(str(p.relative_to(root)).encode() + p.read_bytes())
    return digest.hexdigest()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cameras", type=int, default=64)
    p.add_argument("--per", type=int, default=6)
    p.add_argument("--holdout", type=int, default=16)
    p.add_argument("--workers", default=f"1,{os.cpu_count()}")
    p.add_argument("--size", default="256x192")
    p.add_argument("--store-size", type=int, default=137)
    args = p.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    conf = {
        "n_cameras": args.cameras,
        "images_per_camera": args.per,
        "holdout_cameras": args.holdout,
        "image_size": [width, height],
    }
    n_images = args.cameras * args.per + args.holdout * len(HOLDOUT_CONDITIONS)
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores, {n_images} images")
    with tempfile.TemporaryDirectory() as tmp:
        digests, rates = {}, {}
        for w in [int(x) for x in args.workers.split(",")]:
            out = Path(tmp) / f"w{w}"
            t0 = time.perf_counter()
            generate_webcam_archive(conf, out, workers=w)
            rates[w] = n_images / (time.perf_counter() - t0)
            digests[w] = tree_digest(out)
            base = rates[min(rates)]
            print(
                f"render, {w} worker(s): {rates[w]:7.1f} images/s ({rates[w] / base:.2f}x); "
                f"2,543 cameras x 6 + 128 x 5: {(2543 * 6 + 640) / rates[w] / 60:.1f} min"
            )
        same = len(set(digests.values())) == 1
        print(f"archives identical across worker counts: {same}")
        last = max(digests)
        t0 = time.perf_counter()
        summary = curate_archive(
            resolve_curate_conf({"min_images": 4, "size": args.store_size}),
            Path(tmp) / f"w{last}",
            Path(tmp) / "store",
            num_workers=last,
        )
        dt = time.perf_counter() - t0
        n_files = summary["n_files"]
        print(
            f"curate, {last} thread(s): {n_files / dt:7.1f} images/s ({n_files} files, "
            f"{summary['n_train']} train / {summary['n_val']} val kept, size {args.store_size})"
        )
        if not same:
            raise SystemExit("the archives differ across worker counts")


if __name__ == "__main__":
    main()
