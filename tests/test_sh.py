"""SH irradiance (CONV-SH): the basis, the projection with exact Delta omega, and each engine's
own reconstruction formula against the exact Lambert irradiance."""

import math

import numpy as np

from domega.engine import prefilter as P
from domega.engine import sh
from domega.environment import EnvironmentMap, read
from domega.sphere import LatLong


def _quadrature(w=256, h=128):
    p = LatLong(w, h)
    return p.directions, p.solid_angles


def test_basis_is_orthonormal():
    d, sa = _quadrature(512, 256)
    y = sh.basis(d, 4)
    gram = (y * sa[:, None]).T @ y
    np.testing.assert_allclose(gram, np.eye(25), atol=2e-4)  # the lat-long quadrature's error at 512 x 256


def test_basis_matches_the_closed_forms():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = d.T
    y9 = sh.basis(d, 2)
    ref = np.stack([np.full_like(x, 0.5 / math.sqrt(math.pi)), 0.488603 * y, 0.488603 * z, 0.488603 * x,
                    1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3 * z * z - 1), 1.092548 * x * z,
                    0.546274 * (x * x - y * y)], axis=1)
    np.testing.assert_allclose(y9, ref, atol=2e-6)  # three.js's 6-digit constants


def _quadratic_map():
    # Radiance of degree <= 2: its clamped-cosine convolution is exactly band-limited to l <= 2,
    # so SH9 reproduces the irradiance up to the map's own quadrature.
    p = LatLong(256, 128)
    d = p.directions
    rad = np.stack([1.0 + 0.5 * d[:, 1], 1.0 + 0.3 * d[:, 0] * d[:, 2], 2.0 - d[:, 2] ** 2 + 0.2 * d[:, 0]], axis=1)
    return EnvironmentMap(p, rad)


def test_each_engines_reconstruction_is_the_exact_irradiance():
    env = _quadratic_map()
    rd = read(env)
    coeffs = sh.project_irradiance(rd.map.directions, rd.map.irradiance, 2)
    conv = sh.conventions(coeffs)
    rng = np.random.default_rng(2)
    n = rng.normal(size=(64, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    exact = P.brute_force(n, rd.map.directions, rd.map.irradiance, rd.map.partition.solid_angles, None)
    tol = 2e-3  # the 256 x 128 map's box reading of a smooth function, and three.js's 6-digit constants
    np.testing.assert_allclose(sh.evaluate(coeffs, n), exact, rtol=tol)
    np.testing.assert_allclose(sh.threejs_irradiance(conv["threejs"], n), exact, rtol=tol)
    np.testing.assert_allclose(math.pi * sh.filament_irradiance(conv["filament"], n), exact, rtol=tol)


def test_window_is_per_band_and_keeps_rotation_invariance():
    f = sh.window_factors(4, 0.01)
    for l in range(5):
        band = f[l * l:(l + 1) ** 2]
        assert np.all(band == band[0])  # the same factor for m = -l..l
    assert f[0] == 1.0 and np.all(np.diff([f[l * l] for l in range(5)]) < 0)
    np.testing.assert_array_equal(sh.window_factors(2, None), np.ones(9))


def test_window_reduces_negative_irradiance_on_a_sun():
    p = LatLong(128, 64)
    img = np.full((64, 128, 3), 0.05)
    img[10, 30] = 2e4
    env = EnvironmentMap.from_image(p, img)
    rd = read(env)
    dirs = p.directions
    neg = []
    for window in (None, 0.5):
        c = sh.project_irradiance(rd.map.directions, rd.map.irradiance, 2, window=window)
        neg.append(int((sh.evaluate(c, dirs)[:, 1] < 0).sum()))
    # SH9 of a point sun dips to -0.04 of its peak opposite it; a window of 0.5 damps band 1 to
    # 1/3 and band 2 to 1/19, which leaves 0.25 - 0.167 + 0.016 > 0 (a weak one can add negatives)
    assert neg[0] > 0 and neg[1] == 0
