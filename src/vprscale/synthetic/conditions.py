"""Capture conditions of the synthetic world: how day, dusk, night, winter, fog and rain change
the palette at draw time and the image afterwards (:mod:`vprscale.synthetic.render`)."""

from __future__ import annotations

from dataclasses import dataclass

Color = tuple[float, float, float]


@dataclass(frozen=True)
class Condition:
    """How one capture condition changes the palette and the image (all colours RGB in [0, 1])."""

    name: str
    sky_top: Color
    sky_horizon: Color
    ambient: Color
    cloud_color: Color
    cloud_cover: tuple[float, float]
    haze_color: Color
    haze_distance_m: float
    window_lit_fraction: float
    lamp_intensity: float
    vehicle_lights: bool
    noise_sigma: float
    snow: bool = False
    rain: bool = False


CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition(
            name="day",
            sky_top=(0.32, 0.52, 0.85),
            sky_horizon=(0.74, 0.83, 0.93),
            ambient=(1.0, 1.0, 1.0),
            cloud_color=(0.97, 0.97, 0.98),
            cloud_cover=(0.1, 0.5),
            haze_color=(0.74, 0.83, 0.93),
            haze_distance_m=1800.0,
            window_lit_fraction=0.0,
            lamp_intensity=0.0,
            vehicle_lights=False,
            noise_sigma=0.006,
        ),
        Condition(
            name="dusk",
            sky_top=(0.22, 0.2, 0.42),
            sky_horizon=(0.95, 0.55, 0.3),
            ambient=(0.62, 0.45, 0.36),
            cloud_color=(0.85, 0.45, 0.38),
            cloud_cover=(0.1, 0.45),
            haze_color=(0.8, 0.5, 0.35),
            haze_distance_m=900.0,
            window_lit_fraction=0.15,
            lamp_intensity=0.5,
            vehicle_lights=True,
            noise_sigma=0.015,
        ),
        Condition(
            name="night",
            sky_top=(0.015, 0.02, 0.045),
            sky_horizon=(0.14, 0.1, 0.08),
            ambient=(0.07, 0.07, 0.09),
            cloud_color=(0.17, 0.13, 0.11),
            cloud_cover=(0.0, 0.6),
            haze_color=(0.06, 0.05, 0.05),
            haze_distance_m=600.0,
            window_lit_fraction=0.3,
            lamp_intensity=1.0,
            vehicle_lights=True,
            noise_sigma=0.035,
        ),
        Condition(
            name="winter",
            sky_top=(0.74, 0.76, 0.8),
            sky_horizon=(0.9, 0.9, 0.92),
            ambient=(1.0, 1.0, 1.03),
            cloud_color=(0.8, 0.81, 0.83),
            cloud_cover=(0.4, 0.9),
            haze_color=(0.9, 0.9, 0.92),
            haze_distance_m=700.0,
            window_lit_fraction=0.05,
            lamp_intensity=0.0,
            vehicle_lights=False,
            noise_sigma=0.008,
            snow=True,
        ),
        Condition(
            name="fog",
            sky_top=(0.8, 0.81, 0.82),
            sky_horizon=(0.8, 0.81, 0.82),
            ambient=(0.85, 0.86, 0.88),
            cloud_color=(0.8, 0.81, 0.82),
            cloud_cover=(0.0, 0.0),
            haze_color=(0.8, 0.81, 0.82),
            haze_distance_m=28.0,
            window_lit_fraction=0.05,
            lamp_intensity=0.3,
            vehicle_lights=True,
            noise_sigma=0.01,
        ),
        Condition(
            name="rain",
            sky_top=(0.38, 0.4, 0.44),
            sky_horizon=(0.55, 0.57, 0.6),
            ambient=(0.55, 0.57, 0.62),
            cloud_color=(0.42, 0.43, 0.46),
            cloud_cover=(0.6, 1.0),
            haze_color=(0.55, 0.57, 0.6),
            haze_distance_m=250.0,
            window_lit_fraction=0.1,
            lamp_intensity=0.3,
            vehicle_lights=True,
            noise_sigma=0.025,
            rain=True,
        ),
    )
}


def get_condition(name: str) -> Condition:
    """Return the condition called ``name``; raise ``ValueError`` naming it if unknown."""
    try:
        return CONDITIONS[name]
    except KeyError:
        raise ValueError(
            f"unknown condition {name!r}; known conditions: {', '.join(CONDITIONS)}"
        ) from None
