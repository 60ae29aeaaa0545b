"""Box light sets by clustering: weighted k-means (Lloyd) on the sphere, and equal-area regions.

* ``kmeans``: structured-importance style (Agarwal et al. 2003, "Structured Importance Sampling
  of Environment Maps", SIGGRAPH): cells are clustered by direction with weights
  w_k = lum(R^Delta_k) + floor * Delta omega_k (the floor, a small fraction of the mean
  irradiance, keeps dark regions covered), seeded k-means++ initialisation, Lloyd iterations with
  weighted spherical centroids. Empty clusters are reseeded at the worst-served cell.
* ``equal_area``: cells grouped by the equal-area region (4 pi / L each, ``dirac.equal_area_bands``)
  that contains their centre.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..environment import LUMINANCE_WEIGHTS
from ..errors import DomegaError
from .dirac import equal_area_labels


def kmeans_labels(env, count: int, seed=None, iterations: int = 20, floor: float = 0.05) -> np.ndarray:
    d = env.directions
    k = len(d)
    if not 1 <= count <= k:
        raise DomegaError(f"kmeans: --count must be between 1 and K = {k}, got {count}")
    lum = np.maximum(env.irradiance @ LUMINANCE_WEIGHTS, 0.0)
    sa = env.partition.solid_angles
    w = lum + floor * (lum.sum() / (4.0 * np.pi)) * sa + 1e-300
    rng = np.random.default_rng(seed)
    if count == k:
        return np.arange(k)
    # k-means++ seeding on a weighted sample of the cells (bounded cost on big maps).
    centres = [d[rng.choice(k, p=w / w.sum())]]
    dist = np.full(k, np.inf)
    for _ in range(1, count):
        dist = np.minimum(dist, 1.0 - d @ centres[-1])
        score = w * np.maximum(dist, 0.0)
        s = score.sum()
        idx = rng.choice(k, p=score / s) if s > 0 else int(rng.integers(k))
        centres.append(d[idx])
    c = np.array(centres)
    labels = np.zeros(k, dtype=np.int64)
    for _ in range(iterations):
        _, labels = cKDTree(c).query(d, k=1)
        n = np.bincount(labels, minlength=count)
        acc = np.stack([np.bincount(labels, weights=w * d[:, i], minlength=count) for i in range(3)], axis=1)
        empty = np.flatnonzero(n == 0)
        if len(empty):
            # Reseed empty clusters at the cells farthest (weighted) from their centres.
            far = w * (1.0 - np.einsum("kc,kc->k", d, c[labels]))
            for e, cell in zip(empty, np.argsort(far)[::-1][: len(empty)]):
                acc[e] = d[cell]
        norm = np.linalg.norm(acc, axis=1, keepdims=True)
        new = np.where(norm > 1e-12, acc / np.maximum(norm, 1e-300), c)
        if np.allclose(new, c, atol=1e-10):
            break
        c = new
    _, labels = cKDTree(c).query(d, k=1)
    labels = np.asarray(labels, dtype=np.int64)
    # Renumber to drop empty clusters, then split the largest clusters until the count is met.
    used, labels = np.unique(labels, return_inverse=True)
    while len(used) < count:
        n = np.bincount(labels)
        big = int(np.argmax(n))
        members = np.flatnonzero(labels == big)
        if len(members) < 2:
            raise DomegaError(f"kmeans: cannot form {count} non-empty clusters")
        # Split the biggest cluster in two along its principal direction.
        x = d[members] - d[members].mean(axis=0)
        axis = np.linalg.svd(x, full_matrices=False)[2][0]
        side = x @ axis > 0
        if side.all() or not side.any():
            side = np.arange(len(members)) % 2 == 0
        labels[members[side]] = len(used)
        used = np.arange(len(used) + 1)
    return labels


def equal_area_region_labels(env, count: int, seed=None) -> np.ndarray:
    k = env.partition.size
    if not 1 <= count <= k:
        raise DomegaError(f"equal_area: --count must be between 1 and K = {k}, got {count}")
    labels = equal_area_labels(env.directions, count)
    n = np.bincount(labels, minlength=count)
    if np.any(n == 0):
        raise DomegaError(f"equal_area: {int(np.sum(n == 0))} of the {count} equal-area regions hold no cell "
                          f"centre of {env.partition.spec}; ask for at most about {k // 4} lights or use a finer map")
    return labels
