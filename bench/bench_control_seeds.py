"""How much a random-init control varies with its seed, on the held-out places, beside a trained
model: the yardstick for "trained beats control".

    python bench/bench_control_seeds.py [--configfile config/config.yaml ...] [--model amosnet]
                                        [--seeds 10] [--layer conv5] [--metric auc]

Run it in a finished run's directory (it reads ``results/`` and ``resources/``). For ``--model``
(a model of the config, the scaling study's included, trained on a webcam archive with
held-out cameras), it builds the model's
random-init network (its network, input size, ``init`` and front end, with no ``init_from`` or
``caffemodel``) for seeds 0 .. ``--seeds`` - 1, scores each on the archive's held-out places
exactly as training's validation does (:class:`vprscale.deep.train.places.PlaceValidation`: one
``day`` reference per camera, every other condition as queries, pyramid-pooled descriptors at
``--layer``), and prints, per condition, every seed's value, their min, mean and max, the trained
``results/models/<model>/model.pt`` beside them, and how many seeds it beats.

A single control seed is one draw: on the default run's held-out night the ten seeds of AMOSNet
span 0.11 to 0.40 AUC, wider than any training effect measured at that budget (issue 14).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml


def merged_config(files: list[Path]) -> dict:
    """The config files merged as Snakemake merges ``--configfile``s (its own
    ``snakemake.utils.update_config``: later keys win, nested mappings merged)."""
    from snakemake.utils import update_config

    config: dict = {}
    for f in files:
        try:
            with open(f) as fh:
                update_config(config, yaml.safe_load(fh) or {})
        except (OSError, yaml.YAMLError) as err:
            sys.exit(f"error: config file {f}: {err}")
    return config


def control_conf(mconf: dict, seed: int) -> dict:
    """``mconf`` (:func:`vprscale.deep.models.model_conf`) as its random-init control of
    ``seed``: no weights from another model or file."""
    return {
        **mconf,
        "seed": seed,
        "init_from": None,
        "init_layers": [],
        "caffemodel": None,
        "weights": "random-init",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configfile", nargs="+", type=Path, default=[Path("config/config.yaml")])
    ap.add_argument("--model", default="amosnet")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--layer", default="conv5")
    ap.add_argument("--metric", choices=("auc", "r1"), default="auc")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds must be at least 1; got {args.seeds}")

    import torch

    from vprscale.deep.models import initial_model, load_model, model_conf, model_specs
    from vprscale.deep.nets import network_mean
    from vprscale.deep.nets.preprocess import CaffeTransform, resize_for
    from vprscale.deep.train.places import PlaceValidation

    torch.set_num_threads(max(1, torch.get_num_threads()))
    from vprscale.config import ConfigError
    from vprscale.plan import resolve

    config = merged_config(args.configfile)
    files = ", ".join(map(str, args.configfile))
    try:
        plan = resolve(config)  # as the workflow resolves it: defaults, the scaling study's models
    except ConfigError as err:
        sys.exit(f"error: {files}: {err}")
    if args.model not in config["models"]:
        sys.exit(f"error: --model {args.model!r} is not a model of {files}")
    mconf = model_conf(config, args.model)
    spec = model_specs(config)[args.model]
    if spec.mean_file or spec.caffemodel:
        sys.exit(
            f"error: models.{args.model} reads a mean file or a caffemodel; this bench scores "
            "with the network's per-channel mean only, so its numbers would not be training's"
        )
    holdout = plan.holdout_file(spec.train_on) if spec.train_on else None
    if holdout is None:
        sys.exit(f"error: models.{args.model} trains on no archive with held-out places")
    manifest = Path(holdout)
    if not manifest.is_file():
        sys.exit(f"error: {manifest} not found: run the workflow (its generate_webcams) first")
    size = int(plan.curate_conf["size"])
    resize = resize_for(spec.input_size)
    transform = CaffeTransform(
        spec.input_size, network_mean(spec.network), False, resize, spec.input_norm, None
    )
    places = PlaceValidation(manifest, transform, [args.layer], size=size)
    print(
        f"{args.model} ({spec.network}, {spec.input_size} px, init {spec.init}, front end "
        f"{spec.input_norm}): {len(places)} held-out places of {manifest}, {args.layer}, "
        f"{args.metric}"
    )

    def score(model) -> dict[str, float]:
        model.eval()
        result = places(model)[args.layer]
        return {c: float(result[c][args.metric]) for c in places.conditions}

    seeds = {s: score(initial_model(control_conf(mconf, s))) for s in range(args.seeds)}
    trained_file = Path("results/models") / args.model / "model.pt"
    trained = score(load_model(trained_file)[0]) if trained_file.is_file() else None

    print(f"\n{'condition':14s} " + " ".join(f"s{s:<5d}" for s in seeds))
    for c in places.conditions:
        print(f"{c:14s} " + " ".join(f"{seeds[s][c]:.3f} " for s in seeds))
    print(f"\n{'condition':14s} {'min':>6s} {'mean':>6s} {'max':>6s}   trained  beats")
    for c in places.conditions:
        values = np.array([seeds[s][c] for s in seeds])
        line = f"{c:14s} {values.min():6.3f} {values.mean():6.3f} {values.max():6.3f}"
        if trained is not None:
            beats = int((trained[c] > values).sum())
            line += f"   {trained[c]:.3f}    {beats}/{len(values)} seeds"
        print(line)
    if trained is None:
        print(f"(no {trained_file}: seeds only)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
