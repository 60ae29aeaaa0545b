"""The box image pyramid of a lat-long map (``environment.pyramid``), read by brdf-aggregate's lookups.

Oracles: a constant map reads back the constant at every level and every footprint; each level
holds the solid-angle mean of its blocks (power is kept level by level); and a lookup at the
finest level is the bilinear interpolation of the cell centres' radiance, written out here from
CONV-LATLONG (periodic in u, clamped in theta).
"""

from __future__ import annotations

import numpy as np

from domega.environment import EnvironmentMap
from domega.environment.pyramid import Pyramid
from domega.sphere import LatLong, direction_from_angles

#: a few float64 roundings per level and per interpolation
RTOL = 1e-13


def random_directions(n: int, seed: int) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_constant_map_gives_the_constant_at_every_level_and_footprint():
    part = LatLong(64, 32)
    rgb = np.array([0.3, 1.5, 7.0])
    env = EnvironmentMap(part, np.tile(rgb, (part.size, 1)))
    pyr = Pyramid(part, env.irradiance)
    assert [lv.shape for lv in pyr.levels] == [(32 >> j, 64 >> j, 3) for j in range(5)]
    for lv in pyr.levels:
        np.testing.assert_allclose(lv, np.broadcast_to(rgb, lv.shape), rtol=RTOL)
    d = random_directions(2000, 1)
    for footprint in (1e-6, pyr.cell_sa0, 10 * pyr.cell_sa0, 1.0, 4 * np.pi, 1e3):
        out = pyr.lookup(d, np.full(len(d), footprint))
        np.testing.assert_allclose(out, np.broadcast_to(rgb, out.shape), rtol=RTOL)


def test_levels_keep_the_power():
    part = LatLong(32, 16)
    env = EnvironmentMap(part, np.random.default_rng(2).random((part.size, 3)))
    pyr = Pyramid(part, env.irradiance)
    for j, lv in enumerate(pyr.levels):
        coarse = LatLong(32 >> j, 16 >> j)
        power = (lv * coarse.to_image(coarse.solid_angles)[..., None]).sum(axis=(0, 1))
        np.testing.assert_allclose(power, env.power, rtol=RTOL)


def test_finest_level_lookup_is_bilinear_between_cell_centres():
    part = LatLong(16, 8)
    env = EnvironmentMap(part, np.random.default_rng(4).random((part.size, 3)))
    pyr = Pyramid(part, env.irradiance)
    img = env.image  # (H, W, 3) radiance at cell centres
    # Points at fractions (a, b) of the way between the centres of cells (i, j) and (i + 1, j + 1).
    rng = np.random.default_rng(5)
    i = rng.integers(0, part.width, 500)
    j = rng.integers(0, part.height - 1, 500)
    a, b = rng.random(500), rng.random(500)
    phi = (i + 0.5 + a) * (2.0 * np.pi / part.width)
    theta = (j + 0.5 + b) * (np.pi / part.height)
    want = ((1 - a) * (1 - b))[:, None] * img[j, i] + (a * (1 - b))[:, None] * img[j, (i + 1) % part.width] \
        + ((1 - a) * b)[:, None] * img[j + 1, i] + (a * b)[:, None] * img[j + 1, (i + 1) % part.width]
    d = direction_from_angles(theta, phi)
    np.testing.assert_allclose(pyr.lookup(d, np.full(len(d), 1e-9)), want, rtol=1e-10)
    # Above the first row's centres theta is clamped: the row's own values, interpolated in u.
    theta_top = np.full(500, 0.25 * np.pi / part.height)
    want_top = (1 - a)[:, None] * img[0, i] + a[:, None] * img[0, (i + 1) % part.width]
    np.testing.assert_allclose(pyr.lookup(direction_from_angles(theta_top, phi), np.full(500, 1e-9)), want_top,
                               rtol=1e-10)
