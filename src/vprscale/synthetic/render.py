"""The synthetic world's pinhole camera and fast 2.5D renderer (see :mod:`vprscale.synthetic.world`
for the coordinates and the projection)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from vprscale.synthetic.conditions import Color, Condition
from vprscale.synthetic.world import (
    CLOUD_ELEVATION_MAX,
    HILL_SAMPLES,
    KERB_M,
    LAMP_LATERAL_M,
    MAX_GLOW_FRACTION,
    ROAD_HALF_WIDTH_M,
    ROAD_PATCH_M,
    ROUTE_CAMERA_HEIGHT_M,
    SCALE,
    SHIFT,
    SIDEWALK_OUTER_M,
    SNOW,
    VERGE_BLOCK_M,
    Z_FAR_M,
    Z_NEAR_M,
    Building,
    Car,
    Lamp,
    Pedestrian,
    Tree,
    Variation,
    World,
)

# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at route position ``s``, ``lateral`` metres right of the centre line.

    ``focal_scale`` is the focal length in image widths, ``horizon`` the horizon row as a
    fraction of the image height, ``pitch_px``/``yaw_px`` small shakes in pixels.
    """

    s: float
    lateral: float = 0.0
    height: float = ROUTE_CAMERA_HEIGHT_M
    focal_scale: float = 1.0
    horizon: float = 0.46
    pitch_px: float = 0.0
    yaw_px: float = 0.0


class _Frame:
    """Buffers and projection of one frame.

    ``rgb`` is float radiance, ``depth`` the distance (m) over which haze acts (zero on the sky,
    whose colour already is the far haze), ``glow`` a layer of light sources blurred at the end.
    """

    def __init__(
        self, width: int, height: int, camera: Camera, heading: float, curvature: float
    ) -> None:
        self.width, self.height = width, height
        self.f = camera.focal_scale * width
        self.cx = width / 2.0 + camera.yaw_px
        self.vh = height * camera.horizon + camera.pitch_px
        self.s_c, self.d_c, self.h_c = camera.s, camera.lateral, camera.height
        self.heading, self.half_kappa = heading, 0.5 * curvature
        self.rgb = np.zeros((height, width, 3), np.float32)
        self.depth = np.zeros((height, width), np.float32)
        self.glow = np.zeros((height, width, 3), np.float32)
        self.has_glow = False

    def project(
        self, s: np.ndarray | float, d: np.ndarray | float, y: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates ``(u, v)`` of route points; callers keep ``s - s_c >= Z_NEAR_M``."""
        z = np.asarray(s, np.float64) - self.s_c
        x = np.asarray(d, np.float64) - self.d_c - self.half_kappa * z * z
        return self.cx + self.f * x / z, self.vh - self.f * (np.asarray(y) - self.h_c) / z

    def point(self, s: float, d: float, y: float) -> tuple[float, float]:
        """Pixel coordinates of one route point (scalar fast path of :meth:`project`)."""
        z = s - self.s_c
        x = d - self.d_c - self.half_kappa * z * z
        return self.cx + self.f * x / z, self.vh - self.f * (y - self.h_c) / z

    def poly(self, u: np.ndarray, v: np.ndarray, color: Color, depth: float | None) -> None:
        """Fill one polygon (vertex arrays ``u``, ``v``) or several (arrays of shape (n, k))."""
        pts = np.rint(np.stack([u, v], axis=-1) * SCALE).astype(np.int32)
        self._fill(list(pts) if pts.ndim == 3 else [pts], color, depth)

    def poly_points(
        self, points: list[tuple[float, float]], color: Color, depth: float | None
    ) -> None:
        """Fill the polygon with the given pixel vertices."""
        self._fill([np.rint(np.array(points) * SCALE).astype(np.int32)], color, depth)

    def _fill(self, polys: list[np.ndarray], color: Color, depth: float | None) -> None:
        cv2.fillPoly(self.rgb, polys, color, lineType=cv2.LINE_8, shift=SHIFT)
        if depth is not None:
            cv2.fillPoly(self.depth, polys, (depth,), lineType=cv2.LINE_8, shift=SHIFT)

    def circle(self, u: float, v: float, radius: float, color: Color, depth: float) -> None:
        """Fill a disc of ``radius`` pixels."""
        center = (int(round(u * SCALE)), int(round(v * SCALE)))
        r = max(1, int(round(radius * SCALE)))
        cv2.circle(self.rgb, center, r, color, -1, cv2.LINE_8, SHIFT)
        cv2.circle(self.depth, center, r, (depth,), -1, cv2.LINE_8, SHIFT)

    def line(
        self,
        p0: tuple[float, float],
        p1: tuple[float, float],
        width: float,
        color: Color,
        depth: float,
    ) -> None:
        """Draw a line of ``width`` pixels (at least one) between two pixel positions."""
        a = (int(round(p0[0] * SCALE)), int(round(p0[1] * SCALE)))
        b = (int(round(p1[0] * SCALE)), int(round(p1[1] * SCALE)))
        thickness = max(1, int(round(width)))
        cv2.line(self.rgb, a, b, color, thickness, cv2.LINE_8, SHIFT)
        cv2.line(self.depth, a, b, (depth,), thickness, cv2.LINE_8, SHIFT)

    def add_glow(
        self, center: tuple[float, float], radius: float, color: Color, squash: float = 1.0
    ) -> None:
        """Paint a light source into the glow layer (blurred later); ``squash`` flattens it."""
        c = (int(round(center[0] * SCALE)), int(round(center[1] * SCALE)))
        radius = min(radius, MAX_GLOW_FRACTION * self.width)
        axes = (max(1, int(round(radius * SCALE))), max(1, int(round(radius * squash * SCALE))))
        cv2.ellipse(self.glow, c, axes, 0, 0, 360, color, -1, cv2.LINE_8, SHIFT)
        self.has_glow = True

    def face_s(self, s: float, d0: float, d1: float, y0: float, y1: float, color: Color) -> None:
        """Fill the vertical rectangle across the road at ``s`` from lateral ``d0`` to ``d1``."""
        corners = [
            self.point(s, d0, y0),
            self.point(s, d1, y0),
            self.point(s, d1, y1),
            self.point(s, d0, y1),
        ]
        self.poly_points(corners, color, s - self.s_c)

    def face_d(self, s0: float, s1: float, d: float, y0: float, y1: float, color: Color) -> None:
        """Fill the vertical rectangle along the road at lateral ``d`` from ``s0`` to ``s1``."""
        s0 = max(s0, self.s_c + Z_NEAR_M)
        if s1 <= s0:
            return
        corners = [
            self.point(s0, d, y0),
            self.point(s1, d, y0),
            self.point(s1, d, y1),
            self.point(s0, d, y1),
        ]
        self.poly_points(corners, color, 0.5 * (s0 + s1) - self.s_c)


_SIDEWALK: Color = (0.62, 0.61, 0.58)
_KERB: Color = (0.72, 0.71, 0.68)
_PAINT: Color = (0.85, 0.85, 0.82)


class Renderer:
    """Renders views of one :class:`World` under one :class:`Condition` and :class:`Variation`."""

    def __init__(
        self, world: World, condition: Condition, variation: Variation, size: tuple[int, int]
    ) -> None:
        self.world, self.condition, self.variation = world, condition, variation
        self.width, self.height = int(size[0]), int(size[1])
        self._ground_palette = self._make_ground_palette()

    def shade(self, albedo: Color) -> Color:
        """Reflected colour of a surface of ``albedo`` under the condition's ambient light."""
        a = self.condition.ambient
        return (albedo[0] * a[0], albedo[1] * a[1], albedo[2] * a[2])

    def _make_ground_palette(self) -> np.ndarray:
        """Shaded ground colours indexed by the labels of ``_draw_ground``.

        Rows: right verge blocks, left verge blocks, sidewalk, kerb, paint, then one road colour
        per road patch. Snow covers all but the road, which turns to grey slush.
        """
        world, snow = self.world, self.condition.snow
        verge = np.concatenate([world.verge[1], world.verge[-1]])
        if snow:
            verge[:] = SNOW
        asphalt = (0.64, 0.65, 0.68) if snow else (0.22, 0.22, 0.24)
        if self.condition.rain:
            asphalt = (0.15, 0.15, 0.17)
        specials = np.array(
            [
                SNOW if snow else _SIDEWALK,
                SNOW if snow else _KERB,
                (0.7, 0.7, 0.72) if snow else _PAINT,
            ],
            np.float32,
        )
        road = world.road_patches[:, None] * np.asarray(asphalt, np.float32)
        palette = np.concatenate([verge, specials, road]).astype(np.float32)
        return palette * np.asarray(self.condition.ambient, np.float32)

    def render(self, camera: Camera, time_s: float, rng: np.random.Generator) -> np.ndarray:
        """Render the view of ``camera`` at time ``time_s``; ``rng`` draws the sensor noise.

        Returns an (H, W, 3) uint8 RGB image.
        """
        frame = _Frame(
            self.width,
            self.height,
            camera,
            self.world.heading(camera.s),
            self.world.curvature(camera.s),
        )
        self._draw_sky(frame)
        self._draw_ground(frame)
        self._draw_hills(frame)
        s_lo, s_hi = camera.s + Z_NEAR_M, camera.s + Z_FAR_M
        for building in sorted(self.world.buildings_between(s_lo, s_hi), key=lambda b: -b.s0):
            self._draw_building(frame, building)
        self._draw_street_objects(frame, s_lo, s_hi, time_s)
        return self._finish(frame, rng)

    # -- background ---------------------------------------------------------------------------

    def _column_azimuth(self, frame: _Frame) -> np.ndarray:
        """World azimuth (radians in [0, 2 pi)) seen by each pixel column."""
        u = np.arange(frame.width, dtype=np.float64) + 0.5
        return np.mod(frame.heading - np.arctan((u - frame.cx) / frame.f), 2 * np.pi)

    def _draw_sky(self, frame: _Frame) -> None:
        """Vertical sky gradient with the variation's clouds, above the horizon."""
        rows = min(frame.height, max(0, int(math.ceil(frame.vh))))
        if rows == 0:
            return
        cond = self.condition
        elevation = (frame.vh - (np.arange(rows) + 0.5)) / frame.f
        t = (np.clip(elevation / 0.5, 0.0, 1.0)[:, None] ** 0.6).astype(np.float32)
        horizon = np.asarray(cond.sky_horizon, np.float32)
        sky = horizon + (np.asarray(cond.sky_top, np.float32) - horizon) * t
        clouds = self.variation.clouds
        n_el, n_az = clouds.shape
        el_idx = np.clip(elevation / CLOUD_ELEVATION_MAX * (n_el - 1), 0, n_el - 1).astype(int)
        az_idx = (self._column_azimuth(frame) / (2 * np.pi) * n_az).astype(int) % n_az
        cover = clouds[el_idx[:, None], az_idx[None, :]][..., None]
        cloud = np.asarray(cond.cloud_color, np.float32)
        frame.rgb[:rows] = sky[:, None, :] + (cloud - sky[:, None, :]) * cover

    def _draw_ground(self, frame: _Frame) -> None:
        """Per-pixel road, markings, kerbs, sidewalks and verges below the horizon.

        Each pixel gets a label into the ground palette (verge block of its side, sidewalk,
        kerb, paint, or road patch) from the point of the ground plane it sees.
        """
        first = max(0, int(math.floor(frame.vh + 0.5)))
        if first >= frame.height:
            return
        world = self.world
        n_blocks, n_patches = len(world.verge[1]), len(world.road_patches)
        base = 2 * n_blocks
        sidewalk, kerb, paint, road0 = base, base + 1, base + 2, base + 3
        dv = np.arange(first, frame.height, dtype=np.float32) + np.float32(0.5 - frame.vh)
        z = np.minimum(frame.f * frame.h_c / np.maximum(dv, 1e-3), 5000.0)[:, None]
        u = np.arange(frame.width, dtype=np.float32) + np.float32(0.5 - frame.cx)
        lateral = (u / np.float32(frame.f))[None, :] * z + (frame.d_c + frame.half_kappa * z * z)
        a = np.abs(lateral)
        s = frame.s_c + z
        block = np.clip(((s - world.s_min) / VERGE_BLOCK_M).astype(np.int32), 0, n_blocks - 1)
        labels = np.where(lateral > 0, block, block + n_blocks)
        labels[a < SIDEWALK_OUTER_M] = sidewalk
        labels[a < ROAD_HALF_WIDTH_M + KERB_M] = kerb
        patch = np.clip(((s - world.s_min) / ROAD_PATCH_M).astype(np.int32), 0, n_patches - 1)
        labels = np.where(a < ROAD_HALF_WIDTH_M, road0 + patch, labels)
        dash = np.mod(s, 9.0) < 3.0
        labels[((np.abs(a - 3.0) < 0.07) & dash) | (np.abs(a - 5.75) < 0.08) | (a < 0.1)] = paint
        frame.rgb[first:] = self._ground_palette[labels]
        frame.depth[first:] = z

    def _draw_hills(self, frame: _Frame) -> None:
        """Far and near hill silhouettes standing on the horizon."""
        rows = min(frame.height, max(0, int(math.ceil(frame.vh))))
        if rows == 0:
            return
        hills = self.world.hills
        idx = (self._column_azimuth(frame) / (2 * np.pi) * HILL_SAMPLES).astype(int)
        idx %= HILL_SAMPLES
        v = np.arange(rows, dtype=np.float64)[:, None] + 0.5
        layers = (
            (hills.far, hills.far_color, 1200.0),
            (hills.near, hills.near_color, 500.0),
        )
        for profile, albedo, distance in layers:
            mask = v >= frame.vh - frame.f * profile[idx][None, :]
            frame.rgb[:rows][mask] = self.shade(albedo)
            frame.depth[:rows][mask] = distance

    # -- buildings ----------------------------------------------------------------------------

    def _draw_building(self, frame: _Frame, b: Building) -> None:
        """Facade with its bands and windows, roof, and the end face turned towards the camera.

        The facade is cut into pieces of geometrically growing length so that its depth (for
        haze and fog) follows the distance along it.
        """
        z0, z1 = b.s0 - frame.s_c, b.s1 - frame.s_c
        za = max(z0, Z_NEAR_M)
        if z1 <= za:
            return
        snow = self.condition.snow
        x = b.side * b.setback
        back = x + b.side * b.depth
        pieces = max(1, math.ceil(math.log(z1 / za) / math.log(1.35)))
        zs = za * (z1 / za) ** (np.arange(pieces + 1) / pieces)
        ss = frame.s_c + zs

        def strip(y0: float, y1: float, color: Color, d0: float = x, d1: float = x) -> None:
            u0, v0 = frame.project(ss, d0, y0)
            u1, v1 = frame.project(ss, d1, y1)
            frame.poly(np.concatenate([u1, u0[::-1]]), np.concatenate([v1, v0[::-1]]), color, None)

        strip(0.0, b.height, self.shade(b.wall))
        u_lo, v_lo = frame.project(ss, x, 0.0)
        u_hi, v_hi = frame.project(ss, x, b.height)
        quads = np.stack(
            [
                np.stack([u_lo[:-1], u_lo[1:], u_hi[1:], u_hi[:-1]], axis=1),
                np.stack([v_lo[:-1], v_lo[1:], v_hi[1:], v_hi[:-1]], axis=1),
            ],
            axis=-1,
        )
        quads = np.rint(quads * SCALE).astype(np.int32)
        for k in range(pieces):
            piece_depth = float(math.sqrt(zs[k] * zs[k + 1]))
            cv2.fillPoly(frame.depth, [quads[k]], (piece_depth,), cv2.LINE_8, shift=SHIFT)
        lit = self._draw_windows(frame, b)
        if b.shop is not None:
            glass = (1.0, 0.88, 0.65) if lit[-1] else self.shade((0.1, 0.12, 0.14))
            strip(0.3, 2.9, glass)
            strip(2.9, 3.4, self.shade(b.shop))
        if b.cornice is not None:
            strip(b.height - 0.6, b.height, self.shade(b.cornice))
        if b.roof_height > 0:
            ridge = x + b.side * b.depth / 2
            strip(
                b.height, b.height + b.roof_height, self.shade(SNOW if snow else b.roof), x, ridge
            )
        else:
            if frame.h_c > b.height:
                strip(b.height, b.height, self.shade(SNOW if snow else (0.35, 0.35, 0.36)), x, back)
            if snow:
                strip(b.height - 0.25, b.height + 0.15, self.shade(SNOW))
        if z0 >= Z_NEAR_M:
            end = self.shade((0.78 * b.wall[0], 0.78 * b.wall[1], 0.78 * b.wall[2]))
            frame.face_s(b.s0, x, back, 0.0, b.height, end)
            if b.roof_height > 0:
                gable = [
                    frame.point(b.s0, x, b.height),
                    frame.point(b.s0, back, b.height),
                    frame.point(b.s0, (x + back) / 2, b.height + b.roof_height),
                ]
                frame.poly_points(gable, end, z0)

    def _draw_windows(self, frame: _Frame, b: Building) -> np.ndarray:
        """Paint the window grid (lit ones emissive); return the lit mask (last entry: shop)."""
        length = b.s1 - b.s0
        n_bays = max(1, int(length // b.bay_width))
        n_floors = max(1, int((b.height - 0.8) // b.floor_height))
        lit = self.variation.lit_windows(b, n_bays * n_floors, self.condition.window_lit_fraction)
        first = b.s0 + (length - n_bays * b.bay_width) / 2
        centers = first + (np.arange(n_bays) + 0.5) * b.bay_width
        sa, sb = centers - b.window_width / 2, centers + b.window_width / 2
        za, zb = sa - frame.s_c, sb - frame.s_c
        bays = np.flatnonzero((za >= Z_NEAR_M) & (za < Z_FAR_M))
        floors = np.arange(1 if b.shop is not None else 0, n_floors)
        if bays.size == 0 or floors.size == 0:
            return lit
        x = b.side * b.setback
        ua, _ = frame.project(sa[bays], x, 0.0)
        ub, _ = frame.project(sb[bays], x, 0.0)
        za, zb = za[bays], zb[bays]
        visible = (np.abs(ub - ua) >= 0.5) & (frame.f * b.window_height / za >= 0.7)
        visible &= (np.maximum(ua, ub) >= 0) & (np.minimum(ua, ub) < frame.width)
        if not visible.any():
            return lit
        bays, ua, ub, za, zb = bays[visible], ua[visible], ub[visible], za[visible], zb[visible]
        y_lo = floors * b.floor_height + (b.floor_height - b.window_height) * 0.55 - frame.h_c
        y_hi = y_lo + b.window_height
        fl, bl = np.meshgrid(np.arange(floors.size), np.arange(bays.size), indexing="ij")
        fl, bl = fl.ravel(), bl.ravel()
        f, vh = frame.f, frame.vh
        u = np.stack([ua[bl], ub[bl], ub[bl], ua[bl]], axis=1)
        v = np.stack(
            [
                vh - f * y_lo[fl] / za[bl],
                vh - f * y_lo[fl] / zb[bl],
                vh - f * y_hi[fl] / zb[bl],
                vh - f * y_hi[fl] / za[bl],
            ],
            axis=1,
        )
        on = lit[floors[fl] * n_bays + bays[bl]]
        if not on.all():
            frame.poly(u[~on], v[~on], self.shade(b.window), None)
        if on.any():
            frame.poly(u[on], v[on], (1.0, 0.82, 0.5), None)
        return lit

    # -- street objects -----------------------------------------------------------------------

    def _draw_street_objects(self, frame: _Frame, s_lo: float, s_hi: float, time_s: float) -> None:
        """Trees, lamps, cars and pedestrians, painted far to near."""
        items: list[tuple[float, Callable[[], None]]] = []
        for tree in self.world.trees_between(s_lo + 0.5, s_hi):
            items.append((tree.s, lambda t=tree: self._draw_tree(frame, t)))
        for lamp in self.world.lamps_between(s_lo + 0.5, s_hi):
            items.append((lamp.s, lambda m=lamp: self._draw_lamp(frame, m)))
        for person in self.variation.pedestrians:
            if s_lo + 0.5 <= person.s < s_hi:
                items.append((person.s, lambda p=person: self._draw_pedestrian(frame, p)))
        for car in self.variation.cars:
            rear = car.s0 + car.speed * time_s
            if s_lo + 0.5 <= rear < s_hi:
                items.append((rear, lambda c=car, r=rear: self._draw_car(frame, c, r)))
        for _, draw in sorted(items, key=lambda item: -item[0]):
            draw()

    def _light_attenuation(self, z: float) -> float:
        """Fraction of a light source's glow that reaches the camera through haze or fog."""
        return math.exp(-z / self.condition.haze_distance_m)

    def _draw_tree(self, frame: _Frame, tree: Tree) -> None:
        """Trunk and crown; bare branches (deciduous) or snow-capped cones (conifer) in snow."""
        z, s, d = tree.s - frame.s_c, tree.s, tree.d
        snow, r, trunk = self.condition.snow, tree.crown_radius, tree.trunk_height
        frame.face_s(s, d - 0.15, d + 0.15, 0.0, trunk + 0.5 * r, self.shade((0.3, 0.22, 0.15)))
        if tree.conifer:
            base, apex = 0.4 * trunk, trunk + 2.6 * r
            cone = [frame.point(s, d - 0.9 * r, base), frame.point(s, d + 0.9 * r, base)]
            frame.poly_points(cone + [frame.point(s, d, apex)], self.shade(tree.crown), z)
            if snow:
                mid = base + 0.45 * (apex - base)
                cap = [frame.point(s, d - 0.5 * r, mid), frame.point(s, d + 0.5 * r, mid)]
                frame.poly_points(cap + [frame.point(s, d, apex)], self.shade(SNOW), z)
            return
        if snow:
            fork = frame.point(s, d, trunk)
            bark = self.shade((0.32, 0.3, 0.29))
            for dx, y in tree.branches:
                frame.line(fork, frame.point(s, d + dx, y), frame.f * 0.1 / z, bark, z)
            return
        u, v = frame.point(s, d, trunk + 0.9 * r)
        frame.circle(u, v, frame.f * r / z, self.shade(tree.crown), z)
        lit = (min(1.0, 1.25 * tree.crown[0]), min(1.0, 1.25 * tree.crown[1]), tree.crown[2])
        u, v = frame.point(s, d - 0.25 * r, trunk + 1.15 * r)
        frame.circle(u, v, frame.f * 0.6 * r / z, self.shade(lit), z)

    def _draw_lamp(self, frame: _Frame, lamp: Lamp) -> None:
        """Pole, arm over the road and head; at night the head shines and lights the ground."""
        z = lamp.s - frame.s_c
        x = lamp.side * LAMP_LATERAL_M
        arm = x - lamp.side * 1.3
        foot, top = frame.point(lamp.s, x, 0.0), frame.point(lamp.s, x, lamp.height)
        head = frame.point(lamp.s, arm, lamp.height)
        pole = self.shade((0.28, 0.3, 0.3))
        frame.line(foot, top, frame.f * 0.16 / z, pole, z)
        frame.line(top, head, frame.f * 0.1 / z, pole, z)
        intensity = self.condition.lamp_intensity
        frame.circle(*head, frame.f * 0.22 / z, (1.0, 0.92, 0.75) if intensity > 0 else pole, z)
        if intensity > 0:
            k = intensity * self._light_attenuation(z)
            frame.add_glow(head, max(1.5, frame.f * 0.8 / z), (2.5 * k, 1.9 * k, 1.1 * k))
            pool = frame.point(lamp.s, arm, 0.0)
            frame.add_glow(pool, frame.f * 2.5 / z, (0.2 * k, 0.16 * k, 0.1 * k), frame.h_c / z)

    def _draw_car(self, frame: _Frame, car: Car, rear: float) -> None:
        """Body and cabin boxes; moving cars show head- or tail-lights where the condition
        needs them."""
        z = rear - frame.s_c
        toward = -1.0 if car.d > frame.d_c else 1.0
        c = car.color
        body, dark = self.shade(c), self.shade((0.8 * c[0], 0.8 * c[1], 0.8 * c[2]))
        glass, tyre = self.shade((0.1, 0.12, 0.15)), self.shade((0.04, 0.04, 0.04))
        cabin = rear + (1.1 if car.direction > 0 else 1.0)
        frame.face_d(cabin, cabin + 2.2, car.d + 0.75 * toward, 0.95, 1.45, glass)
        frame.face_s(cabin, car.d - 0.75, car.d + 0.75, 0.95, 1.45, glass)
        frame.face_d(rear, rear + 4.3, car.d + 0.9 * toward, 0.3, 0.95, dark)
        frame.face_d(rear, rear + 4.3, car.d + 0.9 * toward, 0.0, 0.3, tyre)
        frame.face_s(rear, car.d - 0.9, car.d + 0.9, 0.3, 0.95, body)
        frame.face_s(rear, car.d - 0.8, car.d + 0.8, 0.0, 0.3, tyre)
        if not self.condition.vehicle_lights or car.speed == 0:
            return
        headlights = car.direction < 0
        color = (1.0, 0.97, 0.85) if headlights else (0.9, 0.08, 0.05)
        k = (2.2 if headlights else 0.9) * self._light_attenuation(z)
        for dx in (-0.65, 0.65):
            light = frame.point(rear, car.d + dx, 0.7)
            frame.circle(*light, frame.f * 0.12 / z, color, z)
            frame.add_glow(
                light, max(1.2, frame.f * 0.35 / z), (k * color[0], k * color[1], k * color[2])
            )

    def _draw_pedestrian(self, frame: _Frame, person: Pedestrian) -> None:
        """Legs, torso and head."""
        z, h, d = person.s - frame.s_c, person.height, person.d
        frame.face_s(person.s, d - 0.17, d + 0.17, 0.0, 0.47 * h, self.shade(person.trousers))
        frame.face_s(person.s, d - 0.23, d + 0.23, 0.47 * h, 0.85 * h, self.shade(person.shirt))
        u, v = frame.point(person.s, d, 0.92 * h)
        frame.circle(u, v, frame.f * 0.11 / z, self.shade((0.72, 0.56, 0.45)), z)

    # -- image formation ----------------------------------------------------------------------

    def _finish(self, frame: _Frame, rng: np.random.Generator) -> np.ndarray:
        """Haze or fog by depth, light glows, rain streaks, exposure, sensor noise; to uint8."""
        cond = self.condition
        t = np.exp(frame.depth * np.float32(-1.0 / cond.haze_distance_m))[..., None]
        haze = np.asarray(cond.haze_color, np.float32)
        rgb = haze + (frame.rgb - haze) * t
        if frame.has_glow:
            rgb += cv2.GaussianBlur(frame.glow, (0, 0), sigmaX=max(1.0, frame.width / 90.0))
        if cond.rain:
            rgb += self._rain_streaks(frame.width, frame.height, rng)
        rgb *= np.float32(255.0 * self.variation.exposure)
        noise = rng.standard_normal(rgb.shape[:2], dtype=np.float32)[..., None]
        rgb += noise * np.float32(255.0 * cond.noise_sigma) + np.float32(0.5)
        return np.clip(rgb, 0.0, 255.0, out=rgb).astype(np.uint8)

    @staticmethod
    def _rain_streaks(width: int, height: int, rng: np.random.Generator) -> np.ndarray:
        """A layer of faint slanted rain streaks to add to the image."""
        layer = np.zeros((height, width, 3), np.float32)
        n = width * height // 350
        starts = rng.uniform([0, 0], [width, height], (n, 2))
        lengths = rng.uniform(0.04, 0.1, n) * height
        slant = rng.normal(0.15, 0.03)
        for (u, v), length in zip(starts, lengths, strict=True):
            end = (int(u + slant * length), int(v + length))
            cv2.line(layer, (int(u), int(v)), end, (0.12, 0.12, 0.13), 1, cv2.LINE_AA)
        return layer
