"""The grid build's compiled tiles and cones against their NumPy twins (issue 13, item 1).

``reference.grid_tiles`` (compiled band loop) and ``reference.grid_cones`` (its polar terms taken once
per band) must give the very rectangles and the very bits of the per-tile formulas they replaced: the
streamed reference, the grid tree and the set-up cache all read them.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.estimator.reference import TILE, grid_cones, grid_tiles


def numpy_grid_tiles(width: int, height: int, tile: int = TILE) -> np.ndarray:
    """The NumPy band loop ``grid_tiles`` was before it was compiled (its docstring's rule)."""
    divisors = [r for r in range(1, tile + 1) if tile % r == 0 and r * r <= tile]
    st = np.sin((np.arange(height) + 0.5) * (np.pi / height))
    bands, j = [], 0
    while j < height:
        rows = divisors[-1]
        for r in divisors:
            s = max(st[j], st[min(height, j + r) - 1])
            if (tile // r) * s * 2.0 * height <= r * width * (1.0 + 1e-12):
                rows = r
                break
        bands.append((j, min(rows, height - j), min(tile // rows, width)))
        j += bands[-1][1]
    parts = []
    for j, nr, run in bands:
        i0 = np.arange(0, width, run, dtype=np.int64)
        part = np.empty((len(i0), 4), dtype=np.int32)
        part[:, 0], part[:, 1], part[:, 2], part[:, 3] = j, nr, i0, np.minimum(run, width - i0)
        parts.append(part)
    return np.concatenate(parts)


def per_tile_cones(width: int, height: int, tiles: np.ndarray, rot: np.ndarray):
    """Every tile's cone from its own rectangle, each term computed afresh (CONV-STREAM's closed form)."""
    nt = len(tiles)
    axis, sin = np.empty((nt, 3)), np.empty(nt)
    dt, dp = np.pi / height, 2.0 * np.pi / width
    for t in range(nt):
        ta, tb = (tiles[t, 0] + 0.5) * dt, (tiles[t, 0] + tiles[t, 1] - 0.5) * dt
        pa, pb = (tiles[t, 2] + 0.5) * dp, (tiles[t, 2] + tiles[t, 3] - 0.5) * dp
        tm, pm, half = 0.5 * (ta + tb), 0.5 * (pa + pb), 0.5 * (pb - pa)
        a, b = np.sin(tm) * np.cos(half), np.cos(tm)
        cmin = min(a * np.sin(ta) + b * np.cos(ta), a * np.sin(tb) + b * np.cos(tb))
        psi = np.arctan2(a, b)
        if ta <= psi + np.pi <= tb or ta <= psi - np.pi <= tb:
            cmin = -np.sqrt(a * a + b * b)
        lx, ly, lz = np.sin(tm) * np.sin(pm), np.cos(tm), -np.sin(tm) * np.cos(pm)
        w = [rot[i, 0] * lx + rot[i, 1] * ly + rot[i, 2] * lz for i in range(3)]
        norm = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        axis[t] = w[0] / norm, w[1] / norm, w[2] / norm
        c = min(1.0, max(-1.0, cmin - 1e-9))
        sin[t] = np.sqrt(max(0.0, 1.0 - c * c)) if c > 0.0 else 2.0
    return axis, sin


def _yaw(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@pytest.mark.parametrize("size", [(512, 256), (100, 37), (7, 3), (1, 1), (64, 1), (1, 64), (33, 200), (1000, 20)])
def test_compiled_grid_tiles_and_cones_are_their_numpy_twins_bit_for_bit(size):
    w, h = size
    tiles = grid_tiles(w, h, TILE)
    twin = numpy_grid_tiles(w, h, TILE)
    assert tiles.dtype == twin.dtype == np.int32 and np.array_equal(tiles, twin)
    for rot in (np.eye(3), _yaw(37.0)):
        axis, sin = grid_cones(w, h, tiles, rot)
        t_axis, t_sin = per_tile_cones(w, h, twin, rot)
        assert axis.tobytes() == t_axis.tobytes() and sin.tobytes() == t_sin.tobytes()


def test_grid_tiles_of_other_tile_sizes_match_the_twin():
    for tile in (1, 4, 16, 36, 128):
        assert np.array_equal(grid_tiles(300, 150, tile), numpy_grid_tiles(300, 150, tile))
