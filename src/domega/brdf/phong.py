"""The normalized Phong and Blinn-Phong lobes: evaluation, classes, samplers and enclosures.

Evaluation (cosine folded in, zero below either horizon, the contract of :mod:`.lobes`):

* Phong ks (n+2)/(2 pi) max(r.w_i, 0)^n ci, r = 2 (n.w_o) n - w_o, so r.w_i = 2 co ci - cio;
* Blinn-Phong ks c(n) (n.h)^n ci with c(n) = (n + 2)(n + 4) / (8 pi (2^(-n/2) + n)), which makes
  the albedo at normal incidence exactly 1 (the popular (n + 8)/(8 pi) approximates it and
  reflects up to 7.5% more than it receives).

Samplers, in the local frame of n = +z (densities over the whole sphere; samples below the
horizon, where F_r = 0, count as zero):

* Phong: cos^n about the mirror direction r = (-w_o.x, -w_o.y, w_o.z): cos(angle to r) =
  u1^(1 / (n + 1)), pdf_sa = (n + 1) / (2 pi) max(0, r.w_i)^n over the hemisphere about r;
* Blinn-Phong: the half vector h with density (n + 1) / (2 pi) (n.h)^n over the upper
  hemisphere, w_i = reflect(w_o, h); the Jacobian dw_h / dw_i = 1 / (4 |w_o.h|) gives
  pdf_sa = (n + 1) / (2 pi) |n.h|^n / (4 |w_o.h|), h = (w_i + w_o) / |w_i + w_o|.

Both are weighted in a mixture by ks (RGB average).

Enclosures over a cone: each lobe is a product of non-negative non-decreasing factors (n >= 0):
(rw+)^n and ci+ for Phong, (nh+)^n and ci+ for Blinn-Phong, so the ends of the ranges of rw =
r.w_i (resp. nh = n.h) and ci bound it, scaled with the sign of ks.

References: Akenine-Moller et al., Real-Time Rendering 4th ed., Sec. 9.8 (the normalizations);
E. Lafortune and Y. Willems 1994, "Using the Modified Phong Reflectance Model for Physically Based
Rendering", KU Leuven CW 197 (the cos^n lobe sampler).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import DomegaError
from .lobes import INV_PI, positive, scaled_rgb, unit
from .model import ENERGY_ABOVE_ONE, Enclosure, Lobe, as_rgb, as_scalar, check_range, format_rgb, register_lobe
from ..sphere.frame import duff_basis
from .sampling import TWO_PI, rgb_mean, run_pdf, run_sample


@njit(inline="always", cache=True, error_model="numpy")
def phong_norm(n):
    """(n + 2) / (2 pi): the normalization of the Phong lobe (module docstring)."""
    return (n + 2.0) * (0.5 * INV_PI)


@njit(inline="always", cache=True, error_model="numpy")
def blinn_phong_norm(n):
    """c(n) = (n + 2)(n + 4) / (8 pi (2^(-n/2) + n)): the Blinn-Phong normalization (module docstring)."""
    return (n + 2.0) * (n + 4.0) / (8.0 * math.pi * (2.0 ** (-0.5 * n) + n))


@njit(inline="always", cache=True, error_model="numpy")
def phong(p, o, ci, co, cio):
    """Normalized Phong ks (n+2)/(2 pi) max(r.w_i, 0)^n ci; parameters ks_rgb, n."""
    n = p[o + 3]
    cr = positive(2.0 * co * ci - cio)  # r.w_i with r the mirror of w_o
    s = phong_norm(n) * cr ** n * ci
    s = s if (ci > 0.0 and co > 0.0) else 0.0
    return p[o] * s, p[o + 1] * s, p[o + 2] * s


@njit(inline="always", cache=True, error_model="numpy")
def blinn_phong(p, o, ci, co, cio):
    """Normalized Blinn-Phong c(n) (n.h)^n ci; parameters ks_rgb, n (c(n): module docstring)."""
    n = p[o + 3]
    nh = (ci + co) / math.sqrt(positive(2.0 + 2.0 * cio) + 1e-300)
    s = blinn_phong_norm(n) * positive(nh) ** n * ci
    s = s if (ci > 0.0 and co > 0.0) else 0.0
    return p[o] * s, p[o + 1] * s, p[o + 2] * s


@njit(inline="always", cache=True, error_model="numpy")
def phong_interval(p, o, ci_lo, ci_hi, rw_lo, rw_hi):
    """(n+2)/(2 pi) (rw+)^n ci+: a product of non-negative non-decreasing factors (n >= 0)."""
    n = p[o + 3]
    c = phong_norm(n)
    a = c * unit(rw_lo) ** n * unit(ci_lo)
    b = c * unit(rw_hi) ** n * unit(ci_hi)
    return scaled_rgb(a, b, p, o)


@njit(inline="always", cache=True, error_model="numpy")
def blinn_phong_interval(p, o, ci_lo, ci_hi, nh_lo, nh_hi):
    """c(n) (nh+)^n ci+: a product of non-negative non-decreasing factors (n >= 0)."""
    n = p[o + 3]
    c = blinn_phong_norm(n)
    a = c * unit(nh_lo) ** n * unit(ci_lo)
    b = c * unit(nh_hi) ** n * unit(ci_hi)
    return scaled_rgb(a, b, p, o)


@njit(inline="always", cache=True, error_model="numpy")
def _around(ax, ay, az, cos, phi):
    """The unit vector at angle acos(cos) from unit a and azimuth phi in its Duff frame."""
    tx, ty, tz, bx, by, bz = duff_basis(ax, ay, az)
    sin = math.sqrt(max(0.0, 1.0 - cos * cos))
    c, s = sin * math.cos(phi), sin * math.sin(phi)
    return c * tx + s * bx + cos * ax, c * ty + s * by + cos * ay, c * tz + s * bz + cos * az


@njit(inline="always", cache=True, error_model="numpy")
def phong_sample(p, o, wx, wy, wz, u1, u2):
    """cos^n lobe about r, the mirror of w_o: cos(angle to r) = u1^(1 / (n + 1)) has density
    (n + 1) cos^n / (2 pi); n = p[o + 3]."""
    cos = u1 ** (1.0 / (p[o + 3] + 1.0))
    return _around(-wx, -wy, wz, cos, TWO_PI * u2)


@njit(inline="always", cache=True, error_model="numpy")
def phong_pdf(p, o, wx, wy, wz, ix, iy, iz):
    n = p[o + 3]
    cr = -wx * ix - wy * iy + wz * iz
    return (n + 1.0) / TWO_PI * max(0.0, cr) ** n


@njit(inline="always", cache=True, error_model="numpy")
def blinn_phong_sample(p, o, wx, wy, wz, u1, u2):
    """Half vector with density (n + 1)/(2 pi) (n.h)^n about +z, then w_o reflected about it."""
    cos = u1 ** (1.0 / (p[o + 3] + 1.0))
    hx, hy, hz = _around(0.0, 0.0, 1.0, cos, TWO_PI * u2)
    d = 2.0 * (wx * hx + wy * hy + wz * hz)
    return d * hx - wx, d * hy - wy, d * hz - wz


@njit(inline="always", cache=True, error_model="numpy")
def blinn_phong_pdf(p, o, wx, wy, wz, ix, iy, iz):
    """pdf_h / (4 |w_o.h|): exactly one of +-h lies in the upper hemisphere and maps to w_i."""
    sx, sy, sz = wx + ix, wy + iy, wz + iz
    norm = math.sqrt(sx * sx + sy * sy + sz * sz)
    if not norm > 0.0:
        return 0.0
    n = p[o + 3]
    nh = abs(sz / norm)
    oh = abs((wx * sx + wy * sy + wz * sz) / norm)
    # Change of measure from the half vector to w_i: dw_h / dw_i = 1 / (4 |w_o.h|).
    return (n + 1.0) / TWO_PI * nh ** n / (4.0 * oh)


@njit(cache=True, error_model="numpy")
def _phong_sample_each(p, w_o, u1, u2, out):
    for i in range(u1.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = phong_sample(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], u1[i], u2[i])


@njit(cache=True, error_model="numpy")
def _phong_pdf_each(p, w_o, w_i, out):
    for i in range(out.shape[0]):
        out[i] = phong_pdf(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], w_i[i, 0], w_i[i, 1], w_i[i, 2])


@njit(cache=True, error_model="numpy")
def _blinn_sample_each(p, w_o, u1, u2, out):
    for i in range(u1.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = blinn_phong_sample(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], u1[i], u2[i])


@njit(cache=True, error_model="numpy")
def _blinn_pdf_each(p, w_o, w_i, out):
    for i in range(out.shape[0]):
        out[i] = blinn_phong_pdf(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], w_i[i, 0], w_i[i, 1], w_i[i, 2])


@register_lobe
@dataclass(frozen=True)
class Phong(Lobe):
    exponent: float = 32.0
    ks: tuple = (1.0, 1.0, 1.0)
    function = "phong"
    module = "domega.brdf.phong"
    spec_name = "phong"
    spec_keys = ("exponent", "ks")
    spec_grammar = "phong:exponent=N[,ks=S]"

    def __post_init__(self):
        name = self.spec_name or "phong"
        object.__setattr__(self, "ks", as_rgb(self.ks, f"{name} ks"))
        object.__setattr__(self, "exponent", as_scalar(self.exponent, f"{name} exponent"))
        if not self.exponent >= 0:
            raise DomegaError(f"phong exponent must be >= 0, got {self.exponent}")
        # ks is the albedo at normal incidence (normalized lobe): ks > 1 reflects more than it receives
        check_range(self.ks, f"{name} ks", 0.0, warn_above=1.0, why=ENERGY_ABOVE_ONE)

    def params(self):
        return np.array([*self.ks, self.exponent])

    @property
    def spec(self):
        return f"phong:exponent={self.exponent:g},ks={format_rgb(self.ks)}"

    @classmethod
    def from_spec(cls, kw, spec):
        if "exponent" not in kw:
            raise DomegaError(f"{cls.spec_name} needs exponent=N in BRDF {spec!r}")
        return cls(exponent=kw["exponent"], ks=kw.get("ks", 1.0))

    sample_function = "phong_sample"
    pdf_function = "phong_pdf"

    def sample(self, w_o, u1, u2):
        return run_sample(_phong_sample_each, self.params(), w_o, u1, u2)

    def pdf_sa(self, w_o, w_i):
        return run_pdf(_phong_pdf_each, self.params(), w_o, w_i)

    def weight(self):
        return rgb_mean(self.ks)

    def interval(self, offset, bound_offset):
        return Enclosure(("from domega.brdf.phong import phong_interval",),
                         f"phong_interval(p, {offset}, ci_lo, ci_hi, rw_lo, rw_hi)", needs=frozenset({"rw"}))


@register_lobe
@dataclass(frozen=True)
class BlinnPhong(Phong):
    function = "blinn_phong"
    spec_name = "blinn"
    spec_grammar = "blinn:exponent=N[,ks=S]"

    @property
    def spec(self):
        return f"blinn:exponent={self.exponent:g},ks={format_rgb(self.ks)}"

    sample_function = "blinn_phong_sample"
    pdf_function = "blinn_phong_pdf"

    def sample(self, w_o, u1, u2):
        return run_sample(_blinn_sample_each, self.params(), w_o, u1, u2)

    def pdf_sa(self, w_o, w_i):
        return run_pdf(_blinn_pdf_each, self.params(), w_o, w_i)

    def weight(self):  # the same as Phong's, declared here with this lobe's sampler
        return rgb_mean(self.ks)

    def interval(self, offset, bound_offset):
        return Enclosure(("from domega.brdf.phong import blinn_phong_interval",),
                         f"blinn_phong_interval(p, {offset}, ci_lo, ci_hi, nh_lo, nh_hi)", needs=frozenset({"nh"}))
