"""Selection: reducing K cells to L lights with a selection matrix and its pseudo-inverse (seed Sec. 3)."""

from __future__ import annotations

import numpy as np

from ..errors import DomegaError
from .lightset import LightSet, load_lights
from .matrix import PSEUDO_INVERSES, Selection
from .methods import BOX_METHODS, DIRAC_METHODS, LIGHT_METHODS, METHODS, LightMethod

__all__ = ["BOX_METHODS", "DIRAC_METHODS", "LIGHT_METHODS", "METHODS", "PSEUDO_INVERSES", "LightMethod", "LightSet",
           "Selection", "build_lights", "load_lights"]


def build_lights(env, method: str, count: int, seed: int | None = 0) -> LightSet:
    """Exactly ``count`` lights from ``env`` by ``method`` (a name in LIGHT_METHODS), or a DomegaError."""
    k = env.partition.size
    if method not in METHODS:
        raise DomegaError(f"unknown --method {method!r}; use one of {', '.join(METHODS)}")
    if not isinstance(count, (int, np.integer)) or count < 1:
        raise DomegaError(f"--count must be a positive integer, got {count!r}")
    if count > k:
        raise DomegaError(f"--count {count} is more than the map's {k} cells ({env.partition.spec})")
    ls = LIGHT_METHODS[method].build(env, count, seed)
    if ls.count != count:  # invariant: every builder returns exactly what was asked
        raise AssertionError(f"{method} returned {ls.count} lights for {count}")
    return ls
