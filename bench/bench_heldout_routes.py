"""Held-out routes: score model files on streets that are never a test street, in every
condition, as the route benchmark scores a traverse (the validation that chooses recipes).

    python bench/bench_heldout_routes.py MODEL [MODEL ...] [--run DIR] [--routes 4]
                                         [--frames 60] [--places 32] [--seed 0]
                                         [--layers conv4 conv5 conv6] [--cache DIR] [--csv FILE]

``MODEL`` is a model of a finished run (``amosnet`` reads ``DIR/results/models/amosnet/model.pt``)
or a model file's path. Put each trained model beside its random-init control
(``amosnet amosnet_random``): a trained number alone says nothing.

The held-out set is rendered once by the webcam generator
(:func:`vprscale.synthetic.webcams.generate_webcam_archive`, ``holdout_route_frames`` and
``holdout_routes``): ``--routes`` streets of ``--frames`` frames, 3 m apart, driven in day,
dusk, night, winter and fog, plus ``--places`` held-out cameras, all from the webcams' seed range
(ids 40000-79999), so never a training camera and never a test route's street. It is cached
under ``--cache`` (default ``DIR/results/bench/heldout_routes/<seed>_<routes>x<frames>_<places>``)
and reused while its ``conf.json`` matches.

Each model is scored with its own front end and input size by
:class:`vprscale.deep.train.places.PlaceValidation`, exactly as training's validation scores a
held-out route (``train.select_conditions: [route_*]``): per layer, pyramid-pooled descriptors,
each route frame of a condition against every street's day frames (a match on another street is
wrong), correct within +-2 frames; ``auc`` (area under the precision-recall curve of the best
matches) and ``r1``. Held-out places (one day reference per camera) are printed beside them.
It prints one row per model and layer, and the mean over the four route conditions.

This is validation data: choose recipes, checkpoints and layers on it, never on the test routes.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

from vprscale.synthetic.webcams import HOLDOUT_CONDITIONS  # no torch: argument errors stay fast

# the conditions a held-out route is driven in besides its reference (the first, day)
ROUTE_CONDITIONS = HOLDOUT_CONDITIONS[1:]


def heldout_conf(seed: int, routes: int, frames: int, places: int) -> dict:
    """The webcam-generator conf of the held-out set: one training camera (the generator needs
    one; it is never read), ``places`` held-out cameras and ``routes`` held-out routes."""
    return {
        "seed": seed,
        "n_cameras": 1,
        "images_per_camera": 2,
        "black_fraction": 0.0,
        "corrupt_fraction": 0.0,
        "holdout_cameras": places,
        "holdout_route_frames": frames,
        "holdout_routes": routes,
    }


def heldout_set(cache: Path, conf: dict, workers: int) -> Path:
    """The manifest of the held-out set under ``cache``, rendered when missing or made with
    another conf (written to a sibling folder first, so that a killed render is never reused)."""
    import shutil

    from vprscale.synthetic.webcams import generate_webcam_archive

    manifest, conf_file = cache / "manifest.json", cache / "conf.json"
    if manifest.is_file() and conf_file.is_file():
        if json.loads(conf_file.read_text()) == conf:
            return manifest
    tmp = cache.with_name(cache.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    t0 = time.perf_counter()
    generate_webcam_archive(conf, tmp, workers=workers)
    (tmp / "conf.json").write_text(json.dumps(conf, indent=1) + "\n")
    shutil.rmtree(cache, ignore_errors=True)
    cache.parent.mkdir(parents=True, exist_ok=True)
    tmp.rename(cache)
    print(f"rendered the held-out set into {cache} in {time.perf_counter() - t0:.0f} s", flush=True)
    return manifest


def model_path(spec: str, run: Path) -> Path:
    """A model file: ``spec`` when it names a ``.pt`` file, else the run's
    ``results/models/<spec>/model.pt``."""
    path = Path(spec)
    if path.suffix == ".pt":
        if not path.is_file():
            sys.exit(f"error: model file not found: {path}")
        return path
    path = run / "results" / "models" / spec / "model.pt"
    if not path.is_file():
        sys.exit(f"error: {spec}: neither a .pt file nor a model of the run in {run} ({path})")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="+", help="model names of the run, or .pt model files")
    ap.add_argument("--run", type=Path, default=Path("."), help="a finished run's directory")
    ap.add_argument("--routes", type=int, default=4)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--places", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layers", nargs="+", default=["conv4", "conv5", "conv6"])
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--csv", type=Path, help="also write the rows to this CSV file")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    for name in ("routes", "frames", "places"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be at least 1; got {getattr(args, name)}")
    paths = [model_path(m, args.run) for m in args.models]

    import torch

    from vprscale.deep.extract import mean_for
    from vprscale.deep.models import load_model
    from vprscale.deep.nets import network_mean
    from vprscale.deep.nets.preprocess import CaffeTransform, resize_for
    from vprscale.deep.train.places import ROUTE_PREFIX, PlaceValidation

    torch.set_num_threads(max(1, args.threads))
    conf = heldout_conf(args.seed, args.routes, args.frames, args.places)
    tag = f"{args.seed}_{args.routes}x{args.frames}_{args.places}"
    cache = args.cache or args.run / "results" / "bench" / "heldout_routes" / tag
    try:
        manifest = heldout_set(cache, conf, args.threads)
    except ValueError as err:  # the generator's check of the conf, naming the key
        sys.exit(f"error: the held-out set: {err}")

    print(
        f"held-out set: {args.routes} routes x {args.frames} frames (+-2 frames), "
        f"{args.places} places; {cache}"
    )
    validations: dict[tuple, PlaceValidation] = {}
    rows = []
    for spec, path in zip(args.models, paths, strict=True):
        model, meta = load_model(path)
        model.eval()
        size, norm = int(meta["input_size"]), meta.get("input_norm", "none")
        resize = resize_for(size)
        image_mean = mean_for(meta, resize)  # a model's mean image, as extraction uses it
        key = (meta["network"], size, norm, None if image_mean is None else image_mean.tobytes())
        if key not in validations:
            mean = network_mean(meta["network"]) if image_mean is None else image_mean
            transform = CaffeTransform(size, mean, False, resize, norm)
            # as curation resizes a webcam image (the store's size), then the model's transform
            validations[key] = PlaceValidation(manifest, transform, args.layers, size=256)
        val = validations[key]
        t0 = time.perf_counter()
        scores = val(model)
        took = time.perf_counter() - t0
        for layer in args.layers:
            res = scores[layer]
            row = {
                "model": spec,
                "weights": meta.get("weights", ""),
                "input_norm": norm,
                "layer": layer,
            }
            for c in val.conditions:
                row[f"{c}_auc"] = res[c]["auc"]
                row[f"{c}_r1"] = res[c]["r1"]
            route = [res[ROUTE_PREFIX + c]["auc"] for c in ROUTE_CONDITIONS]
            row["route_mean_auc"] = sum(route) / len(route)
            rows.append(row)
            cells = " ".join(f"{c} {res[c]['auc']:.3f}/{res[c]['r1']:.2f}" for c in val.conditions)
            print(f"{spec:20s} {layer:6s} route mean {row['route_mean_auc']:.3f} | {cells}")
        print(f"  ({spec}: {meta.get('weights', '')}, front end {norm}, scored in {took:.0f} s)")
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        fields = list(dict.fromkeys(k for r in rows for k in r))
        with open(args.csv, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {args.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
