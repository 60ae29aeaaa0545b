"""The Lambertian lobe rho / pi ci: evaluation, class, sampler and enclosure.

* Evaluation: rho / pi * ci, zero below either horizon (the contract of :mod:`.lobes`).
* Sampler: cosine-weighted hemisphere (Malley's method, a uniform point on the unit disk lifted
  to the hemisphere), pdf_sa = max(0, z) / pi; weight: the albedo rho (RGB average).
* Enclosure over a cone: rho / pi ci+ is non-decreasing in ci, so the ends of the range of ci
  bound it (scaled with the sign of rho).

Reference: J. H. Lambert 1760, Photometria; Pharr et al., pbrt-v4, Sec. 13.6 (Malley's method).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .lobes import INV_PI, scaled_rgb, unit
from .model import ENERGY_ABOVE_ONE, Enclosure, Lobe, as_rgb, check_range, format_rgb, register_lobe
from .sampling import TWO_PI, rgb_mean, run_pdf, run_sample


@njit(inline="always", cache=True, error_model="numpy")
def lambert(p, o, ci, co, cio):
    """rho / pi * ci; parameters rho_r, rho_g, rho_b."""
    # rho / pi is the same for all pairs (hoisted by the kernels): one product per channel
    c = ci if (ci > 0.0 and co > 0.0) else 0.0
    return (p[o] * INV_PI) * c, (p[o + 1] * INV_PI) * c, (p[o + 2] * INV_PI) * c


@njit(inline="always", cache=True, error_model="numpy")
def lambert_interval(p, o, ci_lo, ci_hi):
    """rho / pi ci+: non-decreasing in ci."""
    a, b = unit(ci_lo) * INV_PI, unit(ci_hi) * INV_PI
    return scaled_rgb(a, b, p, o)


@njit(inline="always", cache=True, error_model="numpy")
def lambert_sample(p, o, wx, wy, wz, u1, u2):
    """Cosine-weighted hemisphere: uniform on the unit disk, lifted to the hemisphere (Malley)."""
    r = math.sqrt(u1)
    phi = TWO_PI * u2
    return r * math.cos(phi), r * math.sin(phi), math.sqrt(max(0.0, 1.0 - u1))


@njit(inline="always", cache=True, error_model="numpy")
def lambert_pdf(p, o, wx, wy, wz, ix, iy, iz):
    """max(0, z) / pi."""
    return iz * INV_PI if iz > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def _sample_each(p, w_o, u1, u2, out):
    for i in range(u1.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = lambert_sample(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], u1[i], u2[i])


@njit(cache=True, error_model="numpy")
def _pdf_each(p, w_o, w_i, out):
    for i in range(out.shape[0]):
        out[i] = lambert_pdf(p, 0, w_o[i, 0], w_o[i, 1], w_o[i, 2], w_i[i, 0], w_i[i, 1], w_i[i, 2])


@register_lobe
@dataclass(frozen=True)
class Lambert(Lobe):
    albedo: tuple = (0.5, 0.5, 0.5)
    function = "lambert"
    module = "domega.brdf.lambert"
    spec_name = "lambert"
    spec_keys = ("albedo",)
    spec_grammar = "lambert:albedo=A"

    def __post_init__(self):
        object.__setattr__(self, "albedo", as_rgb(self.albedo, "lambert albedo"))
        # rho < 0 is no reflectance; rho > 1 reflects more than it receives (legal, warned)
        check_range(self.albedo, "lambert albedo", 0.0, warn_above=1.0, why=ENERGY_ABOVE_ONE)

    def params(self):
        return np.array(self.albedo)

    @property
    def spec(self):
        return f"lambert:albedo={format_rgb(self.albedo)}"

    @classmethod
    def from_spec(cls, kw, spec):
        return cls(albedo=kw.get("albedo", 0.5))

    sample_function = "lambert_sample"
    pdf_function = "lambert_pdf"

    def sample(self, w_o, u1, u2):
        return run_sample(_sample_each, self.params(), w_o, u1, u2)

    def pdf_sa(self, w_o, w_i):
        return run_pdf(_pdf_each, self.params(), w_o, w_i)

    def weight(self):
        return rgb_mean(self.albedo)

    def interval(self, offset, bound_offset):
        return Enclosure(("from domega.brdf.lambert import lambert_interval",),
                         f"lambert_interval(p, {offset}, ci_lo, ci_hi)")
