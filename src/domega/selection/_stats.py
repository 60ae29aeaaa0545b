"""Numba kernel: per-region statistics of a box light set in O(K), in cell order.

Sums run over cells in index order, the order ``np.bincount`` uses, so results equal the
NumPy definitions in ``lightset.region_lights`` to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def region_stats(labels, d, e, lum, sa, count):
    """(n, power, omega, centroid sums, weight sums, first cell) per region; w = lum, or sa
    for a region without energy."""
    k = labels.shape[0]
    n = np.zeros(count, dtype=np.int64)
    power = np.zeros((count, 3))
    omega = np.zeros(count)
    lum_sum = np.zeros(count)
    first = np.full(count, -1, dtype=np.int64)
    for i in range(k):
        r = labels[i]
        n[r] += 1
        power[r, 0] += e[i, 0]
        power[r, 1] += e[i, 1]
        power[r, 2] += e[i, 2]
        omega[r] += sa[i]
        lum_sum[r] += lum[i]
        if first[r] < 0:
            first[r] = i
    c = np.zeros((count, 3))
    wsum = np.zeros(count)
    for i in range(k):
        r = labels[i]
        w = lum[i] if lum_sum[r] > 0.0 else sa[i]
        wsum[r] += w
        c[r, 0] += w * d[i, 0]
        c[r, 1] += w * d[i, 1]
        c[r, 2] += w * d[i, 2]
    return n, power, omega, c, wsum, lum_sum, first


@njit(cache=True)
def region_spread(labels, d, lum, sa, lum_sum, axis, count):
    """(sum w angle^2 per region, representative cell: the region's cell nearest its axis)."""
    k = labels.shape[0]
    s2 = np.zeros(count)
    best = np.full(count, -np.inf)
    rep = np.zeros(count, dtype=np.int64)
    for i in range(k):
        r = labels[i]
        w = lum[i] if lum_sum[r] > 0.0 else sa[i]
        cx = d[i, 1] * axis[r, 2] - d[i, 2] * axis[r, 1]
        cy = d[i, 2] * axis[r, 0] - d[i, 0] * axis[r, 2]
        cz = d[i, 0] * axis[r, 1] - d[i, 1] * axis[r, 0]
        cos = d[i, 0] * axis[r, 0] + d[i, 1] * axis[r, 1] + d[i, 2] * axis[r, 2]
        ang = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), cos)  # exact near 0
        s2[r] += w * ang * ang
        if cos > best[r]:
            best[r] = cos
            rep[r] = i
    return s2, rep


@njit(cache=True)
def summed_area_tables(cnt, e, uc, vc):
    """(6, nv+1, nu+1) summed-area tables of cnt, e, e u, e u^2, e v, e v^2 in one pass."""
    nv, nu = e.shape
    s = np.zeros((6, nv + 1, nu + 1))
    for j in range(nv):
        r0 = r1 = r2 = r3 = r4 = r5 = 0.0
        v = vc[j]
        for i in range(nu):
            u = uc[i]
            x = e[j, i]
            r0 += cnt[j, i]
            r1 += x
            r2 += x * u
            r3 += x * u * u
            r4 += x * v
            r5 += x * v * v
            s[0, j + 1, i + 1] = s[0, j, i + 1] + r0
            s[1, j + 1, i + 1] = s[1, j, i + 1] + r1
            s[2, j + 1, i + 1] = s[2, j, i + 1] + r2
            s[3, j + 1, i + 1] = s[3, j, i + 1] + r3
            s[4, j + 1, i + 1] = s[4, j, i + 1] + r4
            s[5, j + 1, i + 1] = s[5, j, i + 1] + r5
    return s
