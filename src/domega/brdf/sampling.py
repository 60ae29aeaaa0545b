"""Importance sampling of the BRDF lobes in the local frame of n (NumPy, vectorized).

Every lobe of :mod:`domega.brdf.lobes` gets a sampler ``w_i_local = sample(lobe, w_o_local, u1, u2)``
that maps two uniform numbers in [0, 1) to a direction, and the density ``pdf_sa(lobe, w_o_local,
w_i_local)`` of that direction per steradian. The local frame has n = +z (``local_frame`` builds it
from a world normal); all arrays broadcast, directions on the last axis (..., 3).

=============  ==============================================================================
lobe           strategy and density per steradian
=============  ==============================================================================
Lambert        cosine-weighted hemisphere (Malley's method): pdf_sa = max(0, z) / pi.
Phong          cos^n about the mirror direction r = (-w_o.x, -w_o.y, w_o.z):
               pdf_sa = (n + 1) / (2 pi) max(0, r.w_i)^n over the hemisphere about r.
Blinn-Phong    half vector h with density (n + 1) / (2 pi) (n.h)^n over the upper hemisphere,
               w_i = reflect(w_o, h); the Jacobian dw_h / dw_i = 1 / (4 |w_o.h|) gives
               pdf_sa = (n + 1) / (2 pi) |n.h|^n / (4 |w_o.h|),  h = (w_i + w_o) / |w_i + w_o|.
GGX            visible normals (Heitz 2018), w_i = reflect(w_o, h):
               D_v(h) = G1(w_o) max(0, w_o.h) D(h) / cos_o, pdf_sa = D_v(h) / (4 |w_o.h|)
                      = G1(w_o) D(h) / (4 cos_o).
=============  ==============================================================================

The densities are over the whole sphere, so each integrates to 1 there. Phong, Blinn-Phong and
GGX send some samples below the horizon (where F_r = 0): their density integrates to less than 1
over the upper hemisphere. For GGX that integral is the fraction of visible normals whose mirror
direction stays above the horizon, 1 at normal incidence for small alpha and falling at grazing
w_o. An estimator counts such a sample as zero, which keeps it unbiased.

A BRDF (a sum of lobes) is sampled as a mixture: lobe i is picked with probability c_i
proportional to ``lobe_weight`` (a direction-independent albedo estimate, RGB average), and
pdf_sa = sum_i c_i pdf_i (the one-sample mixture density, Veach 1997, Sec. 9.2.4).

The strategy per lobe class is looked up in a dict at the Python boundary (``_STRATEGIES``);
the per-lobe functions are plain vectorized NumPy.

References: T. Duff et al. 2017, "Building an Orthonormal Basis, Revisited", JCGT 6(1); E. Heitz
2018, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4); E. Lafortune and Y. Willems
1994, "Using the Modified Phong Reflectance Model for Physically Based Rendering", KU Leuven
CW 197 (the cos^n lobe sampler); E. Veach 1997, "Robust Monte Carlo Methods for Light Transport
Simulation", PhD thesis, Stanford; B. Walter et al. 2007, "Microfacet Models for Refraction through
Rough Surfaces", EGSR (D and G1 of GGX).
"""

from __future__ import annotations

import numpy as np

from ..errors import DomegaError
# Frames live in sphere.frame; local_frame, to_local and from_local stay importable from here.
from ..sphere.frame import around, from_local, to_local  # noqa: F401
from ..sphere.frame import tangent_frame as local_frame  # noqa: F401
from .model import BRDF, GGX, BlinnPhong, Lambert, Lobe, Phong

INV_PI = 1.0 / np.pi
TWO_PI = 2.0 * np.pi


def _reflect(w_o: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Mirror of w_o about h: 2 (w_o.h) h - w_o."""
    return 2.0 * np.einsum("...k,...k->...", w_o, h)[..., None] * h - w_o


def _half(w_o: np.ndarray, w_i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half vector h = (w_i + w_o) / |w_i + w_o| and |w_i + w_o| (0 where w_i = -w_o)."""
    s = w_i + w_o
    norm = np.linalg.norm(s, axis=-1)
    h = s / np.where(norm > 0.0, norm, 1.0)[..., None]
    return h, norm


# ---- Lambert ------------------------------------------------------------------------------

def _sample_lambert(lobe: Lambert, w_o, u1, u2):
    # Cosine-weighted hemisphere: uniform on the unit disk, lifted to the hemisphere (Malley).
    r = np.sqrt(u1)
    phi = TWO_PI * u2
    z = np.sqrt(np.maximum(0.0, 1.0 - u1))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _pdf_lambert(lobe: Lambert, w_o, w_i):
    return np.maximum(0.0, w_i[..., 2]) * INV_PI


# ---- Phong --------------------------------------------------------------------------------

def _mirror(w_o):
    """Mirror direction r of w_o about n = +z."""
    return w_o * np.array([-1.0, -1.0, 1.0])


def _sample_phong(lobe: Phong, w_o, u1, u2):
    # cos^n lobe about r: cos(angle to r) = u1^(1 / (n + 1)) has density (n + 1) cos^n / (2 pi).
    cos = u1 ** (1.0 / (lobe.exponent + 1.0))
    r = np.broadcast_to(_mirror(w_o), np.shape(cos) + (3,))
    return around(r, cos, TWO_PI * u2)


def _pdf_phong(lobe: Phong, w_o, w_i):
    cr = np.einsum("...k,...k->...", _mirror(w_o), w_i)
    return (lobe.exponent + 1.0) / TWO_PI * np.maximum(0.0, cr) ** lobe.exponent


# ---- Blinn-Phong --------------------------------------------------------------------------

def _sample_blinn(lobe: BlinnPhong, w_o, u1, u2):
    # Half vector with density (n + 1)/(2 pi) (n.h)^n about +z, then reflect w_o about it.
    cos = u1 ** (1.0 / (lobe.exponent + 1.0))
    z = np.zeros(np.shape(cos) + (3,))
    z[..., 2] = 1.0
    h = around(z, cos, TWO_PI * u2)
    return _reflect(np.broadcast_to(w_o, h.shape), h)


def _pdf_blinn(lobe: BlinnPhong, w_o, w_i):
    # Exactly one of +-h lies in the upper hemisphere and maps to w_i, hence the absolute values.
    h, norm = _half(w_o, w_i)
    nh = np.abs(h[..., 2])
    oh = np.abs(np.einsum("...k,...k->...", w_o, h))
    pdf_h = (lobe.exponent + 1.0) / TWO_PI * nh ** lobe.exponent
    # Change of measure from the half vector to w_i: dw_h / dw_i = 1 / (4 |w_o.h|).
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(norm > 0.0, pdf_h / (4.0 * oh), 0.0)


# ---- GGX ----------------------------------------------------------------------------------

def ggx_d(alpha: float, cos_h: np.ndarray) -> np.ndarray:
    """GGX normal distribution D(h) per steradian of h (Walter et al. 2007, Eq. 33)."""
    a2 = alpha * alpha
    t = cos_h * cos_h * (a2 - 1.0) + 1.0
    return np.where(cos_h > 0.0, a2 / (np.pi * t * t), 0.0)


def smith_g1(alpha: float, cos: np.ndarray) -> np.ndarray:
    """Smith G1 of GGX, 2c / (c + sqrt(alpha^2 + (1 - alpha^2) c^2)), 0 below the horizon."""
    a2 = alpha * alpha
    c = np.maximum(cos, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(cos > 0.0, 2.0 * c / (c + np.sqrt(a2 + (1.0 - a2) * c * c)), 0.0)


def _sample_ggx(lobe: GGX, w_o, u1, u2):
    # Heitz 2018, Listing 1, isotropic alpha.
    a = lobe.alpha
    shape = np.broadcast_shapes(np.shape(u1), np.shape(w_o)[:-1])
    w_o = np.broadcast_to(w_o, shape + (3,))
    u1 = np.broadcast_to(u1, shape)
    u2 = np.broadcast_to(u2, shape)
    # Transform the view direction to the hemisphere configuration (alpha = 1).
    v = w_o * np.array([a, a, 1.0])
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    # Orthonormal basis (T1, T2, v), T1 = (-v.y, v.x, 0) / |.| or +x at normal incidence.
    lensq = v[..., 0] ** 2 + v[..., 1] ** 2
    inv = np.where(lensq > 0.0, 1.0 / np.sqrt(np.where(lensq > 0.0, lensq, 1.0)), 0.0)
    t1 = np.stack([-v[..., 1] * inv, v[..., 0] * inv, np.zeros(shape)], axis=-1)
    t1[lensq <= 0.0] = (1.0, 0.0, 0.0)
    t2 = np.cross(v, t1)
    # Uniform point on the disk, warped onto the visible half of the projected hemisphere.
    r = np.sqrt(u1)
    phi = TWO_PI * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + v[..., 2])
    p2 = (1.0 - s) * np.sqrt(np.maximum(0.0, 1.0 - p1 * p1)) + s * p2
    # Reproject onto the hemisphere, then back to the ellipsoid configuration.
    nh = (p1[..., None] * t1 + p2[..., None] * t2
          + np.sqrt(np.maximum(0.0, 1.0 - p1 * p1 - p2 * p2))[..., None] * v)
    h = nh * np.array([a, a, 1.0])
    h[..., 2] = np.maximum(h[..., 2], 0.0)
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    return _reflect(w_o, h)


def _pdf_ggx(lobe: GGX, w_o, w_i):
    co = w_o[..., 2]
    h, norm = _half(w_o, w_i)
    d = ggx_d(lobe.alpha, h[..., 2])
    g1 = smith_g1(lobe.alpha, co)
    # Heitz 2018, Eq. 3 and 17: D_v / (4 w_o.h) = G1(w_o) D(h) / (4 cos_o); w_o.h >= 0 always.
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((norm > 0.0) & (co > 0.0), g1 * d / (4.0 * co), 0.0)


# ---- albedo estimates for the mixture -----------------------------------------------------

def _rgb_mean(rgb) -> float:
    # The plain RGB average: the BRDF package stays free of colour-space constants.
    return float(np.mean(np.asarray(rgb, dtype=np.float64)))


def _conductor_f0(eta, k) -> np.ndarray:
    """Fresnel reflectance of a conductor at normal incidence, ((eta-1)^2 + k^2)/((eta+1)^2 + k^2)."""
    eta, k = np.asarray(eta), np.asarray(k)
    return ((eta - 1.0) ** 2 + k * k) / ((eta + 1.0) ** 2 + k * k)


def _weight_lambert(lobe: Lambert) -> float:
    return _rgb_mean(lobe.albedo)


def _weight_phong(lobe: Phong) -> float:
    return _rgb_mean(lobe.ks)


def _weight_ggx(lobe: GGX) -> float:
    # Cosine-weighted hemispherical average of the Fresnel term: Schlick's is F0 + (1 - F0)/21.
    f0 = np.asarray(lobe.f0)
    fresnel = {"none": np.ones(3), "schlick": f0 + (1.0 - f0) / 21.0,
               "conductor": _conductor_f0(lobe.eta, lobe.k)}[lobe.fresnel]
    return _rgb_mean(np.asarray(lobe.ks) * fresnel)


#: lobe class -> (sample, pdf_sa, weight); BlinnPhong before Phong, its base class
_STRATEGIES = {
    Lambert: (_sample_lambert, _pdf_lambert, _weight_lambert),
    BlinnPhong: (_sample_blinn, _pdf_blinn, _weight_phong),
    Phong: (_sample_phong, _pdf_phong, _weight_phong),
    GGX: (_sample_ggx, _pdf_ggx, _weight_ggx),
}


def _strategy(lobe: Lobe):
    for cls in type(lobe).__mro__:
        if cls in _STRATEGIES:
            return _STRATEGIES[cls]
    raise DomegaError(f"no importance sampler for the lobe {type(lobe).__name__} ({getattr(lobe, 'spec', '?')}); "
                      f"samplers exist for {', '.join(c.__name__ for c in _STRATEGIES)}")


# ---- public interface ---------------------------------------------------------------------

def sample(lobe: Lobe, w_o_local: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Directions w_i (..., 3) in the local frame, drawn from ``lobe``'s strategy by (u1, u2).

    ``w_o_local`` (..., 3) must be above the horizon (z > 0); u1, u2 in [0, 1) broadcast with it.
    """
    w_o = np.asarray(w_o_local, dtype=np.float64)
    u1 = np.asarray(u1, dtype=np.float64)
    u2 = np.asarray(u2, dtype=np.float64)
    shape = np.broadcast_shapes(u1.shape, u2.shape, w_o.shape[:-1])
    out = _strategy(lobe)[0](lobe, w_o, np.broadcast_to(u1, shape), np.broadcast_to(u2, shape))
    return np.broadcast_to(out, shape + (3,))


def pdf_sa(lobe: Lobe, w_o_local: np.ndarray, w_i_local: np.ndarray) -> np.ndarray:
    """Density per steradian (...) with which ``sample`` draws w_i given w_o (local frame)."""
    w_o = np.asarray(w_o_local, dtype=np.float64)
    w_i = np.asarray(w_i_local, dtype=np.float64)
    return _strategy(lobe)[1](lobe, w_o, w_i)


def lobe_weight(lobe: Lobe) -> float:
    """A direction-independent albedo estimate of ``lobe`` (RGB average), the mixture's weight."""
    return float(_strategy(lobe)[2](lobe))


def mixture_weights(brdf: BRDF) -> np.ndarray:
    """Probabilities c_i (L,) of picking each lobe of ``brdf``: proportional to ``lobe_weight``,
    equal when every weight is zero."""
    w = np.array([max(0.0, lobe_weight(lobe)) for lobe in brdf.lobes])
    if not np.isfinite(w).all():
        raise DomegaError(f"lobe weights of BRDF {brdf.spec!r} are not finite: {w}")
    return w / w.sum() if w.sum() > 0.0 else np.full(len(w), 1.0 / len(w))


def sample_brdf(brdf: BRDF, w_o_local: np.ndarray, u0: np.ndarray, u1: np.ndarray, u2: np.ndarray,
                weights: np.ndarray | None = None) -> np.ndarray:
    """Directions (..., 3) drawn from the lobe mixture: lobe picked by u0, direction by (u1, u2)."""
    c = mixture_weights(brdf) if weights is None else np.asarray(weights, dtype=np.float64)
    w_o = np.asarray(w_o_local, dtype=np.float64)
    u0, u1, u2 = (np.asarray(u, dtype=np.float64) for u in (u0, u1, u2))
    shape = np.broadcast_shapes(u0.shape, u1.shape, u2.shape, w_o.shape[:-1])
    if len(brdf.lobes) == 1:
        return sample(brdf.lobes[0], w_o, u1, u2)
    pick = np.minimum(np.searchsorted(np.cumsum(c), np.broadcast_to(u0, shape), side="right"), len(c) - 1)
    w_o_b = np.broadcast_to(w_o, shape + (3,))
    u1_b, u2_b = np.broadcast_to(u1, shape), np.broadcast_to(u2, shape)
    out = np.empty(shape + (3,))
    for i, lobe in enumerate(brdf.lobes):
        m = pick == i
        if m.any():
            out[m] = sample(lobe, w_o_b[m], u1_b[m], u2_b[m])
    return out


def pdf_sa_brdf(brdf: BRDF, w_o_local: np.ndarray, w_i_local: np.ndarray,
                weights: np.ndarray | None = None) -> np.ndarray:
    """Mixture density per steradian, sum_i c_i pdf_sa(lobe_i), of ``sample_brdf``."""
    c = mixture_weights(brdf) if weights is None else np.asarray(weights, dtype=np.float64)
    total = 0.0
    for ci, lobe in zip(c, brdf.lobes):
        if ci > 0.0:
            total = total + ci * pdf_sa(lobe, w_o_local, w_i_local)
    return np.broadcast_to(total, np.broadcast_shapes(np.shape(w_o_local), np.shape(w_i_local))[:-1]).copy()
