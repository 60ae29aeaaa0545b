"""Importance sampling of a BRDF, a mixture of its lobes' samplers, in the local frame of n.

Each lobe declares its own sampler (the ``sampling`` capability of :class:`domega.brdf.Lobe`,
written beside its evaluation: :mod:`.lambert`, :mod:`.phong`, :mod:`.ggx`): a map
``w_i_local = lobe.sample(w_o_local, u1, u2)`` from two uniform numbers in [0, 1) to a
direction, the density ``lobe.pdf_sa(w_o_local, w_i_local)`` of that direction per steradian,
and a direction-independent albedo estimate ``lobe.weight()``. The local frame has n = +z
(:func:`domega.sphere.frame.tangent_frame` builds it from a world normal); all arrays broadcast, directions on the last
axis (..., 3). The densities are over the whole sphere, so each integrates to 1 there; samples
below the horizon (where F_r = 0) count as zero, which keeps an estimator unbiased.

Each built-in sampler is a pair of scalar Numba functions in its lobe's module, named by the
lobe class's ``sample_function`` and ``pdf_function``: ``f(p, o, wx, wy, wz, u1, u2) -> (x, y, z)``
and ``g(p, o, wx, wy, wz, ix, iy, iz) -> pdf``, the lobe's parameters at ``p[o:]`` (the layout of
its ``params``). They are the one home of the formulas: the NumPy ``sample``/``pdf_sa`` methods
run them over arrays (:func:`run_sample`, :func:`run_pdf`), and :func:`mixture_source` inlines them
into the MIS kernel (:mod:`domega.estimator.mis`). A lobe that defines only NumPy methods still
samples (through the NumPy path of the estimator).

A BRDF (a sum of lobes) is sampled as a mixture: lobe i is picked with probability c_i
proportional to ``lobe_weight`` (RGB average), and pdf_sa = sum_i c_i pdf_i (the one-sample
mixture density, Veach 1997, Sec. 9.2.4). :func:`sample`, :func:`pdf_sa` and :func:`lobe_weight`
are the public wrappers of one lobe's methods: they convert the inputs and refuse a lobe without
a sampler, naming it.

References: T. Duff et al. 2017, "Building an Orthonormal Basis, Revisited", JCGT 6(1); E. Veach
1997, "Robust Monte Carlo Methods for Light Transport Simulation", PhD thesis, Stanford.
"""

from __future__ import annotations

import numpy as np

from ..errors import DomegaError
from .model import BRDF, Lobe

TWO_PI = 2.0 * np.pi


def reflect(w_o: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Mirror of w_o about h: 2 (w_o.h) h - w_o."""
    return 2.0 * np.einsum("...k,...k->...", w_o, h)[..., None] * h - w_o


def half_vector(w_o: np.ndarray, w_i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half vector h = (w_i + w_o) / |w_i + w_o| and |w_i + w_o| (0 where w_i = -w_o)."""
    s = w_i + w_o
    norm = np.linalg.norm(s, axis=-1)
    h = s / np.where(norm > 0.0, norm, 1.0)[..., None]
    return h, norm


# ---- helpers of the lobes' samplers and of the mixture -------------------------------------

def rgb_mean(rgb) -> float:
    """The plain RGB average, for lobe weights: the BRDF package stays free of colour-space constants."""
    return float(np.mean(np.asarray(rgb, dtype=np.float64)))


def _sampler(lobe):
    """``lobe``, checked to declare a sampler (else the error names the lobe and the capability)."""
    if not lobe.provides("sampling"):
        raise lobe.lacks("sampling")
    return lobe


def run_sample(each, params: np.ndarray, w_o: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """A lobe's Numba sampler over arrays: ``each(p, w_o (n, 3), u1 (n,), u2 (n,), out (n, 3))``
    (its module's loop over ``sample_function``), the inputs broadcast to one shape first."""
    shape = np.broadcast_shapes(np.shape(u1), np.shape(u2), np.shape(w_o)[:-1])
    wo = np.ascontiguousarray(np.broadcast_to(w_o, shape + (3,)), dtype=np.float64).reshape(-1, 3)
    a = np.ascontiguousarray(np.broadcast_to(u1, shape), dtype=np.float64).ravel()
    b = np.ascontiguousarray(np.broadcast_to(u2, shape), dtype=np.float64).ravel()
    out = np.empty((a.size, 3))
    each(np.ascontiguousarray(params, dtype=np.float64), wo, a, b, out)
    return out.reshape(shape + (3,))


def run_pdf(each, params: np.ndarray, w_o: np.ndarray, w_i: np.ndarray) -> np.ndarray:
    """A lobe's Numba density over arrays: ``each(p, w_o (n, 3), w_i (n, 3), out (n,))``."""
    shape = np.broadcast_shapes(np.shape(w_o)[:-1], np.shape(w_i)[:-1])
    wo = np.ascontiguousarray(np.broadcast_to(w_o, shape + (3,)), dtype=np.float64).reshape(-1, 3)
    wi = np.ascontiguousarray(np.broadcast_to(w_i, shape + (3,)), dtype=np.float64).reshape(-1, 3)
    out = np.empty(wo.shape[0])
    each(np.ascontiguousarray(params, dtype=np.float64), wo, wi, out)
    return out.reshape(shape)


def _owner(cls: type, name: str):
    return next((c for c in cls.__mro__ if name in c.__dict__), None)


def numba_sampler(lobe: Lobe) -> tuple[str, str, str] | None:
    """(module, sample function, pdf function) of ``lobe``'s Numba sampler, or None.

    Only where the class that names them is the one that defines the NumPy ``sample`` and
    ``pdf_sa`` (so a subclass with NumPy methods of its own never inherits its base's kernel).
    """
    cls = type(lobe)
    sf, pf = getattr(cls, "sample_function", ""), getattr(cls, "pdf_function", "")
    if not (sf and pf and lobe.provides("sampling")):
        return None
    owners = {_owner(cls, n) for n in ("sample_function", "pdf_function", "sample", "pdf_sa")}
    return (lobe.module, sf, pf) if len(owners) == 1 else None


def mixture_source(brdf: BRDF) -> str | None:
    """Numba source of ``brdf_sample(p, c, wx, wy, wz, u0, u1, u2) -> (x, y, z)`` and
    ``brdf_pdf(p, c, wx, wy, wz, ix, iy, iz)``, the lobe mixture of :func:`sample_brdf` and
    :func:`pdf_sa_brdf`, or None if a lobe has no Numba sampler.

    ``c`` (2L,) holds the mixture weights c_i, then their running sums: lobe i is picked where
    sum_{j<i} c_j <= u0 < sum_{j<=i} c_j (the last lobe past the end), as ``sample_brdf`` picks it.
    """
    found = [numba_sampler(lobe) for lobe in brdf.lobes]
    if any(f is None for f in found):
        return None
    imports = sorted({f"from {m} import {a}, {b}" for m, a, b in found})
    offsets = np.cumsum([0] + [len(lobe.params()) for lobe in brdf.lobes])
    L = len(found)
    deco = "@njit(inline='always', cache=True, error_model='numpy')\n"
    lines = [deco + "def brdf_sample(p, c, wx, wy, wz, u0, u1, u2):"]
    for i, (_, sf, _) in enumerate(found[:-1]):
        lines.append(f"    if u0 < c[{L + i}]:\n        return {sf}(p, {offsets[i]}, wx, wy, wz, u1, u2)")
    lines.append(f"    return {found[-1][1]}(p, {offsets[L - 1]}, wx, wy, wz, u1, u2)")
    lines += ["", "", deco + "def brdf_pdf(p, c, wx, wy, wz, ix, iy, iz):", "    s = 0.0"]
    for i, (_, _, pf) in enumerate(found):
        lines.append(f"    if c[{i}] > 0.0:\n        s += c[{i}] * {pf}(p, {offsets[i]}, wx, wy, wz, ix, iy, iz)")
    lines.append("    return s")
    return "\n".join(["from numba import njit", *imports, "", ""] + lines) + "\n"


def mixture_array(weights: np.ndarray) -> np.ndarray:
    """The ``c`` argument of :func:`mixture_source`'s functions: weights, then their running sums."""
    w = np.asarray(weights, dtype=np.float64)
    return np.concatenate([w, np.cumsum(w)])


# ---- public interface ---------------------------------------------------------------------

def sample(lobe: Lobe, w_o_local: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Directions w_i (..., 3) in the local frame, drawn by ``lobe``'s sampler from (u1, u2).

    ``w_o_local`` (..., 3) must be above the horizon (z > 0); u1, u2 in [0, 1) broadcast with it.
    """
    w_o = np.asarray(w_o_local, dtype=np.float64)
    u1 = np.asarray(u1, dtype=np.float64)
    u2 = np.asarray(u2, dtype=np.float64)
    shape = np.broadcast_shapes(u1.shape, u2.shape, w_o.shape[:-1])
    out = _sampler(lobe).sample(w_o, np.broadcast_to(u1, shape), np.broadcast_to(u2, shape))
    return np.broadcast_to(out, shape + (3,))


def pdf_sa(lobe: Lobe, w_o_local: np.ndarray, w_i_local: np.ndarray) -> np.ndarray:
    """Density per steradian (...) with which ``sample`` draws w_i given w_o (local frame)."""
    w_o = np.asarray(w_o_local, dtype=np.float64)
    w_i = np.asarray(w_i_local, dtype=np.float64)
    return _sampler(lobe).pdf_sa(w_o, w_i)


def lobe_weight(lobe: Lobe) -> float:
    """A direction-independent albedo estimate of ``lobe`` (RGB average), the mixture's weight."""
    return float(_sampler(lobe).weight())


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
