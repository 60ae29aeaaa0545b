"""A box image pyramid of a lat-long map, read with a footprint (filtered importance sampling).

Level 0 is the map's radiance; each level above averages 2 x 2 blocks of the one below, weighted
by solid angle, so level j holds the mean radiance of 2^j x 2^j cells. ``lookup`` reads the level
whose cells cover about a given solid angle, trilinearly: the footprint rule of filtered
importance sampling, so the lookups of a region of the sphere together cover it once.

Reference: J. Krivanek and M. Colbert 2008, "Real-time Shading with Filtered Importance
Sampling", Computer Graphics Forum 27(4) (EGSR).
"""

from __future__ import annotations

import numpy as np

from ..sphere import LatLong
from ..sphere.frame import uv_from_direction


class Pyramid:
    """Box pyramid of a lat-long map: level j holds the mean radiance of 2^j x 2^j blocks.

    Built from R^Delta (``irradiance``, K x 3) on ``part``: each level sums R^Delta and solid
    angles over 2 x 2 blocks of the level below and stores their ratio, the block's
    solid-angle-weighted mean radiance. Halving stops at an odd side or at a height of 2.
    ``levels[j]`` is an (H / 2^j, W / 2^j, 3) image.
    """

    def __init__(self, part: LatLong, irradiance: np.ndarray):
        h, w = part.height, part.width
        e = part.to_image(irradiance)
        sa = part.to_image(part.solid_angles)
        self.levels = []
        while True:
            level = e / sa[..., None]
            level.setflags(write=False)
            self.levels.append(level)
            if w % 2 or h % 2 or h <= 2:
                break
            e = e.reshape(h // 2, 2, w // 2, 2, 3).sum(axis=(1, 3))
            sa = sa.reshape(h // 2, 2, w // 2, 2).sum(axis=(1, 3))
            h, w = h // 2, w // 2
        self.cell_sa0 = 4.0 * np.pi / part.size  # mean solid angle of a level-0 cell

    def bilinear(self, level: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Radiance (N, 3) of ``levels[level]`` at (u, v) (CONV-LATLONG), bilinear between cell
        centres: periodic in u, clamped in theta."""
        img = self.levels[level]
        h, w = img.shape[:2]
        x = u * w - 0.5  # cell centres at (i + 1/2) / w, periodic in u
        y = np.clip(v * h - 0.5, 0.0, h - 1.0)  # clamped in theta
        i0 = np.floor(x).astype(np.int64)
        j0 = np.minimum(np.floor(y).astype(np.int64), h - 1)
        fx, fy = (x - i0)[:, None], (y - j0)[:, None]
        i0, i1 = i0 % w, (i0 + 1) % w
        j1 = np.minimum(j0 + 1, h - 1)
        top = img[j0, i0] * (1.0 - fx) + img[j0, i1] * fx
        bot = img[j1, i0] * (1.0 - fx) + img[j1, i1] * fx
        return top * (1.0 - fy) + bot * fy

    def lookup(self, directions: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """Radiance (N, 3) averaged over about ``footprint`` sr around each direction (N, 3), map frame.

        The level whose cells match the footprint, read trilinearly: bilinear on the two levels
        around it, linear in log2 of the footprint between them (Krivanek and Colbert 2008).
        """
        u, v = uv_from_direction(directions)
        # Level of matching cell area: each level quadruples it (filtered importance sampling).
        lod = np.clip(0.5 * np.log2(np.maximum(footprint, 1e-300) / self.cell_sa0), 0.0, len(self.levels) - 1.0)
        lo = np.floor(lod).astype(np.int64)
        t = (lod - lo)[:, None]
        out = np.zeros((len(u), 3))
        for lev in np.unique(lo):
            s = lo == lev
            a = self.bilinear(int(lev), u[s], v[s])
            if lev + 1 < len(self.levels):
                a = a * (1.0 - t[s]) + self.bilinear(int(lev) + 1, u[s], v[s]) * t[s]
            out[s] = a
        return out


__all__ = ["Pyramid"]
