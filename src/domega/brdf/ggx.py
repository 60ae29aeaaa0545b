"""The GGX microfacet lobe: evaluation, class, visible-normal sampler and enclosure.

Evaluation (cosine folded in, zero below either horizon, the contract of :mod:`.lobes`):
ks F(h.w_i) D(h) G / (4 co), with the GGX / Trowbridge-Reitz normal distribution D
(:func:`ggx_d`, the one definition of it in domega) and Smith masking (:func:`smith_g1_ggx`, the
one definition of G1), either separable, G1(wi) G1(wo) as in Mitsuba 3's ``roughconductor``, or
height-correlated, 1 / (1 + Lambda(wi) + Lambda(wo)); the Fresnel terms F are in :mod:`.fresnel`.

Sampler: visible normals (Heitz 2018), w_i = reflect(w_o, h), in the local frame of n = +z, as the
scalar Numba functions :func:`ggx_sample` and :func:`ggx_pdf` (the MIS kernel inlines them; the
NumPy methods run them over arrays):
D_v(h) = G1(w_o) max(0, w_o.h) D(h) / cos_o, pdf_sa = D_v(h) / (4 |w_o.h|) = G1(w_o) D(h) /
(4 cos_o). The density is over the whole sphere; some samples fall below the horizon (where
F_r = 0 and an estimator counts them as zero), so over the upper hemisphere it integrates to the
fraction of visible normals whose mirror direction stays above the horizon: 1 at normal incidence
for small alpha, falling at grazing w_o. Its mixture weight is ks times the hemispherical average
of F (RGB average). The NumPy-facing :func:`ggx_d_array` and :func:`smith_g1_array` evaluate
the Numba D and G1 over arrays.

Enclosure over a cone: D(nh) G1(ci) (and the height-correlated G2 / G1(wo)) are each monotone
in one variable on [0, 1] (proofs beside the functions below), times ks and the Fresnel
enclosure per channel (:func:`ggx_combine`).

References: B. Walter et al. 2007, "Microfacet Models for Refraction through Rough Surfaces", EGSR
(D, Eq. 33, and G1); E. Heitz 2014, "Understanding the Masking-Shadowing Function in
Microfacet-Based BRDFs", JCGT 3(2) (height-correlated G2); E. Heitz 2018, "Sampling the GGX
Distribution of Visible Normals", JCGT 7(4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import DomegaError
from .fresnel import FRESNEL_PARAMS, check_fresnel, conductor_minimum, fresnel_average
from .lobes import product, scaled, sincos_turns, sqrt_divider, unit
from .model import ENERGY_ABOVE_ONE, Enclosure, Lobe, as_rgb, as_scalar, check_range, format_rgb, register_lobe
from .sampling import rgb_mean, run_pdf, run_sample


@njit(inline="always", cache=True, error_model="numpy")
def ggx_d(alpha, nh):
    """GGX normal distribution D(h) per unit solid angle of h (Walter et al. 2007, Eq. 33)."""
    a2 = alpha * alpha
    t = nh * nh * (a2 - 1.0) + 1.0
    return a2 / (math.pi * t * t)


@njit(inline="always", cache=True, error_model="numpy")
def smith_g1_ggx(alpha, c):
    """Smith G1 for GGX: 2c / (c + sqrt(alpha^2 + (1 - alpha^2) c^2))."""
    a2 = alpha * alpha
    return 2.0 * c / (c + math.sqrt(a2 + (1.0 - a2) * c * c))


@njit(inline="always", cache=True, error_model="numpy")
def smith_lambda_ggx(alpha, c):
    """Smith Lambda for GGX: (sqrt(1 + alpha^2 tan^2) - 1) / 2."""
    c2 = c * c
    return 0.5 * (math.sqrt(1.0 + alpha * alpha * (1.0 - c2) / c2) - 1.0)


@njit(inline="always", cache=True, error_model="numpy")
def ggx_separable_point(alpha, co):
    """The shading point's factor of :func:`ggx_separable`: k = 2 alpha^2 G1(wo) / (4 pi co), 0 where co <= 0.

    Constant over a point's pairs, so a kernel computes it once per point, and a per-channel weight
    (ks, the Fresnel coefficients) multiplies it there, not per pair (CONV-GGXPAIR).
    """
    a2 = alpha * alpha
    return a2 * 2.0 * smith_g1_ggx(alpha, co) / (math.pi * 4.0 * co) if co > 0.0 else 0.0


@njit(inline="always", cache=True, error_model="numpy")
def ggx_separable_pair(alpha, ci, co, cio):
    """The pair's factor of :func:`ggx_separable`: ci q^2 / (u^2 (ci + sqrt(alpha^2 + (1 - alpha^2) ci^2))),
    q = 2 + 2 cio, u = (ci + co)^2 (alpha^2 - 1) + q; 0 unless ci > 0 and co > 0 (CONV-GGXPAIR).

    One square root and one division, no normalised half vector and no constant factor:
    D = alpha^2 q^2 / (pi u^2), G1(ci) = 2 ci / (ci + sqrt(...)), and the rest is
    :func:`ggx_separable_point`'s.
    """
    a2 = alpha * alpha
    q = 2.0 + 2.0 * cio
    u = (ci + co) * (ci + co) * (a2 - 1.0) + q
    s = ci * q * q / (u * u * (ci + sqrt_divider(a2 + (1.0 - a2) * ci * ci)))
    return s if (ci > 0.0 and co > 0.0) else 0.0


@njit(inline="always", cache=True, error_model="numpy")
def ggx_separable(alpha, ci, co, cio):
    """D G1(wi) G1(wo) / (4 co): GGX reflection with F = 1, cosine folded in, Mitsuba's G.

    Written with one square root and one division per pair: with q = 2 + 2 cio = |wi + wo|^2,
    (n.h)^2 = (ci + co)^2 / q, so D = alpha^2 q^2 / (pi u^2) with u = (ci + co)^2 (alpha^2 - 1) + q,
    and G1(ci) = 2 ci / (ci + sqrt(alpha^2 + (1 - alpha^2) ci^2)). Equal to
    ggx_d(alpha, n.h) * smith_g1_ggx(alpha, ci) * smith_g1_ggx(alpha, co) / (4 co); the product of
    :func:`ggx_separable_point` and :func:`ggx_separable_pair` (CONV-GGXPAIR).
    """
    return ggx_separable_point(alpha, co) * ggx_separable_pair(alpha, ci, co, cio)


@njit(inline="always", cache=True, error_model="numpy")
def ggx_correlated_point(alpha, co):
    """The shading point's factors of :func:`ggx_correlated`: (k, l) = (2 alpha^2 / (4 pi co),
    1 + 2 Lambda(wo)), (0, 1) where co <= 0 (CONV-GGXPAIR)."""
    if co > 0.0:
        return alpha * alpha * 2.0 / (math.pi * 4.0 * co), 1.0 + 2.0 * smith_lambda_ggx(alpha, co)
    return 0.0, 1.0


@njit(inline="always", cache=True, error_model="numpy")
def ggx_correlated_pair(alpha, lam, ci, co, cio):
    """The pair's factor of :func:`ggx_correlated`: ci q^2 / (u^2 (ci l + sqrt(ci^2 + alpha^2 (1 - ci^2)))),
    l = 1 + 2 Lambda(wo) (:func:`ggx_correlated_point`); 0 unless ci > 0 and co > 0."""
    a2 = alpha * alpha
    q = 2.0 + 2.0 * cio
    u = (ci + co) * (ci + co) * (a2 - 1.0) + q
    s = ci * q * q / (u * u * (ci * lam + sqrt_divider(ci * ci + a2 * (1.0 - ci * ci))))
    return s if (ci > 0.0 and co > 0.0) else 0.0


@njit(inline="always", cache=True, error_model="numpy")
def ggx_correlated(alpha, ci, co, cio):
    """D G2 / (4 co) with the height-correlated G2 = 1 / (1 + Lambda(wi) + Lambda(wo)).

    With Lambda(ci) = (sqrt(ci^2 + alpha^2 (1 - ci^2)) / ci - 1) / 2,
    G2 = 2 ci / (ci (1 + 2 Lambda(wo)) + sqrt(ci^2 + alpha^2 (1 - ci^2))); D as in ggx_separable.
    The product of :func:`ggx_correlated_point`'s k and :func:`ggx_correlated_pair` (CONV-GGXPAIR).
    """
    k, lam = ggx_correlated_point(alpha, co)
    return k * ggx_correlated_pair(alpha, lam, ci, co, cio)


# ---- D and G1 over arrays, for the sampler's density --------------------------------------------


@njit(cache=True, error_model="numpy")
def _ggx_d_each(alpha, nh, out):
    for i in range(nh.shape[0]):
        out[i] = ggx_d(alpha, nh[i]) if nh[i] > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def _smith_g1_each(alpha, c, out):
    for i in range(c.shape[0]):
        out[i] = smith_g1_ggx(alpha, c[i]) if c[i] > 0.0 else 0.0


def _each(kernel, alpha: float, x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    flat = np.ascontiguousarray(x).ravel()
    out = np.empty_like(flat)
    kernel(float(alpha), flat, out)
    return out.reshape(x.shape)


def ggx_d_array(alpha: float, nh: np.ndarray) -> np.ndarray:
    """:func:`ggx_d` at every n.h of an array (any shape), 0 where n.h <= 0 (h below the horizon)."""
    return _each(_ggx_d_each, alpha, nh)


def smith_g1_array(alpha: float, c: np.ndarray) -> np.ndarray:
    """:func:`smith_g1_ggx` at every cosine of an array (any shape), 0 where it is <= 0."""
    return _each(_smith_g1_each, alpha, c)


# ---- the visible-normal sampler (scalar Numba: the one home of the formulas) -------------------


@njit(inline="always", cache=True, error_model="numpy")
def ggx_sample(p, o, wx, wy, wz, u1, u2):
    """w_i = reflect(w_o, h), h a visible normal (Heitz 2018, Listing 1, isotropic alpha = p[o])."""
    a = p[o]
    # The view direction in the hemisphere configuration (alpha = 1).
    vx, vy, vz = a * wx, a * wy, wz
    inv = 1.0 / math.sqrt(vx * vx + vy * vy + vz * vz)
    vx, vy, vz = vx * inv, vy * inv, vz * inv
    # Orthonormal basis (T1, T2, v), T1 = (-v.y, v.x, 0) / |.| or +x at normal incidence.
    lensq = vx * vx + vy * vy
    if lensq > 0.0:
        il = 1.0 / math.sqrt(lensq)
        t1x, t1y, t1z = -vy * il, vx * il, 0.0
    else:
        t1x, t1y, t1z = 1.0, 0.0, 0.0
    t2x, t2y, t2z = vy * t1z - vz * t1y, vz * t1x - vx * t1z, vx * t1y - vy * t1x
    # Uniform point on the disk, warped onto the visible half of the projected hemisphere.
    r = math.sqrt(u1)
    c, s_ = sincos_turns(u2)  # cos and sin of phi = 2 pi u2
    p1 = r * c
    p2 = r * s_
    s = 0.5 * (1.0 + vz)
    p2 = (1.0 - s) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + s * p2
    # Reproject onto the hemisphere, then back to the ellipsoid configuration.
    pz = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    hx = a * (p1 * t1x + p2 * t2x + pz * vx)
    hy = a * (p1 * t1y + p2 * t2y + pz * vy)
    hz = max(p1 * t1z + p2 * t2z + pz * vz, 0.0)
    inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx * inv, hy * inv, hz * inv
    d = 2.0 * (wx * hx + wy * hy + wz * hz)
    return d * hx - wx, d * hy - wy, d * hz - wz


@njit(inline="always", cache=True, error_model="numpy")
def ggx_pdf(p, o, wx, wy, wz, ix, iy, iz):
    """D_v(h) / (4 w_o.h) = G1(w_o) D(h) / (4 cos_o) (Heitz 2018, Eqs. 3 and 17); w_o.h >= 0 always."""
    sx, sy, sz = wx + ix, wy + iy, wz + iz
    norm = math.sqrt(sx * sx + sy * sy + sz * sz)
    if not (norm > 0.0 and wz > 0.0):
        return 0.0
    nh = sz / norm
    d = ggx_d(p[o], nh) if nh > 0.0 else 0.0
    return smith_g1_ggx(p[o], wz) * d / (4.0 * wz)


@njit(cache=True, error_model="numpy")
def _sample_each(p, w_o, u1, u2, out):
    for i in range(u1.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = ggx_sample(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], u1[i], u2[i])


@njit(cache=True, error_model="numpy")
def _pdf_each(p, w_o, w_i, out):
    for i in range(out.shape[0]):
        out[i] = ggx_pdf(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], w_i[i, 0], w_i[i, 1], w_i[i, 2])


# ---- enclosures over a cone -------------------------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def ggx_separable_interval(alpha, co, ci_lo, ci_hi, nh_lo, nh_hi):
    """D(nh) G1(ci) G1(co) / (4 co).

    D = alpha^2 / (pi (1 - nh^2 (1 - alpha^2))^2) grows with nh on [0, 1] for alpha <= 1;
    G1(c) = 2 / (1 + sqrt(alpha^2 / c^2 + 1 - alpha^2)) grows with c on (0, 1], G1(0) = 0.
    Each end is the product at the ends of the ranges:
    D G1(c) G1(co) / (4 co) = alpha^2 c / (pi t^2 (c + s_c) (co + s_o)), t = 1 + nh^2 (alpha^2 - 1),
    s_x = sqrt(alpha^2 + (1 - alpha^2) x^2); both ends share one division (:func:`_ggx_ends`).
    """
    a2 = alpha * alpha
    so = co + math.sqrt(a2 + (1.0 - a2) * co * co)
    c0, c1 = unit(ci_lo), unit(ci_hi)
    return _ggx_ends(a2 * c0, a2 * c1, _ggx_den(a2, c0, unit(nh_lo), c0), _ggx_den(a2, c1, unit(nh_hi), c1), so)


@njit(inline="always", cache=True, error_model="numpy")
def _ggx_den(a2, c, nh, cw):
    # pi t^2 (cw + sqrt(alpha^2 + (1 - alpha^2) c^2)), t = 1 + nh^2 (alpha^2 - 1) >= alpha^2 > 0: D(nh) G1(c)'s
    # denominator (cw = c), or that of the height-correlated G2 / G1(wo) (cw = c (1 + 2 Lambda_o))
    t = nh * nh * (a2 - 1.0) + 1.0
    return math.pi * t * t * (cw + math.sqrt(a2 + (1.0 - a2) * c * c))


@njit(inline="always", cache=True, error_model="numpy")
def _ggx_ends(n0, n1, d0, d1, k):
    # (n0 / (d0 k), n1 / (d1 k)) with one division; every d and k is positive (alpha >= ALPHA_MIN:
    # d0 d1 k >= (pi alpha^5)^2 alpha, no underflow)
    r = 1.0 / (d0 * d1 * k)
    return n0 * d1 * r, n1 * d0 * r


@njit(inline="always", cache=True, error_model="numpy")
def ggx_correlated_interval(alpha, co, ci_lo, ci_hi, nh_lo, nh_hi):
    """D(nh) G2(ci, co) / (4 co), G2 height-correlated: D grows with nh, G2 / G1(wo) with ci.

    D(nh) G2 / G1(wo) / (4 co) = 2 alpha^2 c / (pi t^2 (c (1 + 2 Lambda_o) + s) 4 co), s = sqrt(c^2 +
    alpha^2 (1 - c^2)); G2 / G1(wo) = 2 c / (c (1 + 2 Lambda_o) + s) = 2 / (1 + 2 Lambda_o + sqrt(1 +
    alpha^2 (1/c^2 - 1))) grows with c on (0, 1] and is 0 at c = 0. Both ends share one division.
    """
    a2 = alpha * alpha
    lam2 = 1.0 + 2.0 * smith_lambda_ggx(alpha, co)
    c0, c1 = unit(ci_lo), unit(ci_hi)
    return _ggx_ends(2.0 * a2 * c0, 2.0 * a2 * c1, _ggx_den(a2, c0, unit(nh_lo), c0 * lam2),
                     _ggx_den(a2, c1, unit(nh_hi), c1 * lam2), 4.0 * co)


@njit(inline="always", cache=True, error_model="numpy")
def ggx_combine(s, ks_r, ks_g, ks_b, f):
    """[s_lo, s_hi] ks_c [F_lo_c, F_hi_c] per channel; s = (s_lo, s_hi), f = (F_lo rgb, F_hi rgb)."""
    r0, r1 = scaled(s[0], s[1], ks_r)
    g0, g1 = scaled(s[0], s[1], ks_g)
    b0, b1 = scaled(s[0], s[1], ks_b)
    r0, r1 = product(r0, r1, f[0], f[3])
    g0, g1 = product(g0, g1, f[1], f[4])
    b0, b1 = product(b0, b1, f[2], f[5])
    return r0, g0, b0, r1, g1, b1


# ---- the lobe -----------------------------------------------------------------------------------

_SMITH = {"separable": "ggx_separable", "correlated": "ggx_correlated"}


#: the narrowest GGX lobe: its width (about alpha rad, 0.006 deg) is under a 16384x8192 map's cell
#: (0.011 deg), and every square root the kernels take stays a normal number (the reference's
#: Newton root, ``lobes.sqrt_nr``, is exact to 2 ulp on normal numbers only)
ALPHA_MIN = 1e-4


@register_lobe
@dataclass(frozen=True)
class GGX(Lobe):
    """GGX microfacet reflection. ``fresnel`` is 'none', 'schlick' (``f0``) or 'conductor'
    (``eta``, ``k``); ``smith`` is 'separable' (Mitsuba 3) or 'correlated'."""

    alpha: float = 0.3
    fresnel: str = "none"
    f0: tuple = (0.04, 0.04, 0.04)
    eta: tuple = (0.2, 0.9, 1.1)
    k: tuple = (3.9, 2.4, 2.2)
    smith: str = "separable"
    ks: tuple = (1.0, 1.0, 1.0)
    module = "domega.brdf.ggx"
    spec_name = "ggx"
    spec_keys = ("alpha", "f0", "eta", "k", "smith", "ks")
    spec_words = ("smith",)
    spec_grammar = "ggx:alpha=A[,f0=F | ,eta=E,k=K][,smith=separable|correlated][,ks=S]"

    def __post_init__(self):
        object.__setattr__(self, "alpha", as_scalar(self.alpha, "ggx alpha"))
        if not ALPHA_MIN <= self.alpha <= 1.0:
            raise DomegaError(f"ggx alpha must be in [{ALPHA_MIN:g}, 1], got {self.alpha} (below {ALPHA_MIN:g} the "
                              "lobe is narrower than a cell of a 16384x8192 map: use a mirror)")
        if self.fresnel not in FRESNEL_PARAMS:
            raise DomegaError(f"ggx fresnel must be none, schlick or conductor, got {self.fresnel!r}")
        if self.smith not in _SMITH:
            raise DomegaError(f"ggx smith must be separable or correlated, got {self.smith!r}")
        for name in ("f0", "eta", "k", "ks"):
            object.__setattr__(self, name, as_rgb(getattr(self, name), f"ggx {name}"))
        check_fresnel(self.f0, self.eta, self.k, "ggx")
        # ks scales F D G: above 1 the lobe's albedo can exceed 1 (legal, warned)
        check_range(self.ks, "ggx ks", 0.0, warn_above=1.0, why=ENERGY_ABOVE_ONE)

    def params(self):
        fres = [v for name in FRESNEL_PARAMS[self.fresnel] for v in getattr(self, name)]
        return np.array([self.alpha, *self.ks, *fres])

    @property
    def spec(self):
        s = f"ggx:alpha={self.alpha:g}"
        if self.fresnel == "schlick":
            s += f",f0={format_rgb(self.f0)}"
        elif self.fresnel == "conductor":
            s += f",eta={format_rgb(self.eta)},k={format_rgb(self.k)}"
        if self.smith != "separable":
            s += f",smith={self.smith}"
        if self.ks != (1.0, 1.0, 1.0):
            s += f",ks={format_rgb(self.ks)}"
        return s

    @classmethod
    def from_spec(cls, kw, spec):
        if "alpha" not in kw:
            raise DomegaError(f"ggx needs alpha=A in BRDF {spec!r}")
        if "f0" in kw and ("eta" in kw or "k" in kw):
            raise DomegaError(f"ggx takes f0 (Schlick) or eta,k (conductor), not both, in {spec!r}")
        fresnel = "schlick" if "f0" in kw else "conductor" if ("eta" in kw or "k" in kw) else "none"
        extra = {k: kw[k] for k in ("f0", "eta", "k", "ks") if k in kw}
        return cls(alpha=kw["alpha"], fresnel=fresnel, smith=kw.get("smith", "separable"), **extra)

    # ---- evaluation: ks F D G / (4 co) -------------------------------------------------------

    def emit(self, name, offset):
        # ks F D G / (4 co) as k(co) ks F(h.w_i) s(ci, co, cio) (CONV-GGXPAIR): the point's factor k and
        # the per-channel weights k ks and k ks F0, k ks (1 - F0) are loop-invariant in a kernel's pair
        # loop (hoisted), so a pair pays for s, F's one power and one product per channel.
        g = _SMITH[self.smith]
        f = f"fresnel_{self.fresnel}_scaled"
        imports = [f"from domega.brdf.ggx import {g}_point, {g}_pair", f"from domega.brdf.fresnel import {f}",
                   "from domega.brdf.lobes import half_cos"]
        o = offset
        if self.smith == "separable":
            head = (f"    k = {g}_point(p[{o}], co)\n"
                    f"    s = {g}_pair(p[{o}], ci, co, cio)\n")
        else:
            head = (f"    k, lam = {g}_point(p[{o}], co)\n"
                    f"    s = {g}_pair(p[{o}], lam, ci, co, cio)\n")
        src = (
            f"def {name}(p, ci, co, cio):\n" + head +
            f"    fr, fg, fb = {f}(p, {o + 4}, k * p[{o + 1}], k * p[{o + 2}], k * p[{o + 3}], half_cos(cio))\n"
            f"    return s * fr, s * fg, s * fb\n"
        )
        return imports, src

    # ---- sampling: visible normals -----------------------------------------------------------

    sample_function = "ggx_sample"
    pdf_function = "ggx_pdf"

    def sample(self, w_o, u1, u2):
        return run_sample(_sample_each, self.params(), w_o, u1, u2)

    def pdf_sa(self, w_o, w_i):
        return run_pdf(_pdf_each, self.params(), w_o, w_i)

    def weight(self):
        # Cosine-weighted hemispherical average of the Fresnel term (fresnel.fresnel_average).
        return rgb_mean(np.asarray(self.ks) * fresnel_average(self.fresnel, self.f0, self.eta, self.k))

    # ---- enclosure ---------------------------------------------------------------------------

    def interval(self, offset, bound_offset):
        g = _SMITH[self.smith] + "_interval"
        f = f"fresnel_{self.fresnel}_interval"
        o = offset
        expr = (f"ggx_combine({g}(p[{o}], co, ci_lo, ci_hi, nh_lo, nh_hi), p[{o + 1}], p[{o + 2}], p[{o + 3}], "
                f"{f}(p, {o + 4}, pb, {bound_offset}, half_cos(cio_lo), half_cos(cio_hi)))")
        bound = conductor_minimum(self) if self.fresnel == "conductor" else []
        imports = (f"from domega.brdf.ggx import ggx_combine, {g}", f"from domega.brdf.fresnel import {f}",
                   "from domega.brdf.lobes import half_cos")
        return Enclosure(imports, expr, tuple(bound), frozenset({"nh"}))
