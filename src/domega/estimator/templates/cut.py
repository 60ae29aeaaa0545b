"""Kernel template of the light-tree cut (:mod:`domega.estimator.cut`), one module per BRDF.

Read as text by :func:`domega.estimator.cut._cut_kernels`, never imported: the generator drops
the import of the placeholders and defines, ahead of this text, the generated ``brdf`` (the BRDF)
and ``brdf_interval`` with the constants ``_NEEDS_RW`` and ``_NEEDS_NH`` (its enclosure over a
cone, from the lobes' enclosures). Each point's cut is sequential, its sums in a fixed order.

The final cut per point (for the cut with visibility, CONV-CUT "the final cut"): ``cut_sum``
with the arrays ``rec_idx`` (P, C) and ``rec_val`` (P, C, 3) writes, for each point, the
elements of its final cut: a node of the class lists or of zero bound as its index ``i >= 0``
with its estimate (power times F_r at the centroid), a point ``j`` (tree order) of a bucket as
``-(j + 1)`` with its exact term R^Delta_j F_r(d_j). Their count is the cut size; only the
first C are written (the caller reruns a point whose cut size exceeds C). With ``None`` for
both, Numba prunes the recording at compile time (a branch on a None-typed argument): the
plain cut is the same machine code, its results bitwise unchanged.
"""

import numpy as np
from numba import njit

from domega.estimator.cut import (LEAF_PRIORITY, QUEUE_CLASSES, QUEUE_SHIFT, STAGED, STAMP_MOST, cap_range_eps,
                                  half_range)
from domega.estimator.staging import stage_tile
from domega.intrinsics import float_bits, prefetch
from domega.estimator.templates._placeholders import _NEEDS_NH, _NEEDS_RW, brdf, brdf_interval


@njit(inline="always", cache=True, error_model="numpy")
def _node(p, pb, nodes, i, nx, ny, nz, ox, oy, oz, rx, ry, rz, co, eps_c=0.0, eps_p=0.0):
    """(estimate rgb, bound rgb) of node i (its record ``nodes[i]``, LightTree.packed or GridTree.packed)
    as a point light at its energy centroid. ``eps_c``, ``eps_p``: 0 for float64 records; for float32
    ones (the grid tree) the slack on the cone's cosines and the relative rounding of the power
    (CONV-CUT, "the grid tree").

    The record is read by index, not as a row view: a view costs a reference-count increment and
    decrement (two calls and atomic operations) per node."""
    x0, x1, x2 = np.float64(nodes[i, 0]), np.float64(nodes[i, 1]), np.float64(nodes[i, 2])
    fr, fg, fb = brdf(p, nx * x0 + ny * x1 + nz * x2, co, ox * x0 + oy * x1 + oz * x2)
    er, eg, eb = np.float64(nodes[i, 9]) * fr, np.float64(nodes[i, 10]) * fg, np.float64(nodes[i, 11]) * fb
    if np.float64(nodes[i, 15]) == -1.0:  # a leaf of one point: exact (-2: a block of several, bounded)
        return er, eg, eb, 0.0, 0.0, 0.0
    cb = np.float64(nodes[i, 6])
    if cb > 0.0:
        # Exact ranges of ci, cio and r.w_i over the cone; an enclosure of n.h.
        sb = np.float64(nodes[i, 7])
        a0, a1, a2 = np.float64(nodes[i, 3]), np.float64(nodes[i, 4]), np.float64(nodes[i, 5])
        na = nx * a0 + ny * a1 + nz * a2
        ci_lo, ci_hi = cap_range_eps(na, cb, sb, eps_c)
        if ci_hi <= 0.0:  # below the horizon of n: every lobe is zero
            return er, eg, eb, 0.0, 0.0, 0.0
        oa = ox * a0 + oy * a1 + oz * a2
        cio_lo, cio_hi = cap_range_eps(oa, cb, sb, eps_c)
        rw_lo, rw_hi, nh_lo, nh_hi = -1.0, 1.0, 0.0, 1.0  # unread unless a lobe needs them
        if _NEEDS_RW:
            rw_lo, rw_hi = cap_range_eps(rx * a0 + ry * a1 + rz * a2, cb, sb, eps_c)
        if _NEEDS_NH:
            nh_lo, nh_hi = half_range(na, oa, np.float64(nodes[i, 8]), co, ci_lo, ci_hi, cio_lo, cio_hi, eps_c)
    else:  # beta >= pi/2: the cone is not convex; take the whole sphere
        ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi = -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, 0.0, 1.0
    t = brdf_interval(p, pb, co, ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi)
    # |sum_k e_k F(d_k) - P F(x)| <= |P| max(F_hi - F(x), F(x) - F_lo); min/max absorb rounding;
    # eps_p |P| |F(x)| covers a float32 record's rounded P (0 for float64 records: the same bits).
    br = np.float64(nodes[i, 12]) * (max(max(t[3], fr) - fr, fr - min(t[0], fr)) + eps_p * abs(fr))
    bg = np.float64(nodes[i, 13]) * (max(max(t[4], fg) - fg, fg - min(t[1], fg)) + eps_p * abs(fg))
    bb = np.float64(nodes[i, 14]) * (max(max(t[5], fb) - fb, fb - min(t[2], fb)) + eps_p * abs(fb))
    return er, eg, eb, br, bg, bb


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
def _leaves(p, nx, ny, nz, ox, oy, oz, co, dirs, irr, perm, lo, hi):
    """The exact sum over the points lo:hi (tree order) of R^Delta_k F_r(d_k); ``perm`` None (the
    point arrays are in tree order) or the tree's order (position j holds point perm[j]).

    Its own function, compiled with reassociation (and contraction) so that LLVM vectorizes the
    sum, as the reference kernel's: deterministic for a given build, the order fixed by the code.
    """
    sr = 0.0
    sg = 0.0
    sb = 0.0
    for i in range(lo, hi):
        j = i if perm is None else perm[i]
        d0, d1, d2 = dirs[j, 0], dirs[j, 1], dirs[j, 2]
        fr, fg, fb = brdf(p, nx * d0 + ny * d1 + nz * d2, co, ox * d0 + oy * d1 + oz * d2)
        sr += irr[j, 0] * fr
        sg += irr[j, 1] * fg
        sb += irr[j, 2] * fb
    return sr, sg, sb


@njit(cache=True, error_model="numpy", fastmath={"reassoc", "contract"})
def _tile_leaf(p, nx, ny, nz, ox, oy, oz, co, staged, slot):
    """The exact sum over a staged tile ``staged[slot]`` (rows x, y, z, R^Delta r, g, b, as
    :func:`domega.estimator.staging.stage_tile` writes them; its padding carries no irradiance) of
    R^Delta_k F_r(d_k), compiled as :func:`_leaves`."""
    sr = 0.0
    sg = 0.0
    sb = 0.0
    for j in range(staged.shape[2]):
        x, y, z = staged[slot, 0, j], staged[slot, 1, j], staged[slot, 2, j]
        fr, fg, fb = brdf(p, nx * x + ny * y + nz * z, co, ox * x + oy * y + oz * z)
        sr += staged[slot, 3, j] * fr
        sg += staged[slot, 4, j] * fg
        sb += staged[slot, 5, j] * fb
    return sr, sg, sb


@njit(inline="always", cache=True, error_model="numpy")
def _staged_slot(grid, tags, staged, tt):
    """The slot of ``staged`` holding tile tt, staged from the map if it is not there (a direct-mapped
    cache of staged tiles per thread: consecutive shading points refine mostly the same leaves; the
    staged values are the same whether cached or not, so the sums do not depend on it)."""
    slot = tt & (tags.shape[0] - 1)
    if tags[slot] != tt:
        tl = grid[9]
        stage_tile(grid[0], grid[1], grid[2], grid[3], grid[4], grid[5], grid[6], grid[7], grid[8],
                   tl[tt, 0], tl[tt, 1], tl[tt, 2], tl[tt, 3], staged[slot, 0], staged[slot, 1], staged[slot, 2],
                   staged[slot, 3], staged[slot, 4], staged[slot, 5])
        tags[slot] = tt
    return slot


@njit(cache=True, error_model="numpy")
def _cut_point(p, pb, nx, ny, nz, ox, oy, oz, tol, budget, bucket, wl, nodes, start, end, dirs, irr,
               perm, head, nxt, snode, sval, rec_idx, rec_val, grid, bufs, eps_c, eps_p, mark, seed, nseed, seed2,
               own, stack, stamp, links):
    """The cut of one shading point: (estimate rgb, bound rgb, nodes evaluated, cut size, points
    summed exactly in buckets); nodes evaluated -1 when the queue's scratch arrays are too small, -2 when
    the replay's ``stack`` is (the caller grows it and redoes the point).

    The nodes of the cut wait in a queue of priority classes (:data:`QUEUE_SHIFT`, CONV-CUT):
    the node refined next is one of the class of the largest bound, within a factor 2^(1/4) of
    it. A popped node of at most ``bucket`` points is not split but summed exactly over its
    points (each a leaf of the tree, evaluated, bound 0): the levels of the tree below that size
    are never visited; a leaf of several points (a block tree's, LightTree.leaf > 1) is summed
    whatever ``bucket`` (it cannot be split), and when the budget cannot pay for its points the cut
    stops there. ``head`` holds -1 on entry and on return. ``rec_idx`` and ``rec_val``:
    None, or this point's rows of the final cut (module docstring).

    ``grid`` None: the points of a leaf are ``dirs``/``irr`` (through ``perm``). Else the tree is a
    grid tree (:mod:`domega.estimator.grid_tree`): ``grid`` is the map's staging arguments and its
    tiles, a leaf's link is -(t + 2) for tile t, and a refined leaf is staged from the map into
    ``bufs`` (six buffers of a tile) and summed there (Numba prunes the other branch: each tree
    gets its own machine code).

    ``mark`` None: the cut starts at the root. Else it starts from a shared cut (CONV-CUT, "Coherence"): the
    inner nodes ``seed[:nseed]`` (closed under parents) are split without being evaluated, their frontier
    evaluated and queued, and the refinement goes on from there (the seed's links read from ``links``, the
    records' field 15 as int32: a seed's inner node is split without its record's cache line being read);
    ``mark`` (a stamp per node) holds the seed's
    membership under the stamp 2 ``stamp``, the nodes this point splits under 2 ``stamp`` + 1; ``seed2``
    receives the next point's seed (this point's splits, and the seed's nodes one of whose children it split)
    and its count is the tenth value returned; ``own`` and ``stack`` are scratch.
    """
    nrec = 0
    n2 = 0
    tags, staged = bufs  # unpacked once: each unpacking is a reference count taken and dropped
    # Loop invariants read once into registers: a load from an array inside the loop cannot be hoisted
    # (the loop stores to arrays that could alias it). ``p`` and ``pb`` are tuples (cut.cut): the BRDF's
    # factors of the shading point alone are then computed once per point, not per node.
    w0, w1, w2 = wl[0], wl[1], wl[2]
    co = nx * ox + ny * oy + nz * oz
    if co <= 0.0:  # w_o below the horizon: every lobe is zero
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0, n2
    rx, ry, rz = 2.0 * co * nx - ox, 2.0 * co * ny - oy, 2.0 * co * nz - oz  # mirror of w_o
    xr = 0.0  # exact part: leaves and nodes with a zero bound
    xg = 0.0
    xb = 0.0
    n_exact = 0
    n_leaves = 0
    tr = 0.0  # running estimate and bound of the nodes in the queue
    tg = 0.0
    tb = 0.0
    ur = 0.0
    ug = 0.0
    ub = 0.0
    nq = 0  # nodes in the queue
    top = 0  # no class above it holds a node
    low = head.shape[0]  # no class below it was used
    nslot = 0
    visited = 0
    node = 0
    kid = 0  # the first child of the popped node
    first = 0  # the first pending node (siblings side by side)
    pending = 1  # the root
    free = -1  # a free slot of the scratch arrays (that of the last popped node)
    overflow = False
    deep = False  # the overflow was the replay's stack
    sp = 0  # the replay's stack of seed nodes to split
    nown = 0
    forced = 0
    if mark is not None:
        forced = 2 * stamp
        if nseed > 0:
            for i in range(nseed):
                mark[seed[i]] = forced
            stack[0] = 0  # the root (the seed is closed under parents)
            sp = 1
            pending = 0
    while True:
        # Evaluate the pending nodes (the root, then the two children of the popped node).
        # Both children are bounded before either is queued: two independent chains of square
        # roots and divisions that the processor overlaps.
        if pending > 0:
            r0 = _node(p, pb, nodes, first, nx, ny, nz, ox, oy, oz, rx, ry, rz, co, eps_c, eps_p)
            r1 = r0
            if pending == 2:
                r1 = _node(p, pb, nodes, first + 1, nx, ny, nz, ox, oy, oz, rx, ry, rz, co, eps_c, eps_p)
        for c in range(pending):
            child = first + c
            e0, e1, e2, b0, b1, b2 = r0 if c == 0 else r1
            visited += 1
            key = w0 * b0 + w1 * b1 + w2 * b2
            if key > 0.0:
                if free >= 0:  # the popped parent's slot
                    slot = free
                    free = -1
                elif nslot == snode.shape[0]:
                    overflow = True
                    break
                else:
                    slot = nslot
                    nslot += 1
                snode[slot, 0] = child
                g = int(nodes[child, 15])
                snode[slot, 1] = g  # its first child (< 0: a leaf), read at its pop
                sval[slot, 0] = e0
                sval[slot, 1] = e1
                sval[slot, 2] = e2
                sval[slot, 3] = b0
                sval[slot, 4] = b1
                sval[slot, 5] = b2
                if g < 0 and end[child] - start[child] > 1:
                    # a leaf of several cells is summed when refined: ranked by its bound per cost (a leaf of
                    # one cell, as in the full tree under a budget, costs one visit and keeps its bound's rank)
                    key = key * LEAF_PRIORITY
                q = min(float_bits(key) >> QUEUE_SHIFT, head.shape[0] - 1)  # a positive float's bits grow with it
                nxt[slot] = head[q]
                head[q] = slot
                top = max(top, q)
                low = min(low, q)
                nq += 1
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
                if rec_idx is not None:
                    if nrec < rec_idx.shape[0]:
                        rec_idx[nrec] = child
                        rec_val[nrec, 0] = e0
                        rec_val[nrec, 1] = e1
                        rec_val[nrec, 2] = e2
                    nrec += 1
        if overflow:
            break
        pending = 0
        if mark is not None:
            # The shared cut first: split the seed's nodes, unevaluated, depth first (a fixed order).
            while pending == 0 and sp > 0:
                sp -= 1
                x = stack[sp]
                k0 = links[x]  # the link from a compact array: a seed's inner nodes are never evaluated
                f0 = mark[k0] == forced
                f1 = mark[k0 + 1] == forced
                if f0 and f1:
                    if sp + 2 > stack.shape[0]:  # a tree deeper than the scratch (any LightTree): the caller
                        overflow = deep = True  # grows it and redoes the point (``stack`` is never rebound here: a
                        break  # rebound array is reference-counted on every pass of the loop, two atomic operations)
                    stack[sp] = k0 + 1
                    stack[sp + 1] = k0
                    sp += 2
                elif f0:
                    stack[sp] = k0
                    sp += 1
                    first = k0 + 1
                    pending = 1
                elif f1:
                    stack[sp] = k0 + 1
                    sp += 1
                    first = k0
                    pending = 1
                else:
                    first = k0
                    pending = 2
            if overflow:
                break
            if pending > 0:
                continue
        while pending == 0:
            # Stop when the bound is within tol of the estimate, or the budget is spent.
            if nq == 0 or visited + 2 > budget:
                break
            est = w0 * (xr + tr) + w1 * (xg + tg) + w2 * (xb + tb)
            if w0 * ur + w1 * ug + w2 * ub <= tol * abs(est):
                break
            while head[top] < 0:
                top -= 1
            s = head[top]
            node = snode[s, 0]
            kid = snode[s, 1]
            lo, hi = start[node], end[node]
            block = kid < 0  # a leaf of several points (a block tree's): summed, never split
            # (a grid tree's inner node is never summed: its cells are staged tile by tile, at its leaves)
            summed = (block or (grid is None and hi - lo <= bucket)) and visited + (hi - lo) <= budget
            if block and not summed:
                break  # the budget cannot sum the block of the largest bound: the cut stops here
            head[top] = nxt[s]
            nq -= 1
            t = head[top]
            if t >= 0:
                # The node most likely refined next (the next of this class, unless a child of this one
                # outranks it): fetch its children's records (two cache lines each) while this one is
                # worked, or, for a leaf, the cache line at every fourth of its points' rows in each array (a hint:
                # rows are 24 bytes, so two cache lines in three of a stored leaf, one row in four of a permuted one)
                # (CONV-CUT, "Prefetch").
                g = snode[t, 1]
                if g >= 0:
                    prefetch(nodes, g, 0)
                    prefetch(nodes, g, 8)
                    prefetch(nodes, g + 1, 0)
                    prefetch(nodes, g + 1, 8)
                elif grid is None:
                    u = snode[t, 0]
                    for i in range(start[u], end[u], 4):
                        j = i if perm is None else perm[i]
                        prefetch(dirs, j, 0)
                        prefetch(irr, j, 0)
                else:  # a grid leaf: the first and last cell of each of its rows in the map
                    tt = -g - 2
                    rad = grid[0]
                    w = grid[1]
                    tl = grid[9]
                    for a in range(tl[tt, 1]):
                        c0 = (tl[tt, 0] + a) * w + tl[tt, 2]
                        prefetch(rad, c0, 0)
                        prefetch(rad, c0 + tl[tt, 3] - 1, 0)
            free = s
            tr -= sval[s, 0]
            tg -= sval[s, 1]
            tb -= sval[s, 2]
            ur -= sval[s, 3]
            ug -= sval[s, 4]
            ub -= sval[s, 5]
            if summed:
                if grid is not None:
                    # A grid leaf: its tile's cells staged from the map and summed exactly.
                    slot = _staged_slot(grid, tags, staged, -kid - 2)
                    e0, e1, e2 = _tile_leaf(p, nx, ny, nz, ox, oy, oz, co, staged, slot)
                    xr += e0
                    xg += e1
                    xb += e2
                    visited += hi - lo
                    n_leaves += hi - lo
                    if rec_idx is not None:
                        for q in range(hi - lo):  # each cell's term, for its own shadow ray
                            d0, d1, d2 = staged[slot, 0, q], staged[slot, 1, q], staged[slot, 2, q]
                            fr, fg, fb = brdf(p, nx * d0 + ny * d1 + nz * d2, co, ox * d0 + oy * d1 + oz * d2)
                            if nrec < rec_idx.shape[0]:
                                rec_idx[nrec] = -(lo + q + 1)
                                rec_val[nrec, 0] = staged[slot, 3, q] * fr
                                rec_val[nrec, 1] = staged[slot, 4, q] * fg
                                rec_val[nrec, 2] = staged[slot, 5, q] * fb
                            nrec += 1
                else:
                    # A small node: its points exactly (cheaper than visiting its subtree).
                    e0, e1, e2 = _leaves(p, nx, ny, nz, ox, oy, oz, co, dirs, irr, perm, lo, hi)
                    xr += e0
                    xg += e1
                    xb += e2
                    visited += hi - lo
                    n_leaves += hi - lo
                    if rec_idx is not None:
                        for i in range(lo, hi):  # each point's term, for its own shadow ray
                            j = i if perm is None else perm[i]
                            d0, d1, d2 = dirs[j, 0], dirs[j, 1], dirs[j, 2]
                            fr, fg, fb = brdf(p, nx * d0 + ny * d1 + nz * d2, co, ox * d0 + oy * d1 + oz * d2)
                            if nrec < rec_idx.shape[0]:
                                rec_idx[nrec] = -(i + 1)
                                rec_val[nrec, 0] = irr[j, 0] * fr
                                rec_val[nrec, 1] = irr[j, 1] * fg
                                rec_val[nrec, 2] = irr[j, 2] * fb
                            nrec += 1
            else:
                pending = 2
                first = kid
                if mark is not None:
                    if nown == own.shape[0]:
                        overflow = True
                        break
                    own[nown] = node
                    nown += 1
                    mark[node] = forced + 1
        if overflow:
            break
        if pending == 0:
            break
    # Final sums over the cut in a fixed order (class by class, from the top), free of the
    # running sums' cancellation; the classes are left empty for the next point.
    br = 0.0
    bg = 0.0
    bb = 0.0
    for q in range(top, low - 1, -1):
        s = head[q]
        while s >= 0:
            xr += sval[s, 0]
            xg += sval[s, 1]
            xb += sval[s, 2]
            br += sval[s, 3]
            bg += sval[s, 4]
            bb += sval[s, 5]
            if rec_idx is not None:
                if nrec < rec_idx.shape[0]:
                    rec_idx[nrec] = snode[s, 0]
                    rec_val[nrec, 0] = sval[s, 0]
                    rec_val[nrec, 1] = sval[s, 1]
                    rec_val[nrec, 2] = sval[s, 2]
                nrec += 1
            s = nxt[s]
        head[q] = -1
    if mark is not None and not overflow:
        # The next point's seed: this point's splits, and the seed's nodes it split further below (a node
        # of the seed none of whose children this point split is dropped, so the shared cut does not grow
        # from point to point).
        for i in range(nseed):
            x = seed[i]
            k0 = links[x]
            if mark[k0] >= forced or mark[k0 + 1] >= forced:
                if n2 == seed2.shape[0]:
                    overflow = True
                    break
                seed2[n2] = x
                n2 += 1
        for i in range(nown):
            if n2 == seed2.shape[0]:
                overflow = True
                break
            seed2[n2] = own[i]
            n2 += 1
    if overflow:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2 if deep else -1, -1, -1, 0
    return xr, xg, xb, br, bg, bb, visited, nq + n_exact + n_leaves, n_leaves, n2


@njit(nogil=True, cache=True, error_model="numpy")
def cut_sum(p, pb, n, wo, tol, budget, bucket, wl, nodes, start, end, dirs, irr, perm, out, bound, evaluated,
            cut_size, leaves, rec_idx, rec_val, grid, eps_c, eps_p, mark, seed_cos, links, stack0):
    """Per shading point s: the cut estimate out[s], its bound, nodes evaluated, cut size and
    points summed exactly in buckets; with ``rec_idx`` and ``rec_val`` not None, its final cut
    (module docstring).

    ``grid``: None, or a grid tree's staging arguments and tiles (:func:`_cut_point`); ``eps_c``,
    ``eps_p`` the records' slack (:func:`_node`). ``mark``: None (every point's cut from the root), or
    a per-thread uint8 array of a stamp per node and, last, the stamp last used: each point's cut starts
    from the shared cut its predecessor in the slab left (CONV-CUT, "Coherence"; ``links`` (N,) int32 the
    records' links, :func:`domega.estimator.cut.tree_links`), unless its normal or
    its view is more than arccos(``seed_cos``) from the predecessor's. Runs without the GIL; the caller
    gives each thread its own slab of points (the first point of a slab starts from the root, so the
    results do not depend on the thread count).
    """
    # per thread, the grid leaves' staged tiles (STAGED slots of 6 x 64 float64; tags -1: empty)
    bufs = (np.full(STAGED, -1, dtype=np.int64), np.empty((STAGED, 6, 64)))
    head = np.full(QUEUE_CLASSES, -1, dtype=np.int64)
    size = min(budget + 2, 4096)  # scratch of the queue, grown (doubled) when a point's cut outgrows it
    nxt = np.empty(size, dtype=np.int64)
    snode = np.empty((size, 2), dtype=np.int64)  # per slot: the node, its first child (< 0: a leaf)
    sval = np.empty((size, 6))
    ssize = size if mark is not None else 1
    seed = np.empty(ssize, dtype=np.int64)  # the shared cut this point starts from, and the next point's
    seed2 = np.empty(ssize, dtype=np.int64)
    own = np.empty(ssize, dtype=np.int64)
    stack = np.empty(stack0 if mark is not None else 1, dtype=np.int64)  # the replay's, grown when too small
    nseed = 0
    stamp = 0
    if mark is not None:
        stamp = mark[mark.shape[0] - 1]
    for s in range(n.shape[0]):
        if nseed > 0:
            dn = n[s, 0] * n[s - 1, 0] + n[s, 1] * n[s - 1, 1] + n[s, 2] * n[s - 1, 2]
            do = wo[s, 0] * wo[s - 1, 0] + wo[s, 1] * wo[s - 1, 1] + wo[s, 2] * wo[s - 1, 2]
            if dn < seed_cos or do < seed_cos:
                nseed = 0  # too far from the predecessor: from the root
        while True:
            stamp += 1  # a new stamp per attempt: the marks of an earlier one never match
            if mark is not None and 2 * stamp + 1 > STAMP_MOST:
                # the stamps would leave a mark's range: every mark cleared, the stamps begun again (a point's
                # seed is its node list, written into the marks afresh at each attempt: nothing is lost)
                mark[:mark.shape[0] - 1] = 0
                stamp = 1
            if rec_idx is None:
                r = _cut_point(p, pb, n[s, 0], n[s, 1], n[s, 2], wo[s, 0], wo[s, 1], wo[s, 2], tol, budget, bucket,
                               wl, nodes, start, end, dirs, irr, perm, head, nxt, snode, sval, None, None, grid, bufs,
                               eps_c, eps_p, mark, seed, nseed, seed2, own, stack, stamp, links)
            else:
                r = _cut_point(p, pb, n[s, 0], n[s, 1], n[s, 2], wo[s, 0], wo[s, 1], wo[s, 2], tol, budget, bucket,
                               wl, nodes, start, end, dirs, irr, perm, head, nxt, snode, sval, rec_idx[s],
                               rec_val[s], grid, bufs, eps_c, eps_p, mark, seed, nseed, seed2, own, stack, stamp, links)
            if r[6] >= 0:
                break
            if r[6] == -2:  # the replay's stack was too small (a tree deeper than it): doubled
                stack = np.empty(2 * stack.shape[0] + 2, dtype=np.int64)
                continue
            size = min(2 * size, budget + 2)  # the point is redone from its seed: same result, same order
            nxt = np.empty(size, dtype=np.int64)
            snode = np.empty((size, 2), dtype=np.int64)
            sval = np.empty((size, 6))
            if mark is not None:
                grown = np.empty(size, dtype=np.int64)
                grown[:nseed] = seed[:nseed]
                seed = grown
                seed2 = np.empty(size, dtype=np.int64)
                own = np.empty(size, dtype=np.int64)
        if mark is not None:
            seed, seed2 = seed2, seed
            nseed = r[9]
        out[s, 0] = r[0]
        out[s, 1] = r[1]
        out[s, 2] = r[2]
        bound[s, 0] = r[3]
        bound[s, 1] = r[4]
        bound[s, 2] = r[5]
        evaluated[s] = r[6]
        cut_size[s] = r[7]
        leaves[s] = r[8]
    if mark is not None:
        mark[mark.shape[0] - 1] = stamp
