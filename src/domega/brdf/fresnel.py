"""Fresnel terms of the GGX lobe: evaluation, enclosure and mixture weight of each.

Each term is a Numba function ``fresnel_X(p, o, cd) -> (F_r, F_g, F_b)`` of cd = h.w_i
(:func:`.lobes.half_cos`), its parameters at ``p[o:]``, with an enclosure
``fresnel_X_interval(p, o, pb, ob, hw_lo, hw_hi) -> (lo rgb, hi rgb)`` over a range of h.w_i
(bound parameters at ``pb[ob:]``):

* ``none``: F = 1;
* ``schlick``: F0 + (1 - F0)(1 - cos)^5 (Schlick 1994), parameters F0_rgb; affine in
  (1 - h.w_i)^5, so monotone in h.w_i and bounded by the ends of its range;
* ``conductor``: the exact unpolarized reflectance of a conductor eta + i k seen from vacuum
  (pbrt), parameters eta_rgb, k_rgb; taken as unimodal in h.w_i, its single minimum located on a
  grid of CONDUCTOR_GRID points, which is checked when the cut's kernel is set up
  (:func:`conductor_minimum`), the minimum lowered by a margin from the grid's second
  differences.

Mixture weights (:meth:`.ggx.GGX.weight`) use the cosine-weighted hemispherical average of F:
1, F0 + (1 - F0)/21 for Schlick's, and the conductor's reflectance at normal incidence,
((eta - 1)^2 + k^2) / ((eta + 1)^2 + k^2).

References: C. Schlick 1994, "An Inexpensive BRDF Model for Physically-based Rendering",
Computer Graphics Forum 13(3); Pharr et al., pbrt-v4, Sec. 9.5 (the conductor Fresnel).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from ..errors import DomegaError
from .lobes import positive

#: points of the grid on which the conductor Fresnel's unimodality is checked
CONDUCTOR_GRID = 4097
#: the Fresnel terms: their parameters per lobe (names of RGB attributes of the GGX lobe)
FRESNEL_PARAMS = {"none": (), "schlick": ("f0",), "conductor": ("eta", "k")}


def check_fresnel(f0, eta, k, lobe: str) -> None:
    """Raise unless the Fresnel parameters (RGB triples) are in range: Schlick's F0 in [0, 1] (a
    reflectance), the conductor's eta > 0 and k >= 0 (a complex index of refraction eta + i k)."""
    from .model import check_range

    check_range(f0, f"{lobe} f0", 0.0, 1.0)
    check_range(eta, f"{lobe} eta", 0.0, open_lo=True)
    check_range(k, f"{lobe} k", 0.0)


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_none(p, o, cd):
    """F = 1."""
    return 1.0, 1.0, 1.0


@njit(inline="always", cache=True, error_model="numpy")
def schlick_weight(cd):
    """Schlick's weight (1 - cos)^5 in F = F0 + (1 - F0)(1 - cos)^5 (Schlick 1994, module docstring),
    cos = h.w_i: the one home of Schlick's Fresnel, for the lobes, the cut's enclosure and the DFG LUT.

    Multiplied as ((m m)^2) m: the order the float64 kernels' results were pinned with (the reference
    kernel's per-pair form and the DFG quadrature's ``** 5``); a product m m m m m rounds otherwise.
    """
    m = 1.0 - cd
    m2 = m * m
    return m2 * m2 * m


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_schlick(p, o, cd):
    """Schlick: F0 + (1 - F0)(1 - cos)^5; parameters F0_rgb."""
    m5 = schlick_weight(cd)
    return p[o] + (1.0 - p[o]) * m5, p[o + 1] + (1.0 - p[o + 1]) * m5, p[o + 2] + (1.0 - p[o + 2]) * m5


@njit(inline="always", cache=True, error_model="numpy")
def _conductor(eta, k, cd):
    # Exact unpolarized Fresnel reflectance of a conductor eta + i k seen from vacuum (pbrt).
    c2 = cd * cd
    s2 = 1.0 - c2
    t0 = eta * eta - k * k - s2
    a2b2 = math.sqrt(t0 * t0 + 4.0 * eta * eta * k * k)
    a = math.sqrt(positive(0.5 * (a2b2 + t0)))
    t1 = a2b2 + c2
    t2 = 2.0 * a * cd
    rs = (t1 - t2) / (t1 + t2)
    t3 = c2 * a2b2 + s2 * s2
    t4 = t2 * s2
    rp = rs * (t3 - t4) / (t3 + t4)
    return 0.5 * (rs + rp)


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_conductor(p, o, cd):
    """Conductor Fresnel; parameters eta_rgb, k_rgb."""
    return (_conductor(p[o], p[o + 3], cd), _conductor(p[o + 1], p[o + 4], cd),
            _conductor(p[o + 2], p[o + 5], cd))


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_none_scaled(p, o, wr, wg, wb, cd):
    """(wr, wg, wb) F: weights times :func:`fresnel_none` (the GGX lobe's per-point weights, CONV-GGXPAIR)."""
    return wr, wg, wb


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_schlick_scaled(p, o, wr, wg, wb, cd):
    """(wr, wg, wb) times :func:`fresnel_schlick`, as w F0 + w (1 - F0) (1 - cos)^5: the products
    w F0 and w (1 - F0) are the same for all of a point's pairs (hoisted), one FMA per channel."""
    m5 = schlick_weight(cd)
    # written as a + (w - a) m5, a = w F0, not w (F0 + (1 - F0) m5): fast-math's reassociation would
    # factor w back out of w F0 + w (1 - F0) m5 and multiply by it per pair
    ar, ag, ab = wr * p[o], wg * p[o + 1], wb * p[o + 2]
    return ar + (wr - ar) * m5, ag + (wg - ag) * m5, ab + (wb - ab) * m5


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_conductor_scaled(p, o, wr, wg, wb, cd):
    """(wr, wg, wb) times :func:`fresnel_conductor`."""
    fr, fg, fb = fresnel_conductor(p, o, cd)
    return wr * fr, wg * fg, wb * fb


# ---- enclosures over a range of h.w_i ------------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_none_interval(p, o, pb, ob, hw_lo, hw_hi):
    return 1.0, 1.0, 1.0, 1.0, 1.0, 1.0


@njit(inline="always", cache=True, error_model="numpy")
def _schlick1(f0, hw_lo, hw_hi):
    # F0 + (1 - F0) m^5 with m = 1 - h.w_i: monotone in h.w_i, so its ends bound it.
    fa = f0 + (1.0 - f0) * schlick_weight(hw_lo)
    fb = f0 + (1.0 - f0) * schlick_weight(hw_hi)
    return min(fa, fb), max(fa, fb)


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_schlick_interval(p, o, pb, ob, hw_lo, hw_hi):
    r0, r1 = _schlick1(p[o], hw_lo, hw_hi)
    g0, g1 = _schlick1(p[o + 1], hw_lo, hw_hi)
    b0, b1 = _schlick1(p[o + 2], hw_lo, hw_hi)
    return r0, g0, b0, r1, g1, b1


@njit(inline="always", cache=True, error_model="numpy")
def _conductor1(eta, k, hw_lo, hw_hi, c_lo, c_hi, f_min):
    # Unimodal in h.w_i (checked on a grid at setup): the maximum is at an end; the minimum is
    # at an end unless the interval meets [c_lo, c_hi], the grid cells around the minimum.
    fa = _conductor(eta, k, hw_lo)
    fb = _conductor(eta, k, hw_hi)
    lo = min(fa, fb)
    if hw_lo <= c_hi and hw_hi >= c_lo:
        lo = min(lo, f_min)
    return lo, max(fa, fb)


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_conductor_interval(p, o, pb, ob, hw_lo, hw_hi):
    r0, r1 = _conductor1(p[o], p[o + 3], hw_lo, hw_hi, pb[ob], pb[ob + 1], pb[ob + 2])
    g0, g1 = _conductor1(p[o + 1], p[o + 4], hw_lo, hw_hi, pb[ob + 3], pb[ob + 4], pb[ob + 5])
    b0, b1 = _conductor1(p[o + 2], p[o + 5], hw_lo, hw_hi, pb[ob + 6], pb[ob + 7], pb[ob + 8])
    return r0, g0, b0, r1, g1, b1


def conductor_minimum(lobe) -> list[float]:
    """Per channel (c_lo, c_hi, F_min) of a lobe's conductor (its ``eta``, ``k``): grid cells around
    the minimum of the Fresnel in h.w_i and a lower bound of it; raises if not unimodal on the grid."""
    out = []
    for eta, k in zip(lobe.eta, lobe.k):
        out += _conductor_channel(float(eta), float(k))
    return out


@functools.lru_cache(maxsize=64)
def _conductor_channel(eta: float, k: float) -> list[float]:
    c = np.linspace(0.0, 1.0, CONDUCTOR_GRID)
    f = conductor_table(eta, k, c)
    j = int(np.argmin(f))
    df = np.diff(f)
    slack = 1e-14 * np.max(np.abs(f))
    if np.any(df[:j] > slack) or np.any(df[j:] < -slack):
        raise DomegaError(f"cut: the conductor Fresnel eta={eta:g}, k={k:g} is not unimodal in cos; "
                          "the cut has no enclosure for it (use fresnel=schlick or none)")
    # Between grid points the function dips below the grid's minimum by at most about its
    # second difference; four of them is the margin.
    d2 = float(np.max(np.abs(np.diff(f, 2))))
    return [float(c[max(j - 1, 0)]), float(c[min(j + 1, len(c) - 1)]), float(f[j]) - 4.0 * d2 - slack]


# Not cached on disk: it inlines ``positive`` from lobes.py, and Numba keys a file's cache on
# that file alone, so an edit of lobes.py could reuse stale code. It compiles in well under a second.
@njit(error_model="numpy")
def conductor_table(eta, k, c):
    """The conductor Fresnel at every cosine of c."""
    out = np.empty(c.shape[0])
    for i in range(c.shape[0]):
        out[i] = _conductor(eta, k, c[i])
    return out


# ---- mixture weights --------------------------------------------------------------------------


def fresnel_average(fresnel: str, f0=(0.04, 0.04, 0.04), eta=(1.0, 1.0, 1.0), k=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The cosine-weighted hemispherical average of the Fresnel term, RGB (module docstring)."""
    if fresnel == "schlick":
        f0 = np.asarray(f0)
        return f0 + (1.0 - f0) / 21.0
    if fresnel == "conductor":
        eta, k = np.asarray(eta), np.asarray(k)
        return ((eta - 1.0) ** 2 + k * k) / ((eta + 1.0) ** 2 + k * k)  # the reflectance at normal incidence
    return np.ones(3)
