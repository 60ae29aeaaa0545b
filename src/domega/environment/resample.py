"""Conversion of a map from one partition to another that conserves sum R^Delta.

The source is read as a box function (its cells omega_k). Each source cell is split into
s x s exact sub-cells (``Partition.refined``); every sub-cell carries R_k times its own solid
angle, so the sub-cells of a cell carry exactly that cell's R^Delta (seed Eq. 12). Each sub-cell
is then credited whole to the target cell that contains its centre, and the target radiance is
the collected R^Delta over the target cell's solid angle. Power is therefore conserved to
rounding, whatever the two partitions; the only approximation is where a sub-cell straddles a
target edge, which shrinks as s grows. ``s`` defaults to twice the ratio of the largest source
cell to the smallest target cell (in linear size), so that every target cell receives sub-cells.

A rotation, given or stored in the map's ``to_world``, is applied to the sub-cell centres.
"""

from __future__ import annotations

import numpy as np

from ..sphere import Partition
from .envmap import EnvironmentMap

_CHUNK = 1 << 20  # sub-cells per batch: bounds peak memory at ~100 MB


def resample(env: EnvironmentMap, target: Partition, factor: int | None = None,
             rotation: np.ndarray | None = None, progress=None) -> EnvironmentMap:
    """``env`` on partition ``target`` (world frame, to_world = identity), power conserved."""
    src = env.partition
    s = src.default_refinement(target) if factor is None else src.valid_factor(int(factor))
    fine = src.refined(s)
    to_world = env.to_world if rotation is None else np.asarray(rotation, dtype=np.float64) @ env.to_world
    collected = np.zeros((target.size, 3))
    n = fine.size
    for start in range(0, n, _CHUNK):
        cells = np.arange(start, min(n, start + _CHUNK))
        parent = src.coarse_index(cells, s)
        e = env.radiance[parent] * fine.solid_angles_of(cells)[:, None]  # seed Eq. 12 on sub-cells
        t = target.locate(fine.directions_of(cells) @ to_world.T)
        for c in range(3):
            collected[:, c] += np.bincount(t, weights=e[:, c], minlength=target.size)
        if progress is not None:
            progress(len(cells))
    radiance = collected / target.solid_angles[:, None]
    return EnvironmentMap(target, radiance, name=env.name, report={**env.report, "resampled_from": src.spec, "resample_factor": s})
