"""The sun: the dominant compact source of a map, cut out into a directional light (CONV-SUN).

Region: the brightest cell (luminance radiance) and every cell within ``SEARCH_DEG`` of it whose
luminance radiance is at least ``THRESHOLD`` of the peak's. Its fill: the mean RGB radiance of
the ring of cells between the region's radius and twice it (at least ``SEARCH_DEG``), capped per
cell and channel at the cell's own radiance. The residual map keeps fill x Delta omega in each
cut cell; the sun carries the rest,

    E_sun = sum_{k in region} (R^Delta_k - fill_k Delta w_k)   (W m^-2, RGB),

so sun + residual = the full map's power, per channel, exactly (to rounding). Its direction is
the luminance-weighted mean direction of what it carries; its angular diameter that of the cap
with the region's solid angle, 2 acos(1 - Omega / 2 pi); its illuminance 683 lm/W times the
Rec. 709 luminance of E_sun (the photopic weights on linear RGB, CONV-UNITS). A region larger
than ``MAX_SOLID_ANGLE`` sr is no compact source: no sun (and a warning).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap
from ..errors import DomegaWarning
from .types import Sun

#: cells within this angle of the peak are candidates (degrees)
SEARCH_DEG = 5.0
#: fraction of the peak's luminance radiance a cell must reach to belong to the sun
THRESHOLD = 0.02
#: largest solid angle of a compact source (sr): a cap of about 8 degrees diameter
MAX_SOLID_ANGLE = 0.015
#: a sun must carry more than this fraction of its region's luminance power above the surround
SURROUND_MARGIN = 1e-6
#: lumens per watt of the photopic luminous efficacy
LUMENS_PER_WATT = 683.0


def cut_sun(env: EnvironmentMap, search_deg: float = SEARCH_DEG, threshold: float = THRESHOLD):
    """(Sun or None, residual R^Delta (K, 3)) of ``env`` (its cells, world frame; module docstring)."""
    e = env.irradiance
    lum = env.luminance
    peak = int(np.argmax(lum))
    d = env.directions
    cos_peak = d @ d[peak]
    near = cos_peak >= math.cos(math.radians(search_deg))
    region = near & (lum >= threshold * lum[peak])
    sa = env.partition.solid_angles
    omega = float(sa[region].sum())
    if omega > MAX_SOLID_ANGLE or lum[peak] <= 0.0:
        warnings.warn(DomegaWarning(f"--sun auto: no compact source in {env.name or 'the map'} (the brightest "
                                    f"region covers {omega:.3g} sr); prefiltering the whole map"), stacklevel=2)
        return None, np.array(e)
    radius = max(float(np.arccos(np.clip(cos_peak[region].min(), -1, 1))), math.radians(0.5))
    ring = (cos_peak < math.cos(radius)) & (cos_peak >= math.cos(max(2.0 * radius, math.radians(search_deg))))
    ring &= ~region
    fill = (e[ring].sum(axis=0) / sa[ring].sum()) if ring.any() else np.zeros(3)
    rad = env.radiance[region]
    fill_k = np.minimum(fill[None, :], rad)
    residual = np.array(e)
    residual[region] = fill_k * sa[region][:, None]
    carried = e[region] - residual[region]  # what the sun carries, per cell (>= 0)
    e_sun = carried.sum(axis=0)
    w = carried @ LUMINANCE_WEIGHTS
    axis = (w[:, None] * d[region]).sum(axis=0)
    if not w.sum() > SURROUND_MARGIN * float((e[region] @ LUMINANCE_WEIGHTS).sum()) or not np.linalg.norm(axis) > 0.0:
        # the region is no brighter than its surround (to rounding): there is nothing to cut
        warnings.warn(DomegaWarning(f"--sun auto: the brightest region of {env.name or 'the map'} carries no "
                                    "luminance above its surround; prefiltering the whole map"), stacklevel=2)
        return None, np.array(e)
    axis /= np.linalg.norm(axis)
    diameter = math.degrees(2.0 * math.acos(max(-1.0, 1.0 - omega / (2.0 * math.pi))))
    sun = Sun(direction=axis, irradiance=e_sun, illuminance=float(LUMENS_PER_WATT * e_sun @ LUMINANCE_WEIGHTS),
              angular_diameter=diameter, cells=int(region.sum()))
    return sun, residual
