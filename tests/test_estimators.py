"""The seed's estimators of the reflection sum (seed Eqs. 3, 7, 13, 16, 18, Sec. 4).

Every estimator is checked against an independent dense NumPy evaluation of the seed's matrix
form R^Delta S S^+ F_r^T, with F_r a P x K matrix from ``evaluate_brdf`` and S, S^+ from the
selection, and against the reference sum where the seed says it is exact: with L = K lights, on
an equal-area partition for Eq. 3 (seed Sec. 2, condition 1), on a constant map for the
solid-angle filter, on a grey map for the lighting filter, and on a one-hot map (a lamp) for the
point-light forms. The cheap filters are checked to become the exact filter, and to be unbiased.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap, quadrature
from domega.environment.procedural import sky
from domega.environment.resample import resample
from domega.errors import DomegaError
from domega.estimator.approximations import (NEEDS_BOX, NEEDS_LIGHTS, SG_NODES, _subsample, estimate,
                                          lobe_quadrature, vmf_quadrature)
from domega.estimator.reference import evaluate_brdf, reference
from domega.selection import BOX_METHODS, DIRAC_METHODS, build_lights
from domega.selection.lightset import dirac_lights
from domega.shading import ShadingPoints, orthographic_sphere, perspective_sphere
from domega.sphere import Cubemap, HEALPix, LatLong

FOUR_PI = 4.0 * np.pi

#: kernel vs dense NumPy: the same float64 terms summed in another order (<= 192 terms per point,
#: the kernel's fastmath reassociates), measured against the largest pixel of the image
SUM_RTOL = 1e-12
#: the cheap filters averaged over N_SEEDS seeds: an unbiased mean within 5 standard errors
N_SEEDS = 200

#: RGB albedo so that a swapped channel shows; a glossy lobe so that a wrong direction shows
BRDFS = ("lambert:albedo=0.2/0.5/0.9", "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
FILTERS = ("count", "solid-angle", "lighting")
PINV = {"count": "count", "solid-angle": "solid_angle", "lighting": "lighting"}
SMALL = [LatLong(16, 8), Cubemap(4), HEALPix(4)]


def points() -> ShadingPoints:
    """104 shading points: the orthographic sphere (w_o = +Z) and a perspective one (w_o varies)."""
    a, b = orthographic_sphere(8), perspective_sphere(8)
    return ShadingPoints(np.concatenate([a.normals, b.normals]), np.concatenate([a.view, b.view]))


POINTS = points()


def lamp_env(part, seed: int) -> EnvironmentMap:
    """A coloured, log-normal map with three small very bright cells."""
    rng = np.random.default_rng(seed)
    radiance = np.exp(rng.normal(0.0, 1.0, (part.size, 3)))
    radiance[rng.choice(part.size, 3, replace=False)] *= 500.0
    return EnvironmentMap(part, radiance)


def dense_brdf(brdf, directions: np.ndarray, pts: ShadingPoints = POINTS) -> np.ndarray:
    """F_r (P, M, 3) for every shading point and direction: the seed's F_r matrix, per channel."""
    return evaluate_brdf(brdf, pts.view[:, None, :], directions[None, :, :], pts.normals[:, None, :])


def matrix_form(lighting: np.ndarray, s, s_plus, f: np.ndarray) -> np.ndarray:
    """(R^Delta S)(F_r S^{+T})^T per channel (seed Eq. 13), dense."""
    s = s.toarray() if hasattr(s, "toarray") else s
    s_plus = s_plus.toarray() if hasattr(s_plus, "toarray") else s_plus
    reduced_lighting = s.T @ lighting  # (L, 3)
    reduced_brdf = np.einsum("pkc,lk->plc", f, s_plus)  # (P, L, 3)
    return np.einsum("lc,plc->pc", reduced_lighting, reduced_brdf)


def assert_image_close(actual: np.ndarray, expected: np.ndarray, rtol: float = SUM_RTOL) -> None:
    """max |actual - expected| <= rtol * max |expected| (grazing pixels are tiny, not exact zeros)."""
    scale = np.abs(expected).max()
    assert scale > 0
    err = np.abs(actual - expected).max() / scale
    assert err <= rtol, f"relative error {err:.3e} > {rtol:.0e}"


def relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    return float(np.abs(actual - expected).max() / np.abs(expected).max())


def run(name, env, brdf, lights=None, **kw) -> np.ndarray:
    return estimate(name, env, brdf, POINTS, lights, **kw).radiance


def ref(env, brdf) -> np.ndarray:
    return reference(quadrature(env, "box"), brdf, POINTS).radiance


def applicable(lights) -> list[str]:
    """The estimators a light set can feed."""
    box = lights.selection.kind == "box"
    return [n for n in NEEDS_LIGHTS if box or n not in NEEDS_BOX]


# ---- the full sums --------------------------------------------------------------------------------

@pytest.mark.parametrize("part", SMALL, ids=lambda p: p.spec)
@pytest.mark.parametrize("spec", BRDFS)
def test_eq7_and_eq3_against_their_dense_forms(part, spec):
    env, brdf = lamp_env(part, 1), parse_brdf(spec)
    f = dense_brdf(brdf, env.directions)
    eq7 = run("eq7-weighted", env, brdf)
    np.testing.assert_array_equal(eq7, ref(env, brdf))  # Eq. 7 is the reference
    assert_image_close(eq7, np.einsum("kc,pkc->pc", env.irradiance, f))  # R^Delta F_r^T (Eq. 12)
    unweighted = env.radiance * (FOUR_PI / part.size)  # seed Eq. 3 with the constant 4 pi / K
    assert_image_close(run("eq3-unweighted", env, brdf), np.einsum("kc,pkc->pc", unweighted, f))


@pytest.mark.parametrize("spec", BRDFS)
def test_eq3_error_is_large_on_latlong_and_vanishes_on_an_equal_area_partition(spec):
    # seed Sec. 2, condition 1: the weights may be omitted only if every Delta omega_k = 4 pi / K.
    brdf = parse_brdf(spec)
    latlong = resample(sky(256, 128), LatLong(64, 32))
    err = relative_error(run("eq3-unweighted", latlong, brdf), ref(latlong, brdf))
    assert err > 0.1, err  # measured: 0.13 (lambert), 0.18 (lambert + ggx), of the brightest pixel
    healpix = resample(sky(256, 128), HEALPix(16))
    assert_image_close(run("eq3-unweighted", healpix, brdf), ref(healpix, brdf))


# ---- every estimator against the seed's matrix form ------------------------------------------------

@pytest.mark.parametrize("part", SMALL, ids=lambda p: p.spec)
@pytest.mark.parametrize("method", BOX_METHODS)
@pytest.mark.parametrize("spec", BRDFS)
def test_box_estimators_against_the_matrix_form(part, method, spec):
    env, brdf = lamp_env(part, 2), parse_brdf(spec)
    ls = build_lights(env, method, 12, seed=3)
    sel = ls.selection
    sa, e_lum = part.solid_angles, env.irradiance @ LUMINANCE_WEIGHTS
    lighting = env.radiance * (FOUR_PI / part.size) if method == "median_cut_unweighted" else env.irradiance
    f = dense_brdf(brdf, env.directions)
    expected = {
        "eq16-dirac": np.einsum("lc,plc->pc", ls.power, dense_brdf(brdf, ls.directions)),  # Eq. 16 at the centroids
        "eq18-box-point": matrix_form(lighting, sel.matrix, sel.delta().T, f),  # Eq. 18: S_box S_delta^T
    }
    for filt in FILTERS:
        exact = matrix_form(lighting, sel.matrix, sel.pinv(PINV[filt], sa, e_lum), f)  # Sec. 4
        expected[f"sec4-filter-{filt}"] = exact
        expected[f"sec4-filter-{filt}-cheap"] = exact  # with a sample budget >= every region's size
    largest = int(np.bincount(sel.labels).max())
    # sg-extent: each lobe's power times the BRDF averaged over the lobe's cubature directions
    lb = ls.lobes
    dirs, w, ptr = lobe_quadrature(lb.direction, lb.tangent, lb.sigma, SG_NODES)
    lobe = np.add.reduceat(w[None, :, None] * dense_brdf(brdf, dirs), ptr[:-1], axis=1)
    expected["sg-extent"] = np.einsum("lc,plc->pc", lb.power, lobe)
    assert set(expected) == set(applicable(ls))
    for name, want in expected.items():
        assert_image_close(run(name, env, brdf, ls, samples=largest), want)


@pytest.mark.parametrize("part", SMALL, ids=lambda p: p.spec)
@pytest.mark.parametrize("method", DIRAC_METHODS)
@pytest.mark.parametrize("spec", BRDFS)
def test_dirac_estimator_against_the_matrix_form(part, method, spec):
    env, brdf = lamp_env(part, 4), parse_brdf(spec)
    ls = build_lights(env, method, 12, seed=5)
    sel = ls.selection
    f = dense_brdf(brdf, env.directions)
    # Eq. 15-16: R^Delta S_delta S_delta^T F_r^T (S scaled by the Monte Carlo weights for importance)
    want = matrix_form(env.irradiance, sel.matrix, sel.pinv(), f)
    assert_image_close(run("eq16-dirac", env, brdf, ls), want)
    assert np.all(np.isinf(ls.sharpness))  # a point sample has no extent: sg-extent is Eq. 16
    assert_image_close(run("sg-extent", env, brdf, ls, samples=5), want)
    for name in NEEDS_BOX:
        with pytest.raises(DomegaError, match=f"--estimator {name} needs a box light set .* {method} is a Dirac set"):
            run(name, env, brdf, ls)


@pytest.mark.parametrize("filt", FILTERS)
@pytest.mark.parametrize("samples", (1, 3))
def test_cheap_filter_against_the_matrix_form_of_its_samples(filt, samples):
    # The cheap filter is Sec. 4 with a sampled pseudo-inverse: each region's row holds m cells of
    # weight 1/m drawn from the exact row. Build that row from the same draws, densely.
    env, brdf = lamp_env(LatLong(16, 8), 6), parse_brdf(BRDFS[1])
    ls = build_lights(env, "variance", 10)
    sel = ls.selection
    w = sel.member_weights(PINV[filt], env.partition.solid_angles, env.irradiance @ LUMINANCE_WEIGHTS)
    order = np.argsort(sel.labels, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(sel.labels, minlength=sel.count))])
    members, weights, new_ptr = _subsample(order, w[order], ptr, samples, 7)
    s_plus = np.zeros((sel.count, env.partition.size))
    for region in range(sel.count):
        rows = slice(new_ptr[region], new_ptr[region + 1])
        assert np.all(sel.labels[members[rows]] == region)  # samples stay in their region
        np.add.at(s_plus[region], members[rows], weights[rows])
    np.testing.assert_allclose(s_plus @ sel.matrix.toarray(), np.eye(sel.count), rtol=SUM_RTOL)  # S^+ S = I_L
    want = matrix_form(env.irradiance, sel.matrix, s_plus, dense_brdf(brdf, env.directions))
    assert_image_close(run(f"sec4-filter-{filt}-cheap", env, brdf, ls, samples=samples, seed=7), want)


@pytest.mark.parametrize("filt", ("lighting",))
def test_cheap_filter_is_unbiased(filt):
    # Stratified draws from the row's CDF: each draw has the exact filter as its mean. The three
    # filters share the sampler; the lighting one has the least uniform weights.
    env, brdf = lamp_env(LatLong(16, 8), 8), parse_brdf(BRDFS[1])
    ls = build_lights(env, "median_cut", 6)
    exact = run(f"sec4-filter-{filt}", env, brdf, ls)
    runs = np.stack([run(f"sec4-filter-{filt}-cheap", env, brdf, ls, samples=2, seed=s) for s in range(N_SEEDS)])
    mean, se = runs.mean(axis=0), runs.std(axis=0, ddof=1) / np.sqrt(N_SEEDS)
    assert np.all(np.abs(mean - exact) <= 5.0 * se + SUM_RTOL * np.abs(exact).max())
    assert relative_error(runs[0], exact) > 1e-3  # one seed alone is not the exact filter


@pytest.mark.parametrize("filt", FILTERS)
def test_cheap_filter_converges_to_the_exact_filter(filt):
    env, brdf = resample(sky(256, 128), LatLong(64, 32)), parse_brdf(BRDFS[1])
    ls = build_lights(env, "median_cut", 32)
    exact = run(f"sec4-filter-{filt}", env, brdf, ls)
    errors = {m: np.mean([np.sqrt(np.mean((run(f"sec4-filter-{filt}-cheap", env, brdf, ls, samples=m, seed=s)
                                            - exact) ** 2)) for s in range(4)]) / np.sqrt(np.mean(exact ** 2))
              for m in (1, 8, 64)}
    # measured: 0.09-0.13, 0.03, 0.003 of the RMS radiance for m = 1, 8, 64
    assert errors[8] < errors[1] / 2 and errors[64] < errors[8] / 2, errors
    largest = int(np.bincount(ls.selection.labels).max())
    assert_image_close(run(f"sec4-filter-{filt}-cheap", env, brdf, ls, samples=largest, seed=1), exact)


@pytest.mark.parametrize("filt", FILTERS)
def test_cheap_filter_repeats_for_a_seed_and_differs_between_seeds(filt):
    env, brdf = lamp_env(HEALPix(4), 9), parse_brdf(BRDFS[0])
    ls = build_lights(env, "kmeans", 8, seed=0)
    a, b, c = (run(f"sec4-filter-{filt}-cheap", env, brdf, ls, samples=3, seed=s) for s in (5, 5, 6))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("kappa", (0.5, 5.0, 50.0, 2000.0))
def test_vmf_quadrature_has_the_lobes_mean_cosine(kappa):
    # sg-extent's directions: m quantiles of a von Mises-Fisher lobe, whose mean cosine to its
    # axis is coth(kappa) - 1 / kappa; a point light (kappa = inf) keeps its one direction.
    axis = np.array([[0.48, -0.6, 0.64], [0.0, 1.0, 0.0]])
    m = 1024
    dirs, w, ptr = vmf_quadrature(axis, np.array([kappa, np.inf]), m)
    np.testing.assert_array_equal(ptr, [0, m, m + 1])
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, rtol=SUM_RTOL)
    np.testing.assert_allclose(np.add.reduceat(w, ptr[:-1]), 1.0, rtol=SUM_RTOL)
    np.testing.assert_allclose(dirs[m], axis[1], rtol=0, atol=SUM_RTOL)
    # equal-weight quantiles: the quantile's tail is steep (d2 cos / du2 ~ e^(2 kappa) / kappa), so the
    # midpoint rule is only first order in m there; measured error 5e-5 at kappa = 5, m = 1024
    mean_cos = (dirs[:m] @ axis[0]).mean()
    assert mean_cos == pytest.approx(1.0 / np.tanh(kappa) - 1.0 / kappa, abs=1e-4)


# ---- where the seed says the reduced sum is exact ----------------------------------------------------

#: (partition, builder) pairs that can make K regions: the splitting builders cut a (u, v) grid of
#: bins, and on a cube map or HEALPix several cell centres share a bin (test_selection checks that
#: they then say so); equal-area regions of 4 pi / K are smaller than some cells
ALL_CELLS = [(LatLong(16, 8), m) for m in ("median_cut", "median_cut_unweighted", "variance")] + [
    (p, m) for p in SMALL for m in ("kmeans", "grid", "stratified", "fibonacci")]


@pytest.mark.parametrize("part, method", ALL_CELLS, ids=lambda x: getattr(x, "spec", x))
@pytest.mark.parametrize("spec", BRDFS)
def test_every_cell_its_own_light_is_the_reference(part, method, spec):
    env, brdf = lamp_env(part, 10), parse_brdf(spec)
    ls = build_lights(env, method, part.size, seed=0)
    want = ref(env, brdf)
    for name in applicable(ls):
        if method == "median_cut_unweighted":
            # its power is Eq. 3's R 4 pi / K: with L = K it is exactly Eq. 3
            assert_image_close(run(name, env, brdf, ls), run("eq3-unweighted", env, brdf))
        else:
            assert_image_close(run(name, env, brdf, ls), want)


@pytest.mark.parametrize("part", SMALL, ids=lambda p: p.spec)
def test_a_dirac_set_of_all_k_distinct_cells_is_the_reference(part):
    env, brdf = lamp_env(part, 11), parse_brdf(BRDFS[1])
    ls = dirac_lights(np.random.default_rng(1).permutation(part.size), env, "all-cells")
    assert_image_close(run("eq16-dirac", env, brdf, ls), ref(env, brdf))


@pytest.mark.parametrize("part", SMALL, ids=lambda p: p.spec)
@pytest.mark.parametrize("method", ("median_cut", "variance", "kmeans", "equal_area"))
def test_solid_angle_filter_is_exact_on_a_constant_map(part, method):
    # R^Delta_k = c Delta omega_k: (R^Delta S)_l = c Omega_l, and the filter's weights are
    # Delta omega_k / Omega_l, so the product gives back sum_k c Delta omega_k F_k for any L.
    env = EnvironmentMap(part, np.tile([0.3, 1.0, 2.5], (part.size, 1)))
    brdf = parse_brdf(BRDFS[1])
    ls = build_lights(env, method, 9)
    want = ref(env, brdf)
    for name in ("sec4-filter-solid-angle", "sec4-filter-lighting"):
        assert_image_close(run(name, env, brdf, ls), want)
    count = run("sec4-filter-count", env, brdf, ls)
    if isinstance(part, HEALPix):
        assert_image_close(count, want)  # equal cells: the count average is the solid-angle one
    else:
        assert relative_error(count, want) > 0.01  # unequal cells: the plain average is not (measured 0.07-0.20)


@pytest.mark.parametrize("method", ("median_cut", "variance", "kmeans", "equal_area"))
def test_lighting_filter_is_exact_on_a_grey_map(method):
    part = Cubemap(4)
    rng = np.random.default_rng(12)
    env = EnvironmentMap(part, np.repeat(np.exp(rng.normal(0, 1.5, (part.size, 1))), 3, axis=1))
    brdf = parse_brdf(BRDFS[1])
    ls = build_lights(env, method, 7)
    assert_image_close(run("sec4-filter-lighting", env, brdf, ls), ref(env, brdf))


@pytest.mark.parametrize("method", ("median_cut", "variance", "kmeans", "equal_area"))
def test_a_lamp_is_exact_for_point_forms_and_smeared_by_the_count_filter(method):
    # One bright cell (a lamp): the point forms put the light where the lamp is; the count
    # and solid-angle filters spread the lamp's energy over its whole region's BRDF.
    part = HEALPix(4)
    radiance = np.zeros((part.size, 3))
    radiance[77] = [5.0, 4.0, 3.0]
    env, brdf = EnvironmentMap(part, radiance), parse_brdf(BRDFS[1])
    ls = build_lights(env, method, 8)
    want = ref(env, brdf)
    for name in ("eq16-dirac", "eq18-box-point", "sec4-filter-lighting", "sec4-filter-lighting-cheap"):
        assert_image_close(run(name, env, brdf, ls), want)
    for name in ("sec4-filter-count", "sec4-filter-solid-angle"):
        assert relative_error(run(name, env, brdf, ls), want) > 0.05  # measured: 0.41-0.83


# ---- what the estimators refuse ----------------------------------------------------------------------

def test_estimator_errors_name_the_problem():
    env, brdf = lamp_env(LatLong(16, 8), 13), parse_brdf(BRDFS[0])
    box = build_lights(env, "median_cut", 8)
    with pytest.raises(DomegaError, match=r"unknown --estimator 'eq17'; use one of eq3-unweighted, "):
        run("eq17", env, brdf, box)
    for name in NEEDS_LIGHTS:
        with pytest.raises(DomegaError, match=rf"--estimator {name} needs a light set \(--lights lights.json\)"):
            run(name, env, brdf, None)
    other = lamp_env(LatLong(32, 16), 13)
    with pytest.raises(DomegaError, match="the light set was built on latlong:16x8, the map is latlong:32x16"):
        run("sec4-filter-count", other, brdf, box)
    with pytest.raises(DomegaError, match="--samples must be >= 1, got 0"):
        run("sec4-filter-count-cheap", env, brdf, box, samples=0)
