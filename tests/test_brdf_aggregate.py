"""BRDF-based aggregation in a local frame (seed Sec. 4): both forms converge to the reference.

The map is small and adversarial: a smooth sky with a 5-degree sun holding most of the power
(the case where box lookups smear or miss a source), on a 128 x 64 lat-long map.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, quadrature
from domega.estimator.local_frame import brdf_aggregate, brdf_regions
from domega.estimator.reference import reference
from domega.shading import orthographic_sphere
from domega.sphere import LatLong

BUDGETS = (4, 16, 64)
#: relative L2 error allowed at the largest budget (measured: fast 0.001-0.003, exact 0.02-0.04;
#: the exact form keeps the seed's solid-angle filter, whose error on a sun is first order in
#: the width of the sun's region)
TOL = {"fast": 0.02, "exact": 0.08}


def sun_map() -> EnvironmentMap:
    part = LatLong(128, 64)
    d = part.directions
    sky = 0.2 + 0.8 * np.clip(d[:, 1], 0.0, None)[:, None] * np.array([0.4, 0.6, 1.0])
    sun_dir = np.array([0.5, 0.6, 0.62]) / np.linalg.norm([0.5, 0.6, 0.62])
    sun = (d @ sun_dir > np.cos(np.deg2rad(5.0)))[:, None] * np.array([300.0, 270.0, 220.0])
    return EnvironmentMap(part, sky + sun)


def rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def scene():
    env = sun_map()
    pts = orthographic_sphere(10)
    return env, pts


@pytest.mark.parametrize("form", ["fast", "exact"])
@pytest.mark.parametrize("spec", ["lambert:albedo=0.8", "ggx:alpha=0.1"])
def test_error_decreases_with_the_budget(scene, spec, form):
    env, pts = scene
    brdf = parse_brdf(spec)
    ref = reference(quadrature(env), brdf, pts).radiance
    errs = [rel(brdf_aggregate(env, brdf, pts, n, 4, exact=form == "exact").radiance, ref) for n in BUDGETS]
    assert errs[0] > errs[1] > errs[2], errs
    assert errs[2] < TOL[form], errs


def test_fast_form_sums_a_one_hot_map_exactly():
    # One lit cell is among the budget's brightest cells: the fast form gives exactly its term.
    part = LatLong(64, 32)
    rad = np.zeros((part.size, 3))
    rad[part.locate(np.array([[0.3, 0.8, 0.52]]))[0]] = (50.0, 40.0, 30.0)
    env = EnvironmentMap(part, rad)
    pts = orthographic_sphere(8)
    brdf = parse_brdf("ggx:alpha=0.2")
    ref = reference(quadrature(env), brdf, pts).radiance
    got = brdf_aggregate(env, brdf, pts, 4, 2).radiance
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-15)


def test_regions_follow_the_defensive_mass():
    brdf = parse_brdf("ggx:alpha=0.1")
    reg = brdf_regions(brdf, 0.6, 32, 4, res=128)
    up = reg.grid.directions[:, 2] > 0
    # Every above-horizon region holds about 1/L of the defensive mass (median cut, up to the
    # cells a cut cannot divide); the BRDF mass is kept whole; the draws' solid angles add up to
    # the hemisphere in expectation (their mean over regions is exact per region: W_l / pdf).
    live = reg.region_weight > 0
    assert np.std(reg.region_weight[live]) / np.mean(reg.region_weight[live]) < 0.3
    assert reg.omega.sum() == pytest.approx(4 * np.pi)
    assert not np.any(reg.labels[up][:, None] == np.flatnonzero(~live)[None, :])
    assert reg.footprint.sum() == pytest.approx(2 * np.pi, rel=0.2)
