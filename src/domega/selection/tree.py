"""A light tree over the quadrature points of a map: a binary tree of cells with bounding cones.

Built once per map, read by the joint lighting-and-BRDF cut (:mod:`domega.estimator.cut`). The
tree is a binary space partition of the points' unit directions: a node is split along the
longest side of the axis-aligned box of its directions, at the middle of that side (``split =
'midpoint'``, so that siblings cover similar angular extents) or at the median point (``split =
'median'``, a balanced tree: the first child holds the floor(n/2) smallest (coordinate, point
index) pairs, found by selection, :mod:`domega.environment.kd`); when a midpoint cut leaves one
side empty the median is used. A
node holding one point is a leaf, so a tree over K points has exactly 2K - 1 nodes.

Points are stored in tree order (``order[j]`` is the quadrature point at position j) so that
every node is a contiguous range ``start:end`` of positions. Each node carries:

* ``power`` (RGB) and ``luminance``: its summed R^Delta (seed Eq. 12), W m^-2, summed from the
  leaves up, so that a node's power is exactly the sum of its children's; ``power_abs`` the sum
  of |R^Delta| per channel (equal to ``power`` on a non-negative map; the cut's error bound
  needs it where a map keeps negative pixels);
* ``centroid``: the energy centroid, the unit vector along sum_k w_k d_k with w_k the luminance
  of |R^Delta_k| (the direction of the node's point light); a node with no energy takes its
  cone axis;
* a bounding cone of its directions: unit ``axis`` (the normalized mean direction) and the
  half-angle beta, stored as ``cos_beta``, ``sin_beta`` and ``beta``: every direction d of the
  node has d.axis >= cos_beta. cos_beta is shrunk by CONE_MARGIN to cover rounding in the dot
  products of the kernels. When beta < pi/2 the cone is convex, so it also holds the centroid
  (a non-negative combination of its directions); the cut treats wider cones as the whole sphere;
* ``count``, the number of points.

Construction is O(K log K) for the median split and O(K depth) in general (each level touches
every point once), in a Numba kernel; statistics are bottom-up in float64 and deterministic.

**Block tree** (:func:`block_tree`, ``leaf = BLOCK``, what the cut uses without a budget): the
cut sums a node of at most 64 points exactly instead of splitting it (estimator.cut.BUCKET), so
the levels below 64 points are never visited. The block tree stops its explicit nodes there: its
leaves are the reference's tiles, either a grid's (:mod:`domega.environment.tiling`, CONV-TILING:
cube faces, HEALPix, sub-cells; the inner nodes the k-d split of the tile axes) or else the k-d split
of the points (:func:`domega.environment.kd.kd_nodes` with ``tile = 64``: whole tiles to the first
child, leaves of 64 points but the last), 2 ceil(K / 64) - 1 nodes,
so its nodes fit in the processor's cache (4095 at 512x256, 128 bytes each) and it takes about
17 bytes per cell in all (``order`` and the nodes), against about 380 for the full tree. Its
points stay in the quadrature's own arrays (``indexed``: position j holds point ``order[j]``; no
copy in tree order, whose first-touch page faults cost more than the statistics). Leaves get
their exact cone; an inner node's cone is about its mean direction and holds the cones of its
leaves (within a leaf's width of the exact cone, O(K / 64 x depth)), so the statistics are one
pass over the points. Within a leaf the points are in storage order (a bucket reads the
quadrature's arrays in runs). Its leaves are bounded like any node (``packed`` marks them -2) and summed
exactly when the cut refines them. The full tree (``leaf = 1``) stays for a cut with a budget,
with buckets off, and for the midpoint split.
References: Walter et al. 2005, "Lightcuts: a scalable approach to illumination" (SIGGRAPH), for
the tree of lights with bounded error; Conty Estevez & Kulla 2018, "Importance Sampling of Many
Lights with Adaptive Tree Splitting" (HPG), for bounding cones of directions.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from ..environment import LUMINANCE_WEIGHTS
from ..environment import cache as setup_cache
from ..environment import tiling as grid_tilings
from ..environment.kd import kd_nodes
from ..environment.tiling import grid_rule, grid_tiling, tile_tree
from ..errors import DomegaError

#: shrinks cos(beta) of every cone: covers the rounding of d.axis (a few ulp) with room to spare
CONE_MARGIN = 1e-9
SPLITS = ("median", "midpoint")
#: float64 fields per node in ``LightTree.packed``
PACKED_WIDTH = 16
#: points per leaf of the block tree (:func:`block_tree`), the cut's default: the cut sums a node of
#: at most 64 points exactly (estimator.cut.BUCKET), so the levels below it are never visited
BLOCK = 64


@dataclass(frozen=True, eq=False)
class LightTree:
    """A binary tree over K quadrature points (module docstring); node 0 is the root."""

    order: np.ndarray  # (K,) int64, quadrature point at each tree position
    start: np.ndarray  # (N,) int64, first position of each node
    end: np.ndarray  # (N,) int64, one past its last position
    left: np.ndarray  # (N,) int64, child nodes; -1 for a leaf
    right: np.ndarray  # (N,) int64
    power: np.ndarray  # (N, 3) W m^-2, sum of R^Delta
    power_abs: np.ndarray  # (N, 3) W m^-2, sum of |R^Delta|
    centroid: np.ndarray  # (N, 3) unit, energy centroid
    axis: np.ndarray  # (N, 3) unit, cone axis
    cos_beta: np.ndarray  # (N,) cosine of the cone half-angle, CONE_MARGIN included
    sin_beta: np.ndarray  # (N,)
    beta: np.ndarray  # (N,) rad
    point_directions: np.ndarray  # (K, 3) the points' directions as the kernels read them (``perm``)
    point_irradiance: np.ndarray  # (K, 3) their R^Delta, likewise
    split: str
    model: str = "box"  # the reading of the map the points come from
    source: str = ""  # the partition's spec
    leaf: int = 1  # the most points a leaf holds: 1 for the full tree, BLOCK for a block tree
    #: False: the point arrays are in tree order (a copy); True (a block tree): they are the
    #: quadrature's own arrays, in its order, and tree position j holds point order[j]
    indexed: bool = False

    @property
    def perm(self):
        """What the kernels index the point arrays with: None (tree order) or ``order``."""
        return self.order if self.indexed else None

    @cached_property
    def directions(self) -> np.ndarray:
        """(K, 3) the points' directions in tree order (for an indexed tree, gathered on first use)."""
        return self.point_directions[self.order] if self.indexed else self.point_directions

    @cached_property
    def irradiance(self) -> np.ndarray:
        """(K, 3) their R^Delta in tree order (for an indexed tree, gathered on first use)."""
        return self.point_irradiance[self.order] if self.indexed else self.point_irradiance

    @property
    def size(self) -> int:
        """Number of nodes N (2K - 1; 2 ceil(K / leaf) - 1 for a block tree)."""
        return len(self.start)

    @property
    def cells(self) -> int:
        """Number of points (cells) K."""
        return len(self.order)

    @property
    def count(self) -> np.ndarray:
        """(N,) points per node."""
        return self.end - self.start

    @property
    def luminance(self) -> np.ndarray:
        """(N,) luminance of ``power``."""
        return self.power @ LUMINANCE_WEIGHTS

    @property
    def is_leaf(self) -> np.ndarray:
        return self.left < 0

    @cached_property
    def packed(self) -> np.ndarray:
        """(N, 16) float64, one record per node for the kernels (two cache lines): centroid 0:3,
        axis 3:6, cos_beta 6, sin_beta 7, beta 8, power 9:12, power_abs 12:15, left child 15
        (-1 for a leaf of one point, exact; -2 for a leaf of several, a block, bounded like any
        node and summed exactly when the cut refines it; the right child is always left + 1).
        Read-only."""
        rec = np.empty((self.size, PACKED_WIDTH))
        rec[:, 0:3] = self.centroid
        rec[:, 3:6] = self.axis
        rec[:, 6] = self.cos_beta
        rec[:, 7] = self.sin_beta
        rec[:, 8] = self.beta
        rec[:, 9:12] = self.power
        rec[:, 12:15] = self.power_abs
        rec[:, 15] = np.where(self.left >= 0, self.left, np.where(self.count > 1, -2, -1))
        rec.setflags(write=False)
        return rec

    def depth(self) -> np.ndarray:
        """(N,) depth of every node (root 0)."""
        d = np.zeros(self.size, dtype=np.int64)
        for i in range(self.size):  # children come after their parent
            if self.left[i] >= 0:
                d[self.left[i]] = d[self.right[i]] = d[i] + 1
        return d


def light_tree(directions: np.ndarray, irradiance: np.ndarray, split: str = "median", model: str = "box",
               source: str = "") -> LightTree:
    """The light tree over points ``directions`` (K, 3, unit) carrying ``irradiance`` (K, 3)."""
    if split not in SPLITS:
        raise DomegaError(f"unknown tree split {split!r}; use one of {', '.join(SPLITS)}")
    d, e = _checked(directions, irradiance)
    order, start, end, left, right = _build(d, split == "median")
    inner = left >= 0
    assert np.array_equal(right[inner], left[inner] + 1), "siblings are stored side by side"
    dt = np.ascontiguousarray(d[order])
    et = np.ascontiguousarray(e[order])
    w = np.abs(et) @ LUMINANCE_WEIGHTS
    power, power_abs, centroid, axis, cos_beta = _statistics(dt, et, w, start, end, left, right)
    sin_beta = np.sqrt(np.maximum(0.0, 1.0 - cos_beta * cos_beta))
    beta = np.arctan2(sin_beta, cos_beta)
    arrays = dict(order=order, start=start, end=end, left=left, right=right, power=power, power_abs=power_abs,
                  centroid=centroid, axis=axis, cos_beta=cos_beta, sin_beta=sin_beta, beta=beta,
                  point_directions=dt, point_irradiance=et)
    for a in arrays.values():
        a.setflags(write=False)
    return LightTree(**arrays, split=split, model=model, source=source)


def block_tree(directions: np.ndarray, irradiance: np.ndarray, block: int = BLOCK, model: str = "box",
               source: str = "", tiling: dict | None = None) -> LightTree:
    """The block tree over points ``directions`` (K, 3, unit) carrying ``irradiance`` (K, 3).

    The explicit nodes stop at leaves of at most ``block`` points (module docstring, "Block
    tree"): the k-d split of the reference's tile order (:func:`domega.environment.kd.kd_nodes`
    with ``tile = block``), 2 ceil(K / block) - 1 nodes. Leaves get their exact cone (one pass over
    their points); an inner node's cone is the cone about its mean direction that holds the
    cones of its leaves (O(depth) per leaf), so the statistics are one pass over the points in all.

    ``tiling``: a grid tiling of the points in runs of ``block`` (``{"order", "axis"}``,
    :func:`domega.environment.tiling.grid_tiling`, what :func:`quadrature_tree` passes where the
    points lie on a grid): its tiles become the leaves, the inner nodes the k-d split of their
    axes (:func:`domega.environment.tiling.tile_tree`, O(K) and O(K / block log K)), in place of
    the k-d split of the points.
    """
    d, e = _checked(directions, irradiance)
    block = int(block)
    if block < 1:
        raise DomegaError(f"a block tree needs block >= 1 points, got {block}")
    if tiling is not None:
        tiles = -(-len(d) // block)
        if np.shape(tiling["order"]) != (len(d),) or np.shape(tiling["axis"]) != (tiles, 3):
            raise DomegaError(f"block_tree: a tiling of {len(d)} points in runs of {block} needs an order of "
                              f"{len(d)} and {tiles} tile axes, got {np.shape(tiling['order'])} and "
                              f"{np.shape(tiling['axis'])}; pass environment.tiling.grid_tiling(quad, {block})")
        order, start, end, left, right = tile_tree(tiling["order"], tiling["axis"], block)
    else:
        order, start, end, left, right, _ = kd_nodes(d, block, False)
    _sort_leaves(order, start, end, left)
    return _assemble(d, e, order, start, end, left, right, block, model, source)


def _checked(directions, irradiance):
    d = np.ascontiguousarray(directions, dtype=np.float64)
    e = np.ascontiguousarray(irradiance, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3 or e.shape != d.shape or len(d) == 0:
        raise DomegaError(f"a light tree needs (K, 3) directions and irradiance with K >= 1, got {d.shape} and {e.shape}")
    if not _all_finite(d, e):
        raise DomegaError("a light tree needs finite directions and irradiance")
    return d, e


@njit(cache=True)
def _all_finite(d, e):
    # np.all(np.isfinite(.)) of both, in one pass and no (K, 3) temporaries (a tenth of a block tree's build)
    for j in range(d.shape[0]):
        for c in range(3):
            if not (np.isfinite(d[j, c]) and np.isfinite(e[j, c])):
                return False
    return True


def _assemble(d, e, order, start, end, left, right, block, model, source, stats=None) -> LightTree:
    """A block tree from its k-d nodes (``stats``: the node statistics when known, from the cache).

    The points stay in the quadrature's arrays (no copy in tree order: a fresh 48 bytes per cell
    costs more in page faults than the statistics); the kernels read them through ``order``."""
    if stats is None:
        power, power_abs, centroid, axis, cos_beta = _block_statistics(d, e, order, LUMINANCE_WEIGHTS.copy(), start,
                                                                       end, left, right)
    else:
        power, power_abs, centroid, axis, cos_beta = stats
    sin_beta = np.sqrt(np.maximum(0.0, 1.0 - cos_beta * cos_beta))
    beta = np.arctan2(sin_beta, cos_beta)
    arrays = dict(order=order, start=start, end=end, left=left, right=right, power=power, power_abs=power_abs,
                  centroid=centroid, axis=axis, cos_beta=cos_beta, sin_beta=sin_beta, beta=beta)
    for a in arrays.values():
        a.setflags(write=False)
    return LightTree(**arrays, point_directions=d, point_irradiance=e, split="median", model=model, source=source,
                     leaf=block, indexed=True)


#: the arrays of a tree stored in the set-up cache; ``right``, ``sin_beta``, ``beta``, ``directions`` and
#: ``irradiance`` follow from them exactly, and the indices are stored as int32 (half the file)
_STORED = ("order", "start", "end", "left", "power", "power_abs", "centroid", "axis", "cos_beta")
_INDICES = ("order", "start", "end", "left")
_trees: "weakref.WeakKeyDictionary[object, dict]" = weakref.WeakKeyDictionary()  # per Quadrature object
_by_digest: "weakref.WeakValueDictionary[tuple, LightTree]" = weakref.WeakValueDictionary()


def quadrature_tree(quad, split: str = "median", block: int = 1) -> LightTree:
    """The light tree over a :class:`~domega.environment.Quadrature` (a reading of a map);
    ``block`` > 1: the block tree (:func:`block_tree`, the median split only).

    Built once per quadrature in a process (every ``cut`` on it shares the tree, as does another
    Quadrature object with the same content while the tree lives), and kept on disk across
    processes by the set-up cache (:mod:`domega.environment.cache`), verified on load.
    """
    if split not in SPLITS:
        raise DomegaError(f"unknown tree split {split!r}; use one of {', '.join(SPLITS)}")
    block = max(1, int(block))
    if block > 1 and split != "median":
        raise DomegaError(f"a block tree is a median tree; split {split!r} needs block = 1")
    which = split if block == 1 else (split, block)
    per_quad = _trees.setdefault(quad, {})
    tree = per_quad.get(which)
    if tree is not None:
        return tree
    if not setup_cache.uses_disk(quad):
        tree = per_quad[which] = _build_tree(quad, split, block)
        return tree
    # the rule too: the same points with and without their layout are tiled differently
    memo = (setup_cache.quadrature_digest(quad), which, grid_rule(quad, block) if block > 1 else None)
    tree = _by_digest.get(memo)
    if tree is None or tree.model != quad.model or tree.source != quad.source:
        extra = {} if block == 1 else {"block": block, "rule": grid_rule(quad, block),
                                       "grid": setup_cache.code_digest(grid_tilings.__file__)}
        a = setup_cache.cached("tree", quad, lambda: _tree_arrays(_build_tree(quad, split, block)), _STORED,
                               split=split, margin=CONE_MARGIN, code=setup_cache.code_digest(__file__), **extra)
        tree = _from_arrays(quad, split, a, block)
        _by_digest[memo] = tree
    per_quad[which] = tree
    return tree


def _build_tree(quad, split: str, block: int = 1) -> LightTree:
    if block > 1:
        return block_tree(quad.directions, quad.irradiance, block, model=quad.model, source=quad.source,
                          tiling=grid_tiling(quad, block))
    return light_tree(quad.directions, quad.irradiance, split, model=quad.model, source=quad.source)


def _tree_arrays(tree: LightTree) -> dict:
    small = tree.size < 2**31
    return {n: getattr(tree, n).astype(np.int32) if n in _INDICES and small else getattr(tree, n) for n in _STORED}


def _from_arrays(quad, split: str, a: dict, block: int = 1) -> LightTree:
    k = quad.size
    n = len(a["start"])
    shapes = {"order": (k,), "power": (n, 3), "power_abs": (n, 3), "centroid": (n, 3), "axis": (n, 3)}
    if n != 2 * (-(-k // block)) - 1 or any(a[name].shape != shapes.get(name, (n,)) for name in _STORED):
        return _build_tree(quad, split, block)  # a verified entry of another shape cannot happen; never trust it
    a = {name: a[name].astype(np.int64) if name in _INDICES else a[name] for name in _STORED}
    left, cos_beta = a["left"], a["cos_beta"]
    if block > 1:
        d, e = _checked(quad.directions, quad.irradiance)
        return _assemble(d, e, a["order"], a["start"], a["end"], left, np.where(left >= 0, left + 1, -1), block,
                         quad.model, quad.source,
                         stats=(a["power"], a["power_abs"], a["centroid"], a["axis"], cos_beta))
    sin_beta = np.sqrt(np.maximum(0.0, 1.0 - cos_beta * cos_beta))  # as light_tree computes them
    derived = dict(right=np.where(left >= 0, left + 1, -1), sin_beta=sin_beta, beta=np.arctan2(sin_beta, cos_beta))
    order = a["order"]
    derived["point_directions"] = np.ascontiguousarray(np.asarray(quad.directions, dtype=np.float64)[order])
    derived["point_irradiance"] = np.ascontiguousarray(np.asarray(quad.irradiance, dtype=np.float64)[order])
    for x in (*a.values(), *derived.values()):
        x.setflags(write=False)
    return LightTree(**a, **derived, split=split, model=quad.model, source=quad.source)


# ---- kernels ------------------------------------------------------------------------------


def _build(d, median):
    """Binary space partition of directions d (K, 3): (order, start, end, left, right).

    The k-d split of :func:`domega.environment.kd.kd_nodes` with one point per leaf: the median
    split puts the floor(n/2) smallest (coordinate, index) pairs first, found by selection
    (O(K log K) in all)."""
    order, start, end, left, right, _ = kd_nodes(d, 1, not median)
    return order, start, end, left, right


@njit(cache=True)
def _statistics(d, e, w, start, end, left, right):
    """Per node: power, |power|, energy centroid, cone axis and cos(beta), leaves up."""
    n = start.shape[0]
    power = np.zeros((n, 3))
    power_abs = np.zeros((n, 3))
    moment = np.zeros((n, 3))  # sum_k w_k d_k
    dsum = np.zeros((n, 3))  # sum_k d_k
    wsum = np.zeros(n)
    centroid = np.zeros((n, 3))
    axis = np.zeros((n, 3))
    cos_beta = np.ones(n)
    for node in range(n - 1, -1, -1):  # children have larger indices than their parent
        a, b = left[node], right[node]
        if a < 0:
            j = start[node]
            for c in range(3):
                power[node, c] = e[j, c]
                power_abs[node, c] = abs(e[j, c])
                moment[node, c] = w[j] * d[j, c]
                dsum[node, c] = d[j, c]
            wsum[node] = w[j]
        else:
            for c in range(3):
                power[node, c] = power[a, c] + power[b, c]
                power_abs[node, c] = power_abs[a, c] + power_abs[b, c]
                moment[node, c] = moment[a, c] + moment[b, c]
                dsum[node, c] = dsum[a, c] + dsum[b, c]
            wsum[node] = wsum[a] + wsum[b]
        # Cone axis: the normalized mean direction (any unit vector when they cancel).
        ln = np.sqrt(dsum[node, 0] ** 2 + dsum[node, 1] ** 2 + dsum[node, 2] ** 2)
        if ln > 1e-12 * (end[node] - start[node]):
            for c in range(3):
                axis[node, c] = dsum[node, c] / ln
        else:
            axis[node, 0] = 1.0
        # Half-angle: the widest member, exactly (one pass over the node's range).
        cmin = 1.0
        for j in range(start[node], end[node]):
            cd = d[j, 0] * axis[node, 0] + d[j, 1] * axis[node, 1] + d[j, 2] * axis[node, 2]
            cmin = min(cmin, cd)
        cos_beta[node] = max(-1.0, cmin - CONE_MARGIN)
        # Energy centroid: the direction of sum_k w_k d_k.
        lm = np.sqrt(moment[node, 0] ** 2 + moment[node, 1] ** 2 + moment[node, 2] ** 2)
        if a < 0:
            for c in range(3):
                centroid[node, c] = d[start[node], c]
        elif lm > 1e-12 * wsum[node] and lm > 0.0:
            for c in range(3):
                centroid[node, c] = moment[node, c] / lm
        else:
            for c in range(3):
                centroid[node, c] = axis[node, c]
    return power, power_abs, centroid, axis, cos_beta


@njit(cache=True)
def _sort_leaves(order, start, end, left):
    # Each leaf's points by storage index: a bucket then reads the quadrature's arrays in runs
    # (a lat-long leaf is a few row segments), not in the selection's scattered order.
    for node in range(start.shape[0]):
        if left[node] < 0:
            order[start[node]:end[node]] = np.sort(order[start[node]:end[node]])


@njit(cache=True)
def _block_statistics(d, e, perm, wl, start, end, left, right):
    """Per node of a block tree: power, |power|, energy centroid, cone axis and cos(beta), leaves up.

    A leaf: sums over its points and its exact cone (one pass over them). An inner node: sums of
    its children's, the axis its normalized mean direction, and the half-angle that holds the
    cones of all its leaves (below), less CONE_MARGIN on its cosine: one pass over the points and
    O(leaves x depth) = O(K depth / block) for the cones.
    """
    n = start.shape[0]
    power = np.zeros((n, 3))
    power_abs = np.zeros((n, 3))
    moment = np.zeros((n, 3))  # sum_k w_k d_k
    dsum = np.zeros((n, 3))  # sum_k d_k
    wsum = np.zeros(n)
    centroid = np.zeros((n, 3))
    axis = np.zeros((n, 3))
    cos_beta = np.ones(n)
    for node in range(n - 1, -1, -1):  # children have larger indices than their parent
        a, b = left[node], right[node]
        if a < 0:
            for i in range(start[node], end[node]):
                j = perm[i]
                w = wl[0] * abs(e[j, 0]) + wl[1] * abs(e[j, 1]) + wl[2] * abs(e[j, 2])
                for c in range(3):
                    power[node, c] += e[j, c]
                    power_abs[node, c] += abs(e[j, c])
                    moment[node, c] += w * d[j, c]
                    dsum[node, c] += d[j, c]
                wsum[node] += w
        else:
            for c in range(3):
                power[node, c] = power[a, c] + power[b, c]
                power_abs[node, c] = power_abs[a, c] + power_abs[b, c]
                moment[node, c] = moment[a, c] + moment[b, c]
                dsum[node, c] = dsum[a, c] + dsum[b, c]
            wsum[node] = wsum[a] + wsum[b]
        ln = np.sqrt(dsum[node, 0] ** 2 + dsum[node, 1] ** 2 + dsum[node, 2] ** 2)
        if ln > 1e-12 * (end[node] - start[node]):
            for c in range(3):
                axis[node, c] = dsum[node, c] / ln
        else:
            axis[node, 0] = 1.0
        if a < 0:
            cmin = 1.0
            for i in range(start[node], end[node]):
                j = perm[i]
                cd = d[j, 0] * axis[node, 0] + d[j, 1] * axis[node, 1] + d[j, 2] * axis[node, 2]
                cmin = min(cmin, cd)
            cos_beta[node] = max(-1.0, cmin - CONE_MARGIN)
        lm = np.sqrt(moment[node, 0] ** 2 + moment[node, 1] ** 2 + moment[node, 2] ** 2)
        if a < 0 and end[node] - start[node] == 1:
            for c in range(3):
                centroid[node, c] = d[perm[start[node]], c]
        elif lm > 1e-12 * wsum[node] and lm > 0.0:
            for c in range(3):
                centroid[node, c] = moment[node, c] / lm
        else:
            for c in range(3):
                centroid[node, c] = axis[node, c]
    # An inner node's cone: about its axis, the half-angle that holds every leaf cone below it,
    # max over those leaves L of angle(axis, axis_L) + beta_L (capped at pi; the leaves are a few
    # degrees wide, so this is within a leaf's width of the exact cone), O(leaves x depth).
    leaf_nodes = np.empty(n, dtype=np.int64)
    nl = 0
    for node in range(n):
        if left[node] < 0:
            leaf_nodes[nl] = node
            nl += 1
    leaf_nodes = leaf_nodes[:nl][np.argsort(start[leaf_nodes[:nl]])]  # in position order
    first = np.empty(n, dtype=np.int64)  # per node, its first leaf's rank
    last = np.empty(n, dtype=np.int64)
    for r in range(nl):
        first[leaf_nodes[r]] = r
        last[leaf_nodes[r]] = r
    for node in range(n - 1, -1, -1):
        a, b = left[node], right[node]
        if a >= 0:
            first[node] = first[a]
            last[node] = last[b]
    sin_leaf = np.sqrt(np.maximum(0.0, 1.0 - cos_beta * cos_beta))
    for node in range(n):
        if left[node] < 0:
            continue
        cmin = 1.0
        for r in range(first[node], last[node] + 1):
            lf = leaf_nodes[r]
            ct = axis[node, 0] * axis[lf, 0] + axis[node, 1] * axis[lf, 1] + axis[node, 2] * axis[lf, 2]
            ct = min(1.0, max(-1.0, ct))
            cb = cos_beta[lf]
            if ct <= -cb:  # angle + beta_L >= pi
                cmin = -1.0
                break
            cmin = min(cmin, ct * cb - np.sqrt(1.0 - ct * ct) * sin_leaf[lf])
        cos_beta[node] = max(-1.0, cmin - CONE_MARGIN)
    return power, power_abs, centroid, axis, cos_beta
