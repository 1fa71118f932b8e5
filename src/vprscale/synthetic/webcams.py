"""Synthetic AMOS-style webcam archive: fixed cameras over procedural streets, many timestamps."""

from __future__ import annotations

import calendar
import dataclasses
import math
import re
import shutil
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vprscale.defaults import as_float, as_int, merge_defaults
from vprscale.io import atomic_path, clear_generated, encode_jpeg, save_json
from vprscale.log import logger
from vprscale.synthetic.conditions import get_condition
from vprscale.synthetic.pool import render_pool
from vprscale.synthetic.render import Camera, Renderer
from vprscale.synthetic.world import ROUTE_CAMERA_HEIGHT_M, Variation, World

DEFAULT_WEBCAM_CONF: dict[str, Any] = {
    "seed": 0,
    "n_cameras": 16,
    "images_per_camera": 40,
    "image_size": [256, 192],
    "months": ["2014-02", "2014-08"],
    "black_fraction": 0.05,
    "corrupt_fraction": 0.04,
    "jpeg_quality": 90,
    "holdout_cameras": 0,
    "cameras_per_world": 1,
    "holdout_route_frames": 0,
    "holdout_routes": 1,
    "camera_pose": "mounted",
    "snowy_cameras": 0.5,
    "snow_probability": 0.75,
    "fog_probability": 0.08,
    "rain_probability": 0.1,
}
# The weather of the daytime captures (see condition_for_time): a camera lies in a snowy climate
# with probability snowy_cameras; there a daytime capture in the snow months is winter with
# probability snow_probability; any other daytime capture is fog or rain with their
# probabilities. The defaults give the default archive about 5% winter and 3% fog images (night
# about 40%, as the hours are); raising them trains on more of those conditions. Worlds, poses,
# capture times, night and dusk do not depend on them; a daytime capture at a camera whose
# snowiness changed draws once more or less, so its transients (cars, clouds) may differ too.
WEATHER_KEYS = ("snowy_cameras", "snow_probability", "fog_probability", "rain_probability")
# camera_pose: "mounted" (an AMOS webcam: 1.8-7 m up, 5 m either side of the street's centre,
# focal length 0.7-1.3 image widths, horizon at 30-50% of the height, aimed up to 20% of the
# width aside) or "street" (a camera where a vehicle's is, as on the routes: 1.6 m up, within
# 1 m of the centre line, focal length 1.0, horizon at 46%, aimed within 2% of the width). Both
# draw the same numbers, so the rest of an archive (worlds, times, conditions) is the same.
CAMERA_POSES = ("mounted", "street")
# The webcams' scenes are other places than the route benchmark's: each camera's world is drawn
# from a seed in [2**31, 2**32), and route worlds from seeds below 2**31 (the route generator's
# limit), so training (SPED-style) and test places never coincide, as in the paper.
WORLD_SEED_OFFSET = 2**31
SNOW_MONTHS = (12, 1, 2, 3)
DAY_LENGTH_AMPLITUDE_H = 2.5
SOLAR_NOON_H = 13.0
TWILIGHT_H = 0.75
MAX_SHAKE_PX = 1.5
# Held-out places (never a class of training): one capture per condition, day the reference.
HOLDOUT_CONDITIONS = ("day", "dusk", "night", "winter", "fog")
HOLDOUT_DIR = ".holdout"  # hidden: curation skips hidden folders, so never a class
HOLDOUT_STREAM = 7_000_001  # their generators' stream, apart from the training cameras' 1 + k
# The held-out route: one more street (a world of the webcams' seed range, so never a route
# benchmark's), driven as the route benchmark drives, once in each held-out condition.
HOLDOUT_ROUTE_DIR = ".holdout_route"
HOLDOUT_ROUTE_STREAM = 7_000_003
HOLDOUT_ROUTE_SPACING_M = 3.0  # the route benchmark's default frame spacing
_MONTH = re.compile(r"^(\d{4})-(\d{2})$")


def resolve_webcam_conf(conf: dict[str, Any] | None) -> dict[str, Any]:
    """Merge ``conf`` over :data:`DEFAULT_WEBCAM_CONF` and validate it.

    Raises ``ValueError`` naming any unknown key or a bad value.
    """
    resolved = merge_defaults(DEFAULT_WEBCAM_CONF, conf, "webcam archive")
    for key in ("seed", "n_cameras", "images_per_camera", "jpeg_quality", "holdout_cameras"):
        resolved[key] = as_int(resolved[key], key)
    resolved["holdout_route_frames"] = as_int(
        resolved["holdout_route_frames"], "holdout_route_frames", minimum=0
    )
    frames = resolved["holdout_route_frames"]
    if frames != 0 and not 10 <= frames <= 1000:
        raise ValueError(f"holdout_route_frames must be 0 or lie in [10, 1000], got {frames}")
    resolved["holdout_routes"] = as_int(resolved["holdout_routes"], "holdout_routes", minimum=1)
    if resolved["holdout_routes"] > 32:
        raise ValueError(f"holdout_routes must lie in [1, 32], got {resolved['holdout_routes']}")
    if resolved["camera_pose"] not in CAMERA_POSES:
        raise ValueError(
            f"camera_pose must be one of {', '.join(CAMERA_POSES)}, got {resolved['camera_pose']!r}"
        )
    resolved["cameras_per_world"] = as_int(
        resolved["cameras_per_world"], "cameras_per_world", minimum=1
    )
    if resolved["cameras_per_world"] > 8:
        raise ValueError(
            f"cameras_per_world must lie in [1, 8] (each camera keeps a 7.5 m slot of the street's "
            f"60 m), got {resolved['cameras_per_world']}"
        )
    for key in ("black_fraction", "corrupt_fraction", *WEATHER_KEYS):
        resolved[key] = as_float(resolved[key], key)
        if not 0.0 <= resolved[key] <= 1.0:
            raise ValueError(f"{key} must lie in [0, 1], got {resolved[key]}")
    if resolved["black_fraction"] + resolved["corrupt_fraction"] > 1.0:
        raise ValueError("black_fraction + corrupt_fraction must not exceed 1")
    if resolved["fog_probability"] + resolved["rain_probability"] > 1.0:
        raise ValueError(
            f"fog_probability + rain_probability must not exceed 1, got "
            f"{resolved['fog_probability']} + {resolved['rain_probability']}"
        )
    if resolved["seed"] < 0:
        raise ValueError(f"seed must be non-negative, got {resolved['seed']}")
    if resolved["n_cameras"] < 1 or resolved["images_per_camera"] < 1:
        raise ValueError("n_cameras and images_per_camera must be at least 1")
    if not 0 <= resolved["holdout_cameras"] <= 40000:
        raise ValueError(
            f"holdout_cameras must lie in [0, 40000], got {resolved['holdout_cameras']}"
        )
    if resolved["n_cameras"] >= 40000:
        raise ValueError(f"n_cameras must be below 40000, got {resolved['n_cameras']}")
    if not 1 <= resolved["jpeg_quality"] <= 100:
        raise ValueError(f"jpeg_quality must lie in [1, 100], got {resolved['jpeg_quality']}")
    size = resolved["image_size"]
    if not isinstance(size, list | tuple) or len(size) != 2:
        raise ValueError(f"image_size must be [width, height], each at least 16, got {size!r}")
    resolved["image_size"] = [as_int(v, "image_size", minimum=16) for v in size]
    months = resolved["months"]
    if not isinstance(months, list | tuple) or not months:
        raise ValueError("months must be a non-empty list of 'YYYY-MM' strings")
    for month in months:
        match = _MONTH.match(str(month))
        if match is None or not 1 <= int(match.group(2)) <= 12:
            raise ValueError(f"bad month {month!r}: expected 'YYYY-MM'")
    resolved["months"] = [str(m) for m in months]
    return resolved


def condition_for_time(
    when: datetime,
    snowy_camera: bool,
    rng: np.random.Generator,
    weather: dict[str, Any] | None = None,
) -> str:
    """Capture condition of a webcam image taken at local time ``when``.

    Night outside daylight, dusk within ``TWILIGHT_H`` of sunrise or sunset (day length follows
    the month, as at mid-northern latitudes), otherwise day, turned to winter (snow) in the snow
    months at cameras in a snowy climate, or to fog or rain at random. ``weather``: the
    probabilities of :data:`WEATHER_KEYS` (default :data:`DEFAULT_WEBCAM_CONF`'s). The snow
    draw is made only at a snowy camera in the snow months, so the draws that follow it (fog,
    rain, then the capture's transients) shift when ``snowy_camera`` changes.
    """
    weather = DEFAULT_WEBCAM_CONF if weather is None else weather
    hour = when.hour + when.minute / 60.0 + when.second / 3600.0
    day_length = 12.0 + DAY_LENGTH_AMPLITUDE_H * math.cos(2 * math.pi * (when.month - 6.7) / 12)
    sunrise, sunset = SOLAR_NOON_H - day_length / 2, SOLAR_NOON_H + day_length / 2
    if hour < sunrise - TWILIGHT_H or hour > sunset + TWILIGHT_H:
        return "night"
    if abs(hour - sunrise) <= TWILIGHT_H or abs(hour - sunset) <= TWILIGHT_H:
        return "dusk"
    if snowy_camera and when.month in SNOW_MONTHS and rng.random() < weather["snow_probability"]:
        return "winter"
    draw = rng.random()
    if draw < weather["fog_probability"]:
        return "fog"
    if draw < weather["fog_probability"] + weather["rain_probability"]:
        return "rain"
    return "day"


def _random_timestamps(rng: np.random.Generator, months: list[str], n: int) -> list[datetime]:
    """``n`` distinct capture times (whole seconds) within ``months``, sorted."""
    stamps: set[datetime] = set()
    while len(stamps) < n:
        year, month = (int(p) for p in months[int(rng.integers(len(months)))].split("-"))
        day = int(rng.integers(1, calendar.monthrange(year, month)[1] + 1))
        hour, minute, second = (int(v) for v in rng.integers([0, 0, 0], [24, 60, 60]))
        stamps.add(datetime(year, month, day, hour, minute, second))
    return sorted(stamps)


def _write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _black_frame(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A (near-)black frame: a lens cap or an unlit night scene, with faint sensor noise."""
    level = rng.uniform(0.0, 5.0)
    frame = level + rng.normal(0.0, 1.5, (height, width, 1))
    return np.clip(np.repeat(frame, 3, axis=2), 0, 255).astype(np.uint8)


def _garbage_bytes(rng: np.random.Generator) -> bytes:
    """Bytes that no image decoder accepts: empty (a third of the time) or random noise."""
    if rng.random() < 1 / 3:
        return b""
    while True:
        data = rng.integers(0, 256, int(rng.integers(64, 4096)), dtype=np.uint8)
        if cv2.imdecode(data, cv2.IMREAD_COLOR) is None:
            return data.tobytes()


def _world_draws(cam_rng: np.random.Generator) -> tuple[float, int]:
    """A camera's first two draws: its position along the street and its world's seed."""
    s = float(cam_rng.uniform(20.0, 80.0))
    return s, WORLD_SEED_OFFSET + int(cam_rng.integers(2**31))


# with cameras_per_world > 1, the street every camera of a world is built for (the positions
# are 20-80 m, as one camera's)
SHARED_WORLD_M = 80.0


def _camera_world(
    cam_rng: np.random.Generator,
    width: int,
    shared: tuple[int, int, int] | None = None,
    camera_pose: str = "mounted",
) -> tuple[World, Camera]:
    """A fixed camera's world and pose, drawn from its own generator (in this order: the
    position along the street, the world seed, then lateral offset, height, focal length,
    horizon and aim). ``shared = (world seed, slot, cameras per world)``: the camera is one of
    several on one street (``cameras_per_world``), in its own slot of the 20-80 m stretch (its
    position drawn within the middle 60% of the slot, so two cameras of a world stand at least
    0.4 x 60 / cameras_per_world m apart); the world seed it drew is then not used.
    ``camera_pose`` (:data:`CAMERA_POSES`) maps the same draws to a mounted webcam's pose or to
    a street-level one."""
    s, world_seed = _world_draws(cam_rng)
    if shared is None:
        world = World.generate(world_seed, s)
    else:
        world_seed, slot, per_world = shared
        s = 20.0 + 60.0 * (slot + 0.2 + 0.6 * (s - 20.0) / 60.0) / per_world
        world = World.generate(world_seed, SHARED_WORLD_M)
    if camera_pose == "mounted":
        pose = Camera(
            s=s,
            lateral=float(cam_rng.uniform(-5.0, 5.0)),
            height=float(cam_rng.uniform(1.8, 7.0)),
            focal_scale=float(cam_rng.uniform(0.7, 1.3)),
            horizon=float(cam_rng.uniform(0.3, 0.5)),
            yaw_px=float(cam_rng.uniform(-0.2, 0.2) * width),
        )
    else:  # the same five draws (uniform(a, b) is a + (b - a) u), mapped to a vehicle's pose
        u = cam_rng.uniform(0.0, 1.0, 5)
        pose = Camera(
            s=s,
            lateral=float(-1.0 + 2.0 * u[0]),
            height=ROUTE_CAMERA_HEIGHT_M,
            focal_scale=1.0,
            horizon=0.46,
            yaw_px=float((-0.02 + 0.04 * u[4]) * width),
        )
    return world, pose


def _render_capture(
    world: World,
    pose: Camera,
    condition_name: str,
    image_rng: np.random.Generator,
    size: tuple[int, int],
) -> np.ndarray:
    """One capture of a fixed camera: its own transients and a shake of up to 1.5 px."""
    condition = get_condition(condition_name)
    variation = Variation.generate(image_rng, world, condition, (pose.s, pose.s), 0.0)
    shake = np.clip(image_rng.normal(0.0, 0.6, 2), -MAX_SHAKE_PX, MAX_SHAKE_PX)
    camera = dataclasses.replace(
        pose, pitch_px=float(shake[0]), yaw_px=pose.yaw_px + float(shake[1])
    )
    return Renderer(world, condition, variation, size).render(camera, 0.0, image_rng)


def generate_webcam_archive(
    conf: dict[str, Any] | None, out_dir: str | Path, workers: int = 1
) -> dict[str, Any]:
    """Render an AMOS-style archive of fixed outdoor webcams; return its manifest (also written).

    Each camera watches one static procedural street (its own world seed and pose: position,
    height 1.8-7 m, focal length, horizon and aim; see :mod:`vprscale.synthetic.world`) and is
    captured at ``images_per_camera`` random times within ``months``. The condition follows the
    time: ``night`` outside daylight, ``dusk`` around sunrise and sunset (day length follows the
    month), otherwise ``day``, which becomes ``winter`` (snow) in Dec-Mar at cameras in a snowy
    climate (half of them), or ``fog``/``rain`` at random. Every capture has its own transient
    cars, pedestrians, clouds, exposure and a shake of up to 1.5 px.

    Defects, drawn over the whole archive: ``round(black_fraction * total)`` frames are
    pitch-black but decodable JPEGs (mean below 10); ``round(corrupt_fraction * total)`` files
    are corrupt, half ``truncated`` (a real JPEG cut part-way; decoders fail or return a partly
    grey image) and half ``garbage`` (random bytes or zero-length, which never decode).

    Held-out places (``holdout_cameras``, default 0): other fixed cameras (ids 40000-79999, so
    never a training camera), each captured once in every condition of
    :data:`HOLDOUT_CONDITIONS` (day, the reference, then dusk, night, winter and fog), for the
    place validation of training (:mod:`vprscale.deep.train.places`). They lie in the hidden
    folder ``.holdout/``, which curation skips, so they never become a class.

    Cameras are rendered by ``workers`` processes (each camera's images are a function of the
    seed and its number only, so the archive is the same for any number of workers); the log
    states the rendering throughput.

    Configuration (merged over :data:`DEFAULT_WEBCAM_CONF`): ``seed``, ``n_cameras``,
    ``images_per_camera``, ``image_size`` ``[width, height]``, ``months`` (``"YYYY-MM"``),
    ``black_fraction``, ``corrupt_fraction``, ``jpeg_quality``, ``holdout_cameras``,
    ``cameras_per_world`` (default 1: every camera its own world; k > 1: k consecutive cameras,
    training or held-out, stand in slots along one street, so a place must be told from the
    other places of its own world and not only from other worlds, as on a route; the held-out
    places then measure that too), ``camera_pose`` (:data:`CAMERA_POSES`: ``mounted``, the
    default, or ``street``, a vehicle's pose as on the routes), ``holdout_route_frames`` (0, or
    the frames of a held-out route, driven as the route benchmark drives) and ``holdout_routes``
    (how many such routes, each its own street; default 1): manifest ``holdout_route`` lists,
    per condition, the frames of every route in turn, ``route_frames`` per route.

    Layout written under ``out_dir``::

        {camera_id}/{YYYYMMDD_HHMMSS}.jpg   camera ids are zero-padded numbers, e.g. 00000017
        manifest.json                       written last: kind "synthetic_webcams", seed, and
                                            per camera its images sorted by time, each
                                            {file (relative to out_dir), timestamp (ISO 8601),
                                            condition, defect: null|black|truncated|garbage};
                                            with holdout_cameras, "holdout": per held-out
                                            camera [{file, condition}]; with
                                            cameras_per_world > 1, "worlds": per training
                                            camera its street's world seed
        .holdout/{camera_id}/{condition}.jpg
    """
    conf = resolve_webcam_conf(conf)
    out_dir = Path(out_dir)
    logger.info("synthetic webcam archive -> %s with config %s", out_dir, conf)
    seed, n_cameras, per_camera = conf["seed"], conf["n_cameras"], conf["images_per_camera"]
    rng = np.random.default_rng([seed, 2014])
    ids = sorted(int(i) for i in rng.choice(np.arange(1, 40000), n_cameras, replace=False))
    total = n_cameras * per_camera
    n_black = round(conf["black_fraction"] * total)
    n_corrupt = round(conf["corrupt_fraction"] * total)
    picked = rng.permutation(total)[: n_black + n_corrupt]
    defects: dict[int, str] = {int(i): "black" for i in picked[:n_black]}
    n_truncated = (n_corrupt + 1) // 2
    defects.update({int(i): "truncated" for i in picked[n_black : n_black + n_truncated]})
    defects.update({int(i): "garbage" for i in picked[n_black + n_truncated :]})
    holdout_ids = _holdout_ids(conf)
    clear_generated(out_dir, [f"{i:08d}" for i in ids], "cameras")
    shutil.rmtree(out_dir / HOLDOUT_DIR, ignore_errors=True)  # (after the manifest went)
    jobs = [
        (conf, k, numeric_id, _camera_defects(defects, k, per_camera), out_dir)
        for k, numeric_id in enumerate(ids)
    ]
    holdout_jobs = [(conf, k, numeric_id, out_dir) for k, numeric_id in enumerate(holdout_ids)]
    route_jobs = (
        [(conf, c, r, out_dir) for r in range(conf["holdout_routes"]) for c in HOLDOUT_CONDITIONS]
        if conf["holdout_route_frames"]
        else []
    )
    shutil.rmtree(out_dir / HOLDOUT_ROUTE_DIR, ignore_errors=True)
    t0 = time.perf_counter()
    cameras: dict[str, list[dict[str, Any]]] = {}
    holdout: dict[str, list[dict[str, Any]]] = {}
    with render_pool(workers, len(jobs) + len(holdout_jobs) + len(route_jobs)) as pool:
        for camera_id, entries in pool.map(_render_camera, jobs, chunksize=1):
            cameras[camera_id] = entries
            counts: dict[str, int] = {}
            for e in entries:
                key = e["defect"] or e["condition"]
                counts[key] = counts.get(key, 0) + 1
            logger.info(
                "camera %s: %d images (%s)",
                camera_id,
                per_camera,
                ", ".join(f"{key} {n}" for key, n in sorted(counts.items())),
            )
        for camera_id, entries in pool.map(_render_holdout_camera, holdout_jobs, chunksize=1):
            holdout[camera_id] = entries
        route = dict(pool.map(_render_holdout_route, route_jobs, chunksize=1))
    elapsed = time.perf_counter() - t0
    n_images = total + len(holdout_ids) * len(HOLDOUT_CONDITIONS)
    n_images += sum(len(files) for files in route.values())
    logger.info(
        "rendered %d images (%d cameras x %d, %d held-out cameras x %d) in %.1f s: %.1f images/s "
        "with %d workers",
        n_images,
        n_cameras,
        per_camera,
        len(holdout_ids),
        len(HOLDOUT_CONDITIONS),
        elapsed,
        n_images / max(elapsed, 1e-9),
        max(1, workers),
    )
    manifest = {"kind": "synthetic_webcams", "seed": seed, "cameras": cameras}
    if conf["cameras_per_world"] > 1:  # which cameras share a street (train.supcon.batch_by)
        manifest["worlds"] = {
            f"{numeric_id:08d}": _world_seed(conf, k, _camera_rng)
            for k, numeric_id in enumerate(ids)
        }
    if holdout:
        manifest["holdout"] = holdout
    if route:
        manifest["holdout_route"] = {
            "frame_spacing_m": HOLDOUT_ROUTE_SPACING_M,
            "route_frames": conf["holdout_route_frames"],
            "traverses": {
                c: [f for r in range(conf["holdout_routes"]) for f in route[c, r]]
                for c in HOLDOUT_CONDITIONS
            },
        }
    save_json(out_dir / "manifest.json", manifest)
    return manifest


def _camera_defects(defects: dict[int, str], k: int, per_camera: int) -> dict[int, str]:
    """The defects of camera ``k``'s captures, by capture number."""
    first = k * per_camera
    return {j: defects[first + j] for j in range(per_camera) if first + j in defects}


def _render_camera(job) -> tuple[str, list[dict[str, Any]]]:
    """Every capture of training camera ``k`` (a function of the conf and ``k`` only, so cameras
    render in any order and process)."""
    conf, k, numeric_id, defects, out_dir = job
    seed, per_camera = conf["seed"], conf["images_per_camera"]
    width, height = conf["image_size"]
    camera_id = f"{numeric_id:08d}"
    cam_rng = np.random.default_rng([seed, 2014, 1 + k])
    world, pose = _camera_world(cam_rng, width, _shared(conf, k, _camera_rng), conf["camera_pose"])
    snowy = bool(cam_rng.random() < conf["snowy_cameras"])
    entries: list[dict[str, Any]] = []
    for j, when in enumerate(_random_timestamps(cam_rng, conf["months"], per_camera)):
        image_rng = np.random.default_rng([seed, 2014, 1 + k, 1 + j])
        condition_name = condition_for_time(when, snowy, image_rng, conf)
        defect = defects.get(j)
        rel = f"{camera_id}/{when:%Y%m%d_%H%M%S}.jpg"
        if defect == "garbage":
            data = _garbage_bytes(image_rng)
        elif defect == "black":
            data = encode_jpeg(_black_frame(image_rng, width, height), conf["jpeg_quality"])
        else:
            image = _render_capture(world, pose, condition_name, image_rng, (width, height))
            data = encode_jpeg(image, conf["jpeg_quality"])
            if defect == "truncated":
                data = data[: int(len(data) * image_rng.uniform(0.3, 0.8))]
        _write_bytes(Path(out_dir) / rel, data)
        entries.append(
            {
                "file": rel,
                "timestamp": when.isoformat(),
                "condition": condition_name,
                "defect": defect,
            }
        )
    return camera_id, entries


def _holdout_ids(conf: dict[str, Any]) -> list[int]:
    """Camera ids of the held-out places: numbers above the training cameras' range (40000)."""
    n = conf["holdout_cameras"]
    rng = np.random.default_rng([conf["seed"], 2014, HOLDOUT_STREAM])
    return sorted(int(i) for i in rng.choice(np.arange(40000, 80000), n, replace=False))


def _holdout_rng(conf: dict[str, Any], k: int) -> np.random.Generator:
    return np.random.default_rng([conf["seed"], 2014, HOLDOUT_STREAM, 1 + k])


def _render_holdout_camera(job) -> tuple[str, list[dict[str, Any]]]:
    """One held-out place: the same fixed camera captured once in each of
    :data:`HOLDOUT_CONDITIONS` (the first, day, is the reference)."""
    conf, k, numeric_id, out_dir = job
    width, height = conf["image_size"]
    camera_id = f"{numeric_id:08d}"
    world, pose = _camera_world(
        _holdout_rng(conf, k), width, _shared(conf, k, _holdout_rng), conf["camera_pose"]
    )
    entries = []
    for j, condition_name in enumerate(HOLDOUT_CONDITIONS):
        image_rng = np.random.default_rng([conf["seed"], 2014, HOLDOUT_STREAM, 1 + k, 1 + j])
        image = _render_capture(world, pose, condition_name, image_rng, (width, height))
        rel = f"{HOLDOUT_DIR}/{camera_id}/{condition_name}.jpg"
        _write_bytes(Path(out_dir) / rel, encode_jpeg(image, conf["jpeg_quality"]))
        entries.append({"file": rel, "condition": condition_name})
    return camera_id, entries


def _camera_rng(conf: dict[str, Any], k: int) -> np.random.Generator:
    return np.random.default_rng([conf["seed"], 2014, 1 + k])


def _shared(conf: dict[str, Any], k: int, rng_of) -> tuple[int, int, int] | None:
    """``(world seed, slot, cameras per world)`` of camera ``k`` when cameras share worlds: the
    world of group ``k // cameras_per_world`` is the one its first camera drew."""
    per_world = conf["cameras_per_world"]
    if per_world == 1:
        return None
    first = k - k % per_world
    return _world_draws(rng_of(conf, first))[1], k % per_world, per_world


def _world_seed(conf: dict[str, Any], k: int, rng_of) -> int:
    shared = _shared(conf, k, rng_of)
    return shared[0] if shared else _world_draws(rng_of(conf, k))[1]


def holdout_route_seed(conf: dict[str, Any], route: int = 0) -> int:
    """The world seed of held-out route ``route`` (>= :data:`WORLD_SEED_OFFSET`, so no route
    benchmark's); route r > 0 draws from the stream ``HOLDOUT_ROUTE_STREAM + r``."""
    rng = np.random.default_rng([conf["seed"], 2014, HOLDOUT_ROUTE_STREAM + route])
    return WORLD_SEED_OFFSET + int(rng.integers(2**31))


def _render_holdout_route(job) -> tuple[tuple[str, int], list[str]]:
    """One condition of held-out route ``route``: ``holdout_route_frames`` frames 3 m apart,
    JPEG, named by their index in the condition's traverse of all routes (route r's frame i is
    number ``r * holdout_route_frames + i``)."""
    from vprscale.synthetic.routes import stable_key, traverse_frames

    conf, condition_name, route, out_dir = job
    n = conf["holdout_route_frames"]
    world = World.generate(holdout_route_seed(conf, route), n * HOLDOUT_ROUTE_SPACING_M)
    key = [conf["seed"], 2014, HOLDOUT_ROUTE_STREAM + route, stable_key(condition_name)]
    size = tuple(conf["image_size"])
    files = []
    for i, _, image in traverse_frames(
        world, condition_name, n, HOLDOUT_ROUTE_SPACING_M, 0.0, key, size
    ):
        rel = f"{HOLDOUT_ROUTE_DIR}/{condition_name}/{route * n + i:05d}.jpg"
        _write_bytes(Path(out_dir) / rel, encode_jpeg(image, conf["jpeg_quality"]))
        files.append(rel)
    return (condition_name, route), files


def camera_world_seeds(conf: dict[str, Any] | None) -> list[int]:
    """The seed of every camera's world, in camera order (all >= :data:`WORLD_SEED_OFFSET`);
    with ``cameras_per_world`` k, each seed k times in a row."""
    conf = resolve_webcam_conf(conf)
    return [_world_seed(conf, k, _camera_rng) for k in range(conf["n_cameras"])]


def holdout_world_seeds(conf: dict[str, Any] | None) -> list[int]:
    """The seed of every held-out camera's world, in held-out camera order."""
    conf = resolve_webcam_conf(conf)
    return [_world_seed(conf, k, _holdout_rng) for k in range(conf["holdout_cameras"])]


def generate_webcams(
    conf: dict, inputs: dict, output: str | Path, threads: int = 1
) -> dict[str, Any]:
    """Rule ``generate_webcams``: :func:`generate_webcam_archive` of the archive's ``generate``
    conf into the folder of ``output`` (its ``manifest.json``, written last)."""
    return generate_webcam_archive(conf, Path(output).parent, workers=threads)
