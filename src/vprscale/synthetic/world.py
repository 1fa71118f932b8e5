"""Procedural street world and a fast 2.5D renderer for the synthetic benchmarks.

The world is laid out in *route coordinates*: ``s`` is the distance along the road centre line
(metres), ``d`` the lateral offset to the right of it (metres) and ``y`` the height above the
ground (metres). Objects stand on both sides of a four-lane road: buildings (flat-roofed city
blocks or pitched-roof houses, with window grids, shop fronts and cornices), trees, lamp posts,
and, per capture, transient cars and pedestrians. Far away a two-layer range of hills closes the
view; its silhouette is fixed in world azimuth, so it scrolls slowly as the road bends.

This module lays the world out (:class:`World`) and draws each capture's transients
(:class:`Variation`); :mod:`vprscale.synthetic.conditions` holds the conditions and
:mod:`vprscale.synthetic.render` the camera and renderer.

A frame is rendered with a pinhole camera looking down the road: ``u = cx + f x / z``,
``v = v_horizon - f (y - h) / z``, where ``z`` is the distance ahead and ``x`` the lateral offset
from the camera (with a small quadratic term for the road's curvature). The ground is shaded
per pixel; everything else is painted far to near with OpenCV polygons and circles into a float
radiance image and a depth image. Conditions (:data:`CONDITIONS`) then change the palette at draw
time (ambient light, lit windows, snow) and the image afterwards (distance fog, glows, rain
streaks, exposure, sensor noise).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from vprscale.synthetic.conditions import Color, Condition

ROAD_HALF_WIDTH_M = 6.0
KERB_M = 0.2
SIDEWALK_OUTER_M = 9.0
LAMP_LATERAL_M = 6.7
PARKING_LATERAL_M = 4.6
ROUTE_CAMERA_HEIGHT_M = 1.6
Z_NEAR_M = 1.0
Z_FAR_M = 160.0
SHIFT = 4
SCALE = float(1 << SHIFT)
_MAX_BUILDING_LENGTH_M = 26.0
_GRID_STEP_M = 0.5
VERGE_BLOCK_M = 12.0
ROAD_PATCH_M = 15.0
CLOUD_ELEVATION_MAX = 0.7
HILL_SAMPLES = 4096
_CLOUD_SHAPE = (96, 768)
MAX_GLOW_FRACTION = 0.04


# --------------------------------------------------------------------------------------------
# Static world
# --------------------------------------------------------------------------------------------

WALL_PALETTE: tuple[Color, ...] = (
    (0.62, 0.3, 0.22),  # red brick
    (0.78, 0.7, 0.55),  # sandstone
    (0.86, 0.85, 0.8),  # white render
    (0.5, 0.5, 0.52),  # concrete
    (0.35, 0.42, 0.55),  # blue cladding
    (0.72, 0.55, 0.35),  # ochre
    (0.3, 0.3, 0.32),  # dark stone
    (0.55, 0.62, 0.5),  # sage
    (0.85, 0.75, 0.7),  # pink render
)
ROOF_PALETTE: tuple[Color, ...] = (
    (0.45, 0.18, 0.12),
    (0.25, 0.25, 0.28),
    (0.4, 0.3, 0.22),
    (0.2, 0.28, 0.3),
)
PAINT_PALETTE: tuple[Color, ...] = (  # car bodies and shop awnings
    (0.92, 0.92, 0.92),
    (0.08, 0.08, 0.09),
    (0.62, 0.63, 0.66),
    (0.7, 0.1, 0.08),
    (0.12, 0.2, 0.5),
    (0.12, 0.3, 0.18),
    (0.9, 0.75, 0.1),
)
SNOW: Color = (0.93, 0.94, 0.96)


@dataclass(frozen=True)
class Building:
    """A box beside the road: facade at lateral ``side * setback`` from ``s0`` to ``s1``."""

    index: int
    side: int
    s0: float
    s1: float
    setback: float
    depth: float
    height: float
    wall: Color
    window: Color
    floor_height: float
    bay_width: float
    window_width: float
    window_height: float
    roof_height: float
    roof: Color
    cornice: Color | None
    shop: Color | None


@dataclass(frozen=True)
class Tree:
    """A deciduous (round crown) or conifer tree standing at ``(s, d)``."""

    s: float
    d: float
    conifer: bool
    trunk_height: float
    crown_radius: float
    crown: Color
    branches: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Lamp:
    """A street lamp on the sidewalk at ``(s, side * LAMP_LATERAL_M)``."""

    s: float
    side: int
    height: float


@dataclass(frozen=True)
class Hills:
    """Two hill silhouettes as elevation angles (radians) sampled over world azimuth."""

    far: np.ndarray
    near: np.ndarray
    far_color: Color
    near_color: Color


def _smooth_periodic(rng: np.random.Generator, n_terms: int, amplitude: float) -> np.ndarray:
    """A random smooth periodic profile in ``[0, amplitude]`` at ``HILL_SAMPLES`` azimuths."""
    az = np.linspace(0.0, 2.0 * np.pi, HILL_SAMPLES, endpoint=False)
    profile = np.zeros_like(az)
    for k in range(1, n_terms + 1):
        weight = rng.uniform(0.4, 1.0) / k**0.9
        profile += weight * np.sin(k * az + rng.uniform(0, 2 * np.pi))
    profile = (profile - profile.min()) / (profile.max() - profile.min())
    return (amplitude * profile).astype(np.float32)


@dataclass
class World:
    """A static procedural street: zones of city blocks, houses and parks along a bending road.

    Objects are generated left to right along ``s`` with one random stream per object class and
    side, so a longer world starts with exactly the objects of a shorter one with the same seed.
    """

    seed: int
    s_min: float
    s_max: float
    buildings: list[Building]
    trees: list[Tree]
    lamps: list[Lamp]
    hills: Hills
    verge: dict[int, np.ndarray]
    road_patches: np.ndarray
    zones: list[tuple[float, float, str]]
    _grid_s: np.ndarray = field(repr=False)
    _grid_heading: np.ndarray = field(repr=False)
    _grid_curvature: np.ndarray = field(repr=False)
    _grid_xy: np.ndarray = field(repr=False)
    _building_s0: list[float] = field(init=False, repr=False)
    _tree_s: list[float] = field(init=False, repr=False)
    _lamp_s: list[float] = field(init=False, repr=False)
    _zone_starts: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._zone_starts = [zone[0] for zone in self.zones]
        self._building_s0 = [b.s0 for b in self.buildings]
        self._tree_s = [t.s for t in self.trees]
        self._lamp_s = [lamp.s for lamp in self.lamps]

    @classmethod
    def generate(cls, seed: int, length_m: float) -> World:
        """Build the world for a route of ``length_m`` metres starting at ``s = 0``."""
        s_min, s_max = -30.0, float(length_m) + Z_FAR_M + 30.0

        def stream(*key: int) -> np.random.Generator:
            return np.random.default_rng([seed, 7919, *key])

        zones = _generate_zones(stream(1), s_min, s_max)
        buildings: list[Building] = []
        trees: list[Tree] = []
        lamps: list[Lamp] = []
        for side_key, side in ((0, 1), (1, -1)):
            buildings += _generate_buildings(stream(2, side_key), zones, side, side_key)
            trees += _generate_trees(stream(3, side_key), zones, side)
            lamps += _generate_lamps(stream(4, side_key), zones, side)
        buildings.sort(key=lambda b: b.s0)
        trees.sort(key=lambda t: t.s)
        lamps.sort(key=lambda lamp: lamp.s)

        rng = stream(5)
        hills = Hills(
            far=_smooth_periodic(rng, 40, rng.uniform(0.05, 0.12)) + 0.01,
            near=_smooth_periodic(rng, 60, rng.uniform(0.03, 0.07)),
            far_color=(0.45, 0.52, 0.6),
            near_color=tuple(float(c) for c in rng.uniform([0.22, 0.3, 0.18], [0.32, 0.4, 0.25])),
        )
        n_blocks = int(math.ceil((s_max - s_min) / VERGE_BLOCK_M)) + 1
        verge = {
            side: _generate_verge(stream(6, side_key), zones, s_min, n_blocks)
            for side_key, side in ((0, 1), (1, -1))
        }
        n_patches = int(math.ceil((s_max - s_min) / ROAD_PATCH_M)) + 1
        road_patches = stream(7).uniform(0.85, 1.15, n_patches).astype(np.float32)

        grid_s = np.arange(s_min, s_max + _GRID_STEP_M, _GRID_STEP_M)
        heading = _heading_profile(stream(8), grid_s)
        steps = np.stack([np.cos(heading), np.sin(heading)], axis=1) * _GRID_STEP_M
        xy = np.concatenate([[[0.0, 0.0]], np.cumsum((steps[1:] + steps[:-1]) / 2, axis=0)])
        xy -= xy[np.searchsorted(grid_s, 0.0)]
        return cls(
            seed=seed,
            s_min=s_min,
            s_max=s_max,
            buildings=buildings,
            trees=trees,
            lamps=lamps,
            hills=hills,
            verge=verge,
            road_patches=road_patches,
            zones=zones,
            _grid_s=grid_s,
            _grid_heading=heading,
            _grid_curvature=np.gradient(heading, grid_s),
            _grid_xy=xy,
        )

    def heading(self, s: float) -> float:
        """Road heading at ``s``: radians counter-clockwise from the world x axis."""
        return float(np.interp(s, self._grid_s, self._grid_heading))

    def curvature(self, s: float) -> float:
        """Signed curvature (1/m) at ``s``; positive when the road turns left."""
        return float(np.interp(s, self._grid_s, self._grid_curvature))

    def position(self, s: float, lateral: float) -> tuple[float, float]:
        """World ``(x, y)`` (m) of the point ``lateral`` metres right of the centre at ``s``."""
        x = float(np.interp(s, self._grid_s, self._grid_xy[:, 0]))
        y = float(np.interp(s, self._grid_s, self._grid_xy[:, 1]))
        phi = self.heading(s)
        return x + lateral * math.sin(phi), y - lateral * math.cos(phi)

    def zone_at(self, s: float) -> str:
        """Zone type (``city``, ``suburb`` or ``park``) at ``s``."""
        i = bisect.bisect_right(self._zone_starts, s) - 1
        return self.zones[max(0, i)][2]

    def buildings_between(self, s_lo: float, s_hi: float) -> list[Building]:
        """Buildings whose near end lies in ``[s_lo - max length, s_hi)``."""
        lo = bisect.bisect_left(self._building_s0, s_lo - _MAX_BUILDING_LENGTH_M)
        hi = bisect.bisect_left(self._building_s0, s_hi)
        return [b for b in self.buildings[lo:hi] if b.s1 > s_lo]

    def trees_between(self, s_lo: float, s_hi: float) -> list[Tree]:
        """Trees with ``s`` in ``[s_lo, s_hi)``."""
        lo, hi = bisect.bisect_left(self._tree_s, s_lo), bisect.bisect_left(self._tree_s, s_hi)
        return self.trees[lo:hi]

    def lamps_between(self, s_lo: float, s_hi: float) -> list[Lamp]:
        """Lamps with ``s`` in ``[s_lo, s_hi)``."""
        lo, hi = bisect.bisect_left(self._lamp_s, s_lo), bisect.bisect_left(self._lamp_s, s_hi)
        return self.lamps[lo:hi]


def _heading_profile(rng: np.random.Generator, s: np.ndarray) -> np.ndarray:
    """A smooth heading (radians) along ``s``: three sines of 170-700 m wavelength."""
    heading = np.full_like(s, rng.uniform(0, 2 * np.pi))
    for wavelength in (700.0, 330.0, 170.0):
        peak_curvature = rng.uniform(0.0006, 0.0016)
        amplitude = peak_curvature * wavelength / (2 * np.pi)
        heading += amplitude * np.sin(2 * np.pi * s / wavelength + rng.uniform(0, 2 * np.pi))
    return heading


def _generate_zones(
    rng: np.random.Generator, s_min: float, s_max: float
) -> list[tuple[float, float, str]]:
    """Consecutive ``(start, end, kind)`` zones covering ``[s_min, s_max]``."""
    lengths = {"city": (80.0, 200.0), "suburb": (70.0, 170.0), "park": (40.0, 90.0)}
    kinds = list(lengths)
    zones: list[tuple[float, float, str]] = []
    s, kind = s_min, kinds[int(rng.integers(len(kinds)))]
    while s < s_max:
        end = s + rng.uniform(*lengths[kind])
        zones.append((s, end, kind))
        kind = [k for k in kinds if k != kind][int(rng.integers(len(kinds) - 1))]
        s = end
    return zones


def _jitter(rng: np.random.Generator, color: Color, amount: float) -> Color:
    """``color`` with each channel moved by up to ``amount``, clipped to [0, 1]."""
    return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0, 1)) for c in color)


def _generate_buildings(
    rng: np.random.Generator, zones: list[tuple[float, float, str]], side: int, side_key: int
) -> list[Building]:
    """Buildings along one side: dense tall blocks in the city, detached houses in suburbs.

    Indices interleave the sides (``2 k + side_key``) so they do not depend on the world length.
    """
    buildings: list[Building] = []
    for start, end, kind in zones:
        if kind == "park":
            continue
        s = start + rng.uniform(0, 6)
        while True:
            if kind == "city":
                length = rng.uniform(8, 24)
                gap = rng.uniform(0, 2) if rng.random() < 0.75 else rng.uniform(4, 9)
                setback, depth = rng.uniform(9.2, 11.5), rng.uniform(10, 16)
                height = rng.uniform(8, 30) if rng.random() < 0.7 else rng.uniform(30, 45)
                roof_height = 0.0
            else:
                length = rng.uniform(7, 13)
                gap = rng.uniform(4, 14)
                setback, depth = rng.uniform(11, 17), rng.uniform(7, 10)
                height = rng.uniform(4, 7.5)
                roof_height = rng.uniform(1.5, 3.2) if rng.random() < 0.8 else 0.0
            if s + length > end:
                break
            floor_height = rng.uniform(2.8, 3.6)
            bay_width = rng.uniform(2.2, 4.0)
            buildings.append(
                Building(
                    index=2 * len(buildings) + side_key,
                    side=side,
                    s0=s,
                    s1=s + length,
                    setback=setback,
                    depth=depth,
                    height=height,
                    wall=_jitter(rng, WALL_PALETTE[int(rng.integers(len(WALL_PALETTE)))], 0.06),
                    window=_jitter(rng, (0.14, 0.17, 0.22), 0.05),
                    floor_height=floor_height,
                    bay_width=bay_width,
                    window_width=bay_width * rng.uniform(0.35, 0.7),
                    window_height=floor_height * rng.uniform(0.4, 0.65),
                    roof_height=roof_height,
                    roof=_jitter(rng, ROOF_PALETTE[int(rng.integers(len(ROOF_PALETTE)))], 0.04),
                    cornice=_jitter(rng, (0.9, 0.88, 0.82), 0.1) if rng.random() < 0.4 else None,
                    shop=(
                        _jitter(rng, PAINT_PALETTE[int(rng.integers(len(PAINT_PALETTE)))], 0.1)
                        if kind == "city" and rng.random() < 0.5
                        else None
                    ),
                )
            )
            s += length + gap
    return buildings


def _generate_trees(
    rng: np.random.Generator, zones: list[tuple[float, float, str]], side: int
) -> list[Tree]:
    """Street trees on the sidewalk in the city and suburbs, groves in parks."""
    spacing = {"city": (8.0, 22.0), "suburb": (6.0, 14.0), "park": (3.0, 9.0)}
    trees: list[Tree] = []
    for start, end, kind in zones:
        s = start + rng.uniform(0, spacing[kind][0])
        while s < end:
            if kind == "park":
                lateral = rng.uniform(8.0, 30.0)
            else:
                lateral = rng.uniform(7.4, 8.4)
            conifer = rng.random() < (0.35 if kind == "park" else 0.15)
            trunk_height = rng.uniform(1.5, 3.0)
            crown_radius = rng.uniform(1.4, 3.2) * (1.3 if kind == "park" else 1.0)
            n_branches = int(rng.integers(4, 7))
            branches = tuple(
                (
                    float(rng.uniform(-1.0, 1.0) * crown_radius),
                    float(trunk_height + rng.uniform(0.6, 1.9) * crown_radius),
                )
                for _ in range(n_branches)
            )
            trees.append(
                Tree(
                    s=s,
                    d=side * lateral,
                    conifer=conifer,
                    trunk_height=trunk_height,
                    crown_radius=crown_radius,
                    crown=_jitter(
                        rng, (0.16, 0.4, 0.12) if not conifer else (0.08, 0.25, 0.1), 0.06
                    ),
                    branches=branches,
                )
            )
            s += rng.uniform(*spacing[kind])
    return trees


def _generate_lamps(
    rng: np.random.Generator, zones: list[tuple[float, float, str]], side: int
) -> list[Lamp]:
    """Lamp posts every 22-38 m on the sidewalk outside parks."""
    lamps: list[Lamp] = []
    for start, end, kind in zones:
        if kind == "park":
            continue
        s = start + rng.uniform(0, 20)
        while s < end:
            lamps.append(Lamp(s=s, side=side, height=rng.uniform(6.0, 7.5)))
            s += rng.uniform(22, 38)
    return lamps


_GRASS: Color = (0.3, 0.45, 0.2)
_GRAVEL: Color = (0.52, 0.49, 0.44)
_PAVING: Color = (0.6, 0.6, 0.58)
_DIRT: Color = (0.45, 0.36, 0.26)
_VERGE_CHOICES: dict[str, tuple[Color, ...]] = {
    "city": (_PAVING, _GRAVEL, _PAVING),
    "suburb": (_GRASS, _GRASS, _GRAVEL),
    "park": (_GRASS, _DIRT, _GRASS),
}


def _generate_verge(
    rng: np.random.Generator, zones: list[tuple[float, float, str]], s_min: float, n_blocks: int
) -> np.ndarray:
    """Albedo (n_blocks, 3) of the ground beyond the sidewalk, one colour per 12 m block."""
    zone_starts = [z[0] for z in zones]
    colors = np.empty((n_blocks, 3), np.float32)
    for i in range(n_blocks):
        s = s_min + (i + 0.5) * VERGE_BLOCK_M
        options = _VERGE_CHOICES[zones[max(0, bisect.bisect_right(zone_starts, s) - 1)][2]]
        colors[i] = _jitter(rng, options[int(rng.integers(len(options)))], 0.05)
    return colors


# --------------------------------------------------------------------------------------------
# Per-capture variation: transient objects, clouds, exposure, which windows are lit
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Car:
    """A car of centre lateral ``d`` whose rear end is at ``s0 + speed * t`` at time ``t`` (s).

    ``direction`` is +1 for a car facing along the route, -1 for an oncoming one; ``speed`` is
    signed (m/s along ``s``), zero for a parked car.
    """

    s0: float
    d: float
    speed: float
    direction: int
    color: Color


@dataclass(frozen=True)
class Pedestrian:
    """A person standing on the sidewalk at ``(s, d)``."""

    s: float
    d: float
    height: float
    shirt: Color
    trousers: Color


@dataclass
class Variation:
    """What differs between two captures of the same world in the same condition.

    Holds the transient cars and pedestrians, a cloud-cover panorama (elevation x azimuth, in
    [0, 1]), an exposure gain, and a seed that decides which windows are lit.
    """

    seed: int
    cars: list[Car]
    pedestrians: list[Pedestrian]
    clouds: np.ndarray
    exposure: float
    _lit: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    @classmethod
    def generate(
        cls,
        rng: np.random.Generator,
        world: World,
        condition: Condition,
        s_range: tuple[float, float],
        duration_s: float,
    ) -> Variation:
        """Draw transients for captures at ``s`` in ``s_range`` spread over ``duration_s`` s."""
        s_lo, s_hi = s_range[0] - 20.0, s_range[1] + Z_FAR_M
        cars: list[Car] = []
        for side in (1, -1):
            s = s_lo + rng.exponential(15.0)
            while s < s_hi:
                if world.zone_at(s) != "park" and rng.random() < 0.6:
                    cars.append(
                        Car(s, side * PARKING_LATERAL_M, 0.0, side, _pick(rng, PAINT_PALETTE))
                    )
                s += rng.uniform(5.5, 7.5) + rng.exponential(12.0)
        reach = 15.0 * duration_s
        for lateral, direction, mean_gap in ((-1.5, -1, 70.0), (-4.5, -1, 110.0), (1.5, 1, 140.0)):
            s = s_lo - reach + rng.exponential(mean_gap)
            while s < s_hi + reach:
                speed = direction * rng.uniform(8.0, 14.0)
                cars.append(Car(s, lateral, speed, direction, _pick(rng, PAINT_PALETTE)))
                s += rng.exponential(mean_gap) + 8.0
        pedestrians: list[Pedestrian] = []
        for side in (1, -1):
            s = s_lo + rng.exponential(20.0)
            while s < s_hi:
                pedestrians.append(
                    Pedestrian(
                        s=s,
                        d=side * rng.uniform(6.6, 8.8),
                        height=rng.uniform(1.55, 1.9),
                        shirt=tuple(float(c) for c in rng.uniform(0.05, 0.9, 3)),
                        trousers=tuple(float(c) for c in rng.uniform(0.05, 0.35, 3)),
                    )
                )
                s += rng.exponential(14.0 if world.zone_at(s) == "city" else 45.0) + 1.0
        return cls(
            seed=int(rng.integers(2**31)),
            cars=cars,
            pedestrians=pedestrians,
            clouds=_cloud_panorama(rng, rng.uniform(*condition.cloud_cover)),
            exposure=float(rng.uniform(0.92, 1.08)),
        )

    def lit_windows(self, building: Building, n_windows: int, fraction: float) -> np.ndarray:
        """Boolean mask of which of the building's ``n_windows`` (plus its shop) are lit.

        Stable for one variation, so windows do not flicker from frame to frame.
        """
        mask = self._lit.get(building.index)
        if mask is None:
            rng = np.random.default_rng([self.seed, building.index])
            mask = rng.random(n_windows + 1) < fraction
            self._lit[building.index] = mask
        return mask


def _pick(rng: np.random.Generator, palette: tuple[Color, ...]) -> Color:
    """One colour of ``palette``, slightly varied."""
    return _jitter(rng, palette[int(rng.integers(len(palette)))], 0.04)


def _cloud_panorama(rng: np.random.Generator, cover: float) -> np.ndarray:
    """Cloud cover (elevation x azimuth) in [0, 1]; ``cover`` is the covered fraction."""
    noise = np.zeros(_CLOUD_SHAPE, np.float32)
    for (rows, cols), weight in (((4, 24), 1.0), ((8, 64), 0.5), ((16, 128), 0.25)):
        coarse = rng.standard_normal((rows, cols)).astype(np.float32)
        noise += weight * cv2.resize(coarse, _CLOUD_SHAPE[::-1], interpolation=cv2.INTER_CUBIC)
    if cover <= 0:
        return np.zeros_like(noise)
    threshold = np.quantile(noise, 1.0 - cover)
    return np.clip((noise - threshold) / (noise.std() * 0.6), 0.0, 1.0).astype(np.float32)
