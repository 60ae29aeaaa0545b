"""A binary max-heap of (key, slot) pairs in two flat arrays, for Numba kernels.

The prefilter's cut (:mod:`domega.engine.prefilter`) refines the node of largest bound first; the
light-tree cut of the estimators uses priority classes instead (CONV-CUT).
"""

from __future__ import annotations

from numba import njit
@njit(inline="always", cache=True, error_model="numpy")
def heap_push(key, slot, n, k, s):
    """Push (k, s) onto the max-heap key[:n], slot[:n]; returns the new size."""
    i = n
    while i > 0:
        parent = (i - 1) >> 1
        if key[parent] >= k:
            break
        key[i] = key[parent]
        slot[i] = slot[parent]
        i = parent
    key[i] = k
    slot[i] = s
    return n + 1


@njit(inline="always", cache=True, error_model="numpy")
def heap_pop(key, slot, n):
    """Remove the largest entry of key[:n]; returns (its slot, the new size)."""
    top = slot[0]
    n -= 1
    k, s = key[n], slot[n]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and key[c + 1] > key[c]:
            c += 1
        if key[c] <= k:
            break
        key[i] = key[c]
        slot[i] = slot[c]
        i = c
    if n > 0:
        key[i] = k
        slot[i] = s
    return top, n


