"""Stand-ins for the names a kernel template gets from :func:`domega.estimator.build.generate`.

A template imports its placeholders from here, so it is valid, linted Python; the generator
removes that import (through the AST) and defines the real names in the generated module. The
stand-ins fail loudly if a template is ever used as it is.
"""

from __future__ import annotations


class UnassembledTemplate(RuntimeError):
    """A kernel template was used directly instead of through the generator."""


def _refuse(name: str):
    raise UnassembledTemplate(f"{name} is a placeholder of a kernel template: build the kernel with "
                              "domega.estimator.build.generate(brdf, template), do not import the template")


def brdf(p, ci, co, cio):
    """F_r(w_o, w_i, n) cos(theta_i) as (r, g, b), from the dot products ci = n.w_i, co = n.w_o,
    cio = w_o.w_i and the parameter array p (:meth:`domega.brdf.BRDF.source`)."""
    _refuse("brdf")


def brdf_interval(p, pb, co, ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi):
    """(lo r, lo g, lo b, hi r, hi g, hi b) enclosing F_r over the given ranges of the dot
    products (the cut's enclosure, :mod:`domega.estimator.cut`)."""
    _refuse("brdf_interval")


def brdf_sample(p, c, wx, wy, wz, u0, u1, u2):
    """A direction (x, y, z) of the lobe mixture in the local frame of n, from w_o = (wx, wy, wz)
    and three uniforms (MIS, :func:`domega.brdf.sampling.mixture_source`)."""
    _refuse("brdf_sample")


def brdf_pdf(p, c, wx, wy, wz, ix, iy, iz):
    """The mixture's density per steradian of w_i = (ix, iy, iz) given w_o (local frame)."""
    _refuse("brdf_pdf")


class _Flag:
    """A compile-time constant of the generated module (a bool there)."""

    def __init__(self, name: str):
        self.name = name

    def __bool__(self):
        _refuse(self.name)

    def __repr__(self):
        return f"<placeholder {self.name}>"


#: whether the enclosure reads the range of r.w_i (r the mirror of w_o)
_NEEDS_RW = _Flag("_NEEDS_RW")
#: whether the enclosure reads the range of n.h
_NEEDS_NH = _Flag("_NEEDS_NH")
