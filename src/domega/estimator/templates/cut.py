"""Kernel template of the light-tree cut (:mod:`domega.estimator.cut`), one module per BRDF.

Read as text by :func:`domega.estimator.cut._cut_kernels`, never imported: the generator drops
the import of the placeholders and defines, ahead of this text, the generated ``brdf`` (the BRDF)
and ``brdf_interval`` with the constants ``_NEEDS_RW`` and ``_NEEDS_NH`` (its enclosure over a
cone, from the lobes' enclosures). Each point's cut is sequential, its sums in a fixed order.
"""

import numpy as np
from numba import njit

from domega.estimator.cut import cap_range, half_range, heap_pop, heap_push
from domega.estimator.templates._placeholders import _NEEDS_NH, _NEEDS_RW, brdf, brdf_interval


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
