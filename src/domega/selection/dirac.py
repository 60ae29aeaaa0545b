"""Dirac light sets (seed Sec. 3.1): L point samples of the map, and the equal-area bands.

* ``grid``: the centres of L equal-area regions (``equal_area_regions``);
* ``stratified``: one uniformly random direction inside each of those regions (seeded);
* ``importance``: L cells drawn with probability proportional to the luminance of R^Delta
  (stratified inversion of the CDF, seeded). Drawing per cell with p_k ~ R^Delta_k = R_k
  Delta omega_k is drawing directions with density p_k / Delta omega_k per steradian: the
  Delta omega Jacobian. Each light gets the Monte Carlo weight 1 / (L p_k), so its power is
  R^Delta_k / (L p_k) and the set's expected power is the map's;
* ``fibonacci``: the spherical Fibonacci point set (Marques et al. 2013, "Spherical Fibonacci
  Point Sets for Illumination Integrals", CGF 32(8)).

Grid, stratified and Fibonacci points are looked up in the partition (``locate``); when two
points fall in one cell, the later one moves to the nearest free cell, so the L lights sample L
distinct cells and S_delta keeps at most one 1 per row (seed Sec. 3.1, property 3).

Voronoi regions (``voronoi_labels``, for ``--weights voronoi``): every cell goes to the light
direction nearest its centre in great-circle distance. For unit vectors the chord |a - b| =
2 sin(angle / 2) grows with the angle, so the nearest by chord (a k-d tree on the unit vectors)
is the nearest on the sphere.

Equal-area regions: n_b = round(sqrt(pi L / 4)) bands in z = cos(theta) (uniform in z is
uniform in area); band b gets m_b of the L regions (as even as possible) and the height
2 m_b / L in z, so every region has area exactly 4 pi / L.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..environment import LUMINANCE_WEIGHTS
from ..errors import DomegaError
from ..sphere import direction_from_angles


def equal_area_bands(count: int) -> tuple[np.ndarray, np.ndarray]:
    """(z edges (n_b + 1,) from +1 down to -1, regions per band (n_b,)) for ``count`` regions."""
    nb = max(1, min(count, int(round(np.sqrt(np.pi * count / 4.0)))))
    m = np.full(nb, count // nb)
    m[: count % nb] += 1
    # Put the larger bands at the equator, keep the set symmetric-ish.
    m = np.sort(m)
    order = np.argsort(np.abs(np.arange(nb) - (nb - 1) / 2.0), kind="stable")[::-1]
    mm = np.empty(nb, dtype=np.int64)
    mm[order] = m
    z = 1.0 - np.concatenate([[0.0], np.cumsum(2.0 * mm / count)])
    z[-1] = -1.0
    return z, mm


def equal_area_labels(directions: np.ndarray, count: int) -> np.ndarray:
    """Index of the equal-area region (0..count-1) containing each direction."""
    z_edges, m = equal_area_bands(count)
    z = directions[..., 1]
    band = np.clip(np.searchsorted(-z_edges, -z, side="right") - 1, 0, len(m) - 1)
    phi = np.arctan2(directions[..., 0], -directions[..., 2]) % (2.0 * np.pi)
    seg = np.minimum((phi / (2.0 * np.pi) * m[band]).astype(np.int64), m[band] - 1)
    first = np.concatenate([[0], np.cumsum(m)[:-1]])
    return first[band] + seg


def _region_points(count: int, rng: np.random.Generator | None) -> np.ndarray:
    z_edges, m = equal_area_bands(count)
    pts = []
    for b, mb in enumerate(m):
        z0, z1 = z_edges[b + 1], z_edges[b]
        j = np.arange(mb)
        if rng is None:
            z = np.full(mb, 0.5 * (z0 + z1))
            phi = (j + 0.5) / mb * 2.0 * np.pi
        else:
            z = z0 + rng.random(mb) * (z1 - z0)
            phi = (j + rng.random(mb)) / mb * 2.0 * np.pi
        pts.append(direction_from_angles(np.arccos(np.clip(z, -1, 1)), phi))
    return np.concatenate(pts)


def fibonacci_points(count: int) -> np.ndarray:
    """The spherical Fibonacci point set of ``count`` points (z uniform, golden-angle azimuths)."""
    i = np.arange(count)
    z = 1.0 - (2.0 * i + 1.0) / count
    phi = (2.0 * np.pi * i / ((1.0 + np.sqrt(5.0)) / 2.0)) % (2.0 * np.pi)
    return direction_from_angles(np.arccos(z), phi)


def distinct_cells(env, points: np.ndarray) -> np.ndarray:
    """Cells sampled by world directions, moving collisions to the nearest free cell."""
    k = env.partition.size
    if len(points) > k:
        raise DomegaError(f"cannot place {len(points)} Dirac lights in distinct cells of a {k}-cell map")
    cells = env.locate(points)
    taken = np.zeros(k, dtype=bool)
    out = np.empty(len(cells), dtype=np.int64)
    dup = []
    for i, c in enumerate(cells):
        if taken[c]:
            dup.append(i)
        else:
            taken[c] = True
            out[i] = c
    if dup:
        tree = cKDTree(env.directions)
        for i in dup:
            kq = 8
            while True:
                _, idx = tree.query(points[i], k=min(kq, k))
                free = [j for j in np.atleast_1d(idx) if not taken[j]]
                if free:
                    out[i] = free[0]
                    taken[free[0]] = True
                    break
                kq *= 4
    return out


#: cells per k-d tree query of ``voronoi_labels`` (bounds its temporaries to a few tens of MB)
VORONOI_CHUNK = 1 << 20


def voronoi_labels(env, light_directions: np.ndarray) -> np.ndarray:
    """(K,) index of the light direction nearest each cell's centre on the sphere (its Voronoi region).

    Nearest by chord is nearest by great-circle distance (module docstring). An exact tie goes to
    the k-d tree's choice; co-located lights (a cell drawn twice): the first gets the region, the others none.
    """
    lights = np.ascontiguousarray(light_directions, dtype=np.float64)
    # Co-located lights: the tree holds each direction once, and its region goes to the first.
    _, first = np.unique(lights, axis=0, return_index=True)
    first = np.sort(first)
    tree = cKDTree(lights[first])
    d = env.directions
    labels = np.empty(len(d), dtype=np.int64)
    for lo in range(0, len(d), VORONOI_CHUNK):
        labels[lo:lo + VORONOI_CHUNK] = first[tree.query(d[lo:lo + VORONOI_CHUNK], k=1)[1]]
    return labels


def grid_cells(env, count: int, seed=None) -> np.ndarray:
    return distinct_cells(env, _region_points(count, None))


def stratified_cells(env, count: int, seed=None) -> np.ndarray:
    return distinct_cells(env, _region_points(count, np.random.default_rng(seed)))


def fibonacci_cells(env, count: int, seed=None) -> np.ndarray:
    return distinct_cells(env, fibonacci_points(count))


def importance_cells(env, count: int, seed=None) -> tuple[np.ndarray, np.ndarray]:
    """(cells, weights 1 / (L p_k)) drawn with p_k ~ luminance of R^Delta_k (stratified)."""
    lum = np.maximum(env.irradiance @ LUMINANCE_WEIGHTS, 0.0)
    total = lum.sum()
    if not total > 0:
        raise DomegaError("importance sampling needs a map with positive power")
    cdf = np.cumsum(lum) / total
    rng = np.random.default_rng(seed)
    u = (np.arange(count) + rng.random(count)) / count
    cells = np.minimum(np.searchsorted(cdf, u, side="right"), len(lum) - 1)
    p = lum[cells] / total
    return cells, 1.0 / (count * p)
