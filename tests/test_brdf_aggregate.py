"""BRDF-based aggregation in a local frame (seed Sec. 4): both forms converge to the reference.

The map is small and adversarial: a smooth sky with a 5-degree sun holding most of the power
(the case where box lookups smear or miss a source), on a 128 x 64 lat-long map.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, quadrature
from domega.estimator.local_frame import (DEFENSIVE, _bin_centres, _cached_regions, _cached_settings, brdf_aggregate,
                                         brdf_regions)
from domega.estimator.reference import evaluate_brdf, reference
from domega.shading import ShadingPoints, orthographic_sphere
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


def ggx_albedo(brdf, theta_o: float, res: int = 1024) -> float:
    """Directional albedo int F_r dw_i (green) by the midpoint rule on a fine upper hemisphere."""
    d = LatLong(2 * res, res).directions
    sa = LatLong(2 * res, res).solid_angles
    up = d[:, 2] > 0
    w_o = np.array([np.sin(theta_o), 0.0, np.cos(theta_o)])
    return float(evaluate_brdf(brdf, w_o, d[up], np.array([0.0, 0.0, 1.0]))[:, 1] @ sa[up])


GRAZING = np.radians([60.0, 70.0, 80.0])


def test_turned_draws_cover_the_upper_hemisphere_at_grazing_views():
    # The fast form is unbiased only if every direction above a point's horizon has a positive
    # draw density after its bin's draws are turned by gamma about b. Before the even mass
    # reached below the bin's horizon, 0.05%, 0.29% and 0.17% of the GGX albedo at 60, 70 and
    # 80 degrees (gamma -1.6, -2.3, -1.0 degrees) was never sampled.
    brdf = parse_brdf("ggx:alpha=0.1")
    count = 16
    bins, res = _cached_settings(brdf, count, DEFENSIVE)
    regions = _cached_regions(brdf, bins, count, 4, res, 0, DEFENSIVE)
    axes = np.array([r.axis for r in regions])
    part = LatLong(1024, 512)
    d, sa = part.directions, part.solid_angles
    up = d[:, 2] > 0
    d, sa = d[up], sa[up]
    for theta in GRAZING:
        b = min(int(theta / (0.5 * np.pi) * bins), bins - 1)
        gamma = axes[b] - np.interp(theta, _bin_centres(bins), axes)
        assert abs(gamma) <= regions[b].band + 1e-12
        w_o = np.array([np.sin(theta), 0.0, np.cos(theta)])
        f = evaluate_brdf(brdf, w_o, d, np.array([0.0, 0.0, 1.0]))[:, 1] * sa
        # undo the fast form's turn by -gamma: the point's grid frame -> its bin's grid frame
        cg, sg = np.cos(gamma), np.sin(gamma)
        in_bin = np.stack([cg * d[:, 0] + sg * d[:, 2], d[:, 1], -sg * d[:, 0] + cg * d[:, 2]], axis=1)
        covered = regions[b].weight[regions[b].grid.locate(in_bin)] > 0
        assert f[~covered].sum() == 0.0, np.degrees(theta)


def test_constant_map_gives_the_ggx_albedo_at_grazing_views():
    # The Lambert constant test cannot see gamma (a Lambert lobe's axis is n at every view).
    part = LatLong(256, 128)
    env = EnvironmentMap(part, np.ones((part.size, 3)))
    brdf = parse_brdf("ggx:alpha=0.1")
    n = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    for theta in GRAZING:
        t = np.cross(n, [0.3, 0.5, 0.7])
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        pts = ShadingPoints(n, np.cos(theta) * n + np.sin(theta) * t)
        got = brdf_aggregate(env, brdf, pts, 16, 256).radiance
        # 4096 stratified draws per point: measured noise 0.2-0.4% per seed at 512 x 256 (the
        # missed wedge was a 0.05-0.3% bias; the coverage test above is the sharp check).
        np.testing.assert_allclose(got, ggx_albedo(brdf, theta), rtol=0.01)


def test_fast_form_sums_a_hot_cell_on_a_constant_background():
    # Both paths carry energy: the hot cell (one of the L brightest) exactly, the background of
    # radiance 1 (Lambert reflects rho from it) by the pyramid lookups, with the brightest cells
    # cut out of the pyramid so nothing is counted twice.
    part = LatLong(64, 32)
    rad = np.ones((part.size, 3))
    hot = part.locate(np.array([[0.3, 0.8, 0.52]]))[0]
    rad[hot] = 2.0 / part.solid_angles[hot]  # R^Delta = 2: about as much as the background at its peak
    env = EnvironmentMap(part, rad)
    pts = orthographic_sphere(8)
    brdf = parse_brdf("lambert:albedo=0.8")
    ref = reference(quadrature(env), brdf, pts).radiance
    got = brdf_aggregate(env, brdf, pts, 16, 16).radiance
    lit = ref[:, 1] > 1.5 * 0.8  # points that see the hot cell
    assert lit.sum() > 5 and (~lit).sum() > 5
    # the background's share: 16 stratified draws per region (the Lambert constant test's 2%)
    np.testing.assert_allclose(got, ref, rtol=0.02)


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("layout", ["rotated", "cubemap"])
def test_fast_form_on_rotated_and_cubemap_maps(layout):
    # A rotated lat-long map is looked up through to_world; a cubemap is resampled to lat-long
    # first. Either way the fast form must stay within the plain map's tolerance. Measured at
    # L = 64: plain 0.0013 (Lambert) and 0.0006 (GGX 0.1); rotated, Lambert 0.0012-0.0083 over six
    # rotations (the same for every seed, so it comes from the geometry of the regions, not from
    # the draws); cubemap 0.0015 and 0.0008. Ignoring to_world would give 1.19.
    from domega.environment.resample import resample
    from domega.sphere import Cubemap

    plain = sun_map()
    env = (EnvironmentMap(plain.partition, plain.radiance, to_world=_rotation(3)) if layout == "rotated"
           else resample(plain, Cubemap(32)))
    pts = orthographic_sphere(10)
    for spec in ("lambert:albedo=0.8", "ggx:alpha=0.1"):
        brdf = parse_brdf(spec)
        ref = reference(quadrature(env), brdf, pts).radiance
        assert rel(brdf_aggregate(env, brdf, pts, 64, 4).radiance, ref) < TOL["fast"], (layout, spec)
