"""k-d splits of unit directions, in compiled code: the one routine behind the reference's tile
order, the cut's light tree and the ``absorb`` policy's nearest-neighbour search.

A node of points is cut across the widest coordinate extent of its directions (the longest side
of their axis-aligned box; the first axis on a tie). Its ``first`` part is the ``count`` points
with the smallest coordinate on that axis, ties broken by the point's index, so the split is a
function of the point set alone (not of the order the points arrive in): the result is
deterministic and the same on every machine. The cut is found by selection (Hoare quickselect
with a median-of-three pivot, on (key, index) pairs), O(n) per node, so a balanced tree of K
points costs O(K log K) (each level touches every point once), where a sort per node would cost
O(K log^2 K).

* :func:`kd_nodes` builds the nodes, depth first, the first child before the second: with
  ``tile = 1`` the median tree of :mod:`domega.selection.tree` (one point per leaf, the first child
  holding floor(n/2)), with ``tile = 64`` the tile order of :mod:`domega.estimator.reference`
  (the first child holds a whole number of tiles, ceil(n/tile)//2 of them; leaves hold at most
  ``tile`` points). ``midpoint`` cuts at the middle of the side instead (the cut's other split),
  falling back to the median when one side would be empty.
* :func:`nearest_positive` takes the nearest points with positive weight one by one (chord
  distance, exact in float64, ties by index) until their weights reach a need, best first through a
  k-d tree whose leaves are runs of its order, with a bounding box and a count of positive points
  per node.

The tile order and the light tree are kept in the set-up cache (:mod:`.cache`), keyed by their own
modules' source: a change here that changes a split must bump :data:`.cache.FORMAT`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _less(ka, ia, kb, ib):
    return ka < kb or (ka == kb and ia < ib)


@njit(cache=True)
def _select(order, pts, ax, lo, hi, kth):
    """Permute order[lo:hi] (and the coordinates pts (3, K) with it, pts[:, j] being those of
    point order[j]) so that its first ``kth`` entries are the ``kth`` smallest by
    (pts[ax], index): Wirth's selection with a median-of-three pivot."""
    key = pts[ax]
    target = lo + kth  # the first position of the second part
    left, right = lo, hi - 1
    while right > left:
        # Median of three as pivot: sorted and reversed runs stay O(n).
        mid = left + (right - left) // 2
        a, b, c = left, mid, right
        if _less(key[b], order[b], key[a], order[a]):
            a, b = b, a
        if _less(key[c], order[c], key[b], order[b]):
            b = c
            if _less(key[b], order[b], key[a], order[a]):
                b = a
        pk, pi = key[b], order[b]
        i, j = left, right
        while i <= j:
            while _less(key[i], order[i], pk, pi):
                i += 1
            while _less(pk, pi, key[j], order[j]):
                j -= 1
            if i <= j:
                t = order[i]
                order[i] = order[j]
                order[j] = t
                for c in range(3):
                    v = pts[c, i]
                    pts[c, i] = pts[c, j]
                    pts[c, j] = v
                i += 1
                j -= 1
        # Now [left, j] <= pivot <= [i, right], and (j, i) holds the pivot if j + 1 < i.
        if target - 1 <= j:
            right = j
        elif target - 1 >= i:
            left = i
        else:
            break


@njit(cache=True)
def _widest_axis(pts, lo, hi):
    mn0 = mn1 = mn2 = np.inf
    mx0 = mx1 = mx2 = -np.inf
    for j in range(lo, hi):
        x, y, z = pts[0, j], pts[1, j], pts[2, j]
        mn0 = min(mn0, x)
        mx0 = max(mx0, x)
        mn1 = min(mn1, y)
        mx1 = max(mx1, y)
        mn2 = min(mn2, z)
        mx2 = max(mx2, z)
    ext0, ext1, ext2 = mx0 - mn0, mx1 - mn1, mx2 - mn2
    ax = 0
    best = ext0
    lo_v, hi_v = mn0, mx0
    if ext1 > best:
        ax, best, lo_v, hi_v = 1, ext1, mn1, mx1
    if ext2 > best:
        ax, best, lo_v, hi_v = 2, ext2, mn2, mx2
    return ax, lo_v, hi_v


@njit(cache=True)
def kd_nodes(d, tile, midpoint):
    """Nodes of the k-d split of directions d (K, 3) (module docstring).

    Returns (order, start, end, left, right, count): ``order`` (K,) int64 puts the points in
    leaf order; node i covers positions start[i]:end[i]; left/right are its children (-1 for a
    leaf; right = left + 1); node 0 is the root; ``count`` nodes are used (the arrays hold
    2 ceil(K / tile) - 1).
    """
    k = d.shape[0]
    leaves = max(1, -(-k // tile))
    maxn = 2 * leaves - 1
    order = np.arange(k)
    start = np.empty(maxn, dtype=np.int64)
    end = np.empty(maxn, dtype=np.int64)
    left = np.full(maxn, -1, dtype=np.int64)
    right = np.full(maxn, -1, dtype=np.int64)
    stack = np.empty(maxn + 1, dtype=np.int64)
    pts = np.empty((3, k))  # the coordinates in the current order: every pass reads them in sequence
    for j in range(k):
        for c in range(3):
            pts[c, j] = d[j, c]
    start[0], end[0] = 0, k
    nodes = 1
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        lo, hi = start[node], end[node]
        if hi - lo <= tile:
            continue
        ax, vmin, vmax = _widest_axis(pts, lo, hi)
        mid = lo
        if midpoint:
            # The middle of that side: a two-pointer partition (the arrival order decides the order
            # within each side, which the children's own splits then fix).
            cut = 0.5 * (vmin + vmax)
            i, j = lo, hi - 1
            while i <= j:
                if pts[ax, i] < cut:
                    i += 1
                else:
                    t = order[i]
                    order[i] = order[j]
                    order[j] = t
                    for c in range(3):
                        v = pts[c, i]
                        pts[c, i] = pts[c, j]
                        pts[c, j] = v
                    j -= 1
            mid = i
        if mid <= lo or mid >= hi:
            # A whole number of tiles, the smallest by (coordinate, index); tile 1 is the median.
            mid = lo + (-(-(hi - lo) // tile) // 2) * tile
            _select(order, pts, ax, lo, hi, mid - lo)
        a, b = nodes, nodes + 1
        nodes += 2
        start[a], end[a], start[b], end[b] = lo, mid, mid, hi
        left[node], right[node] = a, b
        stack[top] = b  # popped second: the first part is laid out first
        stack[top + 1] = a
        top += 2
    return order, start, end, left, right, nodes


# ---- nearest neighbours ---------------------------------------------------------------------

#: points per leaf of the search tree
KNN_LEAF = 8


@njit(cache=True)
def search_tree(d):
    """A k-d tree for :func:`nearest_positive`: (order, start, end, left, right, box (N, 6))."""
    order, start, end, left, right, n = kd_nodes(d, KNN_LEAF, False)
    box = np.empty((n, 6))
    for node in range(n - 1, -1, -1):  # children come after their parent
        a = left[node]
        if a < 0:
            for c in range(3):
                box[node, c] = np.inf
                box[node, 3 + c] = -np.inf
            for j in range(start[node], end[node]):
                p = order[j]
                for c in range(3):
                    box[node, c] = min(box[node, c], d[p, c])
                    box[node, 3 + c] = max(box[node, 3 + c], d[p, c])
        else:
            b = right[node]
            for c in range(3):
                box[node, c] = min(box[a, c], box[b, c])
                box[node, 3 + c] = max(box[a, 3 + c], box[b, 3 + c])
    return order, start[:n].copy(), end[:n].copy(), left[:n].copy(), right[:n].copy(), box


@njit(cache=True, inline="always")
def _box_dist2(box, node, x, y, z):
    s = 0.0
    v = (x, y, z)
    for c in range(3):
        lo, hi = box[node, c], box[node, 3 + c]
        if v[c] < lo:
            s += (lo - v[c]) ** 2
        elif v[c] > hi:
            s += (v[c] - hi) ** 2
    return s


@njit(cache=True)
def positive_counts(order, start, end, left, right, weight):
    """Per node of a search tree, how many of its points have weight > 0; with each node's parent
    (-1 at the root) and each point's leaf, so :func:`drop_positive` can keep the counts true."""
    n = start.shape[0]
    count = np.zeros(n, dtype=np.int64)
    parent = np.full(n, -1, dtype=np.int64)
    leaf_of = np.empty(order.shape[0], dtype=np.int64)
    for node in range(n - 1, -1, -1):  # children come after their parent
        a = left[node]
        if a < 0:
            for j in range(start[node], end[node]):
                p = order[j]
                leaf_of[p] = node
                if weight[p] > 0.0:
                    count[node] += 1
        else:
            b = right[node]
            parent[a] = node
            parent[b] = node
            count[node] = count[a] + count[b]
    return count, parent, leaf_of


@njit(cache=True)
def drop_positive(count, parent, leaf_of, p):
    """Point p's weight has fallen to <= 0: take it out of its nodes' counts."""
    node = leaf_of[p]
    while node >= 0:
        count[node] -= 1
        node = parent[node]


@njit(cache=True)
def nearest_positive(d, tree_order, start, end, left, right, box, count, weight, x, y, z, need,
                     hk, hs, out_idx, out_d2):
    """The points p with weight[p] > 0 nearest (x, y, z), in order of (squared chord distance,
    index), taken one by one until their weights sum to at least ``need`` (or none is left).

    A best-first search (nodes keyed by their box's distance, which bounds their points'; at an
    equal key a node is opened before a point is taken, so the order is exactly the sorted one),
    skipping nodes whose ``count`` (:func:`positive_counts`) is 0. Returns (n, the weight sum of
    the n points, and the arrays, which grow as needed: heap keys ``hk``, heap ids ``hs``, the
    points ``out_idx`` and their squared chords ``out_d2``)."""
    n_out = 0
    avail = 0.0
    hn = 0
    if count[0] > 0:
        hk[0] = _box_dist2(box, 0, x, y, z)
        hs[0] = -1  # a node is -1 - node, a point its index: at an equal key nodes come first
        hn = 1
    while hn > 0 and avail < need:
        key, sec = hk[0], hs[0]
        hn -= 1  # pop the root: the last entry moves up and sinks
        if hn > 0:
            lk, ls = hk[hn], hs[hn]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= hn:
                    break
                if c + 1 < hn and _less(hk[c + 1], hs[c + 1], hk[c], hs[c]):
                    c += 1
                if _less(hk[c], hs[c], lk, ls):
                    hk[i], hs[i] = hk[c], hs[c]
                    i = c
                else:
                    break
            hk[i], hs[i] = lk, ls
        if sec >= 0:  # a point: the next nearest
            if n_out == out_idx.shape[0]:
                grown_i = np.empty(2 * n_out, dtype=np.int64)
                grown_d = np.empty(2 * n_out)
                grown_i[:n_out] = out_idx
                grown_d[:n_out] = out_d2
                out_idx, out_d2 = grown_i, grown_d
            out_idx[n_out] = sec
            out_d2[n_out] = key
            n_out += 1
            avail += weight[sec]
            continue
        node = -1 - sec
        a = left[node]
        if a < 0:
            first, last = start[node], end[node]
        else:
            first, last = 0, 0
        # push the node's children, or its positive points
        m = 2 if a >= 0 else last - first
        if hn + m > hk.shape[0]:
            cap = 2 * (hn + m)
            grown_k = np.empty(cap)
            grown_s = np.empty(cap, dtype=np.int64)
            grown_k[:hn] = hk[:hn]
            grown_s[:hn] = hs[:hn]
            hk, hs = grown_k, grown_s
        for t in range(m):
            if a >= 0:
                child = a if t == 0 else right[node]
                if count[child] == 0:
                    continue
                k2, s2 = _box_dist2(box, child, x, y, z), -1 - child
            else:
                p = tree_order[first + t]
                if not weight[p] > 0.0:
                    continue
                k2 = (d[p, 0] - x) ** 2 + (d[p, 1] - y) ** 2 + (d[p, 2] - z) ** 2
                s2 = p
            i = hn
            hn += 1
            while i > 0:
                par = (i - 1) // 2
                if _less(k2, s2, hk[par], hs[par]):
                    hk[i], hs[i] = hk[par], hs[par]
                    i = par
                else:
                    break
            hk[i], hs[i] = k2, s2
    return n_out, avail, hk, hs, out_idx, out_d2
