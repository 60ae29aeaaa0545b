"""Irradiance in real spherical harmonics, projected with the exact Delta omega (CONV-SH).

Basis (domega's): the real orthonormal SH in world coordinates (x, y, z) of CONV-FRAME, with z as
the polar axis of the formulas and azimuth atan2(y, x), without the Condon-Shortley phase
(Y_1^1 = +sqrt(3 / 4 pi) x), ordered by l, then m = -l..l (index l^2 + l + m):

    Y_l^m = sqrt(2) K_l^|m| P_l^|m|(z) sin(|m| phi)   (m < 0),   K_l^0 P_l(z)   (m = 0),
            sqrt(2) K_l^m P_l^m(z) cos(m phi)         (m > 0),   K_l^m = sqrt((2l + 1)(l - m)! / (4 pi (l + m)!)),

P_l^m the associated Legendre functions without the (-1)^m. The radiance coefficients are
L_lm = sum_k R^Delta_k Y_lm(w_k) (seed Eq. 12: R^Delta carries the exact Delta omega), and
the irradiance ones E_lm = A_l L_lm with the clamped-cosine band factors A_0 = pi,
A_1 = 2 pi / 3, A_2 = pi / 4, A_3 = 0, A_4 = -pi / 24 (Ramamoorthi and Hanrahan 2001), so that
E(n) ~ sum_lm E_lm Y_lm(n). ``sh`` in a Bake holds E_lm, ((order + 1)^2, 3), W m^-2.

Windowing (Sloan 2017): band l scaled by 1 / (1 + lambda l^2 (l + 1)^2), the same factor for every
m = -l..l of the band, so rotation invariance is kept (the band's energy sum over m is what the
window acts on); lambda is ``window``.

Other engines (:func:`conventions`):

* ``threejs`` (three.js ``SphericalHarmonics3``): nine RGB radiance coefficients L_lm in the
  same order, sign and normalization; ``getIrradianceAt(n)`` multiplies band l by A_l, so it
  returns E(n) (W m^-2).
* ``filament`` (cmgen's irradiance SH for the shader): nine RGB f_i with the basis constants,
  A_l and 1/pi folded in, so that sum_i f_i p_i(n) = E(n) / pi with the polynomials
  p = (1, y, z, x, y x, y z, 3 z^2 - 1, z x, x^2 - y^2) (Filament's shader then multiplies by the
  diffuse colour, the Lambert 1/pi included).

References: R. Ramamoorthi and P. Hanrahan 2001, "An Efficient Representation for Irradiance
Environment Maps", SIGGRAPH; P.-P. Sloan 2008, "Stupid Spherical Harmonics (SH) Tricks", GDC;
P.-P. Sloan 2017, "Deringing Spherical Harmonics", SIGGRAPH Asia technical briefs.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import DomegaError
from .parallel import chunk_map

#: A_l: the clamped cosine's SH band factors (Ramamoorthi and Hanrahan 2001, Eq. 8)
BAND_FACTORS = (math.pi, 2.0 * math.pi / 3.0, math.pi / 4.0, 0.0, -math.pi / 24.0)
#: one line for ibl.json
BASIS_DOC = ("real orthonormal SH, world (x, y, z) with z the polar axis of the formulas, no Condon-Shortley "
             "phase, index l^2 + l + m; irradiance coefficients E_lm = A_l L_lm (docs/conventions.md CONV-SH)")


def _k(l: int, m: int) -> float:
    return math.sqrt((2 * l + 1) * math.factorial(l - m) / (4.0 * math.pi * math.factorial(l + m)))


def basis(directions: np.ndarray, order: int) -> np.ndarray:
    """(..., (order + 1)^2) domega's real SH basis at unit directions (module docstring)."""
    d = np.asarray(directions, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    out = np.zeros(d.shape[:-1] + ((order + 1) ** 2,))
    # Associated Legendre times sin^m (no Condon-Shortley phase), with (cos m phi, sin m phi) sin^m
    # built from x + i y: P_l^m(z) = sin^m theta * Q_l^m(z).
    cm = [np.ones_like(x)]
    sm = [np.zeros_like(x)]
    for m in range(1, order + 1):
        c_prev, s_prev = cm[-1], sm[-1]
        cm.append(c_prev * x - s_prev * y)  # cos(m phi) sin^m theta, from (x + i y)^m
        sm.append(s_prev * x + c_prev * y)  # sin(m phi) sin^m theta
    for m in range(order + 1):
        # Q_m^m = (2m - 1)!!, Q_{m+1}^m = (2m + 1) z Q_m^m, then the recurrence in l.
        q_prev = np.full_like(z, float(np.prod(np.arange(1, 2 * m, 2))) if m > 0 else 1.0)
        q_cur = None
        for l in range(m, order + 1):
            if l == m:
                q = q_prev
            elif l == m + 1:
                q_cur = (2 * m + 1) * z * q_prev
                q = q_cur
            else:
                q_new = ((2 * l - 1) * z * q_cur - (l + m - 1) * q_prev) / (l - m)
                q_prev, q_cur = q_cur, q_new
                q = q_new
            if m == 0:
                out[..., l * l + l] = _k(l, 0) * q
            else:
                f = math.sqrt(2.0) * _k(l, m) * q
                out[..., l * l + l + m] = f * cm[m]
                out[..., l * l + l - m] = f * sm[m]
    return out


def window_factors(order: int, window: float | None) -> np.ndarray:
    """Per-coefficient factors ((order + 1)^2,) of Sloan's window, the same for each m of a band."""
    if window is None:
        return np.ones((order + 1) ** 2)
    if not (window >= 0.0 and math.isfinite(window)):
        raise DomegaError(f"--sh-window must be a finite number >= 0, got {window!r}")
    f = [1.0 / (1.0 + window * (l * l) * (l + 1) ** 2) for l in range(order + 1)]
    return np.array([f[l] for l in range(order + 1) for _ in range(2 * l + 1)])


def project_radiance(directions: np.ndarray, irradiance: np.ndarray, order: int, chunk: int = 1 << 18) -> np.ndarray:
    """L_lm ((order + 1)^2, 3) = sum_k R^Delta_k Y_lm(w_k): radiance SH with the exact Delta omega."""
    d = np.asarray(directions, dtype=np.float64)
    e = np.asarray(irradiance, dtype=np.float64)
    out = np.zeros(((order + 1) ** 2, 3))
    # seed Eq. 12: R^Delta carries Delta omega; chunks on threads, summed in chunk order (same bits)
    for part in chunk_map(lambda a, b: basis(d[a:b], order).T @ e[a:b], len(d), chunk):
        out += part
    return out


def band_factors(order: int) -> np.ndarray:
    return np.array([BAND_FACTORS[l] for l in range(order + 1) for _ in range(2 * l + 1)])


def project_irradiance(directions, irradiance, order: int = 2, window: float | None = None) -> np.ndarray:
    """E_lm ((order + 1)^2, 3) = w_l A_l L_lm: the irradiance's SH (CONV-SH), optionally windowed."""
    if not 0 <= order <= 4:
        raise DomegaError(f"--sh-order must be 0..4, got {order}")
    lm = project_radiance(directions, irradiance, order)
    return lm * (band_factors(order) * window_factors(order, window))[:, None]


def evaluate(coeffs: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """sum_lm c_lm Y_lm(d) at directions (..., 3) for coefficients ((order + 1)^2, 3)."""
    order = int(round(math.sqrt(len(coeffs)))) - 1
    return basis(directions, order) @ coeffs


def conventions(coeffs: np.ndarray) -> dict:
    """The first nine irradiance coefficients in three.js's and Filament's conventions (module docstring)."""
    if len(coeffs) < 9:
        c = np.zeros((9, 3))
        c[:len(coeffs)] = coeffs
    else:
        c = np.asarray(coeffs[:9], dtype=np.float64)
    a = band_factors(2)
    radiance = c / a[:, None]  # three.js stores radiance coefficients; getIrradianceAt applies A_l
    # Filament: the polynomial p_i's constant of Y_i folded in, over pi.
    k = np.array([_k(0, 0), math.sqrt(2) * _k(1, 1), _k(1, 0), math.sqrt(2) * _k(1, 1),
                  math.sqrt(2) * _k(2, 2) * 6.0, math.sqrt(2) * _k(2, 1) * 3.0, _k(2, 0) * 0.5,
                  math.sqrt(2) * _k(2, 1) * 3.0, math.sqrt(2) * _k(2, 2) * 3.0])
    filament = c * k[:, None] / math.pi
    return {"threejs": radiance.astype(np.float64), "filament": filament}


def threejs_irradiance(coeffs9: np.ndarray, n: np.ndarray) -> np.ndarray:
    """three.js SphericalHarmonics3.getIrradianceAt, written from its documented constants."""
    x, y, z = n[..., 0:1], n[..., 1:2], n[..., 2:3]
    c = coeffs9
    return (c[0] * 0.886227 + c[1] * 2.0 * 0.511664 * y + c[2] * 2.0 * 0.511664 * z + c[3] * 2.0 * 0.511664 * x
            + c[4] * 2.0 * 0.429043 * x * y + c[5] * 2.0 * 0.429043 * y * z + c[6] * (0.743125 * z * z - 0.247708)
            + c[7] * 2.0 * 0.429043 * x * z + c[8] * 0.429043 * (x * x - y * y))


def filament_irradiance(coeffs9: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Filament's shader reconstruction sum_i f_i p_i(n) (= E / pi), before its max(., 0)."""
    x, y, z = n[..., 0:1], n[..., 1:2], n[..., 2:3]
    c = coeffs9
    return (c[0] + c[1] * y + c[2] * z + c[3] * x + c[4] * y * x + c[5] * y * z + c[6] * (3.0 * z * z - 1.0)
            + c[7] * z * x + c[8] * (x * x - y * y))
