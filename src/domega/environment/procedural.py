"""domega's built-in environment: a procedural sky with a sun disk and a ground plane.

No download: ``domega demo`` and the tests build it here. Radiance values are chosen to look like
a clear day with an exposure of about 1: a blue-to-white sky gradient (about 0.3-1.0), a sun disk
of angular radius ``sun_radius_deg`` carrying about 80% of the sky's irradiance on a surface
facing it, and a grey ground (0.1-0.2) below the horizon.
"""

from __future__ import annotations

import numpy as np

from ..sphere import LatLong, direction_from_angles
from .envmap import EnvironmentMap


def sky(width: int = 512, height: int = 256, sun_elevation_deg: float = 35.0, sun_azimuth_deg: float = 60.0,
        sun_radius_deg: float = 2.0, sun_radiance: float = 800.0) -> EnvironmentMap:
    """A lat-long sky; the sun's azimuth is measured from -Z towards +X (the map's u * 360)."""
    part = LatLong(width, height)
    d = part.directions
    up = d[:, 1]
    el, az = np.deg2rad(sun_elevation_deg), np.deg2rad(sun_azimuth_deg)
    sun = direction_from_angles(np.pi / 2 - el, az)
    zenith = np.array([0.25, 0.45, 0.95])
    horizon = np.array([0.95, 0.95, 1.0])
    t = np.clip(up, 0.0, 1.0)[:, None] ** 0.5
    radiance = (1 - t) * horizon + t * zenith
    # a soft glow around the sun
    cos_sun = d @ sun
    radiance = radiance + 0.6 * np.exp((cos_sun - 1.0) * 20.0)[:, None] * np.array([1.0, 0.9, 0.7])
    ground = np.array([0.16, 0.14, 0.12]) * (0.6 + 0.4 * np.clip(-up, 0, 1))[:, None] ** 0.5
    radiance = np.where(up[:, None] < 0.0, ground, radiance)
    disk = cos_sun >= np.cos(np.deg2rad(sun_radius_deg))
    radiance[disk] = sun_radiance * np.array([1.0, 0.95, 0.85])
    return EnvironmentMap(part, radiance, name="sky-procedural", report={"layout": "latlong", "file": "<built-in sky>"})
