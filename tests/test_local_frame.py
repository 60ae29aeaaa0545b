"""Selections from the BRDF (seed Sec. 4) and lights that know their extent."""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, quadrature
from domega.environment.io import load_environment
from domega.environment.resample import resample
from domega.estimator.approximations import estimate
from domega.estimator.local_frame import brdf_aggregate
from domega.estimator.reference import reference
from domega.selection import build_lights
from domega.shading import orthographic_sphere
from domega.sphere import LatLong


def rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("exact", [False, True])
def test_constant_environment_gives_the_albedo(exact):
    part = LatLong(64, 32)
    env = EnvironmentMap(part, np.ones((part.size, 3)))
    pts = orthographic_sphere(8)
    brdf = parse_brdf("lambert:albedo=0.8")
    got = brdf_aggregate(env, brdf, pts, 16, 16, exact=exact).radiance
    # Lambert under L = 1 reflects rho; the map cells are a few degrees wide, and the fast form
    # estimates each region's integral from 16 stratified draws (2% budget).
    np.testing.assert_allclose(got, 0.8, rtol=0.02)


def test_exact_brdf_aggregation_converges_with_the_region_count(hdri_dir):
    env = resample(load_environment(hdri_dir / "forest.exr", warn=False), LatLong(128, 64))
    pts = orthographic_sphere(8)
    brdf = parse_brdf("lambert:albedo=0.8")
    ref = reference(quadrature(env), brdf, pts).radiance
    errs = [rel(brdf_aggregate(env, brdf, pts, n, 4, exact=True).radiance, ref) for n in (4, 16, 64)]
    # Measured on forest (512x256, 24x24 sphere): 0.082, 0.023, 0.007 for 16, 64, 256 regions.
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.05


def test_sg_extent_of_point_lights_is_the_dirac_estimator():
    part = LatLong(64, 32)
    rng = np.random.default_rng(4)
    env = EnvironmentMap(part, rng.random((part.size, 3)))
    pts = orthographic_sphere(8)
    brdf = parse_brdf("ggx:alpha=0.2")
    lights = build_lights(env, "fibonacci", 32)  # Dirac: sharpness inf
    a = estimate("sg-extent", env, brdf, pts, lights).radiance
    b = estimate("eq16-dirac", env, brdf, pts, lights).radiance
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_sg_extent_beats_point_lights_on_a_sky(hdri_dir):
    env = load_environment(hdri_dir / "sky.exr", warn=False)
    pts = orthographic_sphere(16)
    brdf = parse_brdf("ggx:alpha=0.1")
    ref = reference(quadrature(env), brdf, pts).radiance
    lights = build_lights(env, "median_cut", 64)
    point = rel(estimate("eq16-dirac", env, brdf, pts, lights).radiance, ref)
    sg = rel(estimate("sg-extent", env, brdf, pts, lights).radiance, ref)
    # sg-extent must at least halve the point-light error; tests/test_sg_extent.py holds the measured ratios per map.
    assert sg < point / 2


def test_sharpness_follows_the_region_spread(hdri_dir):
    env = load_environment(hdri_dir / "studio.exr", warn=False)
    lights = build_lights(env, "median_cut", 64)
    k, s = lights.sharpness, lights.spread
    finite = np.isfinite(k) & (s > 1e-3)
    # For a concentrated vMF lobe E[theta^2] ~ 2 / kappa: the moment fit and the RMS spread agree in order.
    ratio = k[finite] * s[finite] ** 2 / 2
    assert np.median(ratio) == pytest.approx(1.0, rel=0.6)
    single = np.bincount(lights.selection.labels, minlength=lights.count) == 1
    assert np.all(~np.isfinite(k[single])) and np.all(s[single] == 0)
