"""Numba kernel: per-region statistics of a box light set in O(K), in cell order.

Sums run over cells in index order, the order ``np.bincount`` uses, so results equal the
NumPy definitions in ``lightset.region_lights`` to rounding.

The kernels read a cell's direction through ``geo`` and its R^Delta through ``ev`` (see
:func:`cell_geometry`, :func:`cell_irradiance`), so that a lat-long map's directions come from
per-row and per-column tables and its R^Delta from radiance times solid angle, cell by cell, with
the same bits as the (K, 3) arrays and none of their memory (issue 13, item 7).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..sphere.frame import duff_frame


def cell_geometry(d=None, partition=None, to_world=None):
    """The ``geo`` argument of the kernels: explicit directions ``d`` (K, 3), or a lat-long
    partition in its own frame (``to_world`` the identity), whose cell directions are computed
    from per-row and per-column tables (``LatLong.direction_tables``: the same bits)."""
    none = np.zeros(0)
    if d is None:
        st, ct, sp, cp = partition.direction_tables()
        return (np.zeros((0, 3)), np.int64(partition.width), st, ct, sp, cp)
    return (np.ascontiguousarray(d, dtype=np.float64), np.int64(0), none, none, none, none)


def cell_irradiance(values, solid_angles=None):
    """The ``ev`` argument of the kernels: R^Delta (K, 3) itself, or radiance (K, 3) with the
    solid angles (K,) it is multiplied by, cell by cell (seed Eq. 12, the bits of ``R * dw``)."""
    sa = np.zeros(0) if solid_angles is None else np.ascontiguousarray(solid_angles, dtype=np.float64)
    return (np.ascontiguousarray(values), sa)


@njit(inline="always")
def _dir(geo, i):
    d, w, st, ct, sp, cp = geo
    if w > 0:
        j = i // w
        c = i - j * w
        return st[j] * sp[c], ct[j], -st[j] * cp[c]  # frame.direction_from_angles, the same products
    return d[i, 0], d[i, 1], d[i, 2]


@njit(inline="always")
def _irr(ev, i, c):
    e, sa = ev
    if sa.shape[0] > 0:
        return np.float64(e[i, c]) * sa[i]  # seed Eq. 12
    return np.float64(e[i, c])


@njit(cache=True)
def region_stats(labels, geo, ev, lum, sa, count):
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
        power[r, 0] += _irr(ev, i, 0)
        power[r, 1] += _irr(ev, i, 1)
        power[r, 2] += _irr(ev, i, 2)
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
        x, y, z = _dir(geo, i)
        c[r, 0] += w * x
        c[r, 1] += w * y
        c[r, 2] += w * z
    return n, power, omega, c, wsum, lum_sum, first


@njit(cache=True)
def region_spread(labels, geo, lum, sa, lum_sum, axis, count):
    """(sum w angle^2 per region, representative cell: the region's cell nearest its axis)."""
    k = labels.shape[0]
    s2 = np.zeros(count)
    best = np.full(count, -np.inf)
    rep = np.zeros(count, dtype=np.int64)
    for i in range(k):
        r = labels[i]
        w = lum[i] if lum_sum[r] > 0.0 else sa[i]
        d0, d1, d2 = _dir(geo, i)
        cx = d1 * axis[r, 2] - d2 * axis[r, 1]
        cy = d2 * axis[r, 0] - d0 * axis[r, 2]
        cz = d0 * axis[r, 1] - d1 * axis[r, 0]
        cos = d0 * axis[r, 0] + d1 * axis[r, 1] + d2 * axis[r, 2]
        ang = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), cos)  # exact near 0
        s2[r] += w * ang * ang
        if cos > best[r]:
            best[r] = cos
            rep[r] = i
    return s2, rep


@njit(cache=True)
def _lobe_fit(comp, m, geo, ev, lum, fallback):
    """Per lobe j (cells i with comp[i] = j): (cells, power, luminance sum, unit energy centroid z,
    tangent frame (t, b) of z, energy-weighted second moments (aa, ab, bb) of the log map about z,
    rad^2). A lobe without energy takes the direction ``fallback[j]``."""
    n = np.zeros(m, dtype=np.int64)
    power = np.zeros((m, 3))
    wsum = np.zeros(m)
    c = np.zeros((m, 3))
    # Sum each lobe's energy and energy centroid.
    for i in range(comp.shape[0]):
        j = comp[i]
        n[j] += 1
        x, y, zz = _dir(geo, i)
        for ch in range(3):
            power[j, ch] += _irr(ev, i, ch)
        c[j, 0] += lum[i] * x
        c[j, 1] += lum[i] * y
        c[j, 2] += lum[i] * zz
        wsum[j] += lum[i]
    # Unit axis per lobe and a tangent frame about it (Duff et al. 2017).
    z = np.zeros((m, 3))
    for j in range(m):
        norm = math.sqrt(c[j, 0] ** 2 + c[j, 1] ** 2 + c[j, 2] ** 2)
        for ch in range(3):
            z[j, ch] = c[j, ch] / norm if norm > 1e-12 else fallback[j, ch]
    t, b = duff_frame(z)
    # Second moments of the log map (angle times unit tangent) about each lobe's axis.
    mom = np.zeros((m, 3))
    for i in range(comp.shape[0]):
        j = comp[i]
        d0, d1, d2 = _dir(geo, i)
        cos = d0 * z[j, 0] + d1 * z[j, 1] + d2 * z[j, 2]
        px = d0 - cos * z[j, 0]
        py = d1 - cos * z[j, 1]
        pz = d2 - cos * z[j, 2]
        s = math.sqrt(px * px + py * py + pz * pz)
        if s <= 0.0:
            continue
        f = math.atan2(s, cos) / s  # exact near the axis
        u = f * (px * t[j, 0] + py * t[j, 1] + pz * t[j, 2])
        v = f * (px * b[j, 0] + py * b[j, 1] + pz * b[j, 2])
        mom[j, 0] += lum[i] * u * u
        mom[j, 1] += lum[i] * u * v
        mom[j, 2] += lum[i] * v * v
    for j in range(m):
        if wsum[j] > 0.0:
            for q in range(3):
                mom[j, q] /= wsum[j]
    return n, power, wsum, z, t, b, mom


@njit(cache=True)
def principal_axes(mom, t, b):
    """(major axis (m, 3), sigma (m, 2) rad, major >= minor >= 0) of the covariances
    [[aa, ab], [ab, bb]] = ``mom`` in the frames (t, b): the closed-form eigen-decomposition of a
    symmetric 2 x 2 matrix, lambda = (aa + bb) / 2 +- hypot((aa - bb) / 2, ab), major axis at
    psi = atan2(2 ab, aa - bb) / 2 from t."""
    m = mom.shape[0]
    axis = np.empty((m, 3))
    sigma = np.empty((m, 2))
    for j in range(m):
        aa, ab, bb = mom[j, 0], mom[j, 1], mom[j, 2]
        half_tr = 0.5 * (aa + bb)
        dev = math.hypot(0.5 * (aa - bb), ab)
        sigma[j, 0] = math.sqrt(max(half_tr + dev, 0.0))
        sigma[j, 1] = math.sqrt(max(half_tr - dev, 0.0))
        psi = 0.5 * math.atan2(2.0 * ab, aa - bb)
        cp, sp = math.cos(psi), math.sin(psi)
        for ch in range(3):
            axis[j, ch] = cp * t[j, ch] + sp * b[j, ch]
    return axis, sigma


@njit(cache=True)
def lobe_moments(labels, geo, ev, lum, sa, lum_sum, omega, light_dir, count, split):
    """Four energy lobes per region (docs/conventions.md, CONV-LOBES), lobe 4 r + 2 h + s of region
    r: h = 1 for the cells whose radiance (luminance) exceeds ``split`` times the region's mean
    radiance, h = 0 for the rest; each of those two parts then cut in two (s) by the great circle
    through its energy centroid across its major axis. Returns (cells, power, unit energy centroid,
    major axis, sigma) of the four lobes (``_lobe_fit``, ``principal_axes``)."""
    k = labels.shape[0]
    comp = np.empty(k, dtype=np.int32)  # 4 count lobes fit in int32: half the memory of int64
    # Split each region into its bright cells and the rest.
    for i in range(k):
        r = labels[i]
        bright = lum_sum[r] > 0.0 and lum[i] * omega[r] > split * lum_sum[r] * sa[i]  # radiance > split x mean
        comp[i] = 2 * r + 1 if bright else 2 * r
    fallback = np.empty((2 * count, 3))
    for j in range(2 * count):
        fallback[j] = light_dir[j // 2]
    n, power, wsum, z, t, b, mom = _lobe_fit(comp, 2 * count, geo, ev, lum, fallback)
    # Cut each part across the major axis of its covariance.
    axis, _ = principal_axes(mom, t, b)
    for i in range(k):
        j = comp[i]
        d0, d1, d2 = _dir(geo, i)
        side = d0 * axis[j, 0] + d1 * axis[j, 1] + d2 * axis[j, 2] > 0.0
        comp[i] = 2 * j + 1 if side else 2 * j
    fallback = np.empty((4 * count, 3))
    for j in range(4 * count):
        fallback[j] = z[j // 2]
    n, power, wsum, z, t, b, mom = _lobe_fit(comp, 4 * count, geo, ev, lum, fallback)
    tangent, sigma = principal_axes(mom, t, b)
    return n, power, z, tangent, sigma


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def summed_area_energy(e):
    """(nv+1, nu+1) summed-area table of e alone: ``summed_area_tables``' second table, the same bits."""
    nv, nu = e.shape
    s = np.zeros((nv + 1, nu + 1))
    for j in range(nv):
        r1 = 0.0
        for i in range(nu):
            r1 += e[j, i]
            s[j + 1, i + 1] = s[j, i + 1] + r1
    return s


@njit(cache=True, nogil=True)
def label_runs(labels):
    """(runs, 2) int64 [value, length] of a label array, in one pass (no (K,) temporaries)."""
    if labels.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.int64)
    n = 1
    for i in range(1, labels.shape[0]):
        n += labels[i] != labels[i - 1]
    out = np.empty((n, 2), dtype=np.int64)
    r = 0
    start = 0
    for i in range(1, labels.shape[0] + 1):
        if i == labels.shape[0] or labels[i] != labels[i - 1]:
            out[r, 0] = labels[start]
            out[r, 1] = i - start
            r += 1
            start = i
    return out


# ---- the fused, parallel passes of ``lightset.region_lights`` ---------------------------------------
#
# ``region_stats``, ``region_spread`` and ``lobe_moments`` above take nine passes over the cells, find
# a lat-long cell's row and column by an integer division in each, and run on one core. The passes
# below give the same bits in five: every pass that needs only what an earlier one summed is fused
# with it, a cell's row and column are counted, not divided, a cell's lobe is recomputed from its
# region's sums (no (K,) lobe array), and median-cut rectangles are visited as rectangles (no labels
# read). They run on every core and stay deterministic whatever the thread count: each region has one
# owning chunk (``region_owners``), whose thread (``_run_chunks``; the kernels release the GIL) sums
# that region's cells in index order, as the serial kernels do, so every sum has the serial kernels'
# bits (tests/test_region_passes.py pins them against those twins for 1, 2, 3 and 5 chunks). Python
# threads, not a Numba parallel loop: under Numba 0.68 a parallel loop lost the conditional stores made
# through a tuple of arrays (``first[r] = i`` stayed -1).


def region_owners(labels, count, chunks):
    """(cells per region (count,) int64, owning chunk of each region (count,) int64), or None when a
    label is outside [0, count): regions in index order, cut into ``chunks`` runs of about K / chunks
    cells each (a chunk's share of the work)."""
    n = _count_labels(labels, count)
    if n is None:
        return None
    start = np.cumsum(n) - n
    k = max(int(labels.shape[0]), 1)
    owner = np.minimum((start + n // 2) * chunks // k, chunks - 1).astype(np.int64)
    return n, owner


@njit(cache=True, nogil=True)
def _count_labels(labels, count):
    """Cells per region in one pass, or None when a label is outside [0, count)."""
    n = np.zeros(count, dtype=np.int64)
    for i in range(labels.shape[0]):
        r = labels[i]
        if r < 0 or r >= count:
            return None
        n[r] += 1
    return n


@njit(inline="always")
def _dir_at(geo, i, j, c):
    """``_dir`` with the lat-long cell's row j and column c given (counted by the caller)."""
    d, w, st, ct, sp, cp = geo
    if w > 0:
        return st[j] * sp[c], ct[j], -st[j] * cp[c]  # frame.direction_from_angles, the same products
    return d[i, 0], d[i, 1], d[i, 2]


@njit(inline="always")
def _bright(li, sai, r, lum_sum, omega, split):
    """Whether a cell of luminance ``li`` and solid angle ``sai`` is in region r's bright part
    (``lobe_moments``' first split, CONV-LOBES)."""
    return lum_sum[r] > 0.0 and li * omega[r] > split * lum_sum[r] * sai


@njit(inline="always")
def _log_moments(d0, d1, d2, z, t, b, j):
    """(u, v, ok) of the log map of (d0, d1, d2) about lobe j's axis z[j] in its frame (t, b)
    (``_lobe_fit``'s second moments, the same operations)."""
    cos = d0 * z[j, 0] + d1 * z[j, 1] + d2 * z[j, 2]
    px = d0 - cos * z[j, 0]
    py = d1 - cos * z[j, 1]
    pz = d2 - cos * z[j, 2]
    s = math.sqrt(px * px + py * py + pz * pz)
    if s <= 0.0:
        return 0.0, 0.0, False
    f = math.atan2(s, cos) / s  # exact near the axis
    u = f * (px * t[j, 0] + py * t[j, 1] + pz * t[j, 2])
    v = f * (px * b[j, 0] + py * b[j, 1] + pz * b[j, 2])
    return u, v, True


@njit(inline="always")
def _lobe_of(geo, li, sai, i, row, col, r, lum_sum, omega, split, axis1):
    """Cell i's lobe 4 r + 2 h + s (``lobe_moments``' two splits) and its direction."""
    d0, d1, d2 = _dir_at(geo, i, row, col)
    j = 2 * r + 1 if _bright(li, sai, r, lum_sum, omega, split) else 2 * r
    side = d0 * axis1[j, 0] + d1 * axis1[j, 1] + d2 * axis1[j, 2] > 0.0
    return (2 * j + 1 if side else 2 * j), d0, d1, d2


# Each pass is a driver (``_*_chunk``) that runs its body over the cells of the regions a chunk owns,
# in index order: the regions' rectangles when ``rects`` (count, 4) [u0, u1, v0, v1] gives them (a
# lat-long grid in its own frame cut by median cut or variance: no labels are read, and a row's solid
# angle is read once, the partition's ``np.repeat`` of its row values), else every cell's label.
# The five drivers share one text, each with its body written in twice: the body as an inlined
# helper storing into the arrays passed to it ran about 15x slower (sums at 2048x1024: 77 against
# 5 ns a cell; measured, the cause in Numba's code not pinned down).

@njit(cache=True, nogil=True)
def _sums_chunk(chunk, labels, rects, width, sa, owner, a):
    """Pass 1's body (``region_pass_sums``) over the cells of the regions ``chunk`` owns, in index order."""
    ev, lum, power, omega, lum_sum, first = a
    if rects.shape[0] > 0:
        for r in range(owner.shape[0]):
            if owner[r] != chunk:
                continue
            u0, u1, v0, v1 = rects[r, 0], rects[r, 1], rects[r, 2], rects[r, 3]
            for row in range(v0, v1):
                base = row * width
                sai = sa[base + u0]  # a lat-long row's cells share their solid angle (LatLong.solid_angles)
                for col in range(u0, u1):
                    i = base + col
                    power[r, 0] += _irr(ev, i, 0)
                    power[r, 1] += _irr(ev, i, 1)
                    power[r, 2] += _irr(ev, i, 2)
                    omega[r] += sai
                    lum_sum[r] += lum[i]
                    if first[r] < 0:
                        first[r] = i
        return
    k = labels.shape[0]
    w_ = width if width > 0 else k
    row = 0
    col = 0
    for i in range(k):
        r = labels[i]
        if owner[r] == chunk:
            sai = sa[i]
            power[r, 0] += _irr(ev, i, 0)
            power[r, 1] += _irr(ev, i, 1)
            power[r, 2] += _irr(ev, i, 2)
            omega[r] += sai
            lum_sum[r] += lum[i]
            if first[r] < 0:
                first[r] = i
        col += 1
        if col == w_:
            col = 0
            row += 1


@njit(cache=True, nogil=True)
def _centroids_chunk(chunk, labels, rects, width, sa, owner, a):
    """Pass 2's body (``region_pass_centroids``) over the cells of the regions ``chunk`` owns, in index order."""
    geo, lum, lum_sum, omega, split, c, wsum, c1, wsum1 = a
    if rects.shape[0] > 0:
        for r in range(owner.shape[0]):
            if owner[r] != chunk:
                continue
            u0, u1, v0, v1 = rects[r, 0], rects[r, 1], rects[r, 2], rects[r, 3]
            for row in range(v0, v1):
                base = row * width
                sai = sa[base + u0]  # a lat-long row's cells share their solid angle (LatLong.solid_angles)
                for col in range(u0, u1):
                    i = base + col
                    x, y, z = _dir_at(geo, i, row, col)
                    li = lum[i]
                    w = li if lum_sum[r] > 0.0 else sai
                    wsum[r] += w
                    c[r, 0] += w * x
                    c[r, 1] += w * y
                    c[r, 2] += w * z
                    j = 2 * r + 1 if _bright(li, sai, r, lum_sum, omega, split) else 2 * r
                    c1[j, 0] += li * x
                    c1[j, 1] += li * y
                    c1[j, 2] += li * z
                    wsum1[j] += li
        return
    k = labels.shape[0]
    w_ = width if width > 0 else k
    row = 0
    col = 0
    for i in range(k):
        r = labels[i]
        if owner[r] == chunk:
            sai = sa[i]
            x, y, z = _dir_at(geo, i, row, col)
            li = lum[i]
            w = li if lum_sum[r] > 0.0 else sai
            wsum[r] += w
            c[r, 0] += w * x
            c[r, 1] += w * y
            c[r, 2] += w * z
            j = 2 * r + 1 if _bright(li, sai, r, lum_sum, omega, split) else 2 * r
            c1[j, 0] += li * x
            c1[j, 1] += li * y
            c1[j, 2] += li * z
            wsum1[j] += li
        col += 1
        if col == w_:
            col = 0
            row += 1


@njit(cache=True, nogil=True)
def _spread_chunk(chunk, labels, rects, width, sa, owner, a):
    """Pass 3's body (``region_pass_spread``) over the cells of the regions ``chunk`` owns, in index order."""
    geo, lum, lum_sum, omega, split, axis, z1, t1, b1, s2, best, rep, mom = a
    if rects.shape[0] > 0:
        for r in range(owner.shape[0]):
            if owner[r] != chunk:
                continue
            u0, u1, v0, v1 = rects[r, 0], rects[r, 1], rects[r, 2], rects[r, 3]
            for row in range(v0, v1):
                base = row * width
                sai = sa[base + u0]  # a lat-long row's cells share their solid angle (LatLong.solid_angles)
                for col in range(u0, u1):
                    i = base + col
                    d0, d1, d2 = _dir_at(geo, i, row, col)
                    li = lum[i]
                    w = li if lum_sum[r] > 0.0 else sai
                    cx = d1 * axis[r, 2] - d2 * axis[r, 1]
                    cy = d2 * axis[r, 0] - d0 * axis[r, 2]
                    cz = d0 * axis[r, 1] - d1 * axis[r, 0]
                    cos = d0 * axis[r, 0] + d1 * axis[r, 1] + d2 * axis[r, 2]
                    ang = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), cos)  # exact near 0
                    s2[r] += w * ang * ang
                    if cos > best[r]:
                        best[r] = cos
                        rep[r] = i
                    j = 2 * r + 1 if _bright(li, sai, r, lum_sum, omega, split) else 2 * r
                    u, v, ok = _log_moments(d0, d1, d2, z1, t1, b1, j)
                    if ok:
                        mom[j, 0] += li * u * u
                        mom[j, 1] += li * u * v
                        mom[j, 2] += li * v * v
        return
    k = labels.shape[0]
    w_ = width if width > 0 else k
    row = 0
    col = 0
    for i in range(k):
        r = labels[i]
        if owner[r] == chunk:
            sai = sa[i]
            d0, d1, d2 = _dir_at(geo, i, row, col)
            li = lum[i]
            w = li if lum_sum[r] > 0.0 else sai
            cx = d1 * axis[r, 2] - d2 * axis[r, 1]
            cy = d2 * axis[r, 0] - d0 * axis[r, 2]
            cz = d0 * axis[r, 1] - d1 * axis[r, 0]
            cos = d0 * axis[r, 0] + d1 * axis[r, 1] + d2 * axis[r, 2]
            ang = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), cos)  # exact near 0
            s2[r] += w * ang * ang
            if cos > best[r]:
                best[r] = cos
                rep[r] = i
            j = 2 * r + 1 if _bright(li, sai, r, lum_sum, omega, split) else 2 * r
            u, v, ok = _log_moments(d0, d1, d2, z1, t1, b1, j)
            if ok:
                mom[j, 0] += li * u * u
                mom[j, 1] += li * u * v
                mom[j, 2] += li * v * v
        col += 1
        if col == w_:
            col = 0
            row += 1


@njit(cache=True, nogil=True)
def _lobes_chunk(chunk, labels, rects, width, sa, owner, a):
    """Pass 4's body (``region_pass_lobes``) over the cells of the regions ``chunk`` owns, in index order."""
    geo, ev, lum, lum_sum, omega, split, axis1, n, power, c, wsum = a
    if rects.shape[0] > 0:
        for r in range(owner.shape[0]):
            if owner[r] != chunk:
                continue
            u0, u1, v0, v1 = rects[r, 0], rects[r, 1], rects[r, 2], rects[r, 3]
            for row in range(v0, v1):
                base = row * width
                sai = sa[base + u0]  # a lat-long row's cells share their solid angle (LatLong.solid_angles)
                for col in range(u0, u1):
                    i = base + col
                    li = lum[i]
                    j, x, y, zz = _lobe_of(geo, li, sai, i, row, col, r, lum_sum, omega, split, axis1)
                    n[j] += 1
                    for ch in range(3):
                        power[j, ch] += _irr(ev, i, ch)
                    c[j, 0] += li * x
                    c[j, 1] += li * y
                    c[j, 2] += li * zz
                    wsum[j] += li
        return
    k = labels.shape[0]
    w_ = width if width > 0 else k
    row = 0
    col = 0
    for i in range(k):
        r = labels[i]
        if owner[r] == chunk:
            sai = sa[i]
            li = lum[i]
            j, x, y, zz = _lobe_of(geo, li, sai, i, row, col, r, lum_sum, omega, split, axis1)
            n[j] += 1
            for ch in range(3):
                power[j, ch] += _irr(ev, i, ch)
            c[j, 0] += li * x
            c[j, 1] += li * y
            c[j, 2] += li * zz
            wsum[j] += li
        col += 1
        if col == w_:
            col = 0
            row += 1


@njit(cache=True, nogil=True)
def _moments_chunk(chunk, labels, rects, width, sa, owner, a):
    """Pass 5's body (``region_pass_moments``) over the cells of the regions ``chunk`` owns, in index order."""
    geo, lum, lum_sum, omega, split, axis1, z, t, b, mom = a
    if rects.shape[0] > 0:
        for r in range(owner.shape[0]):
            if owner[r] != chunk:
                continue
            u0, u1, v0, v1 = rects[r, 0], rects[r, 1], rects[r, 2], rects[r, 3]
            for row in range(v0, v1):
                base = row * width
                sai = sa[base + u0]  # a lat-long row's cells share their solid angle (LatLong.solid_angles)
                for col in range(u0, u1):
                    i = base + col
                    li = lum[i]
                    j, d0, d1, d2 = _lobe_of(geo, li, sai, i, row, col, r, lum_sum, omega, split, axis1)
                    u, v, ok = _log_moments(d0, d1, d2, z, t, b, j)
                    if ok:
                        mom[j, 0] += li * u * u
                        mom[j, 1] += li * u * v
                        mom[j, 2] += li * v * v
        return
    k = labels.shape[0]
    w_ = width if width > 0 else k
    row = 0
    col = 0
    for i in range(k):
        r = labels[i]
        if owner[r] == chunk:
            sai = sa[i]
            li = lum[i]
            j, d0, d1, d2 = _lobe_of(geo, li, sai, i, row, col, r, lum_sum, omega, split, axis1)
            u, v, ok = _log_moments(d0, d1, d2, z, t, b, j)
            if ok:
                mom[j, 0] += li * u * u
                mom[j, 1] += li * u * v
                mom[j, 2] += li * v * v
        col += 1
        if col == w_:
            col = 0
            row += 1


def _run_chunks(kernel, chunks, labels, rects, geo, sa, owner, a):
    """``kernel`` for every chunk, one thread each (the kernels release the GIL; each chunk writes only
    its own regions' sums, so the threads share no element)."""
    width = int(geo[1])
    if chunks == 1:
        kernel(0, labels, rects, width, sa, owner, a)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(chunks, thread_name_prefix="domega-regions") as pool:
        for f in [pool.submit(kernel, t, labels, rects, width, sa, owner, a) for t in range(chunks)]:
            f.result()


def region_pass_sums(labels, rects, geo, ev, lum, sa, owner, chunks):
    """Pass 1: (power, omega, luminance sum, first cell) per region (``region_stats``' first loop)."""
    count = owner.shape[0]
    power = np.zeros((count, 3))
    omega = np.zeros(count)
    lum_sum = np.zeros(count)
    first = np.full(count, -1, dtype=np.int64)
    _run_chunks(_sums_chunk, chunks, labels, rects, geo, sa, owner, (ev, lum, power, omega, lum_sum, first))
    return power, omega, lum_sum, first


def region_pass_centroids(labels, rects, geo, lum, sa, lum_sum, omega, split, owner, chunks):
    """Pass 2: the regions' weighted centroid sums and weights (``region_stats``' second loop) and the
    bright/rest parts' energy centroid sums and luminance sums (``_lobe_fit``'s first loop over
    ``lobe_moments``' first split; part 2 r + bright of region r)."""
    count = owner.shape[0]
    c = np.zeros((count, 3))
    wsum = np.zeros(count)
    c1 = np.zeros((2 * count, 3))
    wsum1 = np.zeros(2 * count)
    _run_chunks(_centroids_chunk, chunks, labels, rects, geo, sa, owner,
                (geo, lum, lum_sum, omega, float(split), c, wsum, c1, wsum1))
    return c, wsum, c1, wsum1


@njit(cache=True)
def lobe_axes(c, fallback):
    """Unit axis per lobe (its energy centroid, or ``fallback`` without energy) and the Duff frame
    about it: ``_lobe_fit``'s step between its two loops, the same operations."""
    m = c.shape[0]
    z = np.zeros((m, 3))
    for j in range(m):
        norm = math.sqrt(c[j, 0] ** 2 + c[j, 1] ** 2 + c[j, 2] ** 2)
        for ch in range(3):
            z[j, ch] = c[j, ch] / norm if norm > 1e-12 else fallback[j, ch]
    t, b = duff_frame(z)
    return z, t, b


@njit(cache=True)
def lobe_covariance(mom, wsum):
    """The second moments over the luminance sums (``_lobe_fit``'s last step), in place."""
    for j in range(mom.shape[0]):
        if wsum[j] > 0.0:
            for q in range(3):
                mom[j, q] /= wsum[j]
    return mom


def region_pass_spread(labels, rects, geo, lum, sa, lum_sum, omega, split, axis, z1, t1, b1, owner, chunks):
    """Pass 3: ``region_spread`` (sum w angle^2 about each light's ``axis``, the cell nearest it) and
    the second moments of the log map of the bright/rest parts about their axes (``_lobe_fit``'s
    second loop over the first split)."""
    count = owner.shape[0]
    s2 = np.zeros(count)
    best = np.full(count, -np.inf)
    rep = np.zeros(count, dtype=np.int64)
    mom = np.zeros((2 * count, 3))
    _run_chunks(_spread_chunk, chunks, labels, rects, geo, sa, owner,
                (geo, lum, lum_sum, omega, float(split), axis, z1, t1, b1, s2, best, rep, mom))
    return s2, rep, mom


def region_pass_lobes(labels, rects, geo, ev, lum, sa, lum_sum, omega, split, axis1, owner, chunks):
    """Pass 4: the four lobes' cells, power, energy centroid sums and luminance sums (``_lobe_fit``'s
    first loop over ``lobe_moments``' second split)."""
    count = owner.shape[0]
    n = np.zeros(4 * count, dtype=np.int64)
    power = np.zeros((4 * count, 3))
    c = np.zeros((4 * count, 3))
    wsum = np.zeros(4 * count)
    _run_chunks(_lobes_chunk, chunks, labels, rects, geo, sa, owner,
                (geo, ev, lum, lum_sum, omega, float(split), axis1, n, power, c, wsum))
    return n, power, c, wsum


def region_pass_moments(labels, rects, geo, lum, sa, lum_sum, omega, split, axis1, z, t, b, owner, chunks):
    """Pass 5: the four lobes' second moments of the log map about their axes (``_lobe_fit``'s second
    loop over the second split)."""
    count = owner.shape[0]
    mom = np.zeros((4 * count, 3))
    _run_chunks(_moments_chunk, chunks, labels, rects, geo, sa, owner,
                (geo, lum, lum_sum, omega, float(split), axis1, z, t, b, mom))
    return mom
