"""Numba primitives of the BRDF lobes, cosine folded in (the seed's F_r, Eq. 2).

Every lobe here is isotropic about n, so F_r(w_o, w_i, n) depends on three dot products only:
ci = n.w_i, co = n.w_o and cio = w_o.w_i. A lobe function has the signature
``f(p, o, ci, co, cio) -> (r, g, b)``, reading its parameters from ``p[o:]``, and is zero
when either direction is below the horizon of n (ci <= 0 or co <= 0). Kernels rely on that
contract to skip work. Selects, not branches, keep the loops that inline these vectorizable.
Float constants are written as float literals (``1.0 - x``, not ``1 - x``): the float32 kernel
(:func:`domega.estimator.build.single_precision`) casts float literals to float32, while an int
literal in float arithmetic promotes to float64, which that kernel refuses.

Derived quantities, written once here:

* mirror direction r = 2 (n.w_o) n - w_o, so  r.w_i = 2 co ci - cio;
* half vector h = (w_i + w_o)/|w_i + w_o|, |w_i + w_o|^2 = 2 + 2 cio, so
  n.h = (ci + co)/sqrt(2 + 2 cio) and h.w_i = sqrt((1 + cio)/2).

References: Lambert; Phong and Blinn-Phong with the energy normalizations (n+2)/2pi and
(n+2)(n+4)/(8pi(2^(-n/2)+n)) (Akenine-Moller et al., Real-Time Rendering 4th ed., Sec. 9.8); GGX / Trowbridge-Reitz
(Walter et al. 2007, "Microfacet Models for Refraction through Rough Surfaces", EGSR) with Smith
masking, separable G1(wi) G1(wo) as in Mitsuba 3's ``roughconductor``, or height-correlated
(Heitz 2014, "Understanding the Masking-Shadowing Function", JCGT 3(2)); Schlick's Fresnel
(Schlick 1994) and the exact conductor Fresnel for a complex IOR eta + i k (Pharr et al., pbrt).
"""

from __future__ import annotations

import math

from numba import njit

INV_PI = 1.0 / math.pi


@njit(inline="always", cache=True, error_model="numpy")
def positive(x):
    """max(x, 0) as a select (Numba's ``max`` blocks LLVM's vectorizer)."""
    return x if x > 0.0 else 0.0


@njit(inline="always", cache=True, error_model="numpy")
def lambert(p, o, ci, co, cio):
    """rho / pi * ci; parameters rho_r, rho_g, rho_b."""
    s = ci * INV_PI if (ci > 0.0 and co > 0.0) else 0.0
    return p[o] * s, p[o + 1] * s, p[o + 2] * s


@njit(inline="always", cache=True, error_model="numpy")
def phong(p, o, ci, co, cio):
    """Normalized Phong ks (n+2)/(2 pi) max(r.w_i, 0)^n ci; parameters ks_rgb, n."""
    n = p[o + 3]
    cr = positive(2.0 * co * ci - cio)  # r.w_i with r the mirror of w_o
    s = (n + 2.0) * (0.5 * INV_PI) * cr ** n * ci
    s = s if (ci > 0.0 and co > 0.0) else 0.0
    return p[o] * s, p[o + 1] * s, p[o + 2] * s


@njit(inline="always", cache=True, error_model="numpy")
def blinn_phong(p, o, ci, co, cio):
    """Normalized Blinn-Phong c(n) (n.h)^n ci; parameters ks_rgb, n.

    c(n) = (n + 2)(n + 4) / (8 pi (2^(-n/2) + n)) makes the albedo at normal incidence exactly 1
    (the popular (n + 8)/(8 pi) approximates it and reflects up to 7.5% more than it receives).
    """
    n = p[o + 3]
    nh = (ci + co) / math.sqrt(positive(2.0 + 2.0 * cio) + 1e-300)
    s = (n + 2.0) * (n + 4.0) / (8.0 * math.pi * (2.0 ** (-0.5 * n) + n)) * positive(nh) ** n * ci
    s = s if (ci > 0.0 and co > 0.0) else 0.0
    return p[o] * s, p[o + 1] * s, p[o + 2] * s


@njit(inline="always", cache=True, error_model="numpy")
def ggx_d(alpha, nh):
    """GGX normal distribution D(h) per unit solid angle of h."""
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
def ggx_separable(alpha, ci, co, cio):
    """D G1(wi) G1(wo) / (4 co): GGX reflection with F = 1, cosine folded in, Mitsuba's G.

    Written with one square root and one division per pair: with q = 2 + 2 cio = |wi + wo|^2,
    (n.h)^2 = (ci + co)^2 / q, so D = alpha^2 q^2 / (pi u^2) with u = (ci + co)^2 (alpha^2 - 1) + q,
    and G1(ci) = 2 ci / (ci + sqrt(alpha^2 + (1 - alpha^2) ci^2)). Equal to
    ggx_d(alpha, n.h) * smith_g1_ggx(alpha, ci) * smith_g1_ggx(alpha, co) / (4 co).
    """
    a2 = alpha * alpha
    q = 2.0 + 2.0 * cio
    u = (ci + co) * (ci + co) * (a2 - 1.0) + q
    g1o = smith_g1_ggx(alpha, co)  # loop-invariant per shading point
    den = math.pi * u * u * (ci + math.sqrt(a2 + (1.0 - a2) * ci * ci)) * (4.0 * co)
    s = a2 * q * q * 2.0 * ci * g1o / den
    return s if (ci > 0.0 and co > 0.0) else 0.0


@njit(inline="always", cache=True, error_model="numpy")
def ggx_correlated(alpha, ci, co, cio):
    """D G2 / (4 co) with the height-correlated G2 = 1 / (1 + Lambda(wi) + Lambda(wo)).

    With Lambda(ci) = (sqrt(ci^2 + alpha^2 (1 - ci^2)) / ci - 1) / 2,
    G2 = 2 ci / (ci (1 + 2 Lambda(wo)) + sqrt(ci^2 + alpha^2 (1 - ci^2))); D as in ggx_separable.
    """
    a2 = alpha * alpha
    q = 2.0 + 2.0 * cio
    u = (ci + co) * (ci + co) * (a2 - 1.0) + q
    lo = smith_lambda_ggx(alpha, co)  # loop-invariant per shading point
    den = math.pi * u * u * (ci * (1.0 + 2.0 * lo) + math.sqrt(ci * ci + a2 * (1.0 - ci * ci))) * (4.0 * co)
    s = a2 * q * q * 2.0 * ci / den
    return s if (ci > 0.0 and co > 0.0) else 0.0


@njit(inline="always", cache=True, error_model="numpy")
def half_cos(cio):
    """h.w_i = sqrt((1 + w_o.w_i)/2)."""
    return math.sqrt(positive(0.5 + 0.5 * cio))


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_none(p, o, cd):
    """F = 1."""
    return 1.0, 1.0, 1.0


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_schlick(p, o, cd):
    """Schlick: F0 + (1 - F0)(1 - cos)^5; parameters F0_rgb."""
    m = 1.0 - cd
    m5 = m * m * m * m * m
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
