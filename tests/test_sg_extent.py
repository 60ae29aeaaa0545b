"""Lights that know their extent: the energy lobes of a box light and sg-extent."""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap, quadrature
from domega.environment.io import load_environment
from domega.estimator.approximations import estimate, lobe_quadrature
from domega.estimator.reference import reference
from domega.selection import build_lights
from domega.selection.lightset import LOBE_SPLIT
from domega.shading import orthographic_sphere
from domega.sphere import LatLong

#: the claim protected here: sg-extent's error at most half the point-light error at equal light count
ISSUE_RATIO = 2.0
#: sums of a few hundred float64 terms
SUM_RTOL = 1e-12
#: log map of the exponential map's nodes: atan2 and sin round trip
ANGLE_ATOL = 1e-12


def rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def point_error(env, brdf, pts, lights, ref):
    """The better of the two point-light estimators of a box set (energy centroid, nearest cell)."""
    return min(rel(estimate(n, env, brdf, pts, lights).radiance, ref) for n in ("eq16-dirac", "eq18-box-point"))


def log_map(d, z, t):
    """Tangent-plane coordinates (x along t, y along z x t) of unit vectors d about axis z."""
    b = np.cross(z, t)
    cos = np.einsum("...k,...k->...", d, z)
    x, y = np.einsum("...k,...k->...", d, t), np.einsum("...k,...k->...", d, b)
    s = np.hypot(x, y)
    f = np.where(s > 0, np.arctan2(s, cos) / np.where(s > 0, s, 1.0), 1.0)
    return f * x, f * y


def sun_sky(frac: float = 0.1) -> EnvironmentMap:
    """A blue sky brightening towards +Y and +X and a 2.5 degree sun holding ``frac`` of the power."""
    part = LatLong(128, 64)
    d = EnvironmentMap(part, np.ones((part.size, 3))).directions
    sa = part.solid_angles
    sun = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])
    # (not symmetric about any plane of cells, so no cell lies on a lobe's cut: no ties)
    rad = ((0.3 + 0.7 * np.clip(d[:, 1], 0.0, 1.0)) * (1.0 + 0.3 * d[:, 0] + 0.1 * d[:, 2]))[:, None] * np.array([0.5, 0.7, 1.0])
    disk = d @ sun > np.cos(np.radians(2.5))
    sky = float((rad[:, 1] * sa).sum())
    rad[disk] = frac / (1.0 - frac) * sky / sa[disk].sum() * np.array([1.2, 1.0, 0.8])
    return EnvironmentMap(part, rad), sun, disk


# ---- the cubature ---------------------------------------------------------------------------------

@pytest.mark.parametrize("m", (1, 4, 16, 64))
def test_lobe_quadrature_has_the_lobes_first_and_second_moments(m):
    # The product rule integrates r^2 exactly (Gauss-Laguerre in r^2 / 2, n_phi equal azimuths):
    # the log map of the nodes has mean 0 and covariance diag(sigma^2) in (tangent, bitangent).
    z = np.array([[0.48, -0.6, 0.64], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    t = np.array([[0.8, 0.64, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    sigma = np.array([[0.3, 0.1], [0.02, 0.02], [0.5, 0.0], [0.0, 0.0]])
    dirs, w, ptr = lobe_quadrature(z, t, sigma, m)
    assert ptr[-1] == len(w) == len(dirs) and ptr[4] - ptr[3] == 1  # a point lobe keeps one direction
    np.testing.assert_allclose(np.add.reduceat(w, ptr[:-1]), 1.0, rtol=SUM_RTOL)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, rtol=SUM_RTOL)
    np.testing.assert_allclose(dirs[ptr[3]], z[3], atol=ANGLE_ATOL)
    for i in range(3):
        sl = slice(ptr[i], ptr[i + 1])
        x, y = log_map(dirs[sl], z[i], t[i])
        wi = w[sl]
        assert abs(wi @ x) < ANGLE_ATOL and abs(wi @ y) < ANGLE_ATOL
        if m >= 4:  # one ring of >= 3 azimuths integrates cos^2, sin^2 and cos sin exactly
            np.testing.assert_allclose([wi @ (x * x), wi @ (y * y)], sigma[i] ** 2, rtol=1e-10, atol=ANGLE_ATOL)
            assert abs(wi @ (x * y)) < ANGLE_ATOL


# ---- the lobes of a box light ------------------------------------------------------------------------

def lobe_twin(env, lights):
    """NumPy twin of the lobe fit: bright cells and the rest, each cut across its major axis."""
    labels, count, d = lights.selection.labels, lights.count, env.directions
    e, sa = env.irradiance, env.partition.solid_angles
    lum = np.maximum(e @ LUMINANCE_WEIGHTS, 0.0)
    mean = np.bincount(labels, lum, count) / np.bincount(labels, sa, count)
    comp = 2 * labels + (lum / sa > LOBE_SPLIT * mean[labels])
    for stage in range(2):
        m = 2 * count * (stage + 1)
        c = np.stack([np.bincount(comp, lum * d[:, k], m) for k in range(3)], axis=1)
        z = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-300)
        if stage == 0:
            # major axis: the leading eigenvector of the lobe's energy-weighted tangent covariance
            axis = np.zeros((m, 3))
            for j in np.unique(comp):
                cells = comp == j
                p = d[cells] - np.outer(d[cells] @ z[j], z[j])
                ang = np.arccos(np.clip(d[cells] @ z[j], -1, 1))
                nrm = np.linalg.norm(p, axis=1)
                v = p * np.where(nrm > 0, ang / np.where(nrm > 0, nrm, 1), 0)[:, None]
                cov = (lum[cells, None, None] * v[:, :, None] * v[:, None, :]).sum(0)
                axis[j] = np.linalg.eigh(cov)[1][:, -1]
            comp = 2 * comp + (np.einsum("ik,ik->i", d, axis[comp]) > 0)
    return comp, z


def test_lobes_are_the_moments_of_their_cells():
    env, _, _ = sun_sky()
    lights = build_lights(env, "median_cut", 12)
    lb = lights.lobes
    comp, z = lobe_twin(env, lights)
    keep = np.unique(comp)
    # The twin's major axis may point the other way, swapping the two halves of a part: match
    # each lobe to the twin's lobe of the same part with the nearest direction.
    assert len(keep) == len(lb.light)
    match = np.empty(len(keep), dtype=np.int64)
    for i, (light, d) in enumerate(zip(lb.light, lb.direction)):
        same = keep[keep // 4 == light]
        match[i] = same[np.argmax(z[same] @ d)]
    assert len(np.unique(match)) == len(keep)
    np.testing.assert_allclose(lb.direction, z[match], atol=1e-12)
    # every light's lobes sum to its power; the frames are orthonormal; sigma is sorted
    np.testing.assert_allclose(np.add.reduceat(lb.power, np.searchsorted(lb.light, np.arange(lights.count))),
                               lights.power, rtol=SUM_RTOL)
    np.testing.assert_allclose(np.einsum("ik,ik->i", lb.direction, lb.tangent), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(lb.tangent, axis=1), 1.0, rtol=SUM_RTOL)
    assert np.all(lb.sigma[:, 0] >= lb.sigma[:, 1]) and np.all(lb.sigma[:, 1] >= 0)
    # sigma_1^2 + sigma_2^2 is the lobe's energy-weighted mean squared angle about its direction
    lum = np.maximum(env.irradiance @ LUMINANCE_WEIGHTS, 0.0)
    ang = np.arccos(np.clip(np.einsum("ik,ik->i", env.directions, z[comp]), -1, 1))
    msq = np.bincount(comp, lum * ang ** 2, 4 * lights.count)[keep] / np.bincount(comp, lum, 4 * lights.count)[keep]
    np.testing.assert_allclose((lb.sigma ** 2).sum(1), msq[np.searchsorted(keep, match)], rtol=1e-7, atol=1e-14)


def test_lobe_axes_and_widths_are_the_eigen_decomposition_of_their_covariance():
    # The anisotropy itself (the test above checks only rotation-invariant sums): sigma^2 are the
    # two nonzero eigenvalues of each lobe's energy-weighted covariance of the log map about its
    # direction, and the tangent is the major eigenvector, up to sign (NumPy eigh twin).
    env, _, _ = sun_sky()
    lights = build_lights(env, "median_cut", 12)
    lb = lights.lobes
    comp, z = lobe_twin(env, lights)
    d, lum = env.directions, np.maximum(env.irradiance @ LUMINANCE_WEIGHTS, 0.0)
    checked = 0
    for i, (light, zi) in enumerate(zip(lb.light, lb.direction)):
        same = np.unique(comp[comp // 4 == light])
        j = same[np.argmax(z[same] @ zi)]
        cells = comp == j
        p = d[cells] - np.outer(d[cells] @ z[j], z[j])
        nrm = np.linalg.norm(p, axis=1)
        ang = np.arctan2(nrm, d[cells] @ z[j])
        v = p * np.where(nrm > 0, ang / np.where(nrm > 0, nrm, 1.0), 0.0)[:, None]
        w = lum[cells]
        cov = (w[:, None, None] * v[:, :, None] * v[:, None, :]).sum(0) / w.sum()
        val, vec = np.linalg.eigh(cov)  # ascending; the smallest is ~0 (the normal z[j])
        # variances, not sigmas: a rank-1 lobe's minor eigenvalue is rounding (1e-21 rad^2)
        np.testing.assert_allclose(lb.sigma[i] ** 2, val[[2, 1]], rtol=1e-7, atol=1e-12 * val[2] + 1e-18)
        if val[2] > 1e-12 and val[2] - val[1] > 1e-3 * val[2]:  # a well-defined major axis (not one cell)
            assert abs(vec[:, 2] @ lb.tangent[i]) == pytest.approx(1.0, abs=1e-8), i
            checked += 1
    assert checked >= len(lb.light) // 2  # most lobes are anisotropic: the axis check is not vacuous


def test_a_small_bright_source_keeps_its_own_lobe():
    # No smearing: the sun's power stays in lobes no wider than the sun, centred on it, although
    # its region also holds dim sky (the region's RMS spread, which its single vMF fits, is 3x wider).
    env, sun, disk = sun_sky(0.1)
    lights = build_lights(env, "median_cut", 16)
    lb = lights.lobes
    radius = np.radians(2.5)
    sharp = (lb.sigma[:, 0] < radius) & (lb.direction @ sun > np.cos(radius))
    sun_power = env.irradiance[disk].sum(0)
    np.testing.assert_allclose(lb.power[sharp].sum(0), sun_power, rtol=0.01)  # 1%: sky cells inside the disk
    region = lights.selection.labels[np.flatnonzero(disk)[0]]
    assert lights.spread[region] > 2 * radius  # measured 0.139 rad, 3.2 sun radii


# ---- sg-extent halves the point-light error ----------------------------------------------------------------

@pytest.mark.parametrize("spec", ("ggx:alpha=0.05", "ggx:alpha=0.2,f0=0.04"))
def test_sg_extent_halves_the_point_light_error_under_a_sun(spec):
    env, _, _ = sun_sky(0.1)
    pts = orthographic_sphere(16)
    brdf = parse_brdf(spec)
    ref = reference(quadrature(env), brdf, pts).radiance
    for count in (16, 64):
        lights = build_lights(env, "median_cut", count)
        # Measured: ratio 6.0 and 7.6 (alpha 0.05), 3.6 and 11 (alpha 0.2, f0 0.04) at L = 16, 64.
        sg = rel(estimate("sg-extent", env, brdf, pts, lights).radiance, ref)
        assert sg < point_error(env, brdf, pts, lights, ref) / ISSUE_RATIO, count


@pytest.mark.parametrize("name", ("studio", "sky", "warehouse"))
def test_sg_extent_halves_the_point_light_error_on_shared_maps(hdri_dir, name):
    # studio: where the single vMF per region fell short (1.0-1.9x); sky: the sun; warehouse: the
    # hardest at L = 16 (1.7x for the single vMF). Measured at 16x16, L = 16 / 64:
    # studio 14 / 14 (alpha 0.05, f0 0.04), 53 / 17 (alpha 0.2); sky 2.8 / 7.8, 8.2 / 10;
    # warehouse 5.9 / 6.9, 6.5 / 11.
    env = load_environment(hdri_dir / f"{name}.exr", warn=False)
    pts = orthographic_sphere(16)
    for spec in ("ggx:alpha=0.05,f0=0.04", "ggx:alpha=0.2"):
        brdf = parse_brdf(spec)
        ref = reference(quadrature(env), brdf, pts).radiance
        for count in (16, 64):
            lights = build_lights(env, "median_cut", count)
            sg = rel(estimate("sg-extent", env, brdf, pts, lights).radiance, ref)
            assert sg < point_error(env, brdf, pts, lights, ref) / ISSUE_RATIO, (spec, count)


# ---- lights.json lobes and the command line ----------------------------------------------------------

def test_lights_json_lobes_are_validated(tmp_path):
    import json

    from domega.errors import DomegaError
    from domega.selection import load_lights

    env, _, _ = sun_sky()
    path = build_lights(env, "median_cut", 6).save(tmp_path / "ok.json")
    good = json.loads(path.read_text())
    back = load_lights(path, env)
    np.testing.assert_array_equal(back.lobes.power, build_lights(env, "median_cut", 6).lobes.power)
    assert not back.lobes.power.flags.writeable  # shared by every estimate: read-only

    def edited(change):
        data = json.loads(json.dumps(good))
        change(data["lights"])
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(data))
        return bad

    def scale_power(lights):
        lights[2]["power"] = [2.0 * v for v in lights[2]["power"]]

    cases = [
        (scale_power, "light 2's lobes sum to power"),
        (lambda lights: lights[3].pop("lobes"), "5 of 6 lights carry \"lobes\" (light 3 does not)"),
        (lambda lights: lights[1]["lobes"][0].update(tangent=[1.0, 1.0, 0.0]), "light 1, lobe 0: \"tangent\" is not a unit"),
        (lambda lights: lights[0]["lobes"][1].update(sigma=[0.1, -0.01]), "light 0, lobe 1: \"sigma\" must be >= 0"),
        (lambda lights: lights[4]["lobes"][0].update(direction=[0.0, 1.0]), "light 4, lobe 0: \"direction\" must be a list of 3"),
    ]
    for change, phrase in cases:
        bad = edited(change)
        with pytest.raises(DomegaError) as err:
            load_lights(bad, env)
        assert str(bad) in str(err.value) and phrase in str(err.value), str(err.value)
    # Removing every light's lobes is the documented way out: sg-extent falls back to the vMF lobe.
    assert load_lights(edited(lambda lights: [l_.pop("lobes") for l_ in lights]), env).lobes is None


def test_render_samples_sets_sg_extent_nodes_per_lobe(cli, tmp_path):
    # --samples gave sg-extent's lobe points before --count did: it still does.
    from domega.environment.io import read_image, save_environment

    env, _, _ = sun_sky()
    path = save_environment(tmp_path / "sky.exr", env)
    lights = build_lights(env, "median_cut", 8).save(tmp_path / "l.json")
    render = ("render", path, "--brdf", "ggx:alpha=0.2", "--res", "8", "--lights", lights, "--estimator", "sg-extent")
    assert cli(*render, "--samples", "16", "-o", tmp_path / "s.exr").code == 0
    assert cli(*render, "--count", "16", "-o", tmp_path / "c.exr").code == 0
    assert cli(*render, "-o", tmp_path / "d.exr").code == 0
    s, c, d = (read_image(tmp_path / f"{n}.exr") for n in "scd")
    np.testing.assert_array_equal(s, c)
    assert not np.array_equal(s, d)  # the default is SG_NODES = 64, not 16
    r = cli(*render, "--samples", "16", "--count", "32", "-o", tmp_path / "x.exr")
    assert r.code == 2 and "--samples 16 and --count 32 both give the cubature nodes per lobe" in r.err
