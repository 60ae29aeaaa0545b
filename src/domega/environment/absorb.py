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
from scipy.spatial import cKDTree

from ..errors import DomegaError


def absorb_negative(irradiance: np.ndarray, directions: np.ndarray, source: str = "map") -> tuple[np.ndarray, dict]:
    """Absorb negative R^Delta (K, 3) into positive neighbours; return it and statistics."""
    e = np.array(irradiance, dtype=np.float64)
    total = e.sum(axis=0)
    bad = np.flatnonzero(total <= 0.0)
    if len(bad):
        ch = "RGB"[bad[0]]
        raise DomegaError(f"{source}: the total power of channel {ch} is {total[bad[0]]:.4g} <= 0, so its negative "
                          "values cannot be absorbed; the file is broken (use --negative keep or clamp to force it)")
    k = len(e)
    tree = None
    max_angle = 0.0
    moved = np.zeros(3)
    for c in range(3):
        col = e[:, c]
        neg = np.flatnonzero(col < 0.0)
        if len(neg) == 0:
            continue
        if tree is None:
            tree = cKDTree(directions)
        for i in neg[np.lexsort((neg, col[neg]))]:
            deficit = -col[i]
            moved[c] += deficit
            q = 16
            while True:
                q = min(q, k)
                dist, idx = tree.query(directions[i], k=q)
                idx = np.atleast_1d(idx)
                dist = np.atleast_1d(dist)
                pos = np.where(col[idx] > 0.0, col[idx], 0.0)
                avail = np.cumsum(pos)
                if avail[-1] >= deficit or q == k:
                    break
                q *= 4
            m = int(np.searchsorted(avail, deficit))  # smallest neighbourhood that can pay
            m = min(m, len(idx) - 1)
            hood = idx[: m + 1]
            take = min(1.0, deficit / avail[m])
            col[hood] = np.where(col[hood] > 0.0, col[hood] * (1.0 - take), col[hood])
            col[i] = 0.0
            chord = dist[m]
            max_angle = max(max_angle, 2.0 * np.arcsin(min(1.0, chord / 2.0)))
    from .envmap import LUMINANCE_WEIGHTS

    stats = {
        "absorb_max_angle_deg": float(np.degrees(max_angle)),
        "absorb_relocated_fraction": float((moved @ LUMINANCE_WEIGHTS) / (total @ LUMINANCE_WEIGHTS)),
        "absorb_relocated_fraction_rgb": [float(v) for v in moved / total],
    }
    return e, stats
