"""Selection: reducing K cells to L lights with a selection matrix and its pseudo-inverse (seed Sec. 3)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import DomegaError
from .lightset import WEIGHTS, LightSet, check_map, load_lights, map_record, voronoi_lights
from .matrix import PSEUDO_INVERSES, BoxSelection, DiracSelection, Selection
from .methods import BOX, BOX_METHODS, DIRAC_METHODS, LIGHT_METHODS, METHODS, STEPS, LightMethod

__all__ = ["BOX_METHODS", "DIRAC_METHODS", "LIGHT_METHODS", "METHODS", "PSEUDO_INVERSES", "WEIGHTS", "BoxSelection",
           "DiracSelection", "LightMethod", "LightSet", "Selection", "build_lights", "check_map", "load_lights",
           "map_record"]


def build_lights(env, method: str, count: int, seed: int | None = 0, weights: str | None = None,
                 progress: bool = False) -> LightSet:
    """Exactly ``count`` lights from ``env`` by ``method`` (a name in LIGHT_METHODS), or a DomegaError.

    ``weights``: what each light's power is (``LightMethod.weights``); None is the method's default
    (``transpose`` for Dirac sets, seed Eq. 16). The set records the map it was built on (``source``).
    ``progress``: show the builder's stages (:data:`.methods.STEPS`) on a bar (on a terminal only).
    """
    k = env.partition.size
    if method not in METHODS:
        raise DomegaError(f"unknown --method {method!r}; use one of {', '.join(METHODS)}")
    if not isinstance(count, (int, np.integer)) or count < 1:
        raise DomegaError(f"--count must be a positive integer, got {count!r}")
    if count > k:
        raise DomegaError(f"--count {count} is more than the map's {k} cells ({env.partition.spec})")
    entry = LIGHT_METHODS[method]
    if weights is not None and weights not in entry.weights:
        if entry.kind == BOX:
            raise DomegaError(f"--weights {weights}: {method} is a box method, its lights already carry their "
                              f"regions' power; --weights applies to the Dirac methods ({', '.join(DIRAC_METHODS)})")
        raise DomegaError(f"unknown --weights {weights!r}; use one of {', '.join(entry.weights)}")
    from ..progress import bar

    if hasattr(env, "start_radiance_hash"):
        env.start_radiance_hash()  # for the set's ``source`` (map_record): hashed alongside the build
    with bar(len(STEPS), f"{method} lights ({count})", show=progress) as b:
        done = []

        def step(name):
            if done:
                b.update()
            done.append(name)
            b.set_postfix_str(name, refresh=True)

        ls = entry.build(env, count, seed, step)
        b.update()
    if weights == "voronoi":  # the same cells, each light carrying its Voronoi region's power
        ls = voronoi_lights(ls.selection.cells, env, method, ls.params)
    if ls.count != count:  # invariant: every builder returns exactly what was asked
        raise AssertionError(f"{method} returned {ls.count} lights for {count}")
    return replace(ls, source=map_record(env))
