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

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic, overload

INV_PI = 1.0 / math.pi


# ---- square roots on the FMA units ----------------------------------------------------------
# A vector square root (vsqrtpd/vsqrtps) runs on the divider, one instruction per 12-20 cycles,
# while the FMA units issue two instructions a cycle; GGX with Fresnel needs two roots and a
# division per pair, which made the reference kernel divider-bound (docs/BENCHMARKS.md,
# "Reference kernel"). :func:`sqrt_nr` computes sqrt(x) = x / sqrt(x) from the bit-level guess
# of 1/sqrt(x) (the exponent halved by an integer shift, relative error below 3.5%) refined by
# Newton's step y <- y (3/2 - x y^2 / 2), which squares the relative error (times 3/2): 3 steps
# reach 3e-11, 4 reach 1e-20 (float64's is 1.1e-16), so the result
# is within a few units in the last place of math.sqrt. Plain multiplications and integer
# operations only, so LLVM vectorizes it at full width; the roots stay off the divider. In scalar
# code (the MIS kernel) its chain of dependent steps is slower than the hardware root (206 ->
# 278 ns per MIS iteration, measured), so the lobes call math.sqrt and the kernel generator
# rewrites those calls into sqrt_nr for the vectorized reference kernels only
# (domega.estimator.build, ``vector_sqrt``).

_RSQRT_MAGIC = {types.float64: (64, 0x5FE6EB50C7B537A9), types.float32: (32, 0x5F3759DF)}


@intrinsic
def _rsqrt_seed(typingctx, x):
    """A guess of 1/sqrt(x), x > 0 (float32 or float64): magic - (bits(x) >> 1), as a float."""
    if x not in _RSQRT_MAGIC:
        return None
    bits, magic = _RSQRT_MAGIC[x]

    def codegen(context, builder, signature, args):
        ity = ir.IntType(bits)
        i = builder.bitcast(args[0], ity)
        i = builder.sub(ir.Constant(ity, magic), builder.lshr(i, ir.Constant(ity, 1)))
        return builder.bitcast(i, args[0].type)

    return x(x), codegen


def sqrt_nr(x):
    """sqrt(x) for x = 0 or a normal x > 0 (2 ulp; subnormals are outside its domain, which ggx.ALPHA_MIN
    keeps the lobes in): in float64 without the divider (block comment above); in float32
    the divider's vsqrtps, which is cheaper there than the Newton steps (measured)."""


@overload(sqrt_nr, inline="always")
def _sqrt_nr_impl(x):
    if x == types.float32:
        return lambda x: math.sqrt(x)

    def newton(x):
        h = 0.5 * x
        y = _rsqrt_seed(x)
        y = y * (1.5 - h * y * y)
        y = y * (1.5 - h * y * y)
        y = y * (1.5 - h * y * y)
        return x * (y * (1.5 - h * y * y))

    return newton


@njit(inline="always", cache=True, error_model="numpy")
def sqrt_divider(x):
    """sqrt(x) on the hardware root (vsqrtpd) in every kernel: the vectorized float64 kernels'
    rewrite (``vector_sqrt``) turns ``math.sqrt`` into :func:`sqrt_nr` and leaves this one alone.

    A lobe whose pair loop takes two roots and a division (GGX with Fresnel) balances the two
    resources best with one root here and one on the FMA units: the division and one vsqrtpd keep
    the divider busy for about as long as the FMA ports take for the rest of the pair, where two
    Newton roots left the divider idle and the ports the bottleneck (1.26x the pairs per CPU-second
    in float64, docs/BENCHMARKS.md "Reference kernel"). Exact (IEEE) in either precision.
    """
    return np.sqrt(x)


@njit(inline="always", cache=True, error_model="numpy")
def sincos_turns(t):
    """(cos 2 pi t, sin 2 pi t) for t in [0, 1), to about an ulp, without libm's two calls.

    The samplers' azimuth: t = 4 q + s turns into a quarter turn q and theta = (s or s - 1) pi / 2
    in [-pi/4, pi/4], where the Taylor series to theta^16 errs by under 1e-17; the quarter turn
    is applied by a swap of signs. About 4x faster than math.cos and math.sin (measured).
    """
    x = 4.0 * t
    q = int(x)
    f = x - q
    if f > 0.5:
        f -= 1.0
        q += 1
    a = f * (0.5 * math.pi)
    a2 = a * a
    sn = a * (1.0 + a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0 + a2 * (
        1.0 / 362880.0 + a2 * (-1.0 / 39916800.0 + a2 * (1.0 / 6227020800.0 + a2 * (-1.0 / 1307674368000.0))))))))
    cs = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 + a2 * (1.0 / 40320.0 + a2 * (
        -1.0 / 3628800.0 + a2 * (1.0 / 479001600.0 + a2 * (-1.0 / 87178291200.0 + a2 * (
            1.0 / 20922789888000.0))))))))
    q = q & 3
    if q == 0:
        return cs, sn
    if q == 1:
        return -sn, cs
    if q == 2:
        return -cs, -sn
    return sn, -cs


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
