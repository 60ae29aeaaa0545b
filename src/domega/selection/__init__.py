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
    from ..environment.envmap import has_power, no_power_message

    if not has_power(env):
        # Refused, not zero-power lights: every builder splits, samples or weights by power, which is
        # 0 / 0 here, and such a set would render black; an all-zero map is almost always the wrong file.
        raise DomegaError(no_power_message(env, env.report.get("file", env.name)) + ": there is no power to "
                          "reduce to lights; check the file and its --negative policy (a map whose negative pixels "
                          "carry all of its power has none left after clamp)")
    ls = LIGHT_METHODS[method].build(env, count, seed)
    if ls.count != count:  # invariant: every builder returns exactly what was asked
        raise AssertionError(f"{method} returned {ls.count} lights for {count}")
    return ls
