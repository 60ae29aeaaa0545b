"""The sun cut (CONV-SUN): direction, diameter, exact power split, and the bake with --sun auto."""

import math
import warnings

import numpy as np
import pytest

from domega.engine import prefilter as P
from domega.engine.sun import LUMENS_PER_WATT, cut_sun
from domega.environment import EnvironmentMap
from domega.errors import DomegaWarning
from domega.sphere import LatLong


def _disk_map(radius_deg=1.5, w=512, h=256):
    p = LatLong(w, h)
    d = p.directions
    axis = np.array([0.3, 0.8, -0.52])
    axis /= np.linalg.norm(axis)
    rad = np.tile([0.2, 0.3, 0.5], (p.size, 1))
    inside = d @ axis >= math.cos(math.radians(radius_deg))
    rad[inside] = (3e4, 2.8e4, 2.5e4)
    return EnvironmentMap(p, rad), axis, inside


def test_sun_direction_diameter_and_exact_power():
    env, axis, inside = _disk_map()
    sun, residual = cut_sun(env)
    assert sun is not None and sun.cells == inside.sum()
    assert math.degrees(math.acos(min(1, sun.direction @ axis))) < 0.36  # half a cell (0.35 deg)
    assert abs(sun.angular_diameter - 3.0) < 0.1  # the cut region's area as a cap, cells ~0.7 deg
    np.testing.assert_allclose(sun.irradiance + residual.sum(axis=0), env.power, rtol=1e-12)  # summation order
    # the residual keeps the sky level in the cut cells
    fill = residual[inside] / env.partition.solid_angles[inside][:, None]
    assert np.abs(fill - [0.2, 0.3, 0.5]).max() < 1e-12

    assert abs(sun.illuminance - LUMENS_PER_WATT * sun.irradiance @ [0.2126, 0.7152, 0.0722]) < 1e-6


def test_no_compact_source_no_sun():
    env = EnvironmentMap(LatLong(64, 32), np.full((64 * 32, 3), 1.0))
    with pytest.warns(DomegaWarning, match="no compact source"):
        sun, residual = cut_sun(env)
    assert sun is None
    np.testing.assert_array_equal(residual, env.irradiance)


def test_bake_with_sun_prefilters_the_residual():
    env, axis, inside = _disk_map(w=128, h=64, radius_deg=3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = P.bake(env, size=8, lut=4, sun="auto", irradiance_size=4)
        full = P.bake(env, size=8, lut=4, irradiance_size=4)
    assert b.sun is not None
    # the residual's mip 0 holds (almost) no sun: its brightest texel is far below the full map's
    assert b.specular[0].max() < 0.01 * full.specular[0].max()


def test_a_region_no_brighter_than_its_surround_gives_no_sun():
    # A plateau out to 8 degrees (its peak at the centre, 1e-10 above the rest), dark beyond: the
    # 2-degree search region carries nothing above its ring, so there is no sun (and no division
    # by a zero axis).
    p = LatLong(512, 256)
    peak = np.array([0.0, 0.6, 0.8])
    c = p.directions @ peak
    rad = np.where((c >= math.cos(math.radians(8.0)))[:, None], 1.0 + 1e-10 * c[:, None], 0.0) * np.ones((1, 3))
    env = EnvironmentMap(p, rad)
    with pytest.warns(DomegaWarning, match="no luminance above its surround"):
        sun, residual = cut_sun(env, search_deg=2.0)
    assert sun is None
    np.testing.assert_array_equal(residual, env.irradiance)
