"""Staging of a lat-long tile's cells from the map in place (CONV-STREAM): the one home of the
formula that turns a rectangle of grid cells (:func:`stage_tile`, the box reading) or of the bilinear
reading's sub-cells (:func:`stage_bilinear_tile`, CONV-BILINEAR) into directions and R^Delta.

Used by the streamed reference (``templates/reference.py``, ``_stream_block``) and by the cut over
the grid tree (``templates/cut.py``, :mod:`domega.estimator.grid_tree`): both read a tile's cells
from the float32 (or float64) map and O(H + W) tables, no per-cell array. A module of its own
whose only import from the package is :mod:`domega.environment.bilinear` (itself import-free), so
that the compiled kernels that use it are keyed on these two files (:func:`domega.estimator.build.helper_modules`).
"""

import numpy as np
from numba import njit

from domega.environment.bilinear import bilinear_value


@njit(inline="always", cache=True, error_model="numpy")
def _stage_directions(st, ct, sp, cp, rot, turned, j0, nr, i0, nc, x, y, z):
    """The directions of the grid cells (j0 .. j0+nr-1) x (i0 .. i0+nc-1), row by row, into x, y, z:
    (st[j] sp[i], ct[j], -st[j] cp[i]), turned by ``rot`` when ``turned`` (every streamed reading's
    staging; compiled without fast-math, see :func:`stage_tile`)."""
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    q = 0
    for a in range(nr):  # each loop runs along a row of the grid (vectorizable)
        j = j0 + a
        sj = st[j]
        cj = ct[j]
        if turned:
            for b in range(nc):
                dx = sj * sp[i0 + b]
                dz = -sj * cp[i0 + b]
                x[q + b] = r00 * dx + r01 * cj + r02 * dz
                y[q + b] = r10 * dx + r11 * cj + r12 * dz
                z[q + b] = r20 * dx + r21 * cj + r22 * dz
        else:
            for b in range(nc):
                x[q + b] = sj * sp[i0 + b]
                y[q + b] = cj
                z[q + b] = -sj * cp[i0 + b]
        q += nc


@njit(inline="always", cache=True, error_model="numpy")
def _stage_padding(q, x, y, z, er, eg, eb):
    """Buffers from ``q`` on as padding: any unit direction, no irradiance."""
    for r in range(q, x.shape[0]):
        x[r] = 0.0
        y[r] = 1.0
        z[r] = 0.0
        er[r] = 0.0
        eg[r] = 0.0
        eb[r] = 0.0


@njit(cache=True, error_model="numpy")
def stage_tile(radiance, width, st, ct, sp, cp, row_sa, rot, turned, j0, nr, i0, nc, x, y, z, er, eg, eb):
    """Write the directions and R^Delta of the cells (j0 .. j0+nr-1) x (i0 .. i0+nc-1) into the tile
    buffers (in their type, rounded from float64), the rest of the buffers as padding.

    Cell (i, j)'s direction is (st[j] sp[i], ct[j], -st[j] cp[i]) in the map's frame (the products
    ``LatLong.directions`` forms), turned into the world by ``rot`` when ``turned``; its R^Delta is
    R[k] times the row's solid angle in float64 (seed Eq. 12, the product ``EnvironmentMap.irradiance``
    forms). Compiled without fast-math: each value of an unturned map is what the (K, 3) arrays would
    hold, bit for bit; a turned direction is within an ulp of them (a dot product here, NumPy's
    matmul there).
    """
    _stage_directions(st, ct, sp, cp, rot, turned, j0, nr, i0, nc, x, y, z)
    q = 0
    for a in range(nr):  # row by row: each loop runs along a row of the grid (vectorizable)
        j = j0 + a
        wj = row_sa[j]
        base = j * width + i0
        for b in range(nc):
            er[q + b] = np.float64(radiance[base + b, 0]) * wj
            eg[q + b] = np.float64(radiance[base + b, 1]) * wj
            eb[q + b] = np.float64(radiance[base + b, 2]) * wj
        q += nc
    _stage_padding(q, x, y, z, er, eg, eb)


@njit(cache=True, error_model="numpy")
def stage_bilinear_tile(radiance, width, st, ct, sp, cp, node_j, w0, w1, i0, i1, gu, fu, dphi, rot, turned,
                        b0, nr, a0, nc, x, y, z, er, eg, eb):
    """:func:`stage_tile` for the bilinear reading (CONV-BILINEAR): the sub-cells (b0 .. b0+nr-1) x
    (a0 .. a0+nc-1) of its grid LatLong(s W, s (H - 1)), their directions from the sub-row and
    sub-column tables (``bilinear_rows``, ``bilinear_columns``: st, ct of each sub-row's centre polar
    angle, sp, cp of each sub-column's azimuth), their R^Delta from the map's pixels ``radiance``
    (W = ``width`` wide) by ``bilinear_value`` in float64 with the sub-row's node interval ``node_j``
    and weights (w0, w1) and the sub-column's nodes (i0, i1) and weights (gu, fu): the values the
    materialised reading holds, bit for bit (a turned direction within an ulp, as in :func:`stage_tile`).
    """
    _stage_directions(st, ct, sp, cp, rot, turned, b0, nr, a0, nc, x, y, z)
    q = 0
    for r in range(nr):
        b = b0 + r
        j, v0, v1 = node_j[b], w0[b], w1[b]
        for c in range(nc):
            a = a0 + c
            er[q + c] = bilinear_value(radiance, width, j, 0, v0, v1, i0[a], i1[a], gu[a], fu[a], dphi)
            eg[q + c] = bilinear_value(radiance, width, j, 1, v0, v1, i0[a], i1[a], gu[a], fu[a], dphi)
            eb[q + c] = bilinear_value(radiance, width, j, 2, v0, v1, i0[a], i1[a], gu[a], fu[a], dphi)
        q += nc
    _stage_padding(q, x, y, z, er, eg, eb)
