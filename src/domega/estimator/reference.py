"""The reference estimator: the seed's full sum I = R^Delta F_r^T over every quadrature point.

Ben-Artzi 2005, Eqs. 7-12: I(x, w_o, n) = sum_k R(omega_k) F_r(w_o, omega_k, n) Delta omega_k,
evaluated for every shading point with R^Delta taken from a :class:`~domega.environment.Quadrature`
(the box or bilinear reading of a map). Memory is O(P + K): no P x K matrix is formed. The sum
runs in a multi-core Numba kernel (``templates/reference.py``, ``reference_sum``), one thread per block of
16 shading points, which share each pass over the map (a tile is read once per block, so the per-pair cost
does not grow once the map outgrows the caches); each point's sum runs in a fixed order, its tile sums
accumulated in float64, so results are deterministic and independent of the thread count.

The cells are summed in tiles of ``TILE`` spatially compact cells, each with a bounding cone: the
grid's own tiles where the cells lie on a grid (:mod:`domega.environment.tiling`, CONV-TILING: cube
faces, HEALPix NESTED, a lat-long map's sub-cells; O(K)), else :func:`tile_order`, a k-d split of
their directions (kept on disk across processes,
:mod:`domega.environment.cache`); a tile wholly below a point's horizon is
skipped, exactly, since every lobe is zero there.

A lat-long map under the box reading (a :class:`~domega.environment.readings.MapQuadrature`) is
summed in place instead (docs/conventions.md, CONV-STREAM): its tiles are rectangles of the grid
(:func:`grid_tiles`) with closed-form cones (:func:`grid_cones`), and the kernel (``stream_sum``)
stages each tile's directions and R^Delta from the map's pixels and O(H + W) tables once per block of
points, so the reading costs no per-cell array, no tiling and no set-up cache entry. The bilinear
reading of a lat-long map (a :class:`~domega.environment.readings.BilinearQuadrature`) is summed
in place the same way (``stream_sum_bilinear``): its sub-cells form a lat-long grid of their own,
tiled and coned as above, each sub-cell's R^Delta staged from four pixels with the reading's own
weights (``environment.bilinear.bilinear_value``). F_r is evaluated in float64 by default (the
ground truth, equal to a brute-force twin to 1e-12) or, with ``precision="float32"``, in float32
at twice the SIMD width (relative difference about 3e-6, see docs/BENCHMARKS.md).
"""

from __future__ import annotations

import time
import weakref
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..brdf import BRDF
from ..environment import Quadrature
from ..environment import cache as setup_cache
from ..environment.readings import BilinearQuadrature, MapQuadrature
from ..environment.kd import kd_nodes
from ..environment import tiling as grid_tilings
from ..environment.tiling import KD_AFFORDABLE, grid_rule, grid_tiling
from ..environment.tiling import band_rows as _band_rows
from ..environment.tiling import tile_cones_ordered as _tile_cones_ordered
from ..progress import bar as progress_bar
from ..shading import ShadingPoints
from .build import kernels

TILE = 64
face_tile_order = grid_tilings.face_tile_order  # a cube map's face rectangles (its home: environment.tiling)


@dataclass(frozen=True, eq=False)
class Estimate:
    """Outgoing radiance (P, 3) at shading points, with what produced it."""

    radiance: np.ndarray
    estimator: str
    model: str
    brdf: str
    seconds: float
    pairs: int
    precision: str = field(default="float64", kw_only=True)  # the type F_r was evaluated in

    def image(self, points: ShadingPoints) -> np.ndarray:
        return points.to_image(self.radiance)


def tile_cones(directions: np.ndarray, tile: int = TILE) -> tuple[np.ndarray, np.ndarray]:
    """Bounding cones (axis (T, 3), sine of half-angle (T,)) of consecutive tiles of directions.

    A tile whose half-angle reaches pi/2 gets sine 2, which never culls.
    """
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(-1, 3)
    return _tile_cones_ordered(d, np.arange(d.shape[0], dtype=np.int64), int(tile))  # in storage order


def tile_order(directions: np.ndarray, tile: int = TILE) -> np.ndarray:
    """A permutation putting unit directions into spatially compact runs of ``tile``.

    A k-d split (:func:`domega.environment.kd.kd_nodes`, compiled, O(K log K)): each node is cut
    across its widest coordinate extent, at a whole number of tiles (the smallest coordinates
    first, ties by index), so every run of ``tile`` consecutive cells (except the last) is one
    leaf. Compact tiles have narrow bounding cones, so horizon culling skips nearly half the pairs
    (a lat-long map's rows, cut into runs of 64, skip 38% on a sphere; these 47%). Works for any
    partition, and for the sub-cells of a bilinear reading.
    """
    d = np.asarray(directions)
    d = np.ascontiguousarray(d, dtype=d.dtype if d.dtype == np.float32 else np.float64).reshape(-1, 3)
    if len(d) == 0:
        return np.arange(0)
    return kd_nodes(d, int(tile), False)[0]


def storage_dtype(array: np.ndarray, dtype) -> np.dtype:
    """The type the tile-ordered copy of ``array`` is stored in, for F_r evaluated in ``dtype``.

    ``dtype`` itself, except that a float32 input stays float32 for the float64 kernel: the kernel
    widens each element exactly as it reads it, so the sums are those of the float64 values and
    the copy takes half the memory (12 bytes per cell per array, not 24). A float64 input is
    not rounded to float32 for the float64 kernel: that moves the directions by up to 6e-8 and the
    sums by about 1e-7 relative, against the 1e-12 the float64 kernel is held to (its brute-force
    twins, tests/test_reference.py).
    """
    dtype = np.dtype(dtype)
    if dtype == np.float64 and np.asarray(array).dtype == np.float32:
        return np.dtype(np.float32)
    return dtype


def tiled(quad: Quadrature, tile: int = TILE, dtype=np.float64):
    """Quadrature in tile order as 1-D arrays padded to whole tiles (zero R^Delta), and tile cones.

    Directions and R^Delta come in ``dtype`` (the precision F_r is evaluated in), or float32 where
    the quadrature's own arrays are float32 (:func:`storage_dtype`); the cones stay float64 (the
    kernel tests them against the normals as given to it, rounded to ``dtype``; the margin in
    :func:`tile_cones` covers float64 rounding only, so in float32 a cell within about 1e-7 of a
    horizon may be culled, a term of that relative size). One copy of each, written column by
    column from the quadrature's arrays (no (K, 3) temporary).
    """
    m = quad.size
    order, axis, sin = _tiling(quad, tile)
    pad = -(-m // tile) * tile
    d = np.zeros((3, pad), dtype=storage_dtype(quad.directions, dtype))
    d[1, :] = 1.0  # padding: any unit direction; it carries no irradiance
    e = np.zeros((3, pad), dtype=storage_dtype(quad.irradiance, dtype))
    _gather_columns(quad.directions, order, d)  # no (K, 3) temporary in tile order
    _gather_columns(quad.irradiance, order, e)
    return list(d), list(e), axis, sin


@njit(cache=True)
def _gather_columns(src, order, out):
    # out[c, j] = src[order[j], c], rounded to out's type
    for j in range(order.shape[0]):
        for c in range(3):
            out[c, j] = src[order[j], c]


_tilings: "weakref.WeakKeyDictionary[Quadrature, dict]" = weakref.WeakKeyDictionary()


def _tiling(quad: Quadrature, tile: int):
    """(order, cone axes, cone sines) of ``quad``, kept while it lives."""
    per_quad = _tilings.setdefault(quad, {})
    if tile not in per_quad and quad.size == 0:
        per_quad[tile] = (np.arange(0), np.zeros((0, 3)), np.zeros(0))
    if tile not in per_quad:
        a = setup_cache.cached("tiling", quad, lambda: _build_tiling(quad, tile), ("order", "axis", "sin"),
                               tile=int(tile), rule=_tiling_rule(quad, tile),
                               code=setup_cache.code_digest(__file__),
                               grid=setup_cache.code_digest(grid_tilings.__file__))
        nt = -(-quad.size // tile)
        if a["order"].shape != (quad.size,) or a["axis"].shape != (nt, 3) or a["sin"].shape != (nt,):
            a = _build_tiling(quad, tile)  # a verified entry of the wrong shape cannot happen; never trust it
        per_quad[tile] = (a["order"], a["axis"], a["sin"])
    return per_quad[tile]


def _tiling_rule(quad: Quadrature, tile: int = TILE) -> str:
    """The name of the rule :func:`_build_tiling` orders ``quad`` by (part of its set-up cache key,
    :func:`domega.environment.tiling.grid_rule`): a grid tiling where the points are the cells of a
    grid (cube faces, HEALPix NESTED, a lat-long map's sub-cells), else the k-d split or the storage
    order (``kd-widest-or-storage``)."""
    return grid_rule(quad, tile)


def _build_tiling(quad: Quadrature, tile: int) -> dict:
    # A grid's own tiles where the points lie on one (environment.tiling, O(K) compiled passes; the
    # cube faces' rectangles, tests/test_reference_cube_tiles.py), else the k-d order, unless the
    # storage order is more compact. The cones are taken through the order (no permuted (K, 3)
    # copy of the directions); the order is stored as int32 where the cells fit (half the bytes
    # per cell of int64).
    # On a map of at most KD_AFFORDABLE tiles the grid's order is only a candidate beside the two others.
    grid = grid_tiling(quad, tile)
    if grid is not None and quad.size > KD_AFFORDABLE * tile:
        return grid
    best = None
    if grid is not None:
        best = (float(np.arcsin(np.minimum(grid["sin"], 1.0)).mean()), grid["order"], grid["axis"], grid["sin"])
    index = np.int32 if quad.size < 2**31 else np.int64
    for order in (tile_order(quad.directions, tile), None):
        order = np.arange(quad.size, dtype=index) if order is None else order.astype(index, copy=False)
        axis, sin = _tile_cones_ordered(quad.directions, order, int(tile))
        spread = float(np.arcsin(np.minimum(sin, 1.0)).mean())
        if best is None or spread < best[0]:
            best = (spread, order, axis, sin)
    return {"order": best[1], "axis": best[2], "sin": best[3]}


# ---- the streamed reading of a lat-long map (CONV-STREAM) -----------------------------------------

def grid_tiles(width: int, height: int, tile: int = TILE) -> np.ndarray:
    """Rectangles of a W x H lat-long grid, (first row, rows, first column, columns) (T, 4) int32,
    that cover every cell once, in the order the streamed reference sums them.

    Bands of ``rows`` rows from the north pole down, each cut into runs of ``tile // rows``
    columns (the last run of a band, and the last band, may be short). ``rows`` is the smallest
    divisor of ``tile`` (up to sqrt(tile)) whose tile is no wider than it is high on the sphere,
    (tile / rows) sin(theta) 2 pi / W <= rows pi / H at the band's widest row: square tiles of
    sqrt(tile)^2 cells at the equator of a 2:1 map, and toward the poles fewer rows and longer
    runs, so the tiles stay compact, with narrow cones, across the map (at most ``tile`` cells each).
    Compiled, O(H + T) (the same rectangles as the NumPy band loop it replaced, tests/test_grid_build_twins.py).
    """
    width, height, tile = int(width), int(height), int(tile)
    divisors, st = grid_tilings.band_inputs(height, tile)
    return _grid_tiles(width, height, tile, divisors, st)


@njit(cache=True)
def _grid_tiles(width, height, tile, divisors, st):
    # grid_tiles' bands (first row, rows, run), then each band's runs
    bands = np.empty((height, 3), dtype=np.int64)
    nb = 0
    count = 0
    j = 0
    while j < height:
        rows = _band_rows(j, width, height, tile, divisors, st)
        nr, run = min(rows, height - j), min(tile // rows, width)
        bands[nb, 0], bands[nb, 1], bands[nb, 2] = j, nr, run
        nb += 1
        count += -(-width // run)
        j += nr
    out = np.empty((count, 4), dtype=np.int32)
    t = 0
    for b in range(nb):
        run = bands[b, 2]
        for i0 in range(0, width, run):
            out[t, 0], out[t, 1], out[t, 2], out[t, 3] = bands[b, 0], bands[b, 1], i0, min(run, width - i0)
            t += 1
    return out


def grid_cones(width: int, height: int, tiles: np.ndarray, to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding cones (world axis (T, 3), sine of half-angle (T,), 2 for "never cull") of the cell
    centres of lat-long tiles (:func:`grid_tiles`), in closed form (CONV-STREAM).

    For centres at polar angles [ta, tb] and azimuths [pa, pb], the axis is the direction at their
    mid-angles (tm, pm) and, with D = (pb - pa) / 2, a centre's cosine to it is
    sin(tm) sin(t) cos(p - pm) + cos(tm) cos(t) >= g(t) = sin(tm) cos(D) sin(t) + cos(tm) cos(t), a
    sinusoid in t whose minimum over [ta, tb] is at an end, or -|g| where it dips inside. The
    margin (1e-9 on the cosine) covers the rounding of the kernel's directions and dot products,
    as :func:`tile_cones`'s does.
    """
    tiles = np.ascontiguousarray(np.asarray(tiles).reshape(-1, 4), dtype=np.int32)
    return _grid_cones(int(width), int(height), tiles, np.ascontiguousarray(to_world, dtype=np.float64))


@njit(cache=True)
def _grid_cones(width, height, tiles, rot):
    # grid_cones tile by tile (no (T,) temporaries). A tile's polar terms (the sines and cosines of
    # its rows' angles) are those of the tile before it in its band (the same operations on the same
    # inputs, so the same bits): taken once per band, not per tile
    nt = tiles.shape[0]
    axis = np.empty((nt, 3))
    sin = np.empty(nt)
    dt, dp = np.pi / height, 2.0 * np.pi / width
    row, rows = -1, -1
    ta = tb = stm = ctm = sta = cta = stb = ctb = 0.0
    for t in range(nt):
        if tiles[t, 0] != row or tiles[t, 1] != rows:
            row, rows = tiles[t, 0], tiles[t, 1]
            ta = (row + 0.5) * dt
            tb = (row + rows - 0.5) * dt
            tm = 0.5 * (ta + tb)
            stm, ctm = np.sin(tm), np.cos(tm)
            sta, cta, stb, ctb = np.sin(ta), np.cos(ta), np.sin(tb), np.cos(tb)
        pa = (tiles[t, 2] + 0.5) * dp
        pb = (tiles[t, 2] + tiles[t, 3] - 0.5) * dp
        pm, half = 0.5 * (pa + pb), 0.5 * (pb - pa)
        a, b = stm * np.cos(half), ctm
        cmin = min(a * sta + b * cta, a * stb + b * ctb)
        psi = np.arctan2(a, b)  # g(t) = R cos(t - psi): its minimum -R at t = psi +- pi
        if ta <= psi + np.pi <= tb or ta <= psi - np.pi <= tb:
            cmin = -np.sqrt(a * a + b * b)
        lx, ly, lz = stm * np.sin(pm), ctm, -stm * np.cos(pm)
        wx = rot[0, 0] * lx + rot[0, 1] * ly + rot[0, 2] * lz
        wy = rot[1, 0] * lx + rot[1, 1] * ly + rot[1, 2] * lz
        wz = rot[2, 0] * lx + rot[2, 1] * ly + rot[2, 2] * lz
        norm = np.sqrt(wx * wx + wy * wy + wz * wz)
        axis[t, 0], axis[t, 1], axis[t, 2] = wx / norm, wy / norm, wz / norm
        c = min(1.0, max(-1.0, cmin - 1e-9))
        sin[t] = np.sqrt(max(0.0, 1.0 - c * c)) if c > 0.0 else 2.0
    return axis, sin


_grids: "weakref.WeakKeyDictionary[MapQuadrature, dict]" = weakref.WeakKeyDictionary()


def streamed(quad: MapQuadrature, tile: int = TILE) -> tuple:
    """The arguments of the kernels' ``stream_sum`` that describe the map of ``quad``, from
    ``radiance`` to ``tile_sin``: its pixels as they are, O(H + W) direction and solid-angle tables,
    and the O(K / tile) tiles and cones, kept while ``quad`` lives."""
    per = _grids.setdefault(quad, {})
    if tile not in per:
        env = quad.env
        part = env.partition
        st, ct, sp, cp = part.direction_tables()
        rot = np.ascontiguousarray(env.to_world, dtype=np.float64)
        turned = not np.array_equal(rot, np.eye(3))
        tiles = grid_tiles(part.width, part.height, tile)
        axis, sin = grid_cones(part.width, part.height, tiles, rot)
        per[tile] = (env.radiance, np.int64(part.width), st, ct, sp, cp,
                     np.ascontiguousarray(part.row_solid_angles()), rot, turned, tiles, axis, sin)
    return per[tile]


_bilinear_grids: "weakref.WeakKeyDictionary[BilinearQuadrature, dict]" = weakref.WeakKeyDictionary()


def streamed_bilinear(quad: BilinearQuadrature, tile: int = TILE) -> tuple:
    """The arguments of the kernels' ``stream_sum_bilinear`` that describe the bilinear reading
    ``quad``, from ``radiance`` to ``tile_sin``: the map's pixels as they are, the O(sH + sW) sub-row
    and sub-column tables of :mod:`domega.environment.readings` (their directions as sines and
    cosines), and the grid tiles and cones of the sub-cell grid ``quad.grid`` (a lat-long grid
    whose cell centres are the sub-cells' centres: :func:`grid_tiles`, :func:`grid_cones`), kept
    while ``quad`` lives (CONV-STREAM)."""
    per = _bilinear_grids.setdefault(quad, {})
    if tile not in per:
        env = quad.env
        grid = quad.grid
        (node_j, theta, w0, w1), (u_mid, i0, i1, gu, fu), dphi = quad.tables()
        phi = 2.0 * np.pi * u_mid  # the azimuths the materialised reading's directions are formed from
        rot = np.ascontiguousarray(env.to_world, dtype=np.float64)
        turned = not np.array_equal(rot, np.eye(3))
        tiles = grid_tiles(grid.width, grid.height, tile)
        axis, sin = grid_cones(grid.width, grid.height, tiles, rot)
        per[tile] = (np.ascontiguousarray(env.radiance), np.int64(env.partition.width), np.sin(theta), np.cos(theta),
                     np.sin(phi), np.cos(phi), node_j, w0, w1, i0, i1, gu, fu, np.float64(dphi), rot, turned,
                     tiles, axis, sin)
    return per[tile]


def stream_block(points: int, most: int = 256) -> int:
    """Points per block of the streamed sum: ``most`` (the kernels' ``STREAM_BLOCK``), or fewer so
    that each of Numba's threads gets about four blocks, but no fewer than 16. A tile is staged once
    per block; the sums do not depend on the block size."""
    import numba

    return int(max(16, min(most, -(-int(points) // (4 * numba.get_num_threads())))))


def _chunks(n: int, size: int):
    for start in range(0, n, size):
        yield slice(start, min(n, start + size))


def reference(quad: Quadrature, brdf: BRDF, points: ShadingPoints, progress: bool | None = None,
              chunk: int = 4096, precision: str = "float64") -> Estimate:
    """The full weighted sum (seed Eq. 7 / 12) for every shading point.

    ``precision`` is the type F_r is evaluated in, ``"float64"`` (default) or ``"float32"``;
    each point's sum over tiles is float64 either way (in float32 the 64 terms of a tile are
    summed in float32 first).
    """
    k = kernels(brdf, precision)  # checks precision
    dtype = np.dtype(precision)
    p = brdf.params().astype(dtype)
    if isinstance(quad, MapQuadrature):  # a lat-long map under the box reading: read in place
        grid = streamed(quad, TILE)
        block = stream_block(min(chunk, points.size), k.STREAM_BLOCK)

        def run(sl):
            k.stream_sum(p, normals[sl], view[sl], cos_o[sl], *grid, TILE, dtype.type(0), block, out[sl])
    elif isinstance(quad, BilinearQuadrature):  # the bilinear reading of a lat-long map: read in place too
        grid = streamed_bilinear(quad, TILE)
        block = stream_block(min(chunk, points.size), k.STREAM_BLOCK)

        def run(sl):
            k.stream_sum_bilinear(p, normals[sl], view[sl], cos_o[sl], *grid, TILE, dtype.type(0), block, out[sl])
    else:
        d, e, axis, sin = tiled(quad, TILE, dtype)

        def run(sl):
            k.reference_sum(p, normals[sl], view[sl], cos_o[sl], *d, *e, axis, sin, TILE, dtype.type(0), out[sl])
    normals = points.normals.astype(dtype, copy=False)
    view = points.view.astype(dtype, copy=False)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view).astype(dtype)  # in float64, then rounded
    out = np.zeros((points.size, 3))
    pairs = points.size * quad.size
    show = pairs > 5e9 if progress is None else progress
    t0 = time.perf_counter()
    with progress_bar(points.size, f"reference sum ({quad.size} cells)", "pt", show=show) as bar:  # terminal only
        for sl in _chunks(points.size, chunk):
            run(sl)
            bar.update(sl.stop - sl.start)
    return Estimate(out, "reference", quad.model, brdf.spec, time.perf_counter() - t0, pairs,
                    precision=precision)


def evaluate_brdf(brdf: BRDF, w_o: np.ndarray, w_i: np.ndarray, n: np.ndarray) -> np.ndarray:
    """F_r (cosine folded in) for broadcastable arrays of world directions; returns (..., 3)."""
    w_o, w_i, n = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (w_o, w_i, n)))
    shape = w_o.shape[:-1]
    ci = np.ascontiguousarray(np.einsum("...k,...k->...", n, w_i).ravel())
    co = np.ascontiguousarray(np.einsum("...k,...k->...", n, w_o).ravel())
    cio = np.ascontiguousarray(np.einsum("...k,...k->...", w_o, w_i).ravel())
    out = np.zeros((ci.size, 3))
    kernels(brdf).evaluate(brdf.params(), ci, co, cio, out)
    return out.reshape(shape + (3,))
