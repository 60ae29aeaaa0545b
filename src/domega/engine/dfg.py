"""The DFG LUT of the split sum, by deterministic Gauss-Legendre quadrature (CONV-DFG).

For GGX with alpha = roughness^2, n = +z and v at n.v = mu, the specular albedo with Schlick's
Fresnel F = F0 + (1 - F0) Fc, Fc = (1 - v.h)^5, splits as F0 A + B (Karis 2013):

    A = int (1 - Fc) f_1 cos dw_l,   B = int Fc f_1 cos dw_l,   f_1 = D G / (4 mu n.l)  (F = 1),

written over the half vector, dw_l = 4 (v.h) dw_h: f_1 cos dw_l = [G (v.h) / (mu n.h)] D (n.h) dw_h.
D (n.h) dw_h is d(u) d(phi) / 2 pi under u = GGX's CDF of cos theta_h,
cos^2 theta_h = (1 - u) / (1 + (alpha^2 - 1) u), so each integral is a smooth integrand over
(u, phi), with phi cut at the edge of the region where n.l > 0: with
kappa = (mu / (2 cos theta_h) - mu cos theta_h) / (sin theta_v sin theta_h), n.l > 0 exactly for
cos phi > kappa, so phi runs over [0, acos kappa] (symmetric in phi: twice [0, pi]). Gauss-Legendre
in u and in phi over that range, no Monte Carlo.

Multiscatter (channels 2, 3): E_ss(mu) = A + B, the single-scatter albedo at F = 1, whose
complement 1 - E_ss is the energy multiple scattering restores (Turquin 2019: specular times
1 + F0 (1 / E_ss - 1); Fdez-Aguera 2019: E_ms = 1 - E_ss with F_ms from F_avg), and
E_avg = 2 int_0^1 E_ss(mu) mu dmu (Kulla and Conty 2017), one value per roughness row.

Layout of :func:`dfg_lut`: (S, S, 4) float32, row i roughness (i + 1/2) / S, column j
n.v = (j + 1/2) / S, channels (A, B, E_ss, E_avg).

References: B. Karis 2013, "Real Shading in Unreal Engine 4"; E. Turquin 2019, "Practical
multiple scattering compensation for microfacet models"; C. Fdez-Aguera 2019, "A Multiple-
Scattering Microfacet Model for Real-Time Image-based Lighting", JCGT 8(1); C. Kulla and
A. Conty 2017, "Revisiting Physically Based Shading at Imageworks".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..brdf.fresnel import schlick_weight
from ..brdf.ggx import smith_g1_ggx, smith_lambda_ggx
from ..errors import DomegaError

SMITH = {"separable": 0, "correlated": 1}
#: default Gauss-Legendre nodes in u and in phi
NODES_U, NODES_PHI = 64, 32


@njit(cache=True, error_model="numpy")
def _dfg(mu, alpha, smith, xu, wu, xp, wp):
    """(A, B) at n.v = mu for GGX alpha (module docstring); xu, wu / xp, wp GL nodes on [0, 1]."""
    a2 = alpha * alpha
    sv = math.sqrt(max(0.0, 1.0 - mu * mu))
    lam_v = smith_lambda_ggx(alpha, mu)
    g1v = smith_g1_ggx(alpha, mu)
    sa = 0.0
    sb = 0.0
    for i in range(xu.shape[0]):
        u = xu[i]
        c2 = (1.0 - u) / (1.0 + (a2 - 1.0) * u)  # GGX CDF inverted: cos^2 theta_h
        ch = math.sqrt(c2)
        sh = math.sqrt(max(0.0, 1.0 - c2))
        if ch <= 0.0:
            continue
        # phi range where n.l > 0 (module docstring)
        if sv * sh > 1e-300:
            kappa = (mu / (2.0 * ch) - mu * ch) / (sv * sh)
        else:
            kappa = -2.0 if 2.0 * ch * ch - 1.0 > 0.0 else 2.0
        if kappa >= 1.0:
            continue
        pmax = math.pi if kappa <= -1.0 else math.acos(kappa)
        acc_a = 0.0
        acc_b = 0.0
        for j in range(xp.shape[0]):
            phi = pmax * xp[j]
            vh = sv * sh * math.cos(phi) + mu * ch
            nl = 2.0 * vh * ch - mu
            if nl <= 0.0 or vh <= 0.0:
                continue
            if smith == 1:
                g = 1.0 / (1.0 + lam_v + smith_lambda_ggx(alpha, nl))
            else:
                g = g1v * smith_g1_ggx(alpha, nl)
            val = g * vh / (mu * ch)  # f_1 cos dw_l per D (n.h) dw_h
            fc = schlick_weight(vh)  # Schlick's F_c = (1 - v.h)^5 (module docstring)
            acc_a += wp[j] * val * (1.0 - fc)
            acc_b += wp[j] * val * fc
        # d(phi) / 2 pi over [0, 2 pi] = 2 * pmax / (2 pi) * mean over [0, pmax]
        sa += wu[i] * acc_a * pmax / math.pi
        sb += wu[i] * acc_b * pmax / math.pi
    return sa, sb


def gauss_legendre01(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(int(n))
    return 0.5 * (x + 1.0), 0.5 * w


@njit(parallel=True, cache=True, error_model="numpy")
def _table(mus, alphas, smith, xu, wu, xp, wp, out):
    for i in prange(alphas.shape[0]):
        for j in range(mus.shape[0]):
            a, b = _dfg(mus[j], alphas[i], smith, xu, wu, xp, wp)
            out[i, j, 0] = a
            out[i, j, 1] = b


def dfg_terms(mu, alpha, smith: str = "correlated", nodes_u: int = NODES_U, nodes_phi: int = NODES_PHI):
    """(A, B) arrays over the grid mu (M,) x alpha (R,), shape (R, M) each."""
    if smith not in SMITH:
        raise DomegaError(f"dfg: smith must be separable or correlated, got {smith!r}")
    mu = np.ascontiguousarray(np.atleast_1d(mu), dtype=np.float64)
    alpha = np.ascontiguousarray(np.atleast_1d(alpha), dtype=np.float64)
    if np.any(mu <= 0) or np.any(mu > 1) or np.any(alpha <= 0) or np.any(alpha > 1):
        raise DomegaError("dfg: n.v and alpha must be in (0, 1]")
    xu, wu = gauss_legendre01(nodes_u)
    xp, wp = gauss_legendre01(nodes_phi)
    out = np.zeros((len(alpha), len(mu), 2))
    _table(mu, alpha, SMITH[smith], xu, wu, xp, wp, out)
    return out[..., 0], out[..., 1]


def dfg_lut(size: int = 128, smith: str = "correlated", nodes_u: int = NODES_U, nodes_phi: int = NODES_PHI,
            nodes_avg: int = 32) -> np.ndarray:
    """(size, size, 4) float32: rows roughness (i + 1/2)/size (alpha = r^2), columns n.v (j + 1/2)/size,
    channels (A, B, E_ss = A + B, E_avg) (module docstring)."""
    size = int(size)
    if size < 1:
        raise DomegaError(f"--lut must be >= 1, got {size}")
    c = (np.arange(size) + 0.5) / size
    alpha = c * c
    a, b = dfg_terms(c, alpha, smith, nodes_u, nodes_phi)
    xm, wm = gauss_legendre01(nodes_avg)
    am, bm = dfg_terms(xm, alpha, smith, nodes_u, nodes_phi)
    e_avg = 2.0 * ((am + bm) * (xm * wm)[None, :]).sum(axis=1)  # Kulla-Conty average, 2 int E mu dmu
    out = np.stack([a, b, a + b, np.broadcast_to(e_avg[:, None], a.shape)], axis=-1)
    return out.astype(np.float32)


def lut_lookup(lut: np.ndarray, mu, roughness) -> np.ndarray:
    """Bilinear lookup of the LUT at (n.v, roughness), clamped to the texel centres (as a sampler)."""
    s = lut.shape[0]
    x = np.clip(np.asarray(mu, dtype=np.float64) * s - 0.5, 0.0, s - 1.0)
    y = np.clip(np.asarray(roughness, dtype=np.float64) * s - 0.5, 0.0, s - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(s - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(s - 2, 0))
    x1, y1 = np.minimum(x0 + 1, s - 1), np.minimum(y0 + 1, s - 1)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    t = lut.astype(np.float64)
    return ((t[y0, x0] * (1 - fx) + t[y0, x1] * fx) * (1 - fy) + (t[y1, x0] * (1 - fx) + t[y1, x1] * fx) * fy)
