"""Formula-driven pre-training data: FractalDB-style classes of iterated-function-system fractals.

Offline there are no ImageNet weights, so a CaffeNet-architecture network is pre-trained on
images made without natural images (Kataoka et al., "Pre-training without Natural Images",
ACCV 2020 / IJCV 2022). Each class is one iterated function system (IFS): 2-8 random affine
maps ``(x, y) -> (a x + b y + e, c x + d y + f)`` with ``a .. f`` uniform in [-1, 1], drawn by
the chaos game with map probabilities proportional to ``|det| = |a d - b c|``, and kept only
if its point cloud fills enough of the image (the *filling rate*). The instances of a class are
the same IFS with one parameter (``a`` .. ``f``, the same one in every map) scaled by a factor
near 1 (FractalDB's "weight" variation), one of the four flips, and 3x3 random-patch points.

The store is a curated store (:mod:`vprscale.deep.store`, written by its
:func:`~vprscale.deep.store.write_store`, ``store.json`` last), so training reads it as it reads a
curated webcam archive. :func:`generate_fractals` is the rule's entry point.
"""

from __future__ import annotations

import colorsys
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vprscale.deep.store import IMAGES_DIR, STORE_KIND, StoreItem, clear_store, write_store
from vprscale.defaults import as_float, as_int, merge_defaults
from vprscale.io import atomic_path, encode_jpeg, save_json
from vprscale.log import logger

DEFAULT_FRACTAL_CONF: dict[str, Any] = {
    "seed": 0,
    "n_classes": 32,
    "images_per_class": 40,
    "val_per_class": 4,
    "size": 256,
    "n_points": 100_000,
    "n_maps": [2, 8],
    "min_fill": 0.6,
    "fill_grid": 32,
    "weight_range": [0.8, 1.2],
    "flip": True,
    "colour": "grey",
    "jpeg_quality": 90,
}
COLOURS = ("grey", "random")
PARAMETER_NAMES = "abcdef"
IFS_FILE = "ifs.json"
FILL_POINTS = 20_000
MAX_CANDIDATES = 5000
MAX_INSTANCE_TRIES = 4
N_WALKERS = 1024
BURN_IN_STEPS = 32
MAX_COORDINATE = 1e10
SUPERSAMPLE = 2
PAD_FRACTION = 6 / 512
_CLASS_STREAM, _INSTANCE_STREAM = 1, 2


@dataclass(frozen=True, eq=False)
class IFS:
    """An iterated function system: ``maps`` (n, 6) rows ``a b c d e f``, ``probabilities`` (n,).

    Map ``j`` sends ``(x, y)`` to ``(a x + b y + e, c x + d y + f)``; the chaos game picks it with
    probability ``probabilities[j]``.
    """

    maps: np.ndarray
    probabilities: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return {
            "maps": self.maps.tolist(),
            "probabilities": self.probabilities.tolist(),
        }

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> IFS:
        return cls(
            np.asarray(obj["maps"], dtype=np.float64),
            np.asarray(obj["probabilities"], dtype=np.float64),
        )


def merge_fractal_conf(conf: dict[str, Any] | None) -> dict[str, Any]:
    """Merge ``conf`` over :data:`DEFAULT_FRACTAL_CONF` and validate it.

    Raises ``ValueError`` naming any unknown key or the key of a bad value.
    """
    resolved = merge_defaults(DEFAULT_FRACTAL_CONF, conf, "fractal store")
    resolved["seed"] = as_int(resolved["seed"], "seed", minimum=0)
    resolved["n_classes"] = as_int(resolved["n_classes"], "n_classes", minimum=1)
    resolved["images_per_class"] = as_int(
        resolved["images_per_class"], "images_per_class", minimum=1
    )
    resolved["val_per_class"] = as_int(resolved["val_per_class"], "val_per_class", minimum=0)
    resolved["size"] = as_int(resolved["size"], "size", minimum=16)
    resolved["n_points"] = as_int(resolved["n_points"], "n_points", minimum=1000)
    resolved["fill_grid"] = as_int(resolved["fill_grid"], "fill_grid", minimum=4)
    resolved["jpeg_quality"] = as_int(resolved["jpeg_quality"], "jpeg_quality", minimum=1)
    if resolved["jpeg_quality"] > 100:
        raise ValueError(f"jpeg_quality must lie in [1, 100], got {resolved['jpeg_quality']}")
    resolved["min_fill"] = as_float(resolved["min_fill"], "min_fill")
    if not 0.0 < resolved["min_fill"] <= 1.0:
        raise ValueError(f"min_fill must lie in (0, 1], got {resolved['min_fill']}")
    lo, hi = _pair(resolved["n_maps"], "n_maps")
    resolved["n_maps"] = [as_int(lo, "n_maps[0]", minimum=2), as_int(hi, "n_maps[1]")]
    if resolved["n_maps"][1] < resolved["n_maps"][0]:
        raise ValueError(f"n_maps must be [min, max] with min <= max, got {resolved['n_maps']}")
    lo, hi = _pair(resolved["weight_range"], "weight_range")
    resolved["weight_range"] = [as_float(lo, "weight_range[0]"), as_float(hi, "weight_range[1]")]
    if not 0.0 < resolved["weight_range"][0] <= resolved["weight_range"][1]:
        raise ValueError(
            f"weight_range must be [low, high] with 0 < low <= high, got {resolved['weight_range']}"
        )
    if not isinstance(resolved["flip"], bool):
        raise ValueError(f"flip must be true or false, got {resolved['flip']!r}")
    if resolved["colour"] not in COLOURS:
        raise ValueError(f"colour must be one of {', '.join(COLOURS)}, got {resolved['colour']!r}")
    return resolved


def _pair(value: Any, key: str) -> tuple[Any, Any]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ValueError(f"{key} must be a pair [low, high], got {value!r}")
    return value[0], value[1]


def random_ifs(rng: np.random.Generator, n_maps: tuple[int, int] | list[int]) -> IFS:
    """A random IFS of ``n_maps[0] .. n_maps[1]`` maps, parameters uniform in [-1, 1].

    Probabilities are proportional to ``|det|`` of each map's linear part (FractalDB).
    """
    n = int(rng.integers(n_maps[0], n_maps[1] + 1))
    maps = rng.uniform(-1.0, 1.0, (n, 6))
    det = np.abs(maps[:, 0] * maps[:, 3] - maps[:, 1] * maps[:, 2])
    total = det.sum()
    probabilities = det / total if total > 0 else np.full(n, 1.0 / n)
    return IFS(maps, probabilities)


def chaos_game(ifs: IFS, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """``n_points`` points of the attractor of ``ifs`` by the chaos game, shape (2, n_points).

    Row 0 holds x, row 1 y. Vectorised over ``N_WALKERS`` independent walkers that start
    uniform in [-1, 1]^2 and take ``BURN_IN_STEPS`` unrecorded steps first (so the cloud holds
    no transient). Points of a divergent system come back non-finite or huge;
    :func:`filling_rate` scores them 0.
    """
    walkers = min(N_WALKERS, n_points)
    steps = -(-n_points // walkers)
    cumulative = np.cumsum(ifs.probabilities)
    cumulative /= cumulative[-1]
    draws = rng.random((BURN_IN_STEPS + steps, walkers))
    choice = np.zeros(draws.shape, dtype=np.intp)  # j: cumulative[j - 1] <= draw < cumulative[j]
    for bound in cumulative[:-1]:  # a few maps: several times faster than searchsorted
        choice += draws >= bound
    a, b, c, d, e, f = ifs.maps.T
    x, y = rng.uniform(-1.0, 1.0, walkers), rng.uniform(-1.0, 1.0, walkers)
    out = np.empty((2, steps, walkers))
    with np.errstate(all="ignore"):
        for step in range(BURN_IN_STEPS + steps):
            j = choice[step]
            x, y = a[j] * x + b[j] * y + e[j], c[j] * x + d[j] * y + f[j]
            if step >= BURN_IN_STEPS:
                out[0, step - BURN_IN_STEPS] = x
                out[1, step - BURN_IN_STEPS] = y
    return out.reshape(2, -1)[:, :n_points]


def normalise_points(points: np.ndarray) -> np.ndarray | None:
    """``points`` (2, n) scaled to [0, 1] per axis (FractalDB stretches x and y separately).

    ``None`` for a degenerate cloud: non-finite or huge coordinates (a divergent IFS; NaN
    fails every comparison), or an extent of (numerically) zero along an axis.
    """
    if points.size == 0:
        return None
    unit = np.empty_like(points)
    for axis in range(2):
        row = points[axis]
        lo, hi = float(row.min()), float(row.max())
        if not -MAX_COORDINATE <= lo <= hi <= MAX_COORDINATE:
            return None
        span = hi - lo
        if span <= 1e-9 * max(1.0, abs(lo), abs(hi)):
            return None
        np.subtract(row, lo, out=unit[axis])
        unit[axis] /= span
    return unit


def filling_rate(points: np.ndarray, grid: int) -> float:
    """Fraction of the ``grid`` x ``grid`` cells of the cloud's bounding box that hold a point.

    FractalDB's filling rate (pixels of the rendered fractal over all pixels), measured on a
    coarse grid so that it depends on the shape of the attractor, not on the image size (for
    one that does not depend on the number of points either, see :func:`ifs_filling_rate`).
    0 for a degenerate cloud (see :func:`normalise_points`).
    """
    unit = normalise_points(points)
    return 0.0 if unit is None else _unit_filling_rate(unit, grid)


def _unit_filling_rate(unit: np.ndarray, grid: int) -> float:
    cells = np.minimum((unit * grid).astype(np.int64), grid - 1)
    occupied = np.zeros(grid * grid, dtype=bool)
    occupied[cells[1] * grid + cells[0]] = True
    return float(occupied.mean())


def render_points(
    points: np.ndarray,
    size: int,
    rng: np.random.Generator,
    colour: tuple[int, int, int] = (255, 255, 255),
    flip: int = 0,
) -> np.ndarray:
    """An RGB uint8 ``size`` x ``size`` image of ``points`` (2, n) on black.

    The cloud is stretched to the image less a margin (6/512 of the side, as FractalDB), with y
    up; each point is a random non-empty 3x3 binary patch (FractalDB's ``patch`` drawing) at
    twice the resolution, area-averaged down to ``size``, then tinted with ``colour``. ``flip``:
    0 none, 1 top-bottom, 2 left-right, 3 both.
    """
    unit = normalise_points(points)
    if unit is None:
        raise ValueError("cannot render a degenerate point cloud (divergent or flat IFS)")
    return _render_unit(unit, size, rng, colour, flip)


def _render_unit(
    unit: np.ndarray,
    size: int,
    rng: np.random.Generator,
    colour: tuple[int, int, int],
    flip: int,
) -> np.ndarray:
    side = SUPERSAMPLE * size
    pad = max(2, round(side * PAD_FRACTION))
    extent = side - 1 - 2 * pad
    xs = (unit[0] * extent + (pad + 0.5)).astype(np.intp)
    ys = ((1.0 - unit[1]) * extent + (pad + 0.5)).astype(np.intp)
    base = ys * side + xs
    masks = rng.integers(1, 512, len(base), dtype=np.uint16)
    canvas = np.zeros(side * side, dtype=np.uint8)
    for bit in range(9):  # flatnonzero + take: much faster than boolean indexing here
        dy, dx = divmod(bit, 3)
        drawn = np.flatnonzero(((masks >> bit) & 1).astype(bool))
        canvas[base.take(drawn) + ((dy - 1) * side + (dx - 1))] = 255
    grey = cv2.resize(canvas.reshape(side, side), (size, size), interpolation=cv2.INTER_AREA)
    if flip & 1:
        grey = grey[::-1]
    if flip & 2:
        grey = grey[:, ::-1]
    tint = np.asarray(colour, dtype=np.uint16)
    image = (grey[:, :, None].astype(np.uint16) * tint + 127) // 255
    return np.ascontiguousarray(image.astype(np.uint8))


@dataclass(frozen=True, eq=False)
class FractalClass:
    """A class of the store: its IFS, its filling rate and how many candidates were tried."""

    ifs: IFS
    fill: float
    candidates: int


def ifs_filling_rate(ifs: IFS, grid: int, rng: np.random.Generator) -> float:
    """The filling rate of ``ifs``: :func:`filling_rate` of a ``FILL_POINTS``-point cloud.

    A fixed number of points, so that which IFS pass depends neither on ``n_points`` (a small
    cloud misses thin regions; a large one reaches further outliers, which widen the bounding
    box) nor on ``size``; and a cheap test, run before an image's full cloud is drawn.
    """
    return filling_rate(chaos_game(ifs, FILL_POINTS, rng), grid)


def search_class(conf: dict[str, Any], class_index: int) -> FractalClass:
    """Class ``class_index``: the first random IFS whose filling rate reaches ``min_fill``.

    Candidates come from their own stream of ``seed`` and ``class_index``, so a class does not
    depend on how many classes there are, nor (the rate being measured on ``FILL_POINTS``
    points) on ``n_points`` or ``size``. Raises ``ValueError`` naming ``min_fill`` when none of
    ``MAX_CANDIDATES`` passes.
    """
    rng = np.random.default_rng([conf["seed"], _CLASS_STREAM, class_index])
    grid, min_fill = conf["fill_grid"], conf["min_fill"]
    for tried in range(1, MAX_CANDIDATES + 1):
        ifs = random_ifs(rng, conf["n_maps"])
        fill = ifs_filling_rate(ifs, grid, rng)
        if fill >= min_fill:
            return FractalClass(ifs, fill, tried)
    raise ValueError(
        f"no IFS of {conf['n_maps']} maps reached min_fill {min_fill} on a {grid}x{grid} grid "
        f"in {MAX_CANDIDATES} tries: lower min_fill"
    )


def perturb(ifs: IFS, parameter: int, weight: float) -> IFS:
    """``ifs`` with parameter ``parameter`` (0..5 = a..f) of every map scaled by ``weight``.

    FractalDB's "weight" variation; the probabilities stay those of the class.
    """
    maps = ifs.maps.copy()
    maps[:, parameter] *= weight
    return IFS(maps, ifs.probabilities)


def _instance_colour(conf: dict[str, Any], rng: np.random.Generator) -> tuple[int, int, int]:
    if conf["colour"] == "grey":
        return (255, 255, 255)
    hue, saturation = rng.uniform(0.0, 1.0), rng.uniform(0.5, 1.0)
    red, green, blue = colorsys.hsv_to_rgb(hue, saturation, 1.0)
    return (round(255 * red), round(255 * green), round(255 * blue))


def render_instance(
    conf: dict[str, Any], fractal: FractalClass, class_index: int, instance: int
) -> tuple[np.ndarray, dict[str, Any]]:
    """Image ``instance`` of class ``class_index`` and what made it.

    Draws a parameter and a weight in ``weight_range`` until the perturbed IFS still fills
    ``min_fill`` (at most ``MAX_INSTANCE_TRIES`` draws; then the class's own IFS, weight 1),
    renders ``n_points`` of it, and draws a flip (when ``flip``), a colour and the points'
    patches, all from the instance's own stream of ``seed``: instances render independently
    (in any order, on any thread) and identically every time.
    """
    rng = np.random.default_rng([conf["seed"], _INSTANCE_STREAM, class_index, instance])
    low, high = conf["weight_range"]
    parameter, weight, fill, unit = 0, 1.0, fractal.fill, None
    for _ in range(MAX_INSTANCE_TRIES):
        drawn_parameter, drawn_weight = int(rng.integers(6)), float(rng.uniform(low, high))
        ifs = perturb(fractal.ifs, drawn_parameter, drawn_weight)
        drawn_fill = ifs_filling_rate(ifs, conf["fill_grid"], rng)
        if drawn_fill >= conf["min_fill"]:
            unit = normalise_points(chaos_game(ifs, conf["n_points"], rng))
            if unit is not None:
                parameter, weight, fill = drawn_parameter, drawn_weight, drawn_fill
                break
    if unit is None:  # no perturbation kept the fill: the class's own IFS, which passed
        unit = normalise_points(chaos_game(fractal.ifs, conf["n_points"], rng))
        if unit is None:
            raise ValueError(f"class {class_index}: the IFS diverged on a new cloud")
    flip = int(rng.integers(4)) if conf["flip"] else 0
    colour = _instance_colour(conf, rng)
    image = _render_unit(unit, conf["size"], rng, colour, flip)
    record = {
        "parameter": PARAMETER_NAMES[parameter],
        "weight": weight,
        "flip": flip,
        "colour": list(colour),
        "fill": fill,
    }
    return image, record


def generate_fractal_store(
    conf: dict[str, Any], out_dir: str | Path, num_workers: int | None = None
) -> dict[str, Any]:
    """Generate a FractalDB-style curated store under ``out_dir``; return its ``store.json``.

    Class ``k`` (named ``fractal_{k:04d}``) is the first random IFS of its own seeded stream
    whose chaos-game cloud of ``FILL_POINTS`` points fills at least ``min_fill`` of a
    ``fill_grid`` x ``fill_grid`` grid over its bounding box (:func:`search_class`). Its
    ``images_per_class + val_per_class`` instances (:func:`render_instance`) are
    ``n_points``-point renderings of the IFS with one parameter scaled by a weight in
    ``weight_range`` (the perturbed IFS passing ``min_fill`` too; weight 1 where no draw did),
    a random flip (``flip``) and grey or random colour (``colour``) on black; the last
    ``val_per_class`` of each class are the val split. Image density goes with
    ``n_points / size**2``: the default, 100,000 points drawn at 512 x 512 and averaged down
    to 256, is FractalDB's 100,000 points on 512 x 512 (its training crops 224 of them).

    ``conf``, merged over :data:`DEFAULT_FRACTAL_CONF` by :func:`merge_fractal_conf`: ``seed``,
    ``n_classes``, ``images_per_class`` (train), ``val_per_class``, ``size`` (side in pixels),
    ``n_points``, ``n_maps`` ``[min, max]``, ``min_fill``, ``fill_grid``, ``weight_range``
    ``[low, high]``, ``flip``, ``colour`` (``grey`` | ``random``), ``jpeg_quality``.
    ``num_workers`` (threads rendering and encoding; default: the CPU count) is a runtime
    setting: any value gives the same bytes.

    An earlier store in ``out_dir`` (``store.json`` first, the tables, ``images/``) is removed
    before anything is written. Layout (the curated-store format)::

        images/<class>/<i:04d>.jpg   RGB JPEG, size x size
        manifest.csv                 image (relative to out_dir), camera (class name),
                                     class_index, split (train|val), source
                                     (ifs:<class>:<i:04d>), timestamp (empty)
        classes.csv                  class_index, camera, n_train, n_val
        ifs.json                     per class its IFS (maps a b c d e f, probabilities), filling
                                     rate and candidates tried, and per instance its parameter,
                                     weight, flip, colour and filling rate
        store.json                   written last: kind "curated", source "fractal", size,
                                     n_classes, n_train, n_val and the resolved conf
    """
    out_dir = Path(out_dir)
    workers = max(1, num_workers if num_workers is not None else (os.cpu_count() or 1))
    logger.info("fractal store -> %s with config %s (%d worker threads)", out_dir, conf, workers)
    start = time.perf_counter()
    clear_store(out_dir, also=(IFS_FILE,))
    n_train, n_val = conf["images_per_class"], conf["val_per_class"]
    per_class = n_train + n_val
    items: list[StoreItem] = []
    classes: list[dict[str, Any]] = []

    pool = ThreadPoolExecutor(max_workers=workers)
    try:
        # the next class is searched while this one's images render (two clouds in memory)
        searching = pool.submit(search_class, conf, 0)
        for k in range(conf["n_classes"]):
            class_start = time.perf_counter()
            name = f"fractal_{k:04d}"
            fractal = searching.result()
            if k + 1 < conf["n_classes"]:
                searching = pool.submit(search_class, conf, k + 1)

            def write(i: int, fractal=fractal, k=k, name=name) -> dict[str, Any]:
                image, record = render_instance(conf, fractal, k, i)
                with atomic_path(out_dir / IMAGES_DIR / name / f"{i:04d}.jpg") as tmp:
                    tmp.write_bytes(encode_jpeg(image, conf["jpeg_quality"]))
                return record

            instances = list(pool.map(write, range(per_class)))
            for i, record in enumerate(instances):
                split = "train" if i < n_train else "val"
                record.update(index=i, split=split)
                image = f"{IMAGES_DIR}/{name}/{i:04d}.jpg"
                items.append(StoreItem(image, name, k, split, f"ifs:{name}:{i:04d}", ""))
            classes.append(
                {
                    "class_index": k,
                    "camera": name,
                    **fractal.ifs.to_json(),
                    "fill": fractal.fill,
                    "candidates": fractal.candidates,
                    "instances": instances,
                }
            )
            n_perturbed = sum(record["weight"] != 1.0 for record in instances)
            logger.info(
                "class %s: %d maps, fill %.3f (%d candidates), %d images, %d perturbed (%.2f s)",
                name,
                len(fractal.ifs.maps),
                fractal.fill,
                fractal.candidates,
                per_class,
                n_perturbed,
                time.perf_counter() - class_start,
            )
    finally:
        pool.shutdown(wait=True, cancel_futures=True)

    save_json(
        out_dir / IFS_FILE,
        {
            "map": "(x, y) -> (a x + b y + e, c x + d y + f); maps rows are [a, b, c, d, e, f]",
            "fill_grid": conf["fill_grid"],
            "min_fill": conf["min_fill"],
            "classes": classes,
        },
    )
    store = {
        "kind": STORE_KIND,
        "source": "fractal",
        "size": conf["size"],
        "n_classes": conf["n_classes"],
        "n_train": n_train * conf["n_classes"],
        "n_val": n_val * conf["n_classes"],
        "conf": conf,
    }
    store = write_store(out_dir, items, store)  # manifest.csv, classes.csv, store.json last
    logger.info(
        "fractal store: %d classes, %d train + %d val images (%.1f s)",
        conf["n_classes"],
        store["n_train"],
        store["n_val"],
        time.perf_counter() - start,
    )
    return store


def generate_fractals(
    conf: dict[str, Any], inputs: dict, output: str, threads: int = 1
) -> dict[str, Any]:
    """Rule ``generate_fractals``: the fractal store that ``output`` names.

    ``conf``: the store's ``fractals.<f>.generate`` merged by :func:`merge_fractal_conf` (every
    key of :data:`DEFAULT_FRACTAL_CONF`). ``inputs``: none. ``output``:
    ``resources/fractals/<f>/store.json``; the store is its folder. ``threads`` rendering threads.
    """
    return generate_fractal_store(conf, Path(output).parent, num_workers=threads)
