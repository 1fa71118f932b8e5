"""Synthetic route benchmark: several traverses of one procedural street under varied conditions."""

from __future__ import annotations

import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from vprscale.defaults import as_float, as_int, merge_defaults
from vprscale.io import atomic_path, clear_generated, save_json, write_image
from vprscale.log import logger
from vprscale.synthetic.conditions import get_condition
from vprscale.synthetic.pool import render_pool
from vprscale.synthetic.render import Camera, Renderer
from vprscale.synthetic.world import Variation, World

DEFAULT_ROUTE_CONF: dict[str, Any] = {
    "seed": 0,
    "n_frames": 150,
    "frame_spacing_m": 3.0,
    "image_size": [256, 192],
    "traverses": {
        "day": {"condition": "day", "lateral_offset_m": 0.0},
        "day_repeat": {"condition": "day", "lateral_offset_m": 0.0},
        "dusk": {"condition": "dusk", "lateral_offset_m": 0.0},
        "night": {"condition": "night", "lateral_offset_m": 0.0},
        "winter": {"condition": "winter", "lateral_offset_m": 0.0},
        "fog": {"condition": "fog", "lateral_offset_m": 0.0},
        "day_shifted": {"condition": "day", "lateral_offset_m": 2.5},
    },
}
TRAVERSE_KEYS = ("condition", "lateral_offset_m")
# The route's world is World.generate(seed): seeds stay below 2**31, apart from the webcam
# archive's worlds (vprscale.synthetic.webcams.WORLD_SEED_OFFSET).
MAX_SEED = 2**31 - 1
VEHICLE_SPEED_MPS = 10.0
MAX_JITTER_PX = 2.0


def resolve_route_conf(conf: dict[str, Any] | None) -> dict[str, Any]:
    """Merge ``conf`` over :data:`DEFAULT_ROUTE_CONF` and validate it.

    ``traverses``, when given, replaces the default set as a whole. Raises ``ValueError`` naming
    any unknown key (top level or inside a traverse), an unknown condition or a bad value.
    """
    resolved = merge_defaults(DEFAULT_ROUTE_CONF, conf, "route benchmark")
    resolved["seed"] = as_int(resolved["seed"], "seed", minimum=0)
    if resolved["seed"] > MAX_SEED:
        raise ValueError(f"seed must be at most {MAX_SEED}, got {resolved['seed']}")
    resolved["n_frames"] = as_int(resolved["n_frames"], "n_frames", minimum=1)
    resolved["frame_spacing_m"] = as_float(resolved["frame_spacing_m"], "frame_spacing_m")
    resolved["image_size"] = _image_size(resolved["image_size"])
    if resolved["frame_spacing_m"] <= 0:
        raise ValueError(f"frame_spacing_m must be positive, got {resolved['frame_spacing_m']}")
    traverses = resolved["traverses"]
    if not isinstance(traverses, dict) or not traverses:
        raise ValueError("traverses must be a non-empty mapping of name -> {condition, ...}")
    for name, spec in traverses.items():
        if not isinstance(name, str) or not name or "/" in name or name.startswith("."):
            raise ValueError(f"bad traverse name {name!r}: use a plain folder name")
        if not isinstance(spec, dict) or "condition" not in spec:
            raise ValueError(f"traverse {name!r} needs a 'condition'")
        bad = sorted(set(spec) - set(TRAVERSE_KEYS))
        if bad:
            raise ValueError(f"unknown key(s) in traverse {name!r}: {', '.join(bad)}")
        get_condition(spec["condition"])
        spec["lateral_offset_m"] = as_float(
            spec.get("lateral_offset_m", 0.0), f"traverses.{name}.lateral_offset_m"
        )
    return resolved


def _image_size(value: Any) -> list[int]:
    """Validate an ``[width, height]`` pair of positive integers."""
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ValueError(f"image_size must be [width, height], got {value!r}")
    width, height = as_int(value[0], "image_size[0]"), as_int(value[1], "image_size[1]")
    if width < 16 or height < 16:
        raise ValueError(f"image_size must be at least 16 x 16, got {value!r}")
    return [width, height]


def stable_key(name: str) -> int:
    """A seed component derived from ``name`` that is the same in every Python process."""
    return zlib.crc32(name.encode("utf-8"))


def traverse_frames(
    world: World,
    condition_name: str,
    n_frames: int,
    spacing: float,
    lateral: float,
    key: list[int],
    size: tuple[int, int],
):
    """Yield ``(i, s, image)`` for the frames of one traverse of ``world`` in a condition: frame
    ``i`` at ``s = i * spacing``, its transients drawn from ``default_rng(key)`` and its shake
    and noise from ``default_rng(key + [1 + i])`` (the route benchmark's ``key`` is ``[seed,
    stable_key(traverse name)]``; the webcams' held-out route has keys of its own)."""
    condition = get_condition(condition_name)
    step_s = spacing / VEHICLE_SPEED_MPS
    variation = Variation.generate(
        np.random.default_rng(key),
        world,
        condition,
        (0.0, n_frames * spacing),
        n_frames * step_s,
    )
    renderer = Renderer(world, condition, variation, size)
    for i in range(n_frames):
        rng = np.random.default_rng([*key, 1 + i])
        pitch, yaw = np.clip(rng.normal(0.0, 0.7, 2), -MAX_JITTER_PX, MAX_JITTER_PX)
        s = i * spacing
        camera = Camera(s=s, lateral=lateral, pitch_px=float(pitch), yaw_px=float(yaw))
        yield i, s, renderer.render(camera, i * step_s, rng)


def render_route_benchmark(
    conf: dict[str, Any] | None, out_dir: str | Path, workers: int = 1
) -> dict[str, Any]:
    """Render a synthetic route benchmark; return its manifest (also written to disk).

    A camera 1.6 m above the road drives along a procedural street (city blocks, houses, parks,
    trees, lamp posts, hills on the horizon; see :mod:`vprscale.synthetic.world`). Every traverse
    drives the same route, and frame ``i`` of every traverse is taken ``i * frame_spacing_m``
    metres along it, so ground truth is frame-index aligned: frame ``i`` of traverse A shows the
    same place as frame ``i`` of traverse B. ``lateral_offset_m`` moves the camera sideways
    (positive = right), which gives perspective parallax.

    Conditions: ``day`` (clear, sunny palette); ``dusk`` (orange sky, dim warm light, some lit
    windows and lamps, vehicle lights); ``night`` (dark sky and ambient, a random subset of lit
    windows, lamp glows and light pools, head- and tail-lights, strong sensor noise); ``winter``
    (grey sky, snow on ground, roofs and conifers, leafless deciduous trees); ``fog`` (contrast
    decays as ``exp(-z / 28 m)``); ``rain`` (dark overcast, wet road, streaks, noise).
    Each traverse draws its own transient cars and pedestrians, clouds, exposure gain, lit
    windows and per-frame camera shake (up to 2 px of pitch and yaw) from ``seed`` and the
    traverse's name, so two ``day`` traverses are alike but not identical, and the same
    configuration always gives byte-identical files, rendered by any number of ``workers``
    processes (one traverse each at a time).

    Configuration (merged over :data:`DEFAULT_ROUTE_CONF`): ``seed``, ``n_frames``,
    ``frame_spacing_m``, ``image_size`` ``[width, height]`` and ``traverses``, a mapping of
    traverse name to ``{condition, lateral_offset_m}`` that replaces the default set.

    The traverse folders (and the old manifest) are removed first, so frames of an earlier
    configuration never stay behind. Layout written under ``out_dir``::

        {traverse}/{i:05d}.png      frame i, i = 0 .. n_frames - 1
        {traverse}/positions.csv    header index,x_m,y_m: camera position (m, world frame)
        manifest.json               written last (the one list of the frames): kind
                                    "synthetic_route", seed, n_frames,
                                    image_size, frame_spacing_m, and per traverse its condition,
                                    lateral_offset_m, n_frames and image paths (relative to
                                    out_dir, in frame order)
    """
    conf = resolve_route_conf(conf)
    out_dir = Path(out_dir)
    logger.info("synthetic route benchmark -> %s with config %s", out_dir, conf)
    seed, n_frames, spacing = conf["seed"], conf["n_frames"], conf["frame_spacing_m"]
    size = tuple(conf["image_size"])
    clear_generated(out_dir, list(conf["traverses"]), "traverses")
    world = World.generate(seed, n_frames * spacing)
    jobs = [(world, conf, name, out_dir) for name in conf["traverses"]]
    traverses: dict[str, Any] = {}
    with render_pool(workers, len(jobs)) as pool:
        for name, entry, seconds in pool.map(_render_traverse, jobs):  # in the conf's order
            traverses[name] = entry
            logger.info(
                "traverse %s: %d frames, condition %s, lateral offset %.2f m (%.1f s)",
                name,
                n_frames,
                entry["condition"],
                entry["lateral_offset_m"],
                seconds,
            )
    manifest = {
        "kind": "synthetic_route",
        "seed": seed,
        "n_frames": n_frames,
        "image_size": list(size),
        "frame_spacing_m": spacing,
        "traverses": traverses,
    }
    save_json(out_dir / "manifest.json", manifest)
    return manifest


def _render_traverse(job) -> tuple[str, dict[str, Any], float]:
    """Every frame of one traverse and its ``positions.csv`` (a function of the world, the conf
    and the traverse's name only, so traverses render in any order and process); returns its
    name, manifest entry and seconds."""
    world, conf, name, out_dir = job
    spec = conf["traverses"][name]
    seed, n_frames, spacing = conf["seed"], conf["n_frames"], conf["frame_spacing_m"]
    start = time.perf_counter()
    lateral = spec["lateral_offset_m"]
    images, rows = [], ["index,x_m,y_m"]
    frames = traverse_frames(
        world,
        spec["condition"],
        n_frames,
        spacing,
        lateral,
        [seed, stable_key(name)],
        tuple(conf["image_size"]),
    )
    for i, s, image in frames:
        rel = f"{name}/{i:05d}.png"
        write_image(out_dir / rel, image)
        images.append(rel)
        x, y = world.position(s, lateral)
        rows.append(f"{i},{x:.3f},{y:.3f}")
    with atomic_path(out_dir / name / "positions.csv") as tmp:
        tmp.write_text("\n".join(rows) + "\n")
    entry = {
        "condition": spec["condition"],
        "lateral_offset_m": lateral,
        "n_frames": n_frames,
        "images": images,
    }
    return name, entry, time.perf_counter() - start


def generate_route_benchmark(
    conf: dict, inputs: dict, output: str | Path, threads: int = 1
) -> dict[str, Any]:
    """Rule ``generate_route_benchmark``: :func:`render_route_benchmark` of the dataset's
    ``generate`` conf (merged over :data:`DEFAULT_ROUTE_CONF` there) into the folder of
    ``output`` (its ``manifest.json``, written last), its traverses rendered by ``threads``
    processes."""
    return render_route_benchmark(conf, Path(output).parent, workers=threads)
