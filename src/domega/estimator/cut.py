"""Joint selection from lighting and BRDF: an adaptive cut through a light tree, per shading point.

The seed's Sec. 4 choice "based on both the brdf and lighting simultaneously", made per shading
point: a cut through a light tree over the map's quadrature points (:mod:`domega.selection.tree`),
each node standing for its points as one light at its energy centroid x. A node's error is
bounded by |P|_T max(F_hi - F_r(x), F_r(x) - F_lo), [F_lo, F_hi] an enclosure of F_r over the
node's bounding cone; the node with the largest bound is split until the total bound is at most
``tol`` times the estimate or ``budget`` nodes were evaluated (``tol = 0``: the reference sum).
The bound, the cone ranges of ci, cio, rw and nh, the monotone factors of each lobe and the
assumptions are derived in docs/conventions.md, CONV-CUT. A lobe without an enclosure
(its ``interval``, :class:`domega.brdf.Lobe`) is refused, the error naming it.

Kernels: one generated module per BRDF, like :mod:`domega.estimator.build`: the BRDF's
``brdf`` source, its ``brdf_interval`` from the lobes' enclosures (``BRDF.interval_source``), and the
traversal (``templates/cut.py``), cached on disk by Numba. Shading points run in parallel: fixed slabs of
SLAB points, each filled by one call of the GIL-free kernel on a thread pool of Numba's thread
count; each point's cut is sequential and its sums are taken in a fixed order, so results do
not depend on the number of threads. Within a slab each point's cut starts from the shared cut its
predecessor left (CONV-CUT, "Coherence"; the first of each slab from the root), and a queued leaf ranks by
its bound times LEAF_PRIORITY (a leaf refined is summed: several visits' work).

References: Walter et al. 2005, "Lightcuts: a scalable approach to illumination" (SIGGRAPH), the
cut refined by the largest error bound; Ben-Artzi 2005 (the seed), Secs. 3-4.
"""

from __future__ import annotations

import math
import threading
import time
import weakref
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..brdf import BRDF
from ..brdf.lobes import positive
from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap, Quadrature, read
from ..errors import DomegaError
from ..intrinsics import CLASS_SHIFT
from ..selection.tree import BLOCK, LightTree, quadrature_tree
from .build import generate
from .parallel import run_slabs
from .reference import Estimate
from .registry import CUT_TOL

#: shading points per task of the thread pool (one scratch queue per task)
SLAB = 64
#: the default relative error bound per point (``--tol``), chosen in the registry (CUT_TOL)
DEFAULT_TOL = CUT_TOL
#: a popped node of at most this many points is summed exactly over them instead of split
BUCKET = 64
_NO_POINTS = np.zeros((1, 3))
_NO_POINTS.setflags(write=False)
#: staged grid tiles kept per thread of the cut (a power of two; 3 KB each, in float64)
STAGED = 256
#: a point's cut starts from its predecessor's shared cut when their normals and their views are each
#: within arccos(SEED_COS) (CONV-CUT, "Coherence"); else from the root
SEED_COS = math.cos(0.1)
#: a queued leaf's priority is its bound times this (a leaf refined is summed, several visits' cost)
LEAF_PRIORITY = 0.5
#: the coherent cut's replay stack per thread, to start with (a tree's depth and one; grown, the point redone,
#: where a tree is deeper)
REPLAY_STACK = 256
#: the coherent cut's marks, a byte per node (CONV-CUT, "Coherence"): the replay's reads of them stay in
#: cache (a 8192x4096 map's grid tree has 1 M nodes: 1 MB, where int32 marks took 4 MB), and the stamps,
#: which would leave the range after STAMP_MOST // 2 attempts, start again on cleared marks (int32 marks
#: wrapped after 2^30 points per thread)
STAMP_DTYPE = np.uint8
#: the largest mark (2 stamp + 1) a byte holds
STAMP_MOST = int(np.iinfo(STAMP_DTYPE).max)


@dataclass(frozen=True, eq=False)
class CutEstimate(Estimate):
    """An :class:`Estimate` of the cut with, per shading point, its error bound and cost.

    ``bound`` (P, 3) bounds |radiance - reference| per channel; ``evaluated`` (P,) counts the
    nodes evaluated (BRDF at the centroid plus its enclosure, or at the point of a leaf),
    ``cut_size`` (P,) the nodes of the final cut, ``leaves`` (P,) how many of the evaluated
    were points of buckets, summed exactly (``evaluated - leaves`` node visits). ``cells`` is K,
    the number of quadrature points of the tree.
    """

    bound: np.ndarray = None
    evaluated: np.ndarray = None
    cut_size: np.ndarray = None
    leaves: np.ndarray = None
    tol: float = 0.0
    budget: int = 0
    cells: int = 0
    bucket: int = 0

    @property
    def evaluated_fraction(self) -> np.ndarray:
        """(P,) nodes evaluated per point as a fraction of K."""
        return self.evaluated / self.cells


def cut(source, brdf: BRDF, points, tol: float = DEFAULT_TOL, budget: int | None = None, model: str = "box",
        split: str = "median", bucket: int = BUCKET, record: tuple | None = None,
        coherence: bool | None = None) -> CutEstimate:
    """The adaptive cut estimate of the reflection sum for every shading point.

    ``source`` is an EnvironmentMap (read with ``model``, its tree built with ``split``), a
    Quadrature, or a :class:`~domega.selection.tree.LightTree` built once and reused across BRDFs
    and views. A map or a quadrature gets the block tree (leaves of BLOCK points; CONV-CUT, "the
    block tree") when the cut has no budget and ``bucket`` >= BLOCK, and the full tree otherwise;
    a lat-long map under the box reading gets the grid tree instead of the block tree when ``bucket``
    is BLOCK (leaves its grid tiles, staged from the map; CONV-CUT, "the grid tree"; a wider bucket,
    which the grid tree cannot honour, gets the block tree, and a GridTree given with one is refused);
    a block tree's leaves are summed exactly when refined whatever ``bucket``, and under a budget
    that cannot pay for the points of the leaf of the largest bound the cut stops there. ``tol`` >= 0 is the relative error bound (luminance) at which a point's cut stops;
    ``budget`` caps the nodes evaluated per point (default: no cap, at most 2K - 1). With
    ``tol = 0`` and no budget the result is the reference sum to rounding. ``bucket``: a node
    of at most that many points, once chosen for refinement, is summed exactly over its points
    (each counted as an evaluated leaf) instead of split; 0 or 1 always splits, and so does a cut
    with a ``budget`` (which counts evaluations: buckets would spend it on points rather than on
    the nodes of the largest bounds; ``CutEstimate.bucket`` is the value used). ``record``:
    None, or the arrays (idx (P, C) int64, val (P, C, 3)) that receive each point's final cut
    (:func:`final_cut`; the same kernel, the recording pruned at compile time when None).
    ``coherence``: None (the default) or True: without a budget each point's cut starts from the shared
    cut its predecessor in its slab of SLAB points left (CONV-CUT, "Coherence"); True with a budget is
    refused; False: every cut from the root.
    """
    from .grid_tree import CONE_EPS, POWER_EPS, GridTree, readonly  # here, not at the top: the cut template imports
    # this module, and what it imports at the top is part of every cut kernel's identity (build.helper_modules)

    # The grid tree sums only its tiles when it refines (its inner nodes are never bucketed), so a
    # bucket wider than its tiles gets the block tree, which honours it.
    tree = cut_tree(source, model, split, tree_block(budget, bucket, split), grid=int(bucket) <= BLOCK)
    if isinstance(tree, GridTree) and budget is None and int(bucket) > BLOCK:
        raise DomegaError(f"cut: bucket {bucket} is wider than the grid tree's tiles ({BLOCK} cells); pass the map or its "
                          f"quadrature (the cut then builds the block tree, which sums nodes of up to {bucket} points) "
                          f"or leave bucket at {BUCKET}")
    if not (isinstance(tol, (int, float, np.floating)) and tol >= 0.0 and math.isfinite(tol)):
        raise DomegaError(f"cut: --tol must be a finite number >= 0, got {tol!r}")
    most = tree.size if tree.leaf == 1 else tree.size + tree.cells  # the most a cut can evaluate
    cap = most if budget is None else int(budget)
    if cap < 1:
        raise DomegaError(f"cut: --budget must be >= 1 node, got {budget!r}")
    cap = min(cap, most)
    bucket = int(bucket)
    if bucket < 0:
        raise DomegaError(f"cut: bucket must be >= 0 points, got {bucket!r}")
    if budget is not None:
        bucket = 0  # a budget counts evaluations: buckets would spend it on points, not on the largest bounds
    brdf.require("enclosure", "cut")
    k = _cut_kernels(brdf)
    # tuples, not arrays: their values are registers in the kernel, so the BRDF's factors of the shading
    # point alone are hoisted out of the node loop (an array load there could alias the loop's stores)
    p = tuple(float(v) for v in brdf.params())
    pb = tuple(float(v) for v in brdf.bound_params())
    m = points.size
    out = np.zeros((m, 3))
    bnd = np.zeros((m, 3))
    evaluated = np.zeros(m, dtype=np.int64)
    size = np.zeros(m, dtype=np.int64)
    leaves = np.zeros(m, dtype=np.int64)
    wl = LUMINANCE_WEIGHTS.copy()
    nodes = tree.packed
    rec_idx, rec_val = (None, None) if record is None else record
    if isinstance(tree, GridTree):  # leaves staged from the map; float32 records and their slack
        dirs = irr = _NO_POINTS  # typed stand-ins, never read (Numba types the branch it does not take)
        perm = None
        grid, eps_c, eps_p = tree.grid + (tree.tiles,), CONE_EPS, POWER_EPS
    else:
        dirs, irr, perm = tree.point_directions, tree.point_irradiance, tree.perm
        grid, eps_c, eps_p = None, 0.0, 0.0
    # Every input array read-only (views: the callers' flags untouched), so that one kernel specialisation
    # serves trees, readings and shading points made in memory or loaded (writable and read-only arrays are
    # different Numba types: each pair would compile the cut again, 15-66 CPU-s).
    normals, view = readonly(points.normals), readonly(points.view)
    dirs, irr = readonly(dirs), readonly(irr)
    perm = None if perm is None else readonly(perm)

    if coherence and budget is not None:
        raise DomegaError("cut: coherence=True cannot be honoured with a budget (a budgeted cut counts its "
                          "evaluations from the root); leave coherence unset or pass budget=None")
    coherent = budget is None and coherence is not False  # None: coherent wherever it applies (no budget)
    links = tree_links(tree)
    local = threading.local()  # per thread: the stamps of the shared cuts (CONV-CUT, "Coherence")

    def run(sl):
        # one kernel either way (a cos above 1 never seeds: every cut from the root, the traversal of before)
        mark = getattr(local, "mark", None)
        if mark is None:
            mark = local.mark = np.zeros(tree.size + 1, dtype=STAMP_DTYPE)  # last: the stamp last used
        k.cut_sum(p, pb, normals[sl], view[sl], float(tol), cap, bucket, wl, nodes, tree.start,
                  tree.end, dirs, irr, perm, out[sl], bnd[sl], evaluated[sl], size[sl], leaves[sl],
                  None if rec_idx is None else rec_idx[sl], None if rec_val is None else rec_val[sl], grid, eps_c,
                  eps_p, mark, SEED_COS if coherent else 2.0, links, REPLAY_STACK)

    t0 = time.perf_counter()
    run_slabs(run, m, SLAB)  # each thread fills its own slab of points: independent of the thread count
    seconds = time.perf_counter() - t0
    return CutEstimate(out, "cut", tree.model, brdf.spec, seconds, int(evaluated.sum()), bound=bnd,
                       evaluated=evaluated, cut_size=size, leaves=leaves, tol=float(tol), budget=cap, cells=tree.cells,
                       bucket=bucket)


#: per tree, its records' links as int32 (tree_links)
_links: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def tree_links(tree) -> np.ndarray:
    """The links of a tree's records (``packed[:, 15]``: a node's first child, < 0 for a leaf) as a read-only
    int32 array, made once per tree: the coherent cut's replay reads a seed node's link there, 4 bytes (16 a
    cache line, subtrees side by side) where the record's field would cost its whole cache line."""
    out = _links.get(tree)
    if out is None:
        out = np.ascontiguousarray(tree.packed[:, 15], dtype=np.int32)
        if not np.array_equal(out, tree.packed[:, 15]):
            raise DomegaError("cut: a tree's links must fit an int32")
        out.setflags(write=False)
        _links[tree] = out
    return out


def tree_block(budget: int | None, bucket: int = BUCKET, split: str = "median") -> int:
    """The most points per leaf of the tree a cut runs on (one home for every caller): BLOCK (the
    block tree) without a budget, with buckets of at least BLOCK points and the median split; else 1
    (the full tree: a budget is spent on the nodes of the largest bounds, never on a leaf's points)."""
    return BLOCK if budget is None and int(bucket) >= BLOCK and split == "median" else 1


def cut_tree(source, model: str = "box", split: str = "median", block: int | None = None, grid: bool = True):
    """The light tree of ``source`` (a LightTree or GridTree, a Quadrature or an EnvironmentMap read
    with ``model``).

    ``block``: the most points per leaf; 1 the full tree (one point per leaf), > 1 the block tree
    (:func:`domega.selection.tree.block_tree`); default the cut's own choice without a budget,
    BLOCK for the median split (1 for the midpoint split, which has no block tree). A lat-long map
    under the box reading (a :class:`~domega.environment.readings.MapQuadrature`) gets the grid tree
    instead of the block tree (:func:`domega.estimator.grid_tree.grid_tree`: leaves the grid tiles,
    staged from the map in place; CONV-CUT, "the grid tree"), unless ``grid`` is False."""
    from ..environment.readings import MapQuadrature
    from .grid_tree import GridTree, grid_tree

    if block is None:
        block = BLOCK if split == "median" else 1
    if isinstance(source, (LightTree, GridTree)):
        return source
    if isinstance(source, EnvironmentMap):
        source = read(source, model).quadrature  # one reading, one tree per map
    if grid and isinstance(source, MapQuadrature) and block == BLOCK and split == "median":
        return grid_tree(source)
    if isinstance(source, Quadrature):
        return quadrature_tree(source, split, block)
    raise DomegaError(f"cut: expected an environment map, a quadrature or a light tree, got {type(source).__name__}")


#: elements of a point's final cut recorded per point in the first pass of :func:`final_cut`
FINAL_CAPACITY = 256
#: the most recorded elements :func:`final_cut` holds at once when it redoes the wider cuts
FINAL_ELEMENTS = 1 << 21


def final_cut(tree: LightTree, brdf: BRDF, points, tol: float = DEFAULT_TOL, budget: int | None = None,
              bucket: int = BUCKET, capacity: int = FINAL_CAPACITY):
    """The cut of every point and its final cut: (CutEstimate, ptr (P + 1,), idx (N,), val (N, 3)).

    Point s's elements are ``ptr[s]:ptr[s + 1]`` (its ``est.cut_size[s]``; CONV-CUT, "the final
    cut"): a node ``i >= 0`` of the class lists or of zero bound with its estimate, or ``-(j + 1)``
    for the point j (tree order) of a bucket with its exact term; their sum is ``est.radiance``
    to rounding. The kernel records up to ``capacity`` elements per point; the points whose cut
    is wider are redone with rows as wide as the widest, in batches of at most
    :data:`FINAL_ELEMENTS` elements (the same cut, the same order).
    """
    from types import SimpleNamespace

    m = points.size
    c = max(1, int(capacity))
    rows_idx = np.zeros((m, c), dtype=np.int64)
    rows_val = np.zeros((m, c, 3))
    est = cut(tree, brdf, points, tol, budget, bucket=bucket, record=(rows_idx, rows_val))
    size = est.cut_size
    ptr = np.concatenate([[0], np.cumsum(size)]).astype(np.int64)
    idx = np.zeros(ptr[-1], dtype=np.int64)
    val = np.zeros((ptr[-1], 3))

    def scatter(which, ri, rv):
        s, slot = np.nonzero(np.arange(ri.shape[1])[None, :] < size[which][:, None])
        idx[ptr[which[s]] + slot] = ri[s, slot]
        val[ptr[which[s]] + slot] = rv[s, slot]

    scatter(np.flatnonzero(size <= c), rows_idx[size <= c], rows_val[size <= c])
    big = np.flatnonzero(size > c)
    del rows_idx, rows_val
    if len(big):
        # Redone by whole slabs (a point's cut starts from its predecessor's in its slab, CONV-CUT
        # "Coherence"): the same cuts, the same order.
        c2 = int(size[big].max())
        slabs_big = np.unique(big // SLAB)
        step = max(1, FINAL_ELEMENTS // (c2 * SLAB))
        for b0 in range(0, len(slabs_big), step):
            part = np.concatenate([np.arange(q * SLAB, min(m, (q + 1) * SLAB)) for q in slabs_big[b0:b0 + step]])
            ri = np.zeros((len(part), c2), dtype=np.int64)
            rv = np.zeros((len(part), c2, 3))
            sub = SimpleNamespace(normals=points.normals[part], view=points.view[part], size=len(part))  # bitwise
            cut(tree, brdf, sub, tol, budget, bucket=bucket, record=(ri, rv))
            keep = size[part] > c
            scatter(part[keep], ri[keep], rv[keep])
    return est, ptr, idx, val


# ---- enclosures: geometry ------------------------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def cap_range(c, cb, sb):
    """Range of u.w over the cap {w : w.a >= cos beta}, for a unit u with u.a = c.

    [cos(min(pi, t + beta)), cos(max(0, t - beta))] with t = angle(u, a), written with cosines.
    """
    return cap_range_eps(c, cb, sb, 0.0)


@njit(inline="always", cache=True, error_model="numpy")
def cap_range_eps(c, cb, sb, eps):
    """:func:`cap_range` for a c known within ``eps`` (and cb, sb within eps of a consistent pair):
    an enclosure of every range the exact values give (CONV-CUT, "the grid tree": a float32 record).

    With |c' - c| <= eps, 1 - c'^2 <= 1 - c^2 + 2 eps, so s' <= sqrt(1 - c^2 + 2 eps), and each end
    moves by at most eps more; eps = 0 is :func:`cap_range`, bit for bit.
    """
    s = math.sqrt(positive(1.0 - c * c + 2.0 * eps))
    hi = 1.0 if c + eps >= cb else c * cb + s * sb + eps  # t <= beta: u itself is in the cap
    lo = -1.0 if c - eps <= -cb else c * cb - s * sb - eps  # t + beta >= pi: -u is in the cap
    return max(-1.0, lo), min(1.0, hi)


@njit(inline="always", cache=True, error_model="numpy")
def half_range(na, oa, beta, co, ci_lo, ci_hi, cio_lo, cio_hi, eps=0.0):
    """Enclosure of n.h over the cap (axis a, half-angle beta), clamped to [0, 1] (CONV-CUT);
    na = n.a and oa = w_o.a, each known within ``eps`` (0: exact; a float32 record's slack, CONV-CUT
    "the grid tree": the cap about h(a) is widened by a bound on the error of its cosine)."""
    # Lipschitz: h moves by at most gamma = beta / (2 hw_min) from the half vector of the axis,
    # h(a) = (a + w_o) / |a + w_o|, |a + w_o|^2 = q_a = 2 + 2 oa, n.h(a) = (na + co) / sqrt(q_a); with
    # hw_min^2 = (1 + cio_lo) / 2, gamma^2 = beta^2 / q_i, q_i = 2 + 2 cio_lo. The cap of half-angle
    # arccos(cg) >= gamma, cg = 1 - gamma^2 / 2, has sin^2 = gamma^2 (1 - gamma^2 / 4), so its cap range
    # (cap_range's formula) takes two roots: sqrt(q_a), and that of the product sin(t)^2 sin^2.
    q_a = 2.0 + 2.0 * oa
    q_i = 2.0 + 2.0 * cio_lo
    g2 = beta * beta / q_i if q_i > 0.0 else 4.0
    if q_a > max(1e-24, 16.0 * eps) and g2 < 4.0:
        cg = 1.0 - 0.5 * g2
        sq = math.sqrt(q_a)
        c = max(-1.0, min(1.0, (na + co) / sq))
        ec = 0.0
        if eps > 0.0:
            # c = (na + co) / sqrt(2 + 2 oa): dc/dna = 1 / sq, dc/doa = -c / sq^2; doubled for the
            # curvature (q_a >= 16 eps keeps the second order below the first)
            ec = 2.0 * eps * (1.0 + abs(c) / sq) / sq
        ss = math.sqrt((positive(1.0 - c * c) + 2.0 * ec) * (g2 * (1.0 - 0.25 * g2)))
        hi = 1.0 if c + ec >= cg else c * cg + ss + ec
        lo = -1.0 if c - ec <= -cg else c * cg - ss - ec
    else:
        # Box (where the Lipschitz cap is the whole sphere: wide cones, w_i near -w_o): nh = (ci + co) /
        # sqrt(2 + 2 cio) over ci in [ci_lo, ci_hi], cio in [cio_lo, cio_hi]. Where both apply the cap
        # is the tighter by far (0.1% more node visits without the box on sky and sunset, measured).
        lo, hi = -1.0, 1.0
        if q_i > 0.0:
            q_lo = math.sqrt(q_i)
            q_hi = math.sqrt(positive(2.0 + 2.0 * cio_hi))
            num_lo, num_hi = ci_lo + co, ci_hi + co
            hi = num_hi / q_lo if num_hi >= 0.0 else num_hi / q_hi
            lo = num_lo / q_hi if num_lo >= 0.0 else num_lo / q_lo
    lo = min(max(lo, 0.0), 1.0)
    hi = min(max(hi, 0.0), 1.0)
    return min(lo, hi), hi


# ---- the queue of a point's cut ---------------------------------------------------------------


#: a node's priority class: the bits of its bound (luminance, a positive float64) shifted right by
#: this (``intrinsics.CLASS_SHIFT``: four classes per octave)
QUEUE_SHIFT = CLASS_SHIFT
#: the number of classes (every positive float64 has one below it)
QUEUE_CLASSES = 1 << (63 - QUEUE_SHIFT)


# ---- per-BRDF kernel generation --------------------------------------------------------------------


#: generated modules by (BRDF source, enclosure source): generate() hashes every helper file on
#: each call (about 30 ms), too much for a call of the cut on a few points
_modules: dict = {}


def _cut_kernels(brdf: BRDF):
    """The generated module (BRDF, its enclosure, the traversal) for ``brdf``, built on first use."""
    interval = brdf.interval_source()[0]
    memo = (brdf.source(), interval)
    module = _modules.get(memo)
    if module is None:
        module = _modules[memo] = generate(brdf, "cut", extra_sources=(interval,))
    return module
