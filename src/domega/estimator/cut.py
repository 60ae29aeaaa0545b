"""Joint selection from lighting and BRDF: an adaptive cut through a light tree, per shading point.

The seed's Sec. 4 closes with "choices on deviations from the true identity matrix can be made
based on both the brdf and lighting simultaneously". Here the choice is made per shading point:
the selection is a cut through a light tree over the map's quadrature points
(:mod:`domega.selection.tree`), each node of the cut standing for its points as one light of
the node's power at its energy centroid x (a box selection S with a Dirac pseudo-inverse at x,
seed Eqs. 17-18). The deviation of S S^+ from the identity is then priced by both factors: for a
node T with points k,

    | sum_k R^Delta_k F_r(d_k) - P_T F_r(x) |  <=  |P|_T  max(F_hi - F_r(x), F_r(x) - F_lo),

per RGB channel, where |P|_T = sum_k |R^Delta_k| and [F_lo, F_hi] encloses F_r over the node's
bounding cone (both x and every d_k lie in the cone). The cut starts at the root and splits the
node with the largest bound (luminance) until the total bound is at most ``tol`` times the
current estimate (luminance) or ``budget`` nodes were evaluated. A leaf is one point, evaluated
exactly with bound 0, so ``tol = 0`` reproduces the reference sum to rounding. Per point the
result reports the estimate, the bound (RGB) and the number of nodes evaluated (one BRDF
evaluation and one enclosure each).

Enclosures of F_r over a cone (axis a, half-angle beta < pi/2; wider cones count as the whole
sphere), with co = n.w_o fixed per point:

* the ranges of ci = n.w_i, cio = w_o.w_i and rw = r.w_i (r the mirror of w_o) over a spherical
  cap are exact: for a unit vector u at angle t from a, u.w_i spans [cos(min(pi, t + beta)),
  cos(max(0, t - beta))];
* nh = n.h, h the half vector: the map w_i -> h has differential norm at most 1 / (2 h.w_i), so
  along the radial arc from a to w_i (inside the cap, where h.w_i >= hw_min =
  sqrt((1 + cio_lo)/2)) h moves by at most gamma = beta / (2 hw_min), and nh lies in the cap
  range of n.h(a) widened by gamma. It is intersected with the interval of
  (ci + co) / sqrt(2 + 2 cio) over the (ci, cio) box. Both are enclosures, so is their meet;
* each lobe is written as a product of non-negative factors, each monotone in one of those
  variables on [0, 1] (proofs beside each function below), so its enclosure is the product of the
  factors at the interval ends: Lambert ci; Phong (rw+)^n ci; Blinn-Phong (nh+)^n ci; GGX
  D(nh) G1(ci) (D grows with nh on [0, 1] for alpha <= 1, G1 and the height-correlated
  2 ci / (ci (1 + 2 Lambda_o) + sqrt(ci^2 + alpha^2 (1 - ci^2))) grow with ci); Schlick's
  Fresnel is affine in (1 - h.w_i)^5; the conductor Fresnel is taken as unimodal in h.w_i (its
  single minimum located on a grid of CONDUCTOR_GRID points, which is checked when the kernel
  is set up, the minimum lowered by a margin from the grid's second differences);
* a sum of lobes gets the sum of the enclosures.

Assumptions: the lobes vanish below either horizon (the contract of :mod:`domega.brdf.lobes`);
ks, albedo and F0 may have any sign (intervals are scaled with it). A lobe without an
enclosure (its ``interval``, :class:`domega.brdf.Lobe`) is refused, the error naming it.

Kernels: one generated module per BRDF, like :mod:`domega.estimator.build`: the BRDF's
``brdf`` source, its ``brdf_interval`` built from the per-lobe enclosures below, and the
traversal (``_KERNEL``), cached on disk by Numba. Shading points run in parallel: fixed slabs of
SLAB points, each filled by one call of the GIL-free kernel on a thread pool of Numba's thread
count; each point's cut is sequential and its sums are taken in a fixed order, so results do
not depend on the number of threads.

References: Walter et al. 2005, "Lightcuts: a scalable approach to illumination" (SIGGRAPH), the
cut refined by the largest error bound; Ben-Artzi 2005 (the seed), Secs. 3-4.
"""

from __future__ import annotations

import hashlib
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numba import njit

from ..brdf import BRDF
from ..brdf.lobes import positive
from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap, Quadrature, quadrature
from ..errors import DomegaError
from ..selection.tree import LightTree, quadrature_tree
from .build import _dependency_digest, load_generated
from .reference import Estimate

#: shading points per task of the thread pool (one scratch heap per task)
SLAB = 64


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
    brdf.require("enclosure", "cut")
    k = _cut_kernels(brdf)
    p = brdf.params()
    pb = brdf.bound_params()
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
    slabs = [slice(a, min(m, a + SLAB)) for a in range(0, m, SLAB)]
    if len(slabs) <= 1 or numba.get_num_threads() == 1:
        for sl in slabs:
            run(sl)
    else:  # each thread fills its own slab of points: the result does not depend on the thread count
        with ThreadPoolExecutor(min(numba.get_num_threads(), len(slabs))) as pool:
            list(pool.map(run, slabs))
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
    """Enclosure of n.h over the cap (axis a, half-angle beta), clamped to [0, 1] (module docstring)."""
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


def _cut_kernels(brdf: BRDF):
    """The generated module (BRDF, its enclosure, the traversal) for ``brdf``, built on first use."""
    interval, _ = brdf.interval_source()
    digest = hashlib.sha256(_dependency_digest(brdf).encode() + Path(__file__).read_bytes()).hexdigest()[:16]
    # The header names the lobes, not their parameters: BRDFs of one structure share a kernel.
    lobes = "+".join(type(lobe).__name__ for lobe in brdf.lobes)
    source = (f"# generated by domega.estimator.cut for the lobes {lobes}\n# sources: {digest}\n"
              + brdf.source() + "\n\n" + _IMPORTS + "\n\n" + interval + "\n\n" + _KERNEL)
    return load_generated(source, "cut", "domega_cut")


_IMPORTS = """\
import math

import numpy as np

from domega.estimator.cut import cap_range, half_range, heap_pop, heap_push
"""

_KERNEL = '''\
@njit(cache=True, error_model="numpy")
def _node(p, pb, rec, nx, ny, nz, ox, oy, oz, rx, ry, rz, co):
    """(estimate rgb, bound rgb) of one node (its record ``rec``, LightTree.packed) as a point
    light at its energy centroid."""
    x0, x1, x2 = rec[0], rec[1], rec[2]
    fr, fg, fb = brdf(p, nx * x0 + ny * x1 + nz * x2, co, ox * x0 + oy * x1 + oz * x2)
    er, eg, eb = rec[9] * fr, rec[10] * fg, rec[11] * fb
    if rec[15] < 0.0:  # a leaf is one point: exact
        return er, eg, eb, 0.0, 0.0, 0.0
    cb = rec[6]
    if cb > 0.0:
        # Exact ranges of ci, cio and r.w_i over the cone; an enclosure of n.h.
        sb = rec[7]
        a0, a1, a2 = rec[3], rec[4], rec[5]
        ci_lo, ci_hi = cap_range(nx * a0 + ny * a1 + nz * a2, cb, sb)
        if ci_hi <= 0.0:  # below the horizon of n: every lobe is zero
            return er, eg, eb, 0.0, 0.0, 0.0
        cio_lo, cio_hi = cap_range(ox * a0 + oy * a1 + oz * a2, cb, sb)
        rw_lo, rw_hi, nh_lo, nh_hi = -1.0, 1.0, 0.0, 1.0  # unread unless a lobe needs them
        if _NEEDS_RW:
            rw_lo, rw_hi = cap_range(rx * a0 + ry * a1 + rz * a2, cb, sb)
        if _NEEDS_NH:
            nh_lo, nh_hi = half_range(nx, ny, nz, ox, oy, oz, a0, a1, a2, rec[8], co, ci_lo, ci_hi, cio_lo, cio_hi)
    else:  # beta >= pi/2: the cone is not convex; take the whole sphere
        ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi = -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, 0.0, 1.0
    t = brdf_interval(p, pb, co, ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi)
    # |sum_k e_k F(d_k) - P F(x)| <= |P| max(F_hi - F(x), F(x) - F_lo); min/max absorb rounding.
    br = rec[12] * max(max(t[3], fr) - fr, fr - min(t[0], fr))
    bg = rec[13] * max(max(t[4], fg) - fg, fg - min(t[1], fg))
    bb = rec[14] * max(max(t[5], fb) - fb, fb - min(t[2], fb))
    return er, eg, eb, br, bg, bb


@njit(cache=True, error_model="numpy")
def _cut_point(p, pb, nx, ny, nz, ox, oy, oz, tol, budget, wl, nodes, hkey, hslot, snode, sval):
    """The cut of one shading point: (estimate rgb, bound rgb, nodes evaluated, cut size)."""
    co = nx * ox + ny * oy + nz * oz
    if co <= 0.0:  # w_o below the horizon: every lobe is zero
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0
    rx, ry, rz = 2.0 * co * nx - ox, 2.0 * co * ny - oy, 2.0 * co * nz - oz  # mirror of w_o
    xr = 0.0  # exact part: leaves and nodes with a zero bound
    xg = 0.0
    xb = 0.0
    n_exact = 0
    tr = 0.0  # running estimate and bound of the nodes in the heap
    tg = 0.0
    tb = 0.0
    ur = 0.0
    ug = 0.0
    ub = 0.0
    nheap = 0
    nslot = 0
    visited = 0
    node = 0
    first = True
    while True:
        # Evaluate the pending nodes (the root, then the two children of the popped node).
        for c in range(1 if first else 2):
            child = node if first else int(nodes[node, 15]) + c  # siblings side by side
            e0, e1, e2, b0, b1, b2 = _node(p, pb, nodes[child], nx, ny, nz, ox, oy, oz, rx, ry, rz, co)
            visited += 1
            key = wl[0] * b0 + wl[1] * b1 + wl[2] * b2
            if key > 0.0:
                snode[nslot] = child
                sval[nslot, 0] = e0
                sval[nslot, 1] = e1
                sval[nslot, 2] = e2
                sval[nslot, 3] = b0
                sval[nslot, 4] = b1
                sval[nslot, 5] = b2
                nheap = heap_push(hkey, hslot, nheap, key, nslot)
                nslot += 1
                tr += e0
                tg += e1
                tb += e2
                ur += b0
                ug += b1
                ub += b2
            else:
                xr += e0
                xg += e1
                xb += e2
                n_exact += 1
        first = False
        # Stop when the bound is within tol of the estimate, or the budget is spent.
        if nheap == 0 or visited + 2 > budget:
            break
        est = wl[0] * (xr + tr) + wl[1] * (xg + tg) + wl[2] * (xb + tb)
        if wl[0] * ur + wl[1] * ug + wl[2] * ub <= tol * abs(est):
            break
        s, nheap = heap_pop(hkey, hslot, nheap)
        node = snode[s]
        tr -= sval[s, 0]
        tg -= sval[s, 1]
        tb -= sval[s, 2]
        ur -= sval[s, 3]
        ug -= sval[s, 4]
        ub -= sval[s, 5]
    # Final sums over the cut in heap order (fixed), free of the running sums' cancellation.
    for i in range(nheap):
        s = hslot[i]
        xr += sval[s, 0]
        xg += sval[s, 1]
        xb += sval[s, 2]
    br = 0.0
    bg = 0.0
    bb = 0.0
    for i in range(nheap):
        s = hslot[i]
        br += sval[s, 3]
        bg += sval[s, 4]
        bb += sval[s, 5]
    return xr, xg, xb, br, bg, bb, visited, nheap + n_exact


@njit(nogil=True, cache=True, error_model="numpy")
def cut_sum(p, pb, n, wo, tol, budget, wl, nodes, out, bound, evaluated, cut_size):
    """Per shading point s: the cut estimate out[s], its bound, nodes evaluated and cut size.

    Runs without the GIL; the caller gives each thread its own slab of points.
    """
    hkey = np.empty(budget + 2)
    hslot = np.empty(budget + 2, dtype=np.int64)
    snode = np.empty(budget + 2, dtype=np.int64)
    sval = np.empty((budget + 2, 6))
    for s in range(n.shape[0]):
        r = _cut_point(p, pb, n[s, 0], n[s, 1], n[s, 2], wo[s, 0], wo[s, 1], wo[s, 2], tol, budget, wl, nodes,
                       hkey, hslot, snode, sval)
        out[s, 0] = r[0]
        out[s, 1] = r[1]
        out[s, 2] = r[2]
        bound[s, 0] = r[3]
        bound[s, 1] = r[4]
        bound[s, 2] = r[5]
        evaluated[s] = r[6]
        cut_size[s] = r[7]
'''
