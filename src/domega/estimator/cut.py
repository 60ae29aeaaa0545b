"""Joint selection from lighting and BRDF: an adaptive cut through a light tree, per shading point.

The seed's Sec. 4 choice "based on both the brdf and lighting simultaneously", made per shading
point: a cut through a light tree over the map's quadrature points (:mod:`domega.selection.tree`),
each node standing for its points as one light at its energy centroid x. A node's error is
bounded by |P|_T max(F_hi - F_r(x), F_r(x) - F_lo), [F_lo, F_hi] an enclosure of F_r over the
node's bounding cone; the node with the largest bound is split until the total bound is at most
``tol`` times the estimate or ``budget`` nodes were evaluated (``tol = 0``: the reference sum).
The bound, the cone ranges of ci, cio, rw and nh, the monotone factors of each lobe and the
assumptions are derived in docs/conventions.md, CONV-CUT. A lobe without an enclosure here
raises a DomegaError naming it; add one to ``_INTERVALS``.

Kernels: one generated module per BRDF, like :mod:`domega.estimator.build`: the BRDF's
``brdf`` source, its ``brdf_interval`` built from the per-lobe enclosures below, and the
traversal (``templates/cut.py``), cached on disk by Numba. Shading points run in parallel: fixed slabs of
SLAB points, each filled by one call of the GIL-free kernel on a thread pool of Numba's thread
count; each point's cut is sequential and its sums are taken in a fixed order, so results do
not depend on the number of threads.

References: Walter et al. 2005, "Lightcuts: a scalable approach to illumination" (SIGGRAPH), the
cut refined by the largest error bound; Ben-Artzi 2005 (the seed), Secs. 3-4.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..brdf import BRDF
from ..brdf.lobes import _conductor, ggx_d, positive, smith_g1_ggx, smith_lambda_ggx
from ..brdf.model import GGX, BlinnPhong, Lambert, Phong
from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap, Quadrature, quadrature
from ..errors import DomegaError
from ..selection.tree import LightTree, quadrature_tree
from .build import generate
from .parallel import run_slabs
from .reference import Estimate

#: points of the grid on which the conductor Fresnel's unimodality is checked
CONDUCTOR_GRID = 4097
#: shading points per task of the thread pool (one scratch heap per task)
SLAB = 64
INV_PI = 1.0 / math.pi


@dataclass(frozen=True, eq=False)
class CutEstimate(Estimate):
    """An :class:`Estimate` of the cut with, per shading point, its error bound and cost.

    ``bound`` (P, 3) bounds |radiance - reference| per channel; ``evaluated`` (P,) counts the
    nodes evaluated (BRDF at the centroid plus its enclosure), ``cut_size`` (P,) the nodes of the
    final cut. ``cells`` is K, the number of quadrature points of the tree.
    """

    bound: np.ndarray = None
    evaluated: np.ndarray = None
    cut_size: np.ndarray = None
    tol: float = 0.0
    budget: int = 0
    cells: int = 0

    @property
    def evaluated_fraction(self) -> np.ndarray:
        """(P,) nodes evaluated per point as a fraction of K."""
        return self.evaluated / self.cells


def cut(source, brdf: BRDF, points, tol: float = 0.1, budget: int | None = None, model: str = "box",
        split: str = "median") -> CutEstimate:
    """The adaptive cut estimate of the reflection sum for every shading point.

    ``source`` is an EnvironmentMap (read with ``model``, its tree built with ``split``), a
    Quadrature, or a :class:`~domega.selection.tree.LightTree` built once and reused across BRDFs
    and views. ``tol`` >= 0 is the relative error bound (luminance) at which a point's cut stops;
    ``budget`` caps the nodes evaluated per point (default: no cap, at most 2K - 1). With
    ``tol = 0`` and no budget the result is the reference sum to rounding.
    """
    if isinstance(source, LightTree):
        tree = source
    elif isinstance(source, Quadrature):
        tree = quadrature_tree(source, split)
    elif isinstance(source, EnvironmentMap):
        tree = quadrature_tree(quadrature(source, model), split)
    else:
        raise DomegaError(f"cut: expected an environment map, a quadrature or a light tree, got {type(source).__name__}")
    if not (isinstance(tol, (int, float, np.floating)) and tol >= 0.0 and math.isfinite(tol)):
        raise DomegaError(f"cut: --tol must be a finite number >= 0, got {tol!r}")
    cap = tree.size if budget is None else int(budget)
    if cap < 1:
        raise DomegaError(f"cut: --budget must be >= 1 node, got {budget!r}")
    cap = min(cap, tree.size)
    k = _cut_kernels(brdf)
    p = brdf.params()
    pb = bound_params(brdf)
    m = points.size
    out = np.zeros((m, 3))
    bnd = np.zeros((m, 3))
    evaluated = np.zeros(m, dtype=np.int64)
    size = np.zeros(m, dtype=np.int64)
    wl = LUMINANCE_WEIGHTS.copy()
    nodes = tree.packed

    def run(sl):
        k.cut_sum(p, pb, points.normals[sl], points.view[sl], float(tol), cap, wl, nodes, out[sl], bnd[sl],
                  evaluated[sl], size[sl])

    t0 = time.perf_counter()
    run_slabs(run, m, SLAB)  # each thread fills its own slab of points: independent of the thread count
    seconds = time.perf_counter() - t0
    return CutEstimate(out, "cut", tree.model, brdf.spec, seconds, int(evaluated.sum()), bound=bnd,
                       evaluated=evaluated, cut_size=size, tol=float(tol), budget=cap, cells=tree.cells)


# ---- enclosures: geometry ------------------------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def cap_range(c, cb, sb):
    """Range of u.w over the cap {w : w.a >= cos beta}, for a unit u with u.a = c.

    [cos(min(pi, t + beta)), cos(max(0, t - beta))] with t = angle(u, a), written with cosines.
    """
    s = math.sqrt(positive(1.0 - c * c))
    hi = 1.0 if c >= cb else c * cb + s * sb  # t <= beta: u itself is in the cap
    lo = -1.0 if c <= -cb else c * cb - s * sb  # t + beta >= pi: -u is in the cap
    return max(-1.0, lo), min(1.0, hi)


@njit(inline="always", cache=True, error_model="numpy")
def half_range(nx, ny, nz, ox, oy, oz, a0, a1, a2, beta, co, ci_lo, ci_hi, cio_lo, cio_hi):
    """Enclosure of n.h over the cap (axis a, half-angle beta), clamped to [0, 1] (CONV-CUT)."""
    lo, hi = -1.0, 1.0
    # Lipschitz: h moves by at most beta / (2 hw_min) from the half vector of the axis.
    hx, hy, hz = a0 + ox, a1 + oy, a2 + oz
    ln = math.sqrt(hx * hx + hy * hy + hz * hz)
    hw_min = math.sqrt(positive(0.5 + 0.5 * cio_lo))
    if ln > 1e-12 and hw_min > 0.0:
        gamma = beta / (2.0 * hw_min)
        if gamma < math.pi:
            lo, hi = cap_range((nx * hx + ny * hy + nz * hz) / ln, math.cos(gamma), math.sin(gamma))
    # Box: nh = (ci + co) / sqrt(2 + 2 cio) over ci in [ci_lo, ci_hi], cio in [cio_lo, cio_hi].
    q_lo = math.sqrt(positive(2.0 + 2.0 * cio_lo))
    q_hi = math.sqrt(positive(2.0 + 2.0 * cio_hi))
    num_lo, num_hi = ci_lo + co, ci_hi + co
    if q_lo > 0.0:
        hi = min(hi, num_hi / q_lo if num_hi >= 0.0 else num_hi / q_hi)
        lo = max(lo, num_lo / q_hi if num_lo >= 0.0 else num_lo / q_lo)
    lo = min(max(lo, 0.0), 1.0)
    hi = min(max(hi, 0.0), 1.0)
    return min(lo, hi), hi


@njit(inline="always", cache=True, error_model="numpy")
def scaled(lo, hi, k):
    """k [lo, hi] for a scalar k of either sign."""
    return (k * lo, k * hi) if k >= 0.0 else (k * hi, k * lo)


@njit(inline="always", cache=True, error_model="numpy")
def product(alo, ahi, blo, bhi):
    """[alo, ahi] x [blo, bhi], interval product."""
    p1, p2, p3, p4 = alo * blo, alo * bhi, ahi * blo, ahi * bhi
    return min(min(p1, p2), min(p3, p4)), max(max(p1, p2), max(p3, p4))


@njit(inline="always", cache=True, error_model="numpy")
def _unit(x):
    return min(positive(x), 1.0)


# ---- enclosures: lobes -----------------------------------------------------------------------
# Each returns (lo_r, lo_g, lo_b, hi_r, hi_g, hi_b) for one lobe with parameters at p[o:].


@njit(inline="always", cache=True, error_model="numpy")
def lambert_interval(p, o, ci_lo, ci_hi):
    """rho / pi ci+: non-decreasing in ci."""
    a, b = _unit(ci_lo) * INV_PI, _unit(ci_hi) * INV_PI
    r0, r1 = scaled(a, b, p[o])
    g0, g1 = scaled(a, b, p[o + 1])
    b0, b1 = scaled(a, b, p[o + 2])
    return r0, g0, b0, r1, g1, b1


@njit(inline="always", cache=True, error_model="numpy")
def phong_interval(p, o, ci_lo, ci_hi, rw_lo, rw_hi):
    """(n+2)/(2 pi) (rw+)^n ci+: a product of non-negative non-decreasing factors (n >= 0)."""
    n = p[o + 3]
    c = (n + 2.0) * (0.5 * INV_PI)
    a = c * _unit(rw_lo) ** n * _unit(ci_lo)
    b = c * _unit(rw_hi) ** n * _unit(ci_hi)
    r0, r1 = scaled(a, b, p[o])
    g0, g1 = scaled(a, b, p[o + 1])
    b0, b1 = scaled(a, b, p[o + 2])
    return r0, g0, b0, r1, g1, b1


@njit(inline="always", cache=True, error_model="numpy")
def blinn_phong_interval(p, o, ci_lo, ci_hi, nh_lo, nh_hi):
    """c(n) (nh+)^n ci+: a product of non-negative non-decreasing factors (n >= 0)."""
    n = p[o + 3]
    c = (n + 2.0) * (n + 4.0) / (8.0 * math.pi * (2.0 ** (-0.5 * n) + n))
    a = c * _unit(nh_lo) ** n * _unit(ci_lo)
    b = c * _unit(nh_hi) ** n * _unit(ci_hi)
    r0, r1 = scaled(a, b, p[o])
    g0, g1 = scaled(a, b, p[o + 1])
    b0, b1 = scaled(a, b, p[o + 2])
    return r0, g0, b0, r1, g1, b1


@njit(inline="always", cache=True, error_model="numpy")
def ggx_separable_interval(alpha, co, ci_lo, ci_hi, nh_lo, nh_hi):
    """D(nh) G1(ci) G1(co) / (4 co).

    D = alpha^2 / (pi (1 - nh^2 (1 - alpha^2))^2) grows with nh on [0, 1] for alpha <= 1;
    G1(c) = 2 / (1 + sqrt(alpha^2 / c^2 + 1 - alpha^2)) grows with c on (0, 1], G1(0) = 0.
    """
    k = smith_g1_ggx(alpha, co) / (4.0 * co)
    lo = ggx_d(alpha, _unit(nh_lo)) * smith_g1_ggx(alpha, _unit(ci_lo)) * k
    hi = ggx_d(alpha, _unit(nh_hi)) * smith_g1_ggx(alpha, _unit(ci_hi)) * k
    return lo, hi


@njit(inline="always", cache=True, error_model="numpy")
def _g2_over_g1o(alpha, c, lam_o):
    # 2 c / (c (1 + 2 Lambda_o) + sqrt(c^2 + alpha^2 (1 - c^2))) = 2 / (1 + 2 Lambda_o +
    # sqrt(1 + alpha^2 (1/c^2 - 1))): grows with c on (0, 1]; 0 at c = 0.
    return 2.0 * c / (c * (1.0 + 2.0 * lam_o) + math.sqrt(c * c + alpha * alpha * (1.0 - c * c)))


@njit(inline="always", cache=True, error_model="numpy")
def ggx_correlated_interval(alpha, co, ci_lo, ci_hi, nh_lo, nh_hi):
    """D(nh) G2(ci, co) / (4 co), G2 height-correlated: factors as in ``_g2_over_g1o``."""
    lam = smith_lambda_ggx(alpha, co)
    k = 1.0 / (4.0 * co)
    lo = ggx_d(alpha, _unit(nh_lo)) * _g2_over_g1o(alpha, _unit(ci_lo), lam) * k
    hi = ggx_d(alpha, _unit(nh_hi)) * _g2_over_g1o(alpha, _unit(ci_hi), lam) * k
    return lo, hi


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_none_interval(p, o, pb, ob, hw_lo, hw_hi):
    return 1.0, 1.0, 1.0, 1.0, 1.0, 1.0


@njit(inline="always", cache=True, error_model="numpy")
def _schlick1(f0, hw_lo, hw_hi):
    # F0 + (1 - F0) m^5 with m = 1 - h.w_i: monotone in h.w_i, so its ends bound it.
    a = 1.0 - hw_lo
    b = 1.0 - hw_hi
    fa = f0 + (1.0 - f0) * a * a * a * a * a
    fb = f0 + (1.0 - f0) * b * b * b * b * b
    return min(fa, fb), max(fa, fb)


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_schlick_interval(p, o, pb, ob, hw_lo, hw_hi):
    r0, r1 = _schlick1(p[o], hw_lo, hw_hi)
    g0, g1 = _schlick1(p[o + 1], hw_lo, hw_hi)
    b0, b1 = _schlick1(p[o + 2], hw_lo, hw_hi)
    return r0, g0, b0, r1, g1, b1


@njit(inline="always", cache=True, error_model="numpy")
def _conductor1(eta, k, hw_lo, hw_hi, c_lo, c_hi, f_min):
    # Unimodal in h.w_i (checked on a grid at setup): the maximum is at an end; the minimum is
    # at an end unless the interval meets [c_lo, c_hi], the grid cells around the minimum.
    fa = _conductor(eta, k, hw_lo)
    fb = _conductor(eta, k, hw_hi)
    lo = min(fa, fb)
    if hw_lo <= c_hi and hw_hi >= c_lo:
        lo = min(lo, f_min)
    return lo, max(fa, fb)


@njit(inline="always", cache=True, error_model="numpy")
def fresnel_conductor_interval(p, o, pb, ob, hw_lo, hw_hi):
    r0, r1 = _conductor1(p[o], p[o + 3], hw_lo, hw_hi, pb[ob], pb[ob + 1], pb[ob + 2])
    g0, g1 = _conductor1(p[o + 1], p[o + 4], hw_lo, hw_hi, pb[ob + 3], pb[ob + 4], pb[ob + 5])
    b0, b1 = _conductor1(p[o + 2], p[o + 5], hw_lo, hw_hi, pb[ob + 6], pb[ob + 7], pb[ob + 8])
    return r0, g0, b0, r1, g1, b1


@njit(inline="always", cache=True, error_model="numpy")
def ggx_combine(s, ks_r, ks_g, ks_b, f):
    """[s_lo, s_hi] ks_c [F_lo_c, F_hi_c] per channel; s = (s_lo, s_hi), f = (F_lo rgb, F_hi rgb)."""
    r0, r1 = scaled(s[0], s[1], ks_r)
    g0, g1 = scaled(s[0], s[1], ks_g)
    b0, b1 = scaled(s[0], s[1], ks_b)
    r0, r1 = product(r0, r1, f[0], f[3])
    g0, g1 = product(g0, g1, f[1], f[4])
    b0, b1 = product(b0, b1, f[2], f[5])
    return r0, g0, b0, r1, g1, b1


# ---- the max-heap of a point's cut -------------------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def heap_push(key, slot, n, k, s):
    """Push (k, s) onto the max-heap key[:n], slot[:n]; returns the new size."""
    i = n
    while i > 0:
        parent = (i - 1) >> 1
        if key[parent] >= k:
            break
        key[i] = key[parent]
        slot[i] = slot[parent]
        i = parent
    key[i] = k
    slot[i] = s
    return n + 1


@njit(inline="always", cache=True, error_model="numpy")
def heap_pop(key, slot, n):
    """Remove the largest entry of key[:n]; returns (its slot, the new size)."""
    top = slot[0]
    n -= 1
    k, s = key[n], slot[n]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and key[c + 1] > key[c]:
            c += 1
        if key[c] <= k:
            break
        key[i] = key[c]
        slot[i] = slot[c]
        i = c
    if n > 0:
        key[i] = k
        slot[i] = s
    return top, n


# ---- per-BRDF kernel generation --------------------------------------------------------------------


def _lambert_src(lobe, o, ob):
    return "lambert_interval(p, {o}, ci_lo, ci_hi)".format(o=o), []


def _phong_src(lobe, o, ob):
    return f"phong_interval(p, {o}, ci_lo, ci_hi, rw_lo, rw_hi)", []


def _blinn_src(lobe, o, ob):
    return f"blinn_phong_interval(p, {o}, ci_lo, ci_hi, nh_lo, nh_hi)", []


def _ggx_src(lobe, o, ob):
    g = {"separable": "ggx_separable_interval", "correlated": "ggx_correlated_interval"}[lobe.smith]
    f = f"fresnel_{lobe.fresnel}_interval"
    expr = (f"ggx_combine({g}(p[{o}], co, ci_lo, ci_hi, nh_lo, nh_hi), p[{o + 1}], p[{o + 2}], p[{o + 3}], "
            f"{f}(p, {o + 4}, pb, {ob}, half_cos(cio_lo), half_cos(cio_hi)))")
    extra = _conductor_minimum(lobe) if lobe.fresnel == "conductor" else []
    return expr, extra


#: Lobe type -> emitter of its enclosure (an expression) and the bound parameters it reads
_INTERVALS = {Lambert: _lambert_src, Phong: _phong_src, BlinnPhong: _blinn_src, GGX: _ggx_src}


def _conductor_minimum(lobe) -> list[float]:
    """Per channel (c_lo, c_hi, F_min): grid cells around the minimum of the conductor Fresnel in
    h.w_i and a lower bound of its minimum; raises if it is not unimodal on the grid."""
    out = []
    for eta, k in zip(lobe.eta, lobe.k):
        out += _conductor_channel(float(eta), float(k))
    return out


@functools.lru_cache(maxsize=64)
def _conductor_channel(eta: float, k: float) -> list[float]:
    c = np.linspace(0.0, 1.0, CONDUCTOR_GRID)
    f = _conductor_table(eta, k, c)
    j = int(np.argmin(f))
    df = np.diff(f)
    slack = 1e-14 * np.max(np.abs(f))
    if np.any(df[:j] > slack) or np.any(df[j:] < -slack):
        raise DomegaError(f"cut: the conductor Fresnel eta={eta:g}, k={k:g} is not unimodal in cos; "
                          "the cut has no enclosure for it (use fresnel=schlick or none)")
    # Between grid points the function dips below the grid's minimum by at most about its
    # second difference; four of them is the margin.
    d2 = float(np.max(np.abs(np.diff(f, 2))))
    return [float(c[max(j - 1, 0)]), float(c[min(j + 1, len(c) - 1)]), float(f[j]) - 4.0 * d2 - slack]


@njit(cache=True, error_model="numpy")
def _conductor_table(eta, k, c):
    """The conductor Fresnel at every cosine of c."""
    out = np.empty(c.shape[0])
    for i in range(c.shape[0]):
        out[i] = _conductor(eta, k, c[i])
    return out


def bound_params(brdf: BRDF) -> np.ndarray:
    """The extra parameters the enclosures read (``pb``), in lobe order (never empty)."""
    pb = _interval_source(brdf)[1]
    return np.array(pb if pb else [0.0], dtype=np.float64)


def _interval_source(brdf: BRDF) -> tuple[str, list[float]]:
    """Source of ``brdf_interval(p, pb, co, ci_lo, ...)``: the sum of the lobes' enclosures."""
    args = "p, pb, co, ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi"
    bodies, pb, offset = [], [], 0
    for i, lobe in enumerate(brdf.lobes):
        emit = _INTERVALS.get(type(lobe))
        if emit is None:
            raise DomegaError(f"cut: no enclosure of the lobe {lobe.spec!r} ({type(lobe).__name__}); "
                              "add one to domega.estimator.cut._INTERVALS")
        expr, extra = emit(lobe, offset, len(pb))
        pb += extra
        bodies.append(f"@njit(inline='always', cache=True, error_model='numpy')\n"
                      f"def _ilobe{i}({args}):\n    return {expr}\n")
        offset += len(lobe.params())
    n = len(brdf.lobes)
    # Which enclosures of the geometry the lobes read: compile-time constants of the kernel.
    kinds = {type(lobe) for lobe in brdf.lobes}
    flags = f"_NEEDS_RW = {Phong in kinds}\n_NEEDS_NH = {bool(kinds & {BlinnPhong, GGX})}\n\n"
    lines = [f"    t{i} = _ilobe{i}({args})" for i in range(n)]
    tot = ", ".join(" + ".join(f"t{i}[{c}]" for i in range(n)) for c in range(6))
    src = flags + "\n\n".join(bodies) + (
        "\n\n@njit(inline='always', cache=True, error_model='numpy')\n"
        f"def brdf_interval({args}):\n" + "\n".join(lines) + f"\n    return {tot}\n")
    return src, pb



def _cut_kernels(brdf: BRDF):
    """The generated module (BRDF, its enclosure, the traversal) for ``brdf``, built on first use."""
    interval, _ = _interval_source(brdf)
    return generate(brdf, "cut", extra_sources=(_INTERVAL_IMPORTS + "\n" + interval,))


#: the import lines of the source of ``brdf_interval`` (``_interval_source``)
_INTERVAL_IMPORTS = """\
from domega.brdf.lobes import half_cos
from domega.estimator.cut import (blinn_phong_interval, fresnel_conductor_interval, fresnel_none_interval,
                                  fresnel_schlick_interval, ggx_combine, ggx_correlated_interval,
                                  ggx_separable_interval, lambert_interval, phong_interval)
"""
