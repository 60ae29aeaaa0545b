"""The reference estimator: the seed's full sum I = R^Delta F_r^T over every quadrature point.

Ben-Artzi 2005, Eqs. 7-12: I(x, w_o, n) = sum_k R(omega_k) F_r(w_o, omega_k, n) Delta omega_k,
evaluated for every shading point with R^Delta taken from a :class:`~domega.environment.Quadrature`
(the box or bilinear reading of a map). Memory is O(P + K): no P x K matrix is formed. The sum
runs in a multi-core Numba kernel (``_template.reference_sum``), float64 throughout, one thread
per shading point, so results are deterministic and independent of the thread count.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..brdf import BRDF
from ..environment import Quadrature
from ..shading import ShadingPoints
from .build import kernels

TILE = 64


@dataclass(frozen=True, eq=False)
class Estimate:
    """Outgoing radiance (P, 3) at shading points, with what produced it."""

    radiance: np.ndarray
    estimator: str
    model: str
    brdf: str
    seconds: float
    pairs: int

    def image(self, points: ShadingPoints) -> np.ndarray:
        return points.to_image(self.radiance)


def tile_cones(directions: np.ndarray, tile: int = TILE) -> tuple[np.ndarray, np.ndarray]:
    """Bounding cones (axis (T, 3), sine of half-angle (T,)) of consecutive tiles of directions.

    A tile whose half-angle reaches pi/2 gets sine 2, which never culls.
    """
    m = len(directions)
    nt = -(-m // tile)
    pad = np.zeros((nt * tile, 3))
    pad[:m] = directions
    blocks = pad.reshape(nt, tile, 3)
    axis = blocks.sum(axis=1)
    norm = np.linalg.norm(axis, axis=1)
    axis = np.where(norm[:, None] > 1e-12, axis / np.maximum(norm, 1e-300)[:, None], [1.0, 0.0, 0.0])
    valid = (np.arange(nt * tile) < m).reshape(nt, tile)
    cos = np.where(valid, np.einsum("tkc,tc->tk", blocks, axis), 1.0).min(axis=1)
    # Half-angle beta of the cone; margin covers rounding in the kernel's dot products.
    cos = np.clip(cos - 1e-9, -1.0, 1.0)
    sin = np.where(cos > 0.0, np.sqrt(1.0 - cos * cos), 2.0)
    return np.ascontiguousarray(axis), np.ascontiguousarray(sin)


def tiled(quad: Quadrature, tile: int = TILE):
    """Quadrature as 1-D float64 arrays padded to whole tiles (zero R^Delta), and tile cones."""
    m = quad.size
    pad = -(-m // tile) * tile
    d = np.zeros((3, pad))
    d[1, :] = 1.0  # padding: any unit direction; it carries no irradiance
    d[:, :m] = quad.directions.T
    e = np.zeros((3, pad))
    e[:, :m] = quad.irradiance.T
    axis, sin = tile_cones(quad.directions, tile)
    return list(d), list(e), axis, sin


def _chunks(n: int, size: int):
    for start in range(0, n, size):
        yield slice(start, min(n, start + size))


def reference(quad: Quadrature, brdf: BRDF, points: ShadingPoints, progress: bool | None = None,
              chunk: int = 4096) -> Estimate:
    """The full weighted sum (seed Eq. 7 / 12) for every shading point."""
    k = kernels(brdf)
    p = brdf.params()
    d, e, axis, sin = tiled(quad)
    out = np.zeros((points.size, 3))
    pairs = points.size * quad.size
    show = pairs > 5e9 if progress is None else progress
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=points.size, unit="pt", desc=f"reference sum ({quad.size} cells)", leave=False)
    t0 = time.perf_counter()
    for sl in _chunks(points.size, chunk):
        k.reference_sum(p, points.normals[sl], points.view[sl], *d, *e, axis, sin, TILE, out[sl])
        if bar is not None:
            bar.update(sl.stop - sl.start)
    if bar is not None:
        bar.close()
    return Estimate(out, "reference", quad.model, brdf.spec, time.perf_counter() - t0, pairs)


def evaluate_brdf(brdf: BRDF, w_o: np.ndarray, w_i: np.ndarray, n: np.ndarray) -> np.ndarray:
    """F_r (cosine folded in) for broadcastable arrays of world directions; returns (..., 3)."""
    w_o, w_i, n = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (w_o, w_i, n)))
    shape = w_o.shape[:-1]
    ci = np.ascontiguousarray(np.einsum("...k,...k->...", n, w_i).ravel())
    co = np.ascontiguousarray(np.einsum("...k,...k->...", n, w_o).ravel())
    cio = np.ascontiguousarray(np.einsum("...k,...k->...", w_o, w_i).ravel())
    out = np.zeros((ci.size, 3))
    kernels(brdf).evaluate(brdf.params(), ci, co, cio, out)
    return out.reshape(shape + (3,))
