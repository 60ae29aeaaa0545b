"""Grid tilings: the cells of a quadrature whose points lie on a grid, in runs of ``tile`` that are
compact patches of the grid, in O(K) compiled passes (docs/conventions.md, CONV-TILING).

The reference sums a quadrature's points in tiles of ``tile`` consecutive cells of a permutation
(``order``), each with a bounding cone (:mod:`domega.estimator.reference`), and the block tree of the
cut has those tiles as its leaves (:func:`domega.selection.tree.block_tree`). Where no grid is known
the permutation is the k-d split of the directions (:func:`domega.environment.kd.kd_nodes`,
O(K log K), about 130 ns a cell). Where the points are the cells of a grid in storage order, the
grid gives compact runs directly (:func:`grid_rule` names which):

* ``cube-face-rectangles``: a cube map whose faces are a whole number of sqrt(tile)-square
  rectangles (:func:`face_tile_order`): every run one rectangle of one face.
* ``cube-face-bands``: any other cube map (a ragged face, n not a multiple of 8): each face cut
  into round(n / 8) bands of about 8 rows (as equal as the rows allow: 6 or 7 at n = 13 and 20, one band of n rows for n <= 11), each band walked column by
  column, top to bottom in a column, the bands of a face in alternate directions (a snake), so a run
  of 64 cells is about 8 columns of a band, or the last columns of one band and the first of the
  next, side by side at the face's edge. Where 64 does not divide n^2 a run crosses from one face's
  last cell into the next face's first (at most 5 tiles of the map): the face sequence and each
  face's transposition and flips are chosen (a search over the 720 sequences, O(1) in K) so that
  those two cells meet at a corner of the cube, and the crossing tile stays compact.
* ``healpix-nested``: a HEALPix map in NESTED order (the partition's own): the storage order,
  whose runs of 64 are 8 x 8 squares of a base pixel from nside 8 up.
* ``latlong-bands``: the sub-cells of a lat-long map (the box reading with subdivisions, whose
  points are the cells of LatLong(sW, sH), or the bilinear reading's, LatLong(sW, s(H - 1))):
  bands of rows from the north pole down, each walked column by column, the band's height the
  reference's lat-long rule (the fewest rows, a divisor of ``tile``, whose run of tile / rows columns
  is no wider than high on the sphere at the band's widest row; ``estimator.reference.grid_tiles``),
  so runs are square patches at the equator and longer, lower ones toward the poles; a run that
  ends a band continues at the first columns of the next, across the seam (column W - 1 borders
  column 0).

Every rule is checked on its result: a tiling whose mean cone half-angle is over
:data:`LOOSE` times that of a disc of ``tile`` cells (the points were not the grid their tag
said) is dropped for the k-d split. Correctness never depends on the tiling: any permutation with
exact cones gives the same sums up to their order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: a grid tiling whose mean cone half-angle exceeds LOOSE x 2 sqrt(tile / K) (a disc of ``tile``
#: cells of the mean solid angle) is not trusted; the grids' own are 0.8-1.3x that
LOOSE = 3.0
#: up to this many tiles the k-d split costs next to nothing, and on small maps the grids' tiles can be
#: wider than its (ragged cube faces of n < 13: 65 against 50 degrees mean at n = 9): there the reference's
#: tiling is the most compact of the grid's, the k-d split's and the storage order (estimator.reference)
KD_AFFORDABLE = 16


def face_tile_order(n: int, tile: int = 64) -> np.ndarray:
    """The cells of a cube map of six n x n faces (cell = face n^2 + row n + column) in runs of
    ``tile`` that are rectangles of a face where they can be: each face cut into bands of
    sqrt(tile) rows (8 for 64), each band into runs of sqrt(tile) columns, row by row inside a run
    (the last band and run of a face may be short, and a run of ``tile`` consecutive cells then
    spans two rectangles). O(K) in NumPy, no k-d split: a face's texels are a grid already."""
    n, tile = int(n), int(tile)
    side = max(1, int(np.sqrt(tile)))
    cells = np.arange(6 * n * n, dtype=np.int64).reshape(6, n, n)
    parts = []
    for r0 in range(0, n, side):  # per band of rows, every face at once
        band = cells[:, r0:r0 + side, :]  # (6, rows, n)
        rows = band.shape[1]
        full = (n // side) * side
        blocks = band[:, :, :full].reshape(6, rows, n // side, side).transpose(0, 2, 1, 3).reshape(6, -1)
        parts.append(np.concatenate([blocks, band[:, :, full:].reshape(6, -1)], axis=1))
    order = np.concatenate(parts, axis=1) if parts else np.zeros((6, 0), dtype=np.int64)  # (6, n^2): face by face
    return order.reshape(-1)


def _side(tile: int) -> int:
    return max(1, math.isqrt(int(tile)))


def _latlong_spec(source: str):
    if not source.startswith("latlong:"):
        return None
    try:
        w, h = (int(x) for x in source.split(":", 1)[1].split("x"))
    except ValueError:
        return None
    return w, h


def _subcell_grid(quad):
    """(W', H') of the lat-long grid whose cells are ``quad``'s points in storage order, where it is a
    sub-cell reading of a lat-long map (s >= 2), else None."""
    grid = getattr(quad, "grid", None)
    if grid is not None and getattr(quad, "model", None) == "bilinear":  # a BilinearQuadrature
        return grid.width, grid.height
    wh = _latlong_spec(getattr(quad, "source", ""))
    if wh is None:
        return None
    w, h = wh
    k = quad.size
    rows = h if quad.model == "box" else h - 1  # the bilinear sub-cells span H - 1 node rows
    if w < 1 or rows < 1 or k % (w * rows):
        return None
    s = math.isqrt(k // (w * rows))
    if s < 2 or s * s * w * rows != k:
        return None  # s = 1: the lat-long map itself under the box reading, which keeps its own path
    return s * w, s * rows


def _healpix_nside(quad):
    source = getattr(quad, "source", "")
    if not source.startswith("healpix:"):
        return None
    n = math.isqrt(quad.size // 12)
    if n < 1 or 12 * n * n != quad.size or n & (n - 1):
        return None
    return n


def grid_rule(quad, tile: int = 64) -> str:
    """The name of the rule that tiles ``quad`` in runs of ``tile`` (module docstring), part of the
    set-up cache keys of the reference's tiling and of the block tree: ``kd-widest-or-storage``
    where no grid is known (the k-d split, or the storage order where that is more compact)."""
    layout = getattr(quad, "layout", None)
    side = _side(tile)
    if layout is not None and layout[0] == "cubemap" and 6 * layout[1] ** 2 == quad.size:
        return "cube-face-rectangles" if layout[1] % side == 0 and side * side == tile else "cube-face-bands"
    if _healpix_nside(quad) is not None:
        return "healpix-nested"
    if _subcell_grid(quad) is not None:
        return "latlong-bands"
    return "kd-widest-or-storage"


def grid_tiling(quad, tile: int = 64):
    """``{"order", "axis", "sin"}`` of ``quad``'s grid tiling (module docstring), or None where no grid is
    known or the grid's tiles are not compact (:data:`LOOSE`): the permutation (int32 where the
    cells fit) and the exact bounding cone of every run of ``tile`` (:func:`tile_cones_ordered`)."""
    rule = grid_rule(quad, tile)
    if rule == "kd-widest-or-storage" or quad.size == 0:
        return None
    index = np.int32 if quad.size < 2**31 else np.int64
    tile = int(tile)
    if rule == "cube-face-rectangles":
        order = face_tile_order(quad.layout[1], tile).astype(index)
    elif rule == "cube-face-bands":
        order = _cube_walk(quad, _side(tile), np.zeros(0, dtype=index))
    elif rule == "healpix-nested":
        order = np.arange(quad.size, dtype=index)
    else:
        w, h = _subcell_grid(quad)
        divisors, st = band_inputs(h, tile)
        order = _latlong_bands(np.int64(w), np.int64(h), np.int64(tile), divisors, st, np.zeros(0, dtype=index))
    axis, sin = tile_cones_ordered(quad.directions, order, tile)
    ideal = 2.0 * math.sqrt(tile / quad.size)
    if rule != "cube-face-rectangles" and quad.size > KD_AFFORDABLE * tile:
        spread = float(np.arcsin(np.minimum(sin, 1.0)).mean())
        if spread > LOOSE * ideal:
            return None
    return {"order": order, "axis": axis, "sin": sin}


@njit(cache=True)
def _cube_bands(n, side, faces, flips, like):
    # cube-face-bands: per face (in the sequence ``faces``), nb = max(1, round(n / side)) bands of
    # rows (boundaries n b // nb), each walked column by column (top to bottom), the bands in
    # alternate directions; then the face's (row, column) transposed and flipped by flips[f]
    order = np.empty(6 * n * n, dtype=like.dtype)
    nb = max(1, (2 * n + side) // (2 * side))
    j = 0
    for i in range(6):
        f = faces[i]
        base = f * n * n
        for b in range(nb):
            r0, r1 = (n * b) // nb, (n * (b + 1)) // nb
            for q in range(n):
                c = q if b % 2 == 0 else n - 1 - q
                for r in range(r0, r1):
                    rr, cc = (c, r) if flips[f, 0] else (r, c)
                    if flips[f, 1]:
                        rr = n - 1 - rr
                    if flips[f, 2]:
                        cc = n - 1 - cc
                    order[j] = base + rr * n + cc
                    j += 1
    return order


def _cube_walk(quad, side: int, like) -> np.ndarray:
    """The cube-face-bands order: the face sequence and each face's transposition and flips chosen
    so that each face's walk ends next to where the next one's starts (least sum of chord
    distances between those cells: the runs that cross from one face to the next, where 64 does not
    divide n^2, are then two patches meeting at a corner of the cube, not two faces apart)."""
    import itertools

    n = int(quad.layout[1])
    nb = max(1, (2 * n + side) // (2 * side))
    variants = list(itertools.product((0, 1), repeat=3))  # (transpose, flip rows, flip columns)
    last_c = n - 1 if (nb - 1) % 2 == 0 else 0
    ends = {}
    for f in range(6):
        for v, (t, fr, fc) in enumerate(variants):
            cells = []
            for r, c in ((0, 0), (n - 1, last_c)):  # the walk's first and last cell
                rr, cc = (c, r) if t else (r, c)
                rr, cc = (n - 1 - rr if fr else rr), (n - 1 - cc if fc else cc)
                cells.append(f * n * n + rr * n + cc)
            ends[f, v] = np.asarray(quad.directions[cells], dtype=np.float64)
    first = np.array([[ends[f, v][0] for v in range(8)] for f in range(6)])  # (6, 8, 3)
    last = np.array([[ends[f, v][1] for v in range(8)] for f in range(6)])
    gap = np.linalg.norm(last[:, :, None, None, :] - first[None, None, :, :, :], axis=-1)  # (6, 8, 6, 8)
    seqs = np.array(list(itertools.permutations(range(6))), dtype=np.int64)  # 720 face sequences
    seq, chosen = _best_walk(gap, seqs)
    flips = np.zeros((6, 3), dtype=np.int64)
    for f, v in zip(seq, chosen):
        flips[f] = variants[int(v)]
    return _cube_bands(np.int64(n), np.int64(side), np.asarray(seq, dtype=np.int64), flips, like)


@njit(cache=True)
def _best_walk(gap, seqs):
    # the face sequence and per-face variants of least total gap: a dynamic programme over the 8
    # variants of each face, for each of the sequences; the first of equal costs
    best = np.inf
    best_seq = seqs[0]
    best_var = np.zeros(6, dtype=np.int64)
    cost = np.empty(8)
    nxt = np.empty(8)
    back = np.empty((5, 8), dtype=np.int64)
    for s in range(seqs.shape[0]):
        cost[:] = 0.0
        for i in range(5):
            a, b = seqs[s, i], seqs[s, i + 1]
            for w in range(8):
                m, arg = np.inf, 0
                for v in range(8):
                    c = cost[v] + gap[a, v, b, w]
                    if c < m:
                        m, arg = c, v
                nxt[w] = m
                back[i, w] = arg
            cost[:] = nxt
        v = np.argmin(cost)
        if cost[v] < best - 1e-12:
            best = cost[v]
            best_seq = seqs[s]
            best_var[5] = v
            for i in range(4, -1, -1):
                best_var[i] = back[i, best_var[i + 1]]
    return best_seq.copy(), best_var


@njit(cache=True)
def _latlong_bands(width, height, tile, divisors, st, like):
    # latlong-bands: bands by the reference's lat-long rule (grid_tiles), each walked column by column
    order = np.empty(width * height, dtype=like.dtype)
    j = 0
    r0 = 0
    while r0 < height:
        rows = band_rows(r0, width, height, tile, divisors, st)
        r1 = min(height, r0 + rows)
        for c in range(width):
            for r in range(r0, r1):
                order[j] = r * width + c
                j += 1
        r0 = r1
    return order


def band_inputs(height: int, tile: int) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`band_rows` reads: the divisors r of ``tile`` with r^2 <= tile (int64, ascending) and
    the sine of each of ``height`` rows' centre polar angle."""
    tile = int(tile)
    divisors = np.array([r for r in range(1, tile + 1) if tile % r == 0 and r * r <= tile], dtype=np.int64)
    return divisors, np.sin((np.arange(height) + 0.5) * (np.pi / height))


@njit(cache=True, inline="always")
def band_rows(j, width, height, tile, divisors, st):
    """The rows of the lat-long band that starts at row ``j`` (CONV-STREAM; the reference's
    ``grid_tiles`` and the sub-cells' ``latlong-bands``): the fewest, among ``divisors`` of ``tile``,
    whose run of tile / rows columns is no wider than it is high on the sphere at the band's widest
    row, (tile / rows) sin(theta) 2 pi / W <= rows pi / H; the most divisor where none is."""
    rows = divisors[-1]
    for q in range(divisors.shape[0]):
        r = divisors[q]
        s = max(st[j], st[min(height, j + r) - 1])
        if (tile // r) * s * 2.0 * height <= r * width * (1.0 + 1e-12):
            rows = r
            break
    return rows


@njit(cache=True)
def tile_cones_ordered(d, order, tile):
    """Bounding cones (axis (T, 3), sine of half-angle (T,)) of the runs of ``tile`` points of
    ``d[order]``, without the copy (sums in float64, in that order); a cone of half-angle pi/2 or
    more gets sine 2, which never culls."""
    m = order.shape[0]
    nt = -(-m // tile)
    axis = np.empty((nt, 3))
    sin = np.empty(nt)
    for t in range(nt):
        lo, hi = t * tile, min(m, (t + 1) * tile)
        sx = sy = sz = 0.0
        for j in range(lo, hi):
            k = order[j]
            sx += np.float64(d[k, 0])
            sy += np.float64(d[k, 1])
            sz += np.float64(d[k, 2])
        norm = np.sqrt(sx * sx + sy * sy + sz * sz)
        if norm > 1e-12:
            ax, ay, az = sx / norm, sy / norm, sz / norm
        else:
            ax, ay, az = 1.0, 0.0, 0.0
        cmin = 1.0
        for j in range(lo, hi):
            k = order[j]
            cmin = min(cmin, np.float64(d[k, 0]) * ax + np.float64(d[k, 1]) * ay + np.float64(d[k, 2]) * az)
        # Half-angle beta of the cone; margin covers rounding in the kernel's dot products.
        c = min(1.0, max(-1.0, cmin - 1e-9))
        axis[t, 0], axis[t, 1], axis[t, 2] = ax, ay, az
        sin[t] = np.sqrt(1.0 - c * c) if c > 0.0 else 2.0
    return axis, sin


def tile_tree(order: np.ndarray, axis: np.ndarray, tile: int):
    """The nodes of a block tree whose leaves are the tiles of a tiling (runs of ``tile`` in
    ``order``, cone axes ``axis``): the k-d split of the T tile axes (one tile per leaf,
    :func:`domega.environment.kd.kd_nodes`, O(T log T) = O(K / tile log K)), its leaves' cells
    laid out in leaf order. Returns (order, start, end, left, right) over the cells, int64, as
    ``kd_nodes(d, tile, False)`` gives them (2T - 1 nodes, depth first, siblings side by side)."""
    from .kd import kd_nodes

    torder, tstart, tend, left, right, _ = kd_nodes(np.ascontiguousarray(axis, dtype=np.float64), 1, False)
    cells, start, end = _tile_tree_cells(np.asarray(order), torder, tstart, tend, np.int64(tile))
    return cells, start, end, left, right


@njit(cache=True)
def _tile_tree_cells(order, torder, tstart, tend, tile):
    k = order.shape[0]
    nt = torder.shape[0]
    pos = np.empty(nt + 1, dtype=np.int64)  # first cell position of each leaf rank
    pos[0] = 0
    for r in range(nt):
        t = torder[r]
        pos[r + 1] = pos[r] + min(k, (t + 1) * tile) - t * tile
    cells = np.empty(k, dtype=np.int64)
    for r in range(nt):
        t = torder[r]
        lo = t * tile
        for i in range(pos[r + 1] - pos[r]):
            cells[pos[r] + i] = order[lo + i]
    n = tstart.shape[0]
    start = np.empty(n, dtype=np.int64)
    end = np.empty(n, dtype=np.int64)
    for i in range(n):
        start[i] = pos[tstart[i]]
        end[i] = pos[tend[i]]
    return cells, start, end
