"""Kernel template of the reference sum and of the filtered (grouped) sums, one module per BRDF.

Read as text by :func:`domega.estimator.build.kernels`, never imported: the generator drops the
import of the placeholder ``brdf`` and puts the generated definition of ``brdf(p, ci, co, cio) ->
(r, g, b)`` (a sum of lobes, cosine folded in) ahead of this text, then writes the module to the kernel
cache, where Numba caches the compiled code on disk. The kernels take arrays and scalars only.

Determinism: every shading point is summed by one thread in a fixed order, so results do not
depend on the number of threads. Each pair of consecutive tiles (tiles 2u and 2u + 1, or the one
of them a point sees, :func:`_span`) is summed in the type F_r is evaluated in (float64, or float32
for the float32 kernel) and those sums in float64.

The pair loop (docs/conventions.md CONV-GGXPAIR, docs/BENCHMARKS.md "Reference kernel"): the lobes'
per-point constants are loop-invariant and hoisted, the loop over a tile's TILE_CELLS (or a pair's
2 TILE_CELLS) cells has a compile-time trip count, and a point pays the loop's set-up and its three
horizontal sums once per 128 cells.

Blocking over points (``reference_sum``): a thread takes ``BLOCK`` consecutive shading points and
passes over the tiles once for all of them, so each tile (64 cells, 3 KB in float64) is read from
memory once per block and reused from L1 by the block's points: the map is streamed P / BLOCK
times, not P times, and the per-pair cost stays flat once the map outgrows the caches
(docs/BENCHMARKS.md, reference section). Each point's sum runs over the same tiles in the same
order with the same inner loop as point by point (``reference_sum_unblocked``, kept as its twin),
so the two agree to the rounding of a tile's sum (the inner loop may reassociate, and LLVM may
vectorize it differently in the two; tests/test_reference.py, BLOCKED_RTOL).
"""

import numpy as np
from numba import njit, prange

from domega.estimator.staging import stage_bilinear_tile as _stage_bilinear
from domega.estimator.staging import stage_tile as _stage
from domega.estimator.templates._placeholders import brdf

# reassoc lets LLVM vectorize the sums (the order is still fixed for a given build); nnan/ninf
# let it use the vector sqrt instruction instead of libm's errno-setting call. Inputs are
# validated finite; NaN can only arise in lanes that the lobes' horizon selects discard.
_FASTMATH = {"reassoc", "contract", "nsz", "arcp", "nnan", "ninf"}


#: the cells of a tile, ``domega.estimator.reference.TILE`` (tests/test_reference.py checks they agree):
#: the pair loop of a tile of this size has a trip count known at compile time
TILE_CELLS = 64


@njit(inline="always", cache=True, fastmath=_FASTMATH, error_model="numpy")
def _tile_loop(p, nx, ny, nz, ox, oy, oz, co, x, y, z, r_, g_, b_, count, zero):
    tr = zero
    tg = zero
    tb = zero
    for j in range(count):
        ci = nx * x[j] + ny * y[j] + nz * z[j]
        cio = ox * x[j] + oy * y[j] + oz * z[j]
        fr, fg, fb = brdf(p, ci, co, cio)
        tr += r_[j] * fr
        tg += g_[j] * fg
        tb += b_[j] * fb
    return tr, tg, tb


@njit(inline="always", cache=True, fastmath=_FASTMATH, error_model="numpy")
def _tile_terms(p, nx, ny, nz, ox, oy, oz, co, x, y, z, r_, g_, b_, count, zero):
    """sum_j e[j] F_r(w_o, d[j], n) over ``count`` directions (x, y, z) and R^Delta (r_, g_, b_), from
    ``zero`` (the evaluation precision): the one inner loop of every sum here.

    ``count`` is a tile's cells or a pair of tiles' (:func:`_span`); for a pair of 2 TILE_CELLS (most
    of the work) the loop is a copy whose trip count is that constant: LLVM then vectorizes it with
    no remainder loops, whose set-up (scalar copies of the point's constants kept live, spilled and
    reloaded per tile and point) is part of what a tile costs apart from its pairs. One copy more,
    not two (a constant TILE_CELLS as well measured no faster, and each copy adds compile time). The
    terms and their order are the same in both copies.
    """
    if count == 2 * TILE_CELLS:
        return _tile_loop(p, nx, ny, nz, ox, oy, oz, co, x, y, z, r_, g_, b_, 2 * TILE_CELLS, zero)
    return _tile_loop(p, nx, ny, nz, ox, oy, oz, co, x, y, z, r_, g_, b_, count, zero)


@njit(inline="always", cache=True, error_model="numpy")
def _span(see0, see1, tile_size):
    """(first cell, cells) of a pair of consecutive tiles that a point sums in one loop: both tiles
    when it sees both, else the one it sees. A pair is summed from zero in the evaluation precision
    (so the per-tile-and-point work, the loop's set-up and its three sums, is paid once for 128
    cells, not twice for 64), the pairs' sums in float64; which tiles pair up depends on the tile
    index only, so every point's sum is a fixed sequence whatever its block or thread."""
    if see0 and see1:
        return 0, 2 * tile_size
    if see0:
        return 0, tile_size
    return tile_size, tile_size


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _point_sum(p, nx, ny, nz, ox, oy, oz, co, dx, dy, dz, er, eg, eb, tile_axis, tile_sin, tile_size, zero):
    """sum_k e[k] F_r(w_o, d[k], n) for one shading point (co = n.w_o), tile by tile (fixed order).

    Each tile's terms are summed from ``zero``, which carries the evaluation precision (so a
    float32 kernel keeps its full vector width); the tile sums are accumulated in float64.
    """
    ar = 0.0
    ag = 0.0
    ab = 0.0
    if co <= 0.0:  # lobes vanish when w_o is below the horizon
        return ar, ag, ab
    count = tile_axis.shape[0]
    for t in range(0, count, 2):
        # Skip a tile wholly below the horizon of n: every lobe is exactly zero there.
        see0 = nx * tile_axis[t, 0] + ny * tile_axis[t, 1] + nz * tile_axis[t, 2] >= -tile_sin[t]
        see1 = t + 1 < count and (nx * tile_axis[t + 1, 0] + ny * tile_axis[t + 1, 1] + nz * tile_axis[t + 1, 2]
                                  >= -tile_sin[t + 1])
        if not (see0 or see1):
            continue
        off, cells = _span(see0, see1, tile_size)
        # Fixed-length slices let LLVM vectorize the inner loop.
        b = t * tile_size + off
        x, y, z = dx[b:b + cells], dy[b:b + cells], dz[b:b + cells]
        r_, g_, b_ = er[b:b + cells], eg[b:b + cells], eb[b:b + cells]
        tr, tg, tb = _tile_terms(p, nx, ny, nz, ox, oy, oz, co, x, y, z, r_, g_, b_, cells, zero)
        ar += tr
        ag += tg
        ab += tb
    return ar, ag, ab


@njit(inline="always", cache=True, error_model="numpy")
def _store(acc, s0, out):
    """out[s0 + i] = acc[i]: a block's sums written out."""
    for i in range(acc.shape[0]):
        out[s0 + i, 0] = acc[i, 0]
        out[s0 + i, 1] = acc[i, 1]
        out[s0 + i, 2] = acc[i, 2]


#: shading points per block of ``reference_sum`` (a tile is read once per block)
BLOCK = 16


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _block_sum(p, n, wo, cos_o, s0, s1, dx, dy, dz, er, eg, eb, tile_axis, tile_sin, tile_size, zero, out):
    """out[s] for the points s0 .. s1 - 1: one pass over the tiles, each tile summed for every point.

    Per point, the tiles come in the same order and each is summed by the same loop as in
    :func:`_point_sum`, so each point's sum is the same to the rounding of a tile's sum.
    """
    m = s1 - s0
    acc = np.zeros((m, 3))
    count = tile_axis.shape[0]
    for t in range(0, count, 2):  # pairs of tiles (:func:`_span`)
        ax, ay, az, lim = tile_axis[t, 0], tile_axis[t, 1], tile_axis[t, 2], -tile_sin[t]
        two = t + 1 < count
        u = t + 1 if two else t
        bx, by, bz, blim = tile_axis[u, 0], tile_axis[u, 1], tile_axis[u, 2], -tile_sin[u]
        for i in range(m):
            s = s0 + i
            co = cos_o[s]
            if co <= 0.0:  # w_o below the horizon: all lobes vanish
                continue
            nx, ny, nz = n[s, 0], n[s, 1], n[s, 2]
            # a tile wholly below the horizon of n is skipped
            see0 = nx * ax + ny * ay + nz * az >= lim
            see1 = two and nx * bx + ny * by + nz * bz >= blim
            if not (see0 or see1):
                continue
            # the pair's cells sliced here and in the two other pair sums, not by one inlined helper: one
            # changed how LLVM vectorizes this loop for Phong (results moved by an ulp; measured,
            # s8-clean); _span is the rule's one home
            off, cells = _span(see0, see1, tile_size)
            b = t * tile_size + off
            x, y, z = dx[b:b + cells], dy[b:b + cells], dz[b:b + cells]
            r_, g_, b_ = er[b:b + cells], eg[b:b + cells], eb[b:b + cells]
            ox, oy, oz = wo[s, 0], wo[s, 1], wo[s, 2]
            tr, tg, tb = _tile_terms(p, nx, ny, nz, ox, oy, oz, co, x, y, z, r_, g_, b_, cells, zero)
            acc[i, 0] += tr
            acc[i, 1] += tg
            acc[i, 2] += tb
    _store(acc, s0, out)


@njit(parallel=True, cache=True, error_model="numpy")
def reference_sum(p, n, wo, cos_o, dx, dy, dz, er, eg, eb, tile_axis, tile_sin, tile_size, zero, out):
    """out[s] = sum_k e[k] F_r(wo[s], d[k], n[s]), by blocks of ``BLOCK`` points (module docstring).

    The arguments are those of :func:`reference_sum_unblocked`, and the results its own to rounding.
    """
    count = n.shape[0]
    for blk in prange((count + BLOCK - 1) // BLOCK):
        s0 = blk * BLOCK
        _block_sum(p, n, wo, cos_o, s0, min(count, s0 + BLOCK), dx, dy, dz, er, eg, eb, tile_axis, tile_sin,
                   tile_size, zero, out)


@njit(parallel=True, cache=True, error_model="numpy")
def reference_sum_unblocked(p, n, wo, cos_o, dx, dy, dz, er, eg, eb, tile_axis, tile_sin, tile_size, zero, out):
    """out[s] = sum_k e[k] F_r(wo[s], d[k], n[s])  (seed Eq. 12: R^Delta F_r^T).

    cos_o[s] = n[s].wo[s], computed by the caller in float64 (in float32 from rounded vectors it
    would lose its relative accuracy at grazing views, where GGX divides by it).

    (dx, dy, dz)[k] are unit directions and (er, eg, eb)[k] the R^Delta they carry, padded with
    zero irradiance to a whole number of tiles of ``tile_size`` points; each tile has a bounding
    cone (unit axis, sine of its half-angle, 2 for "never cull"). ``zero`` is 0 in the type F_r
    is evaluated in (the type of n, wo, d, e and p).
    """
    for s in prange(n.shape[0]):
        r, g, b = _point_sum(p, n[s, 0], n[s, 1], n[s, 2], wo[s, 0], wo[s, 1], wo[s, 2], cos_o[s],
                             dx, dy, dz, er, eg, eb, tile_axis, tile_sin, tile_size, zero)
        out[s, 0] = r
        out[s, 1] = g
        out[s, 2] = b


# ---- the streamed reference: a lat-long map read in place (CONV-STREAM) -------------------------

#: the most shading points per block of ``stream_sum``: each tile is staged once per block, so the
#: staging (a few ns a cell) is spread over the block's pairs (the caller picks the block size,
#: smaller for few points so that every thread has blocks; results do not depend on it)
STREAM_BLOCK = 256


@njit(inline="always", cache=True, fastmath=_FASTMATH, error_model="numpy")
def _block_sees(n, cos_o, s0, m, ax, ay, az, lim, sees):
    """sees[i]: point s0 + i sees the tile (cone axis, -sine ``lim``): w_o above its horizon and the
    tile not wholly below the horizon of n. Returns whether any point does."""
    seen = False
    for i in range(m):
        s = s0 + i
        v = not (cos_o[s] <= 0.0 or n[s, 0] * ax + n[s, 1] * ay + n[s, 2] * az < lim)
        sees[i] = v
        seen = seen or v
    return seen


@njit(inline="always", cache=True, fastmath=_FASTMATH, error_model="numpy")
def _block_terms(p, n, wo, cos_o, s0, m, sees0, sees1, x, y, z, r_, g_, b_, tile_size, zero, acc):
    """acc[i] += the staged pair of tiles' sum for every point s0 + i that sees either (:func:`_span`,
    :func:`_tile_terms`); the buffers hold the first tile's cells, then the second's."""
    for i in range(m):
        if not (sees0[i] or sees1[i]):
            continue
        s = s0 + i
        co = cos_o[s]
        nx, ny, nz = n[s, 0], n[s, 1], n[s, 2]
        ox, oy, oz = wo[s, 0], wo[s, 1], wo[s, 2]
        # sliced here, not by a helper (_block_sum's comment)
        off, cells = _span(sees0[i], sees1[i], tile_size)
        tr, tg, tb = _tile_terms(p, nx, ny, nz, ox, oy, oz, co, x[off:off + cells], y[off:off + cells],
                                 z[off:off + cells], r_[off:off + cells], g_[off:off + cells], b_[off:off + cells],
                                 cells, zero)
        acc[i, 0] += tr
        acc[i, 1] += tg
        acc[i, 2] += tb


@njit(inline="always", cache=True, error_model="numpy")
def _pair_buffers(m, tile_size, p):
    """A streamed block's float64 sums (m, 3), its two visibility masks (m,) and the six buffers a pair
    of tiles is staged in (2 ``tile_size`` cells each, the type of ``p``: the first tile, then the second)."""
    c = 2 * tile_size
    return (np.zeros((m, 3)), np.zeros(m, dtype=np.bool_), np.zeros(m, dtype=np.bool_),
            np.empty(c, dtype=p.dtype), np.empty(c, dtype=p.dtype), np.empty(c, dtype=p.dtype),
            np.empty(c, dtype=p.dtype), np.empty(c, dtype=p.dtype), np.empty(c, dtype=p.dtype))


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _stream_block(p, n, wo, cos_o, s0, s1, radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles,
                  tile_axis, tile_sin, tile_size, zero, out):
    """out[s] for the points s0 .. s1 - 1 over the map's tiles, each tile staged once for the block.

    Per point: the tiles in index order, a tile skipped when wholly below its horizon (as in
    :func:`_block_sum`), consecutive pairs of tiles summed by the same loop over their staged cells
    (from ``zero``, :func:`_span`), the pairs' sums accumulated in float64. Its twin
    :func:`_stream_block_bilinear` differs in the staging alone: the buffers, the pair sums and the
    write-out are shared helpers; the pair's visibility test stays written out in both, since as an
    inlined helper (measured, s8-clean) it cost the pair loop 3 instructions a vector in float64 (63
    to 66) and 4 in float32 (53 to 57).
    """
    m = s1 - s0
    acc, sees0, sees1, x, y, z, r_, g_, b_ = _pair_buffers(m, tile_size, p)
    for t in range(0, tile_axis.shape[0], 2):
        # w_o below the horizon (all lobes vanish) or the tile wholly below the horizon of n
        any0 = _block_sees(n, cos_o, s0, m, tile_axis[t, 0], tile_axis[t, 1], tile_axis[t, 2], -tile_sin[t], sees0)
        any1 = False
        if t + 1 < tile_axis.shape[0]:
            any1 = _block_sees(n, cos_o, s0, m, tile_axis[t + 1, 0], tile_axis[t + 1, 1], tile_axis[t + 1, 2],
                               -tile_sin[t + 1], sees1)
        else:
            sees1[:] = False
        h = tile_size
        if any0:
            _stage(radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles[t, 0], tiles[t, 1], tiles[t, 2],
                   tiles[t, 3], x[:h], y[:h], z[:h], r_[:h], g_[:h], b_[:h])
        if any1:
            _stage(radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles[t + 1, 0], tiles[t + 1, 1],
                   tiles[t + 1, 2], tiles[t + 1, 3], x[h:], y[h:], z[h:], r_[h:], g_[h:], b_[h:])
        if any0 or any1:
            _block_terms(p, n, wo, cos_o, s0, m, sees0, sees1, x, y, z, r_, g_, b_, tile_size, zero, acc)
    _store(acc, s0, out)


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _stream_block_bilinear(p, n, wo, cos_o, s0, s1, radiance, width, st, ct, sp, cp, node_j, w0, w1, i0, i1, gu,
                           fu, dphi, rot, turned, tiles, tile_axis, tile_sin, tile_size, zero, out):
    """:func:`_stream_block` over the sub-cells of the bilinear reading (:func:`_stage_bilinear`): the
    same helpers (buffers, pair sums, write-out) and visibility test, another staging."""
    m = s1 - s0
    acc, sees0, sees1, x, y, z, r_, g_, b_ = _pair_buffers(m, tile_size, p)
    for t in range(0, tile_axis.shape[0], 2):
        any0 = _block_sees(n, cos_o, s0, m, tile_axis[t, 0], tile_axis[t, 1], tile_axis[t, 2], -tile_sin[t], sees0)
        any1 = False
        if t + 1 < tile_axis.shape[0]:
            any1 = _block_sees(n, cos_o, s0, m, tile_axis[t + 1, 0], tile_axis[t + 1, 1], tile_axis[t + 1, 2],
                               -tile_sin[t + 1], sees1)
        else:
            sees1[:] = False
        h = tile_size
        if any0:
            _stage_bilinear(radiance, width, st, ct, sp, cp, node_j, w0, w1, i0, i1, gu, fu, dphi, rot, turned,
                            tiles[t, 0], tiles[t, 1], tiles[t, 2], tiles[t, 3], x[:h], y[:h], z[:h], r_[:h], g_[:h],
                            b_[:h])
        if any1:
            _stage_bilinear(radiance, width, st, ct, sp, cp, node_j, w0, w1, i0, i1, gu, fu, dphi, rot, turned,
                            tiles[t + 1, 0], tiles[t + 1, 1], tiles[t + 1, 2], tiles[t + 1, 3], x[h:], y[h:], z[h:],
                            r_[h:], g_[h:], b_[h:])
        if any0 or any1:
            _block_terms(p, n, wo, cos_o, s0, m, sees0, sees1, x, y, z, r_, g_, b_, tile_size, zero, acc)
    _store(acc, s0, out)


@njit(parallel=True, cache=True, error_model="numpy")
def stream_sum_bilinear(p, n, wo, cos_o, radiance, width, st, ct, sp, cp, node_j, w0, w1, i0, i1, gu, fu, dphi,
                        rot, turned, tiles, tile_axis, tile_sin, tile_size, zero, block, out):
    """:func:`stream_sum` over the bilinear reading of a lat-long map, read in place (CONV-STREAM):
    ``radiance`` (K, 3) the map's pixels, W = ``width``; (st, ct, node_j, w0, w1) per sub-row and (sp,
    cp, i0, i1, gu, fu) per sub-column of the grid LatLong(s W, s (H - 1)) (``bilinear_rows``,
    ``bilinear_columns``), ``dphi`` = 2 pi / (s W); ``tiles`` rectangles of that grid with their cones.
    Deterministic whatever the thread count and the block size, as :func:`stream_sum`.
    """
    count = n.shape[0]
    for blk in prange((count + block - 1) // block):
        s0 = blk * block
        _stream_block_bilinear(p, n, wo, cos_o, s0, min(count, s0 + block), radiance, width, st, ct, sp, cp, node_j,
                               w0, w1, i0, i1, gu, fu, dphi, rot, turned, tiles, tile_axis, tile_sin, tile_size, zero,
                               out)


@njit(parallel=True, cache=True, error_model="numpy")
def stream_sum(p, n, wo, cos_o, radiance, width, st, ct, sp, cp, row_sa, rot, turned, tiles, tile_axis, tile_sin,
               tile_size, zero, block, out):
    """out[s] = sum_k R^Delta_k F_r(wo[s], d_k, n[s]) over the cells of a lat-long map, read in place.

    ``radiance`` (K, 3) is the map's (float32 or float64), cell k = j W + i with W = ``width``;
    (st, ct) the sine and cosine of each row's centre polar angle, (sp, cp) of each column's
    azimuth, ``row_sa`` each row's cell solid angle, ``rot`` the map's ``to_world`` (applied when
    ``turned``). ``tiles`` (T, 4) are rectangles of the grid, (first row, rows, first column,
    columns), at most ``tile_size`` cells each, with bounding cones as in :func:`reference_sum`.
    The other arguments are those of :func:`reference_sum`; the buffers a tile is staged in have
    the type of ``p``. Blocks of ``block`` points, each point summed by one thread in a fixed order
    whatever the block it is in: deterministic whatever the thread count and the block size.
    """
    count = n.shape[0]
    for blk in prange((count + block - 1) // block):
        s0 = blk * block
        _stream_block(p, n, wo, cos_o, s0, min(count, s0 + block), radiance, width, st, ct, sp, cp, row_sa,
                      rot, turned, tiles, tile_axis, tile_sin, tile_size, zero, out)


@njit(parallel=True, cache=True, error_model="numpy")
def grouped_sum(p, n, wo, qd, qw, qe, group_ptr, out):
    """out[s] = sum_g qe[:, g] sum_{k in g} qw[k] F_r(wo[s], qd[:, k], n[s]).

    The seed's Eq. 13 with a box selection: qe (3, L) is the reduced lighting R^Delta S, and
    the inner sum is the filtered BRDF F_r S^{+T} with the pseudo-inverse's weights qw over the
    members of each group (members of group g are group_ptr[g] .. group_ptr[g+1]-1).
    """
    ng = group_ptr.shape[0] - 1
    for s in prange(n.shape[0]):
        nx, ny, nz = n[s, 0], n[s, 1], n[s, 2]
        ox, oy, oz = wo[s, 0], wo[s, 1], wo[s, 2]
        co = nx * ox + ny * oy + nz * oz
        ar = 0.0
        ag = 0.0
        ab = 0.0
        if co > 0.0:
            for g in range(ng):
                fr_ = 0.0
                fg_ = 0.0
                fb_ = 0.0
                for k in range(group_ptr[g], group_ptr[g + 1]):
                    dx, dy, dz = qd[0, k], qd[1, k], qd[2, k]
                    ci = nx * dx + ny * dy + nz * dz
                    cio = ox * dx + oy * dy + oz * dz
                    fr, fg, fb = brdf(p, ci, co, cio)
                    fr_ += qw[k] * fr
                    fg_ += qw[k] * fg
                    fb_ += qw[k] * fb
                ar += qe[0, g] * fr_
                ag += qe[1, g] * fg_
                ab += qe[2, g] * fb_
        out[s, 0] = ar
        out[s, 1] = ag
        out[s, 2] = ab


@njit(parallel=True, cache=True, error_model="numpy")
def evaluate(p, ci, co, cio, out):
    """out[i] = F_r for arrays of the three dot products (cosine folded in)."""
    for i in prange(ci.shape[0]):
        r, g, b = brdf(p, ci[i], co[i], cio[i])
        out[i, 0] = r
        out[i, 1] = g
        out[i, 2] = b
