"""The ``absorb`` policy: negative values paid for by their positive neighbours.

Lossy codecs (DWAB) ring around bright sources: the file encodes overshoot and undershoot, and
their signed sum is the scene's energy. Clamping keeps the overshoot and deletes the undershoot,
adding energy that was never there (+13.5% on ``sky.exr``); keeping the negatives is faithful for
sums but breaks every use of the map as a density. Absorbing keeps both properties:

for each channel, every cell with negative R^Delta (seed Eq. 12) takes its deficit out of the
nearest cells with positive R^Delta, nearest by angle between cell centres (a solid-angle
neighbourhood, valid on any partition, where lat-long rows near the poles are tiny). The
neighbourhood grows, nearest first, until its positive energy can pay; every positive cell in it
then gives the same fraction of its energy, so no cell turns negative. Afterwards nothing is
negative and sum R^Delta is unchanged per channel (to rounding). Cells are treated from the most
negative, ties by index, so the result is deterministic.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import DomegaError
from .kd import drop_positive, nearest_positive, positive_counts, search_tree

#: room for this many neighbours first (the search's arrays grow as a neighbourhood needs)
FIRST_NEIGHBOURS = 16


def absorb_negative(irradiance: np.ndarray, directions, source: str = "map") -> tuple[np.ndarray, dict]:
    """Absorb negative R^Delta (K, 3) into positive neighbours; return it and statistics.

    ``directions``: (K, 3), or a function of an array of cell indices returning theirs.
    """
    e = np.array(irradiance, dtype=np.float64)
    return absorb_radiance(e, np.ones(len(e)), directions, source, out=e)


def absorb_radiance(radiance: np.ndarray, solid_angles: np.ndarray, directions, source: str,
                    out: np.ndarray | None = None, grid: tuple[int, int] | None = None,
                    totals: np.ndarray | None = None, negatives: tuple | None = None) -> tuple[np.ndarray, dict]:
    """The absorbed radiance (K, 3) of a map with ``radiance`` (K, 3) on cells of ``solid_angles``,
    and the statistics: the policy runs on R^Delta = R Delta omega (seed Eq. 12) one channel at a
    time, and only the cells it changed get a new radiance (R^Delta / Delta omega); every other
    value is kept bit for bit. ``out``: where to write it (default a copy of ``radiance``; it may
    be ``radiance`` itself).

    ``directions``: the cells' centre directions (K, 3), or a function of an array of cell indices
    returning theirs. ``grid`` = (W, H) says the cells are a lat-long grid (cell j W + i at row j,
    column i; :meth:`~domega.sphere.Partition.uv_grid`): then only the cells within an angle
    ``radius`` of a negative cell take part (found from the grid, no direction computed for the
    others), which gives the same result as searching every cell whenever no neighbourhood
    reaches past ``radius``; otherwise the radius grows 4x and the policy runs again.

    ``totals`` and ``negatives``: the signed channel sums and the per-channel negative cells from
    the caller's pass of ``policies.negative_statistics`` (else they are found here).
    """
    sa = np.ascontiguousarray(solid_angles, dtype=np.float64)
    # Per channel: the total R^Delta (seed Eq. 12; blocked sums) and the cells where it is negative,
    # in one compiled pass over the map, no (K,) temporary.
    r = np.ascontiguousarray(radiance)
    if totals is None:
        from .policies import negative_statistics  # policies imports this module

        stats = negative_statistics(r, sa)
        totals, negatives = stats.signed, stats.negatives
    total = np.array(totals, dtype=np.float64)
    negatives = list(negatives if negatives is not None else _negative_cells(r, sa))
    del r
    bad = np.flatnonzero(total <= 0.0)
    if len(bad):
        ch = "RGB"[bad[0]]
        raise DomegaError(f"{source}: the total power of channel {ch} is {total[bad[0]]:.4g} <= 0, so its negative "
                          "values cannot be absorbed; the file is broken (use --negative keep or clamp to force it)")
    if out is None:  # a copy, float32 kept as float32
        out = np.array(radiance, dtype=np.float32 if radiance.dtype == np.float32 else np.float64)
    k = len(sa)
    if not any(len(n) for n in negatives):
        return out, {"absorb_max_angle_deg": 0.0, "absorb_relocated_fraction": 0.0,
                     "absorb_relocated_fraction_rgb": [0.0, 0.0, 0.0]}
    get = directions if callable(directions) else (lambda cells: directions[cells])
    anyneg = np.unique(np.concatenate(negatives))
    radius = WINDOW_RADIUS if grid is not None else np.inf
    while True:
        if radius >= np.pi or grid is None:
            cand = None  # every cell
            d = directions(np.arange(k)) if callable(directions) else directions
            radius = np.inf
        else:
            w, h = grid
            mask = np.zeros(k, dtype=np.bool_)
            _mark_window(anyneg, w, h, radius, mask)
            cand = np.flatnonzero(mask)
            del mask
            d = get(cand)
        d = np.ascontiguousarray(d, dtype=np.float64)
        result = _absorb_on(radiance, sa, d, cand, negatives, radius)
        if result is not None:
            break
        radius *= 4.0
    changes, moved, max_chord = result
    for c, (t, values) in enumerate(changes):
        was = radiance[t, c] * sa[t]  # radiance[:, c] is not written before this line
        # Cells whose R^Delta the absorption left as it was keep their radiance bit for bit.
        new = np.where(values == was, radiance[t, c], values / sa[t])
        if out.dtype == np.float32:  # float32 storage: round so that the channel's sum is kept
            new = _round_keeping_sum(new, values, sa[t], values != was)
        out[t, c] = new
    from .envmap import LUMINANCE_WEIGHTS

    max_angle = 2.0 * np.arcsin(min(1.0, max_chord / 2.0))
    stats = {
        "absorb_max_angle_deg": float(np.degrees(max_angle)),
        "absorb_relocated_fraction": float((moved @ LUMINANCE_WEIGHTS) / (total @ LUMINANCE_WEIGHTS)),
        "absorb_relocated_fraction_rgb": [float(v) for v in moved / total],
    }
    return out, stats


@njit(cache=True)
def _negative_cells(r, sa):
    """The cells with a negative R^Delta, per channel, in index order (counted, then listed)."""
    counts = np.zeros(3, dtype=np.int64)
    for j in range(r.shape[0]):
        for c in range(3):
            if np.float64(r[j, c]) * sa[j] < 0.0:
                counts[c] += 1
    out = (np.empty(counts[0], dtype=np.int64), np.empty(counts[1], dtype=np.int64),
           np.empty(counts[2], dtype=np.int64))
    n = np.zeros(3, dtype=np.int64)
    for j in range(r.shape[0]):
        for c in range(3):
            if np.float64(r[j, c]) * sa[j] < 0.0:
                out[c][n[c]] = j
                n[c] += 1
    return out


def _round_keeping_sum(new, values, sa, changed):
    """Float32 radiance of the changed cells whose R^Delta (radiance x sa) sums to that of
    ``values`` to float64 rounding: each cell's float32 rounding error is carried into the next
    changed cell, the largest R^Delta first, so what is left is below the rounding of the smallest
    (a map stored in float32 keeps absorb's 'total power unchanged'). No value turns negative;
    zeros stay zero."""
    idx = np.flatnonzero(changed & (values > 0.0))
    idx = idx[np.argsort(-values[idx], kind="stable")]
    out = new.astype(np.float32)
    _carry_rounding(idx, values, sa, out)
    return out


@njit(cache=True)
def _carry_rounding(idx, values, sa, out):
    carry = 0.0
    for i in idx:
        target = values[i] + carry
        x = np.float32(target / sa[i]) if target > 0.0 else np.float32(0.0)
        carry = target - np.float64(x) * sa[i]
        out[i] = x


#: the first search radius (rad) around negative cells on a lat-long grid: 2 degrees (the shared
#: maps move energy at most 0.7 degrees)
WINDOW_RADIUS = float(np.radians(2.0))


def _absorb_on(radiance, sa, d, cand, negatives, radius):
    """Run the policy on the cells ``cand`` (None: all) with directions d; None if a
    neighbourhood reached past ``radius`` (then cells outside ``cand`` might have been nearer)."""
    tree = search_tree(d)
    moved = np.zeros(3)
    max_chord = 0.0
    changes = []
    chord_limit = 2.0 * np.sin(min(np.pi, radius) / 2.0) if np.isfinite(radius) else np.inf
    for c in range(3):
        neg = negatives[c]
        if len(neg) == 0:
            changes.append((np.zeros(0, dtype=np.int64), np.zeros(0)))
            continue
        cells = cand if cand is not None else slice(None)
        col = radiance[cells, c] * sa[cells]  # seed Eq. 12 on the cells taking part
        local = neg if cand is None else np.searchsorted(cand, neg)
        local = local[np.lexsort((neg, col[local]))]  # the most negative first, ties by cell index
        mark = np.zeros(len(col), dtype=np.bool_)
        moved[c], chord, ok = _absorb_channel(d, *tree, col, local, mark, FIRST_NEIGHBOURS, chord_limit)
        if not ok:
            return None
        max_chord = max(max_chord, chord)
        t = np.flatnonzero(mark)
        changes.append((t if cand is None else cand[t], col[t]))
    return changes, moved, max_chord


@njit(cache=True)
def _mark_window(cells, w, h, radius, mask):
    """Mark every cell of a W x H lat-long grid within angle ``radius`` of a cell in ``cells``
    (sorted; a superset: one row and one column of margin). Row by row: each nearby cell adds its
    run of columns to a difference array, and one pass over the row marks their union."""
    dt = np.pi / h
    dp = 2.0 * np.pi / w
    s2 = np.sin(0.5 * radius)
    rows = int(np.ceil(radius / dt)) + 1
    n = cells.shape[0]
    if n == 0:
        return
    diff = np.zeros(w + 1, dtype=np.int64)
    lo = 0
    hi = 0
    for jj in range(max(0, cells[0] // w - rows), min(h, cells[n - 1] // w + rows + 1)):
        while hi < n and cells[hi] // w <= jj + rows:
            hi += 1
        while lo < hi and cells[lo] // w < jj - rows:
            lo += 1
        if lo == hi:
            continue
        stt = np.sin((jj + 0.5) * dt)
        full = False
        last_row = -1
        half = 0
        for t in range(lo, hi):
            j, i = cells[t] // w, cells[t] % w
            if j != last_row:  # the run's half-width depends on the two rows only
                last_row = j
                # angle <= radius needs sin(theta) sin(theta') sin^2(dphi / 2) <= sin^2(radius / 2)
                ss = np.sqrt(np.sin((j + 0.5) * dt) * stt)
                half = w if ss <= s2 else int(np.ceil(2.0 * np.arcsin(s2 / ss) / dp)) + 1
            if 2 * half + 1 >= w:
                full = True
                break
            a, b = i - half, i + half  # columns a..b, modulo w
            if a < 0:
                diff[a + w] += 1
                diff[w] -= 1
                diff[0] += 1
                diff[b + 1] -= 1
            elif b >= w:
                diff[a] += 1
                diff[w] -= 1
                diff[0] += 1
                diff[b - w + 1] -= 1
            else:
                diff[a] += 1
                diff[b + 1] -= 1
        run = 0
        for ii in range(w):
            run += diff[ii]
            diff[ii] = 0
            if full or run > 0:
                mask[jj * w + ii] = True
        diff[w] = 0


@njit(cache=True)
def _absorb_channel(d, order, start, end, left, right, box, col, neg, mark, first, chord_limit):
    """Each negative cell (in the order given) pays its deficit out of its nearest positive cells
    (module docstring), taken nearest first until they can pay; returns the energy moved, the
    largest chord to a paying cell, and False as soon as a neighbourhood reaches past
    ``chord_limit`` or runs out of cells."""
    count, parent, leaf_of = positive_counts(order, start, end, left, right, col)
    moved = 0.0
    max_chord = 0.0
    hk = np.empty(4 * first)
    hs = np.empty(4 * first, dtype=np.int64)
    idx = np.empty(first, dtype=np.int64)
    d2 = np.empty(first)
    for i in neg:
        deficit = -col[i]
        moved += deficit
        x, y, z = np.float64(d[i, 0]), np.float64(d[i, 1]), np.float64(d[i, 2])
        n, avail, hk, hs, idx, d2 = nearest_positive(d, order, start, end, left, right, box, count, col,
                                                     x, y, z, deficit, hk, hs, idx, d2)
        if chord_limit < np.inf and avail < deficit:
            return moved, max_chord, False  # cells outside the window might pay
        mark[i] = True
        col[i] = 0.0
        if n == 0:
            continue
        # The smallest neighbourhood that can pay; every positive cell in it gives the same fraction.
        take = min(1.0, deficit / avail) if avail > 0.0 else 1.0
        for j in range(n):
            p = idx[j]
            col[p] = col[p] * (1.0 - take)
            mark[p] = True
            if not col[p] > 0.0:
                drop_positive(count, parent, leaf_of, p)
        chord = np.sqrt(d2[n - 1])
        if chord > chord_limit:
            return moved, max_chord, False
        max_chord = max(max_chord, chord)
    return moved, max_chord, True
