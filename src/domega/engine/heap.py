"""A priority queue for Numba kernels: a bucket queue (approximate max-first, O(1) push and pop).

The prefilter's cut (:mod:`domega.engine.prefilter`) refines about the node of largest bound
first, from the bucket queue; the light-tree cut of the estimators uses priority classes instead
(CONV-CUT).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..intrinsics import CLASS_SHIFT, float_bits


# ---- a bucket queue: approximate max-first order, O(1) push and pop ------------------------------
#
# The prefilter's cut needs the node of about the largest bound, not exactly the largest: any order
# of refinement gives a valid bound (CONV-PREFILTER). Keys >= 0 go to the bucket of their priority
# class (``intrinsics.CLASS_SHIFT``: their float64 bits >> 50, four buckets per octave, monotone in
# the key, each spanning a factor of at most 5/4), each bucket a LIFO list through ``nxt``; a pop takes
# from the highest non-empty bucket, so it returns a key above 4/5 of the largest. The live slots are also kept unordered
# in ``slot[:n]`` (``pos`` the inverse) for passes over the whole queue.
#
# One int64 work array ``qi`` holds head (NBUCKET), nxt (cap) and pos (cap); :func:`bucket_reset`
# empties it (only the buckets a previous use touched, recorded in its last two cells).

#: buckets of the queue (the class of a key >= 0, +inf included, is below 8192)
NBUCKET = 8192


@njit(cache=True)
def bucket_workspace(cap):
    """(qi, slot) for a queue of ``cap`` slots, empty."""
    qi = np.empty(NBUCKET + 2 * cap + 2, dtype=np.int64)
    qi[:NBUCKET] = -1  # the heads; nxt and pos are written before they are read
    qi[-2] = NBUCKET  # lowest bucket touched
    qi[-1] = -1  # highest bucket touched
    return qi, np.empty(cap, dtype=np.int64)


@njit(inline="always", cache=True, error_model="numpy")
def bucket_reset(qi):
    """Empty the queue; returns the top bucket (-1: empty)."""
    for b in range(qi[-2], qi[-1] + 1):
        qi[b] = -1
    qi[-2] = NBUCKET
    qi[-1] = -1
    return -1


@njit(inline="always", cache=True, error_model="numpy")
def bucket_push(qi, slot, n, top, k, s):
    """Push slot s with key k >= 0; returns (new size, new top bucket)."""
    b = float_bits(np.float64(k)) >> CLASS_SHIFT
    if b < 0:
        b = 0  # a key of -0.0 or below: the lowest bucket
    elif b >= NBUCKET:
        b = NBUCKET - 1
    cap = slot.shape[0]
    qi[NBUCKET + s] = qi[b]  # nxt[s] = head[b]
    qi[b] = s
    if b > top:
        top = b
    if b < qi[-2]:
        qi[-2] = b
    if b > qi[-1]:
        qi[-1] = b
    slot[n] = s
    qi[NBUCKET + cap + s] = n  # pos[s]
    return n + 1, top


@njit(inline="always", cache=True, error_model="numpy")
def bucket_pop(qi, slot, n, top):
    """Remove a slot of the highest non-empty bucket (n > 0); returns (slot, new size, new top)."""
    while qi[top] < 0:
        top -= 1
    s = qi[top]
    cap = slot.shape[0]
    qi[top] = qi[NBUCKET + s]
    i = qi[NBUCKET + cap + s]
    last = slot[n - 1]
    slot[i] = last
    qi[NBUCKET + cap + last] = i
    return s, n - 1, top
