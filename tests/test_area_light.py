"""The seed's Fig. 1: a square area light split into equal areas, not equal solid angles.

Oracles: the closed-form irradiance against an independent numerical integration (SciPy's
adaptive dblquad of L cos(theta) d(omega) = L h^2 / r^4 dx dy over the square); the light's total
solid angle against the rectangle formula 4 asin(a^2 / (a^2 + 4 h^2)); the midpoint rule's
second-order convergence of the solid-angle-weighted sum; and the seed's claim (Sec. 3.1) that
the 1/N constant errs more as the patches subtend more different solid angles, i.e. as the light
gets larger or closer, and keeps that error however finely it is split.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import dblquad

from domega.analysis.area_light import exact_irradiance, patch_sums, sweep

#: closed form vs dblquad run at epsabs = epsrel = 1e-13: a smooth integrand, so both are near float64 rounding
QUAD_RTOL = 1e-10
#: sums over n^2 <= 4096 patches of closed-form terms
EXACT_RTOL = 1e-12
#: the observed order log2(e(n) / e(2n)) of a second-order rule, once n resolves the light (n >= 16)
ORDER = (1.9, 2.1)

RATIOS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)


def irradiance_by_quadrature(a: float, h: float, radiance: float = 1.0) -> float:
    """E = int L cos(theta) d(omega) over the square, as L h^2 / (x^2 + y^2 + h^2)^2 dx dy."""
    # cos(theta) = h / r at the point, and d(omega) = cos(theta') dA / r^2 with cos(theta') = h / r
    # for a light plane parallel to the surface.
    b = a / 2.0
    value, _ = dblquad(lambda y, x: radiance * h * h / (x * x + y * y + h * h) ** 2, -b, b, -b, b,
                       epsabs=1e-13, epsrel=1e-13)
    return value


@pytest.mark.parametrize("a, h", [(0.05, 1.0), (0.5, 1.0), (1.0, 1.0), (2.0, 0.5), (20.0, 1.0), (3.0, 7.0)])
def test_exact_irradiance_against_numerical_integration(a, h):
    assert exact_irradiance(a, h) == pytest.approx(irradiance_by_quadrature(a, h), rel=QUAD_RTOL)
    assert exact_irradiance(a, h, radiance=2.5) == pytest.approx(2.5 * exact_irradiance(a, h), rel=EXACT_RTOL)


def test_exact_irradiance_limits():
    # an infinite plane gives E = pi L; a small light gives E = L a^2 / h^2 (solid angle times cos 0)
    assert exact_irradiance(1e7, 1.0) == pytest.approx(np.pi, rel=1e-6)
    assert exact_irradiance(1e-4, 1.0) == pytest.approx(1e-8, rel=1e-7)


@pytest.mark.parametrize("ratio", RATIOS)
def test_patch_solid_angles_sum_to_the_lights(ratio):
    for n in (1, 3, 16):
        s = patch_sums(ratio, 1.0, n)
        assert s["solid_angle"] == pytest.approx(4.0 * np.arcsin(ratio ** 2 / (ratio ** 2 + 4.0)), rel=EXACT_RTOL)
        assert s["exact"] == pytest.approx(exact_irradiance(ratio, 1.0), rel=EXACT_RTOL)
        assert s["solid_angle_spread"] >= 1.0


@pytest.mark.parametrize("ratio", RATIOS)
def test_solid_angle_weights_converge_at_second_order(ratio):
    errors = [abs(patch_sums(ratio, 1.0, n)["weighted_error"]) for n in (16, 32, 64)]
    for coarse, fine in zip(errors, errors[1:]):
        assert ORDER[0] < np.log2(coarse / fine) < ORDER[1], errors
    assert errors[-1] < 1e-4 * max(1.0, ratio ** 2)  # measured: 2e-7 (a/h = 0.1) to 3.4e-4 (a/h = 8)


def test_one_over_n_error_grows_with_the_light_and_does_not_vanish_with_n():
    # n = 64 resolves the light: what remains of the 1/N error is its bias, Omega times the
    # area-average of cos(theta) in place of the integral of cos(theta) d(omega).
    errors = [abs(patch_sums(r, 1.0, 64)["one_over_n_error"]) for r in RATIOS]
    assert np.all(np.diff(errors) > 0), errors  # measured: 6e-7 (a/h = 0.1) ... 0.42 (a/h = 8)
    assert errors[-1] > 0.3
    for ratio in (1.0, 2.0, 4.0, 8.0):
        e32, e64 = (abs(patch_sums(ratio, 1.0, n)["one_over_n_error"]) for n in (32, 64))
        assert e64 == pytest.approx(e32, rel=0.05)  # converged, to the wrong value


#: a/h = 1 at n = 4 is the one near tie (measured 2.1e-3 vs 2.2e-3): the midpoint rule's own error
#: there is as large as the 1/N bias; from n = 8 on, or for larger lights, the bias dominates
LARGE = [(r, n) for r in (2.0, 4.0, 8.0) for n in (4, 8, 16, 32)] + [(1.0, n) for n in (8, 16, 32)]


@pytest.mark.parametrize("ratio, n", LARGE)
def test_one_over_n_is_worse_than_solid_angle_weights_for_large_lights(ratio, n):
    s = patch_sums(ratio, 1.0, n)
    assert abs(s["one_over_n_error"]) > abs(s["weighted_error"])


def test_a_two_by_two_split_has_equal_solid_angles_so_both_agree():
    # by symmetry the four patches subtend equal solid angles: the 1/N constant is then exact
    for ratio in RATIOS:
        s = patch_sums(ratio, 1.0, 2)
        assert s["solid_angle_spread"] == pytest.approx(1.0, rel=EXACT_RTOL)
        assert s["one_over_n"] == pytest.approx(s["weighted"], rel=EXACT_RTOL)


@pytest.mark.parametrize("n", (4, 8))
def test_both_errors_vanish_for_a_small_distant_light(n):
    # cos(theta) and the patches' solid angles both vary as (a/h)^2 across the light
    for key in ("weighted_error", "one_over_n_error"):
        e1, e2 = (abs(patch_sums(r, 1.0, n)[key]) for r in (0.01, 0.02))
        assert e1 < 1e-6 and 3.5 < e2 / e1 < 4.5, (key, e1, e2)


def test_distance_and_size_enter_only_as_their_ratio():
    a, b = patch_sums(2.0, 1.0, 8), patch_sums(6.0, 3.0, 8)
    for key in ("a_over_h", "weighted_error", "one_over_n_error", "solid_angle", "exact"):
        assert a[key] == pytest.approx(b[key], rel=EXACT_RTOL)


def test_sweep_covers_every_size_and_split():
    rows = sweep(ratios=(0.5, 2.0), counts=(2, 8, 16))
    assert [(r["a_over_h"], r["n"]) for r in rows] == [(0.5, 2), (0.5, 8), (0.5, 16), (2.0, 2), (2.0, 8), (2.0, 16)]
    for r in rows:
        assert r["weighted_error"] == pytest.approx(r["weighted"] / r["exact"] - 1.0, rel=EXACT_RTOL)
