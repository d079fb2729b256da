"""Light and ground cover of the two sample days: a bright summer afternoon and a grey winter one."""

from __future__ import annotations

from dataclasses import dataclass

from relattr_viz.sample.world import Ground

__all__ = ["GROUND_SUMMER", "GROUND_TEXTURE", "GROUND_WINTER", "SUMMER", "WINTER", "Season"]


@dataclass(frozen=True)
class Season:
    """Light and ground cover of one day. Colours are BGR in [0, 255]; angles in degrees."""

    name: str
    sky_zenith: tuple[float, float, float]
    sky_horizon: tuple[float, float, float]
    sun_azimuth: float
    """From north towards east, like yaw."""
    sun_elevation: float
    sun_glow: float
    ambient: float
    diffuse: float
    snow: bool
    foliage: bool
    haze: tuple[float, float, float]
    haze_distance: float
    shadow: float
    """How much a shadow darkens the ground (0 = no shadows)."""
    clouds: float
    """0 = clear, 1 = overcast."""
    exposure: float


SUMMER = Season(
    name="summer",
    sky_zenith=(205.0, 120.0, 45.0),
    sky_horizon=(250.0, 220.0, 185.0),
    sun_azimuth=200.0,
    sun_elevation=66.0,
    sun_glow=0.9,
    ambient=0.62,
    shadow=0.42,
    diffuse=0.55,
    snow=False,
    foliage=True,
    haze=(235.0, 215.0, 195.0),
    haze_distance=380.0,
    clouds=0.4,
    exposure=1.05,
)
WINTER = Season(
    name="winter",
    sky_zenith=(170.0, 160.0, 150.0),
    sky_horizon=(215.0, 212.0, 208.0),
    sun_azimuth=210.0,
    sun_elevation=17.0,
    sun_glow=0.35,
    ambient=0.55,
    shadow=0.18,
    diffuse=0.3,
    snow=True,
    foliage=False,
    haze=(210.0, 207.0, 204.0),
    haze_distance=190.0,
    clouds=0.8,
    exposure=0.92,
)

# Ground colours (BGR) per Ground class; the winter table replaces grass by snow.
GROUND_SUMMER = {
    Ground.LAWN: (60, 135, 80),
    Ground.FIELD: (75, 165, 150),
    Ground.ROAD: (88, 86, 84),
    Ground.MARKING: (40, 185, 225),
    Ground.SIDEWALK: (165, 168, 170),
    Ground.PARKING: (100, 98, 96),
    Ground.STRIPE: (225, 225, 225),
    Ground.FOREST: (35, 80, 65),
    Ground.PLAZA: (150, 160, 170),
}
GROUND_WINTER = {
    Ground.LAWN: (238, 234, 230),
    Ground.FIELD: (240, 236, 232),
    Ground.ROAD: (112, 110, 108),
    Ground.MARKING: (120, 160, 180),
    Ground.SIDEWALK: (200, 200, 200),
    Ground.PARKING: (150, 150, 150),
    Ground.STRIPE: (200, 200, 200),
    Ground.FOREST: (220, 218, 215),
    Ground.PLAZA: (190, 192, 195),
}
GROUND_TEXTURE = {  # strength of the fine texture per class
    Ground.LAWN: 0.35,
    Ground.FIELD: 0.45,
    Ground.ROAD: 0.18,
    Ground.MARKING: 0.1,
    Ground.SIDEWALK: 0.15,
    Ground.PARKING: 0.2,
    Ground.STRIPE: 0.05,
    Ground.FOREST: 0.6,
    Ground.PLAZA: 0.15,
}
