"""The grid tree: the cut's light tree over a lat-long map read in place (CONV-CUT, "the grid tree").

For a lat-long map under the box reading (:class:`~domega.environment.readings.MapQuadrature`,
CONV-STREAM) the leaves of the tree are the streamed reference's grid tiles
(:func:`domega.estimator.reference.grid_tiles`: rectangles of at most 64 cells with exact
closed-form cones, :func:`~domega.estimator.reference.grid_cones`), and a leaf refined by the cut
is summed exactly by staging its cells from the map (:func:`domega.estimator.staging.stage_tile`,
the streamed reference's own staging). No per-cell array is formed: the build is

1. one compiled pass over the map, tile by tile (parallel over fixed chunks of tiles, each tile's
   sums in a fixed order): per tile the power sum R Delta omega per channel, its |.| sum, the
   energy moment sum w_k d_k (w_k the luminance of |R^Delta_k|) and the sum of its directions (a
   row with no sign bit set skips the |.| sums, which are then its sums, bit for bit);
2. the split of the tile grid (:func:`_grid_split`, one tile per leaf): a node is a rectangle of
   bands by columns holding whole tiles, cut across its longer side on the sphere near its middle,
   O(1) a node with no sort or selection; 2T - 1 nodes, siblings side by side, each subtree a
   contiguous run of tiles (:data:`SPLIT` = "kd" takes the k-d split of the tile cone axes instead,
   :func:`domega.environment.kd.kd_nodes`, as the tree was first built: 6x the time at 8192x4096,
   and 11-22% more node visits per shading point in the cut, docs/BENCHMARKS.md "Grid tree");
3. statistics, children before their parent, in one pass with step 4 (:func:`_records`, the sums
   on a stack of the tree's depth, no per-node float64 array): sums of the children's; an inner node's axis its normalized mean
   direction; its half-angle, for a node of at most EXACT_TILES tiles, the widest angle(axis,
   axis_L) + beta_L over the tiles L below it, and above that the same over the groups of at most
   EXACT_TILES tiles below it (their cones, which hold their tiles'; O(T) per level of groups);
   the energy centroid the direction of the moment;
4. one record of 64 bytes (16 float32, one cache line, the array aligned to 64 bytes) per node
   (:func:`pack`): centroid 0:3, axis 3:6, cos beta 6, sin beta 7, beta 8, power 9:12, |power|
   12:15, link 15 (the first child, or -(t + 2) for a leaf of tile t; the second child is always
   the first + 1). Rounded to float32 with a stated margin (below), so the cut's bound stays
   rigorous.

The float32 margin (CONV-CUT): the stored axis a32 is within delta = |a - a32/|a32|| (computed per
node) of the float64 axis, so the cone about a32/|a32| of half-angle beta + delta holds the node;
cos and sin of that angle are rounded down and up, beta up, |power| up. The kernel's dot products
with a32 then err by at most |1 - |a32|| + rounding < 2.5e-7 (a32's components are within 2^-24
of a unit vector's), and cos/sin rounding adds 1.2e-7: the cut runs its cone ranges with
:data:`CONE_EPS` = 1e-6 on every cosine (``cap_range`` and ``half_range`` widened by it), and
adds :data:`POWER_EPS` |power| |F_r(x)| to a node's bound for the float32 rounding of its power.

Inner nodes come depth first, siblings side by side (a subtree is a contiguous run of records,
the order ``kd_nodes`` also gives), which keeps the nodes one point's cut visits near each other.
The build is deterministic: the tile pass sums each tile in a fixed order whatever the thread
count, and the split and the records pass are serial.
"""

from __future__ import annotations

import json
import hashlib
import weakref
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

from ..environment import LUMINANCE_WEIGHTS
from ..environment import cache as setup_cache
from ..environment.kd import kd_nodes
from ..environment.readings import MapQuadrature
from ..errors import DomegaError
from .staging import stage_tile

#: cells per tile (the streamed reference's tile, estimator.reference.TILE)
TILE = 64
#: float32 fields per record (64 bytes)
RECORD = 16
#: the slack on every cosine the cut derives from a record (module docstring)
CONE_EPS = 1e-6
#: the relative rounding of a record's power (float32: 2^-24), doubled
POWER_EPS = 2.0 ** -23
#: shrinks an inner node's cos(beta) (float64 rounding of its cone), as tree.CONE_MARGIN
CONE_MARGIN = 1e-9
#: True: the grid tree always goes through the disk cache (grid_tree); False: only where the map's
#: hash is already known
DISK = False
#: tiles per task of the tile pass
CHUNK = 256
#: an inner node with at most this many tiles gets the cone of its tiles, one above it that of its children
EXACT_TILES = 64
#: "grid": the split of the tile grid (:func:`_grid_split`); "kd": the k-d split of the tile axes
#: (module docstring, step 2)
SPLIT = "grid"
#: the records pass walks the subtrees this many levels below the root in parallel (up to 2^depth)
SPLIT_DEPTH = 2
#: the most nodes whose indices a float32 link holds exactly
MOST_NODES = 1 << 24


@dataclass(frozen=True, eq=False)
class GridTree:
    """The cut's light tree over the grid tiles of a lat-long map (module docstring); node 0 is the root.

    ``packed`` (N, 16) float32, one 64-byte record per node; ``start``/``end`` (N,) int64 a node's
    cells as positions in tree order (the tiles in leaf order, each tile's cells row by row, as
    staged); ``tile_order`` (T,) the tile at each leaf rank; ``grid`` the map's staging arguments
    (``estimator.reference.streamed`` less the tile cones), ``tiles`` the grid tiles (T, 4).
    """

    packed: np.ndarray
    start: np.ndarray
    end: np.ndarray
    tile_order: np.ndarray
    tiles: np.ndarray
    grid: tuple
    model: str = "box"
    source: str = ""
    leaf: int = TILE  # the most cells a leaf holds (the cut counts a leaf's cells as evaluations)

    @property
    def size(self) -> int:
        return len(self.start)

    @property
    def cells(self) -> int:
        return int(self.end[0])

    @property
    def count(self) -> np.ndarray:
        return self.end - self.start

    @property
    def link(self) -> np.ndarray:
        """(N,) int64: the first child, or -(t + 2) for a leaf of tile t."""
        return self.packed[:, 15].astype(np.int64)

    @property
    def left(self) -> np.ndarray:
        lk = self.link
        return np.where(lk >= 0, lk, -1)

    @property
    def right(self) -> np.ndarray:
        lk = self.link
        return np.where(lk >= 0, lk + 1, -1)

    @property
    def is_leaf(self) -> np.ndarray:
        return self.link < 0

    @property
    def leaf_tile(self) -> np.ndarray:
        """(N,) the tile of each leaf, -1 for an inner node."""
        lk = self.link
        return np.where(lk < 0, -lk - 2, -1)

    @property
    def centroid(self) -> np.ndarray:
        return self.packed[:, 0:3].astype(np.float64)

    @property
    def axis(self) -> np.ndarray:
        return self.packed[:, 3:6].astype(np.float64)

    @property
    def cos_beta(self) -> np.ndarray:
        return self.packed[:, 6].astype(np.float64)

    @property
    def power(self) -> np.ndarray:
        return self.packed[:, 9:12].astype(np.float64)

    @property
    def power_abs(self) -> np.ndarray:
        return self.packed[:, 12:15].astype(np.float64)

    @property
    def luminance(self) -> np.ndarray:
        return self.power @ LUMINANCE_WEIGHTS

    @cached_property
    def directions(self) -> np.ndarray:
        """(K, 3) the cells' directions in tree order, staged from the map (formed on first use:
        48 bytes per cell with :attr:`irradiance`; the cut never asks, the cut with visibility does)."""
        return self._staged()[0]

    @cached_property
    def irradiance(self) -> np.ndarray:
        """(K, 3) their R^Delta in tree order, likewise."""
        return self._staged()[1]

    def _staged(self):
        got = self.__dict__.get("_staged_arrays")
        if got is None:
            d = np.empty((self.cells, 3))
            e = np.empty((self.cells, 3))
            leaf_pos = np.concatenate([[0], np.cumsum(np.prod(self.tiles[self.tile_order][:, [1, 3]], axis=1))])
            _stage_all(*self.grid, self.tiles, self.tile_order, leaf_pos.astype(np.int64), d, e)
            d.setflags(write=False)
            e.setflags(write=False)
            got = (d, e)
            object.__setattr__(self, "_staged_arrays", got)
        return got


def grid_tree(quad: MapQuadrature) -> GridTree:
    """The grid tree of ``quad`` (module docstring), shared by every cut on it in this process (and
    by another MapQuadrature of the same content while the tree lives).

    On disk (the set-up cache, :mod:`domega.environment.cache`, kind ``gridtree``), keyed by the
    map's content hash (``EnvironmentMap.radiance_hash``), its storage type, its partition, its
    ``to_world`` (yaw; the negative policy is in the radiance), the reading and this builder's code;
    an entry that fails its checks (the cache's checksum, then the shapes here) is rebuilt. The disk
    is used where the key is free, i.e. the map's hash is already known (``lights`` computes it), or
    with :data:`DISK`: the key hashes the map in float64 (1.0 CPU-s at 8192x4096), more than the
    build itself (docs/BENCHMARKS.md, "Grid tree"), so a fresh key would only slow the cut down.
    """
    if not isinstance(quad, MapQuadrature):
        raise DomegaError(f"a grid tree needs a lat-long map under the box reading, got {quad!r}")
    tree = _trees.get(quad)
    if tree is not None:
        return tree
    from .reference import streamed

    g = streamed(quad, TILE)
    grid, tiles, tile_axis, tile_sin = (readonly(g[0]),) + g[1:9], g[9], g[10], g[11]
    if 2 * len(tiles) - 1 > MOST_NODES:
        raise DomegaError(f"a grid tree holds at most {MOST_NODES} nodes; this map has {len(tiles)} tiles")
    if setup_cache.uses_disk(quad) and (DISK or "radiance_hash" in quad.env.__dict__):
        memo = _key(quad)
        tree = _by_key.get(memo)
        if tree is None:
            a = setup_cache.load("gridtree", memo, _STORED)
            tree = _from_arrays(a, quad, grid, tiles) if a is not None else None
            if tree is None:
                tree = build(quad, grid, tiles, tile_axis, tile_sin)
                setup_cache.store("gridtree", memo, {"packed": tree.packed, "start": _small(tree.start),
                                                     "end": _small(tree.end), "tile_order": _small(tree.tile_order)})
            _by_key[memo] = tree
    else:
        tree = build(quad, grid, tiles, tile_axis, tile_sin)
    _trees[quad] = tree
    return tree


_STORED = ("packed", "start", "end", "tile_order")
_trees: "weakref.WeakKeyDictionary[MapQuadrature, GridTree]" = weakref.WeakKeyDictionary()
_by_key: "weakref.WeakValueDictionary[str, GridTree]" = weakref.WeakValueDictionary()


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` as a read-only view (the same memory): a map's pixels are read-only when loaded from a
    file and may be writable when made in memory; one array type, so the kernels compile once (the
    cut passes every input array through it too)."""
    if not a.flags.writeable:
        return a
    v = a.view()
    v.setflags(write=False)
    return v


def _built_by() -> tuple[str, ...]:
    from . import reference
    from ..environment import kd
    from . import staging

    return (__file__, reference.__file__, kd.__file__, staging.__file__)


def _key(quad: MapQuadrature) -> str:
    """The disk-cache key: the map's content, reading, frame and layout, and the code of every module
    whose formulas a stored tree holds (this one; the tiles and cones of ``reference.grid_tiles`` and
    ``grid_cones``; the k-d split of ``kd``; the staging), so a change to any of them rebuilds it."""
    env = quad.env
    text = json.dumps({"format": setup_cache.FORMAT, "kind": "gridtree", "radiance": env.radiance_hash,
                       "dtype": env.radiance.dtype.str, "partition": quad.source, "model": quad.model,
                       "to_world": np.asarray(env.to_world, dtype=np.float64).tobytes().hex(), "tile": TILE,
                       "record": RECORD, "eps": CONE_EPS, "split": SPLIT, "code": [setup_cache.code_digest(f) for f in _built_by()]}, sort_keys=True)
    return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


def _small(a):
    return a.astype(np.int32) if len(a) and int(a.max()) < 2**31 else a


def _from_arrays(a: dict, quad, grid, tiles) -> GridTree | None:
    t = len(tiles)
    n = 2 * t - 1
    if (a["packed"].shape != (n, RECORD) or a["packed"].dtype != np.float32 or a["start"].shape != (n,)
            or a["end"].shape != (n,) or a["tile_order"].shape != (t,)):
        return None
    start, end = a["start"].astype(np.int64), a["end"].astype(np.int64)
    if int(end[0]) != quad.size or int(start[0]) != 0:
        return None
    packed = _aligned(n)
    packed[:] = a["packed"]
    return _tree(packed, start, end, a["tile_order"].astype(np.int64), tiles, grid, quad)


def _tree(packed, start, end, tile_order, tiles, grid, quad) -> GridTree:
    for x in (packed, start, end, tile_order):
        x.setflags(write=False)
    return GridTree(packed, start, end, tile_order, tiles, grid, model=quad.model, source=quad.source)


def _aligned(n: int) -> np.ndarray:
    """An (n, 16) float32 array whose records start on 64-byte boundaries (one cache line each)."""
    buf = np.empty(n * RECORD + RECORD, dtype=np.float32)
    off = (-buf.ctypes.data % 64) // 4
    return buf[off:off + n * RECORD].reshape(n, RECORD)


def build(quad, grid, tiles, tile_axis, tile_sin) -> GridTree:
    """The grid tree from the map's staging arguments and its tiles and cones (no cache)."""
    stats = _tile_pass(*grid, tiles, LUMINANCE_WEIGHTS.copy(), CHUNK, _sign_bits(grid[0]))
    if SPLIT == "grid":
        order, start, end, left = _grid_split(grid[1], grid[0].shape[0] // grid[1], tiles)
    else:
        order, start, end, left, right, _ = kd_nodes(np.ascontiguousarray(tile_axis), 1, False)
    packed = _aligned(len(start))
    cell_start, cell_end = _records(packed, order, start, end, left, stats, tile_axis, tile_sin, tiles)
    return _tree(packed, cell_start, cell_end, order, tiles, grid, quad)


def _sign_bits(radiance: np.ndarray) -> np.ndarray:
    """The map's pixels as signed integers of their width (the same memory; the sign bit is the
    float's), for the tile pass's test of a row with no negative value; (0, 3) where the dtype has none."""
    kind = {np.dtype(np.float32): np.int32, np.dtype(np.float64): np.int64}.get(radiance.dtype)
    if kind is None or radiance.ndim != 2 or not radiance.flags.c_contiguous:
        return np.zeros((0, 3), dtype=np.int32)
    return radiance.view(kind)


def pack(out, power, power_abs, centroid, axis, cos_beta, link) -> None:
    """Round the float64 node statistics into float32 records ``out`` (N, 16) with the margins of
    the module docstring: the cone about the stored axis holds the node's, |power| rounded up."""
    _pack(out, power, power_abs, centroid, axis, cos_beta, np.ascontiguousarray(link, dtype=np.int64))
    if not np.array_equal(out[:, 15].astype(np.int64), link):
        raise DomegaError("a grid tree's links must fit a float32 exactly")


@intrinsic
def _bits(typingctx, f):
    """The bits of a float32 as an int32 (a bit cast)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))
    return types.int32(types.float32), codegen


@intrinsic
def _float(typingctx, b):
    """The float32 of the bits b (int32)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.FloatType())
    return types.float32(types.int32), codegen


@intrinsic
def _sign_word(typingctx, x):
    """The bits of a float32 or float64 as an int64 whose sign is the float's sign bit (a bit cast,
    widened with its sign): the tile pass's test for a negative value on the value it has read."""
    if x == types.float32:
        def codegen32(context, builder, signature, args):
            return builder.sext(builder.bitcast(args[0], ir.IntType(32)), ir.IntType(64))
        return types.int64(types.float32), codegen32
    if x == types.float64:
        def codegen64(context, builder, signature, args):
            return builder.bitcast(args[0], ir.IntType(64))
        return types.int64(types.float64), codegen64
    return None


@njit(inline="always", cache=True)
def _down(x):
    # the largest float32 <= x: np.nextafter(f, -inf) of its nearest f where f > x, taken on the bits
    # (float32 order is the sign-magnitude order of the bits; from a zero the least negative subnormal),
    # without branches (a mispredicted branch per field cost more than the rest of a record)
    f = np.float32(x)
    b = _bits(f)
    nb = np.int32(-2147483647) if (b & 0x7FFFFFFF) == 0 else (b - np.int32(1) if b > 0 else b + np.int32(1))
    return _float(nb) if np.float64(f) > x else f


@njit(inline="always", cache=True)
def _up(x):
    # the smallest float32 >= x, likewise
    f = np.float32(x)
    b = _bits(f)
    nb = np.int32(1) if (b & 0x7FFFFFFF) == 0 else (b + np.int32(1) if b >= 0 else b - np.int32(1))
    return _float(nb) if np.float64(f) < x else f


@njit(inline="always", cache=True)
def _record(out, i, p0, p1, p2, q0, q1, q2, c0, c1, c2, x0, x1, x2, cos_beta, link):
    # node i's record from its float64 statistics (power p, |power| q, centroid c, axis x), the margins
    # of the module docstring
    half = 0.5 * np.pi
    a0, a1, a2 = np.float32(x0), np.float32(x1), np.float32(x2)
    h0, h1, h2 = np.float64(a0), np.float64(a1), np.float64(a2)
    ln = np.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
    e0, e1, e2 = x0 - h0 / ln, x1 - h1 / ln, x2 - h2 / ln
    delta = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) * 1.001 + 1e-12  # the angle to the stored axis, from the chord
    cb = min(1.0, max(-1.0, cos_beta))
    sb = np.sqrt(max(0.0, 1.0 - cb * cb))
    beta = np.arccos(cb) + delta
    out[i, 0], out[i, 1], out[i, 2] = np.float32(c0), np.float32(c1), np.float32(c2)
    out[i, 3], out[i, 4], out[i, 5] = a0, a1, a2
    if beta >= half or cb <= 0.0:
        out[i, 6] = -1.0
        out[i, 7] = 1.0
    else:
        # cos(beta + delta) >= cb (1 - delta^2 / 2) - sb delta, sin(beta + delta) <= sb + cb delta
        out[i, 6] = _down(cb * (1.0 - 0.5 * delta * delta) - sb * delta - 1e-16)
        out[i, 7] = _up(min(1.0, sb + cb * delta + 1e-16))
    out[i, 8] = _up(min(beta, np.pi))
    out[i, 9], out[i, 10], out[i, 11] = np.float32(p0), np.float32(p1), np.float32(p2)
    out[i, 12], out[i, 13], out[i, 14] = _up(q0), _up(q1), _up(q2)
    out[i, 15] = np.float32(link)


@njit(cache=True)
def _pack(out, power, power_abs, centroid, axis, cos_beta, link):
    for i in range(out.shape[0]):
        _record(out, i, power[i, 0], power[i, 1], power[i, 2], power_abs[i, 0], power_abs[i, 1], power_abs[i, 2],
                centroid[i, 0], centroid[i, 1], centroid[i, 2], axis[i, 0], axis[i, 1], axis[i, 2], cos_beta[i],
                link[i])


# ---- kernels ------------------------------------------------------------------------------


@njit(parallel=True, cache=True)
def _tile_pass(radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles, wl, chunk, bits):
    """Per tile the sums of :func:`_tile_sums` (T, 13), in parallel over fixed chunks of tiles."""
    nt = tiles.shape[0]
    stats = np.empty((nt, 13))
    for c in prange((nt + chunk - 1) // chunk):
        for t in range(c * chunk, min(nt, (c + 1) * chunk)):
            _tile_sums(radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles, wl, t, stats, t, bits)
    return stats


@njit(inline="always", cache=True)
def _row_abs(radiance, base, nc, sp, cp, i0, wl):
    # one row of a tile with |.|: the sums of R, |R|, lum|R|, lum|R| sp_i and lum|R| cp_i, in column order
    r0 = r1 = r2 = q0 = q1 = q2 = lum = ls = lc = 0.0
    for b in range(nc):
        x0 = np.float64(radiance[base + b, 0])
        x1 = np.float64(radiance[base + b, 1])
        x2 = np.float64(radiance[base + b, 2])
        u = wl[0] * abs(x0) + wl[1] * abs(x1) + wl[2] * abs(x2)
        r0 += x0
        r1 += x1
        r2 += x2
        q0 += abs(x0)
        q1 += abs(x1)
        q2 += abs(x2)
        lum += u
        ls += u * sp[i0 + b]
        lc += u * cp[i0 + b]
    return r0, r1, r2, q0, q1, q2, lum, ls, lc


@njit(inline="always", cache=True)
def _tile_sums(radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles, wl, t, out, row, bits):
    """Tile t's sums into out[row]: power 0:3, |power| 3:6, energy moment 6:9, direction sum 9:12, weight sum 12.

    The sums over the tile's cells of R^Delta_k = R_k dw_j, its |.|, w_k d_k (w_k = dw_j lum|R_k|)
    and d_k, with d_k = rot (st_j sp_i, ct_j, -st_j cp_i) (the staged direction,
    :func:`~domega.estimator.staging.stage_tile`), factored row by row: each row's sums of R, |R|,
    lum|R|, lum|R| sp_i and lum|R| cp_i times its own constants, and the rotation applied once per
    tile. One read of each cell's three floats, no per-cell store; each tile's sums in a fixed order,
    so any thread count gives the same bits. Two rows are summed side by side (their sums are
    independent chains, each in column order, folded into the tile's in row order: the bits of one
    row at a time, with twice the work in flight).
    """
    j0, nr, i0, nc = tiles[t, 0], tiles[t, 1], tiles[t, 2], tiles[t, 3]
    fast = bits.shape[0] > 0
    flat = radiance.reshape(-1)
    w0, w1, w2 = wl[0], wl[1], wl[2]
    ssp = 0.0
    scp = 0.0
    for b in range(nc):
        ssp += sp[i0 + b]
        scp += cp[i0 + b]
    p0 = p1 = p2 = a0 = a1 = a2 = m0 = m1 = m2 = d0 = d1 = d2 = ws = 0.0
    for a in range(0, nr, 2):
        two = a + 1 < nr
        j = j0 + a
        base = j * width + i0
        base2 = base + width if two else base
        r0 = r1 = r2 = lum = ls = lc = 0.0
        s0 = s1 = s2 = lum2 = ls2 = lc2 = 0.0
        neg = 0
        neg2 = 0
        if fast:  # no |.|: with no sign bit set in the row, |x| is x and the |.| sums are the sums, bit for bit
            # unsigned positions (no index is negative: no wraparound test per load)
            u0, u1, c0 = np.uint64(3 * base), np.uint64(3 * base2), np.uint64(i0)
            for b in range(np.uint64(nc)):
                e, f, g = u0 + np.uint64(3) * b, u1 + np.uint64(3) * b, c0 + b
                v0, v1, v2 = flat[e], flat[e + np.uint64(1)], flat[e + np.uint64(2)]
                z0, z1, z2 = flat[f], flat[f + np.uint64(1)], flat[f + np.uint64(2)]
                neg |= _sign_word(v0) | _sign_word(v1) | _sign_word(v2)  # the sign bits of the values read
                neg2 |= _sign_word(z0) | _sign_word(z1) | _sign_word(z2)
                x0, x1, x2 = np.float64(v0), np.float64(v1), np.float64(v2)
                y0, y1, y2 = np.float64(z0), np.float64(z1), np.float64(z2)
                u = w0 * x0 + w1 * x1 + w2 * x2
                v = w0 * y0 + w1 * y1 + w2 * y2
                r0 += x0
                r1 += x1
                r2 += x2
                s0 += y0
                s1 += y1
                s2 += y2
                lum += u
                lum2 += v
                spb, cpb = sp[g], cp[g]
                ls += u * spb
                lc += u * cpb
                ls2 += v * spb
                lc2 += v * cpb
            q0, q1, q2 = r0, r1, r2
            g0, g1, g2 = s0, s1, s2
        if not fast or neg < 0:  # a sign bit set (or no bits to look at): the row again, with |.|
            r0, r1, r2, q0, q1, q2, lum, ls, lc = _row_abs(radiance, base, nc, sp, cp, i0, wl)
        if two and (not fast or neg2 < 0):
            s0, s1, s2, g0, g1, g2, lum2, ls2, lc2 = _row_abs(radiance, base2, nc, sp, cp, i0, wl)
        for k in range(2 if two else 1):  # the rows' sums into the tile's, in row order
            if k == 1:
                j = j0 + a + 1
                r0, r1, r2, q0, q1, q2, lum, ls, lc = s0, s1, s2, g0, g1, g2, lum2, ls2, lc2
            wj, sj, cj = row_sa[j], st[j], ct[j]
            p0 += wj * r0
            p1 += wj * r1
            p2 += wj * r2
            a0 += wj * q0
            a1 += wj * q1
            a2 += wj * q2
            ws += wj * lum
            m0 += wj * sj * ls
            m1 += wj * cj * lum
            m2 -= wj * sj * lc
            d0 += sj * ssp
            d1 += nc * cj
            d2 -= sj * scp
    if turned:
        m0, m1, m2 = (rot[0, 0] * m0 + rot[0, 1] * m1 + rot[0, 2] * m2, rot[1, 0] * m0 + rot[1, 1] * m1
                      + rot[1, 2] * m2, rot[2, 0] * m0 + rot[2, 1] * m1 + rot[2, 2] * m2)
        d0, d1, d2 = (rot[0, 0] * d0 + rot[0, 1] * d1 + rot[0, 2] * d2, rot[1, 0] * d0 + rot[1, 1] * d1
                      + rot[1, 2] * d2, rot[2, 0] * d0 + rot[2, 1] * d1 + rot[2, 2] * d2)
    out[row, 0], out[row, 1], out[row, 2], out[row, 3], out[row, 4], out[row, 5] = p0, p1, p2, a0, a1, a2
    out[row, 6], out[row, 7], out[row, 8], out[row, 9], out[row, 10], out[row, 11] = m0, m1, m2, d0, d1, d2
    out[row, 12] = ws


@njit(inline="always", cache=True)
def _among(node, stops):
    for q in range(stops.shape[0]):
        if stops[q] == node:
            return True
    return False


@njit(cache=True)
def _walk(root, stops, stop_sums, result, out, order, start, end, left, stats, cones, pos, g_axis, g_cos, g_end,
          cell_start, cell_end):
    """The records of the subtree of ``root``, children first (:func:`_records`), but for the subtrees
    of the nodes ``stops``, taken as done, their sums ``stop_sums``; the root's sums into ``result``."""
    n = start.shape[0]
    # stacks as deep as the tree could be (n): only the entries the depth reaches are ever touched
    nodes = np.empty(n + 1, dtype=np.int64)
    state = np.empty(n + 1, dtype=np.int64)
    sums = np.empty((n + 1, 13))
    vt = 0
    nodes[0], state[0] = root, 0
    top = 1
    while top > 0:
        node = nodes[top - 1]
        a = left[node]
        if a >= 0 and state[top - 1] < 2 and not _among(node, stops):
            nodes[top], state[top] = a + state[top - 1], 0
            state[top - 1] += 1
            top += 1
            continue
        top -= 1
        k = -1
        for q in range(stops.shape[0]):
            if stops[q] == node:
                k = q
        if k >= 0:  # a subtree walked before: its sums as that walk left them
            for c in range(13):
                sums[vt, c] = stop_sums[k, c]
            vt += 1
            continue
        size = end[node] - start[node]
        cell_start[node], cell_end[node] = pos[start[node]], pos[end[node]]
        if a < 0:
            r = start[node]
            t = order[r]
            for c in range(13):
                sums[vt, c] = stats[t, c]
            vt += 1
            x0, x1, x2 = cones[r, 0], cones[r, 1], cones[r, 2]
            cb = cones[r, 3]  # the tile's closed-form cone (grid_cones), its margin included
            link = -(t + 2)
        else:
            vt -= 1  # the second child's sums on top, the first's below: their sum replaces them
            for c in range(13):
                sums[vt - 1, c] = sums[vt - 1, c] + sums[vt, c]
            ln = np.sqrt(sums[vt - 1, 9] ** 2 + sums[vt - 1, 10] ** 2 + sums[vt - 1, 11] ** 2)
            if ln > 1e-12:
                x0, x1, x2 = sums[vt - 1, 9] / ln, sums[vt - 1, 10] / ln, sums[vt - 1, 11] / ln
            else:
                x0, x1, x2 = 1.0, 0.0, 0.0
            cmin = 1.0
            if size <= EXACT_TILES:
                for r in range(start[node], end[node]):
                    cmin = min(cmin, _outer_cos3(x0, x1, x2, cones[r, 0], cones[r, 1], cones[r, 2], cones[r, 3],
                                                 cones[r, 4]))
            else:
                r = start[node]
                while r < end[node]:
                    cm = g_cos[r]
                    cmin = min(cmin, _outer_cos3(x0, x1, x2, g_axis[r, 0], g_axis[r, 1], g_axis[r, 2], cm,
                                                 np.sqrt(max(0.0, 1.0 - cm * cm))))
                    r = g_end[r]
            cb = max(-1.0, cmin - CONE_MARGIN)
            link = a
        if size <= EXACT_TILES:
            r = start[node]
            g_axis[r, 0], g_axis[r, 1], g_axis[r, 2] = x0, x1, x2
            g_cos[r] = cb
            g_end[r] = end[node]
        v = vt - 1
        lm = np.sqrt(sums[v, 6] ** 2 + sums[v, 7] ** 2 + sums[v, 8] ** 2)
        if lm > 1e-12 * sums[v, 12] and lm > 0.0:
            c0, c1, c2 = sums[v, 6] / lm, sums[v, 7] / lm, sums[v, 8] / lm
        else:
            c0, c1, c2 = x0, x1, x2
        _record(out, node, sums[v, 0], sums[v, 1], sums[v, 2], sums[v, 3], sums[v, 4], sums[v, 5],
                c0, c1, c2, x0, x1, x2, cb, link)
    for c in range(13):
        result[c] = sums[0, c]


@njit(parallel=True, cache=True)
def _records(out, order, start, end, left, stats, tile_axis, tile_sin, tiles):
    """The records ``out`` of every node (module docstring, steps 3 and 4) in one pass, children
    before their parent.

    A node's sums are its children's (a leaf's its tile's), its axis and centroid follow, then its
    cone (of its tiles where it has at most EXACT_TILES of them, else of its groups': the largest
    nodes of at most EXACT_TILES tiles below it, each kept at its first leaf rank, where of the
    nodes starting there the largest is finished last) and its record. The nodes are taken depth first, children first, so the
    sums wait on a stack of the tree's depth and no per-node float64 array is formed (they cost
    more in page faults than in arithmetic); the operations and their order are those of a pass per
    step (tests/test_cut_grid.py checks: the same bits). The subtrees of the nodes SPLIT_DEPTH levels
    down are walked in parallel, then the nodes above them: each node's record is a function of its
    subtree alone, so any thread count gives the same bits. Returns the nodes' cells as positions in
    tree order, (start, end).
    """
    n = start.shape[0]
    nt = order.shape[0]
    # per leaf rank (so the scans below read in sequence): the tile's axis, the cosine of its cone and
    # the sine as the inner cones take it (from that cosine), and its first cell in tree order
    cones = np.empty((nt, 5))
    pos = np.empty(nt + 1, dtype=np.int64)
    pos[0] = 0
    for r in range(nt):
        t = order[r]
        s = tile_sin[t]
        c = np.sqrt(max(0.0, 1.0 - s * s)) if s <= 1.0 else -1.0
        cones[r, 0], cones[r, 1], cones[r, 2] = tile_axis[t, 0], tile_axis[t, 1], tile_axis[t, 2]
        cones[r, 3], cones[r, 4] = c, np.sqrt(max(0.0, 1.0 - c * c))
        pos[r + 1] = pos[r] + np.int64(tiles[t, 1]) * np.int64(tiles[t, 3])
    cell_start = np.empty(n, dtype=np.int64)
    cell_end = np.empty(n, dtype=np.int64)
    g_axis = np.empty((nt, 3))  # per leaf rank: the last node of at most EXACT_TILES tiles starting there
    g_cos = np.empty(nt)
    g_end = np.empty(nt, dtype=np.int64)
    frontier = np.zeros(1, dtype=np.int64)  # the roots of the subtrees walked in parallel
    for _ in range(SPLIT_DEPTH):
        grown = np.empty(2 * frontier.shape[0], dtype=np.int64)
        m = 0
        for q in range(frontier.shape[0]):
            f = frontier[q]
            if left[f] >= 0:
                grown[m], grown[m + 1] = left[f], left[f] + 1
                m += 2
            else:
                grown[m] = f
                m += 1
        frontier = grown[:m].copy()
    none = np.zeros(0, dtype=np.int64)
    below = np.empty((frontier.shape[0], 13))
    if frontier.shape[0] > 1:
        for q in prange(frontier.shape[0]):
            _walk(frontier[q], none, below, below[q], out, order, start, end, left, stats, cones, pos, g_axis, g_cos,
                  g_end, cell_start, cell_end)
        _walk(0, frontier, below, np.empty(13), out, order, start, end, left, stats, cones, pos, g_axis, g_cos, g_end,
              cell_start, cell_end)
    else:
        _walk(0, none, below, np.empty(13), out, order, start, end, left, stats, cones, pos, g_axis, g_cos, g_end,
              cell_start, cell_end)
    return cell_start, cell_end


@njit(inline="always", cache=True)
def _outer_cos3(x0, x1, x2, bx, by, bz, cb, sb):
    # cos(angle(x, b) + beta_b), -1 where that reaches pi (as _outer_cos)
    ct = min(1.0, max(-1.0, x0 * bx + x1 * by + x2 * bz))
    if ct <= -cb:
        return -1.0
    return ct * cb - np.sqrt(1.0 - ct * ct) * sb


@njit(cache=True)
def _grid_split(width, height, tiles):
    """The split of the tile grid (module docstring, step 2): (order, start, end, left), as
    :func:`~domega.environment.kd.kd_nodes` returns them (depth first, the first child first,
    siblings side by side, node 0 the root).

    A node is a rectangle of the grid, bands b0:b1 of tiles by cell columns c0:c1, where c0 and c1
    (unless c1 = W) are multiples of every run (a tile's columns) of its bands, so it holds whole
    tiles: ceil(c1 / run) - c0 / run of each band (c1 = W) or (c1 - c0) / run. It is cut across its
    longer side on the sphere, (c1 - c0) 2 pi / W times the largest sin(theta) of its rows against
    its rows pi / H: the columns at the multiple of its widest run nearest the middle (where one is
    inside), else the bands at the band boundary nearest its middle row. O(1) per node but the
    scans of its bands (O(bands x depth) in all): no sort, no selection.
    """
    nt = tiles.shape[0]
    nb = 0
    for t in range(nt):
        if t == 0 or tiles[t, 0] != tiles[t - 1, 0]:
            nb += 1
    first = np.empty(nb + 1, dtype=np.int64)  # per band: its first tile, first row, run
    row0 = np.empty(nb + 1, dtype=np.int64)
    run = np.empty(nb, dtype=np.int64)
    b = 0
    for t in range(nt):
        if t == 0 or tiles[t, 0] != tiles[t - 1, 0]:
            first[b], row0[b], run[b] = t, tiles[t, 0], tiles[t, 3]
            b += 1
    first[nb], row0[nb] = nt, height
    n = 2 * nt - 1
    order = np.empty(nt, dtype=np.int64)
    start = np.empty(n, dtype=np.int64)
    end = np.empty(n, dtype=np.int64)
    left = np.full(n, -1, dtype=np.int64)
    stack = np.empty((n + 1, 5), dtype=np.int64)  # node, its bands b0:b1 and columns c0:c1 (the depth's entries touched)
    dt, dp = np.pi / height, 2.0 * np.pi / width
    start[0], end[0] = 0, nt
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4] = 0, 0, nb, 0, width
    nodes = 1
    top = 1
    while top > 0:
        top -= 1
        node, b0, b1, c0, c1 = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4]
        if end[node] - start[node] == 1:
            order[start[node]] = first[b0] + c0 // run[b0]
            continue
        wide = 0
        for b in range(b0, b1):
            wide = max(wide, run[b])
        m = -1  # a column cut: a multiple of the widest run strictly inside, nearest the middle
        if c0 + wide < c1:
            m = ((c0 + c1) // 2 + wide // 2) // wide * wide
            m = min(max(m, c0 + wide), (c1 - 1) // wide * wide)
        ja, jb = row0[b0], row0[b1]
        smax = 1.0 if ja * 2 <= height <= jb * 2 else max(np.sin(ja * dt), np.sin(jb * dt))
        if m > 0 and (b1 - b0 == 1 or (c1 - c0) * dp * smax >= (jb - ja) * dt):
            ra0, ra1, ra2, ra3 = b0, b1, c0, m
            rb0, rb1, rb2, rb3 = b0, b1, m, c1
        else:
            bm = b0 + 1  # the band boundary nearest the middle row (the first on a tie)
            for b in range(b0 + 2, b1):
                if abs(2 * row0[b] - ja - jb) < abs(2 * row0[bm] - ja - jb):
                    bm = b
            ra0, ra1, ra2, ra3 = b0, bm, c0, c1
            rb0, rb1, rb2, rb3 = bm, b1, c0, c1
        count = 0
        for b in range(ra0, ra1):
            count += ((ra3 + run[b] - 1) // run[b] if ra3 == width else ra3 // run[b]) - ra2 // run[b]
        a = nodes
        nodes += 2
        start[a], end[a], start[a + 1], end[a + 1] = start[node], start[node] + count, start[node] + count, end[node]
        left[node] = a
        # the second part popped second: the first is laid out first
        stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4] = a + 1, rb0, rb1, rb2, rb3
        stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2], stack[top + 1, 3], stack[top + 1, 4] = a, ra0, ra1, ra2, ra3
        top += 2
    return order, start, end, left


@njit(cache=True)
def _stage_all(radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles, tile_order, leaf_pos, d, e):
    x = np.empty(TILE)
    y = np.empty(TILE)
    z = np.empty(TILE)
    er = np.empty(TILE)
    eg = np.empty(TILE)
    eb = np.empty(TILE)
    for r in range(tile_order.shape[0]):
        t = tile_order[r]
        stage_tile(radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles[t, 0], tiles[t, 1], tiles[t, 2],
                   tiles[t, 3], x, y, z, er, eg, eb)
        p0 = leaf_pos[r]
        for q in range(leaf_pos[r + 1] - p0):
            d[p0 + q, 0] = x[q]
            d[p0 + q, 1] = y[q]
            d[p0 + q, 2] = z[q]
            e[p0 + q, 0] = er[q]
            e[p0 + q, 1] = eg[q]
            e[p0 + q, 2] = eb[q]
