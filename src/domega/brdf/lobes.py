"""The lobe contract and the Numba helpers shared by the lobe modules (the seed's F_r, Eq. 2).

Every lobe is isotropic about n, so F_r(w_o, w_i, n) depends on three dot products only:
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
  n.h = (ci + co)/sqrt(2 + 2 cio) and h.w_i = sqrt((1 + cio)/2) (:func:`half_cos`).

Each lobe family is one module of this package, holding its evaluation, its ``Lobe`` class, its
importance sampler and its interval enclosure: :mod:`.lambert`, :mod:`.phong` (Phong and
Blinn-Phong), :mod:`.ggx` (with the Fresnel terms of :mod:`.fresnel`). This module holds what
they share, and imports nothing of domega: the kernel builder hashes and rewrites to float32
every module a lobe imports from, transitively. Each lobe function is imported from its family
module (``from domega.brdf.ggx import ggx_d``).

The interval helpers (``unit``, ``scaled``, ``product``) serve the lobes' enclosures over a cone
of directions, for the light-tree cut (:mod:`domega.estimator.cut`): an enclosure returns
(lo_r, lo_g, lo_b, hi_r, hi_g, hi_b).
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
def half_cos(cio):
    """h.w_i = sqrt((1 + w_o.w_i)/2)."""
    return math.sqrt(positive(0.5 + 0.5 * cio))


# ---- interval arithmetic of the enclosures ---------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def unit(x):
    """x clamped to [0, 1]."""
    return min(positive(x), 1.0)


@njit(inline="always", cache=True, error_model="numpy")
def scaled(lo, hi, k):
    """k [lo, hi] for a scalar k of either sign."""
    return (k * lo, k * hi) if k >= 0.0 else (k * hi, k * lo)


@njit(inline="always", cache=True, error_model="numpy")
def scaled_rgb(lo, hi, p, o):
    """[lo, hi] scaled by the RGB factors p[o:o+3]: (lo r, lo g, lo b, hi r, hi g, hi b)."""
    r0, r1 = scaled(lo, hi, p[o])
    g0, g1 = scaled(lo, hi, p[o + 1])
    b0, b1 = scaled(lo, hi, p[o + 2])
    return r0, g0, b0, r1, g1, b1


@njit(inline="always", cache=True, error_model="numpy")
def product(alo, ahi, blo, bhi):
    """[alo, ahi] x [blo, bhi], interval product."""
    p1, p2, p3, p4 = alo * blo, alo * bhi, ahi * blo, ahi * bhi
    return min(min(p1, p2), min(p3, p4)), max(max(p1, p2), max(p3, p4))
