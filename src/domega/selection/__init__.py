"""Selection: reducing K cells to L lights with a selection matrix and its pseudo-inverse (seed Sec. 3)."""

from __future__ import annotations

import numpy as np

from ..errors import DomegaError
from .lightset import LightSet, dirac_lights, load_lights, region_lights
from .matrix import PSEUDO_INVERSES, Selection

DIRAC_METHODS = ("grid", "stratified", "importance", "fibonacci")
BOX_METHODS = ("median_cut", "median_cut_unweighted", "variance", "kmeans", "equal_area")
METHODS = DIRAC_METHODS + BOX_METHODS

__all__ = ["BOX_METHODS", "DIRAC_METHODS", "METHODS", "PSEUDO_INVERSES", "LightSet", "Selection",
           "build_lights", "load_lights"]


def build_lights(env, method: str, count: int, seed: int | None = 0) -> LightSet:
    """Exactly ``count`` lights from ``env`` by ``method`` (one of METHODS), or a DomegaError."""
    from . import clustering, dirac, regions

    k = env.partition.size
    if method not in METHODS:
        raise DomegaError(f"unknown --method {method!r}; use one of {', '.join(METHODS)}")
    if not isinstance(count, (int, np.integer)) or count < 1:
        raise DomegaError(f"--count must be a positive integer, got {count!r}")
    if count > k:
        raise DomegaError(f"--count {count} is more than the map's {k} cells ({env.partition.spec})")
    params = {"seed": seed}
    if method in DIRAC_METHODS:
        if method == "importance":
            cells, w = dirac.importance_cells(env, count, seed)
            ls = dirac_lights(cells, env, method, weights=w, params=params)
        else:
            cells = {"grid": dirac.grid_cells, "stratified": dirac.stratified_cells,
                     "fibonacci": dirac.fibonacci_cells}[method](env, count, seed)
            ls = dirac_lights(cells, env, method, params=params)
    else:
        power = None
        if method == "median_cut":
            labels = regions.split_map(env, count, "median_cut", "solid_angle")
        elif method == "median_cut_unweighted":
            labels = regions.split_map(env, count, "median_cut", "none")
            power = env.radiance * (4.0 * np.pi / k)  # the common error: seed Eq. 3 with 4 pi / K
            params["weighting"] = "none"
        elif method == "variance":
            labels = regions.split_map(env, count, "variance", "solid_angle")
        elif method == "kmeans":
            labels = clustering.kmeans_labels(env, count, seed)
        else:
            labels = clustering.equal_area_region_labels(env, count)
        ls = region_lights(labels, count, env, method, power_irradiance=power, params=params)
    if ls.count != count:  # invariant: every builder returns exactly what was asked
        raise AssertionError(f"{method} returned {ls.count} lights for {count}")
    return ls
