"""The light-set methods, one registry entry each: what ``domega lights --method`` can build.

An entry names the method, says whether it yields Dirac lights (one cell per light, seed Eq. 14)
or box lights (a partition of the cells into regions, seed Eq. 15), and holds its builder
``build(env, count, seed) -> LightSet``, a one-line description and the colour every report
figure draws it in. :func:`domega.selection.build_lights` validates the count and calls the
builder, then applies the weights asked for (``LightMethod.weights``: a Dirac set's lights carry
their own cells' power, ``transpose``, the default, or their Voronoi regions', ``voronoi``; a box
set's carry their regions' power, ``region``, and nothing else applies); the CLI help, ``compare``, the report and the README list :data:`LIGHT_METHODS`.
Adding a method is one entry here (and its tests); ``python docs/make_tables.py`` regenerates
the README's table. Builders import their numerics lazily.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

DIRAC, BOX = "dirac", "box"
#: the stages every builder reports to ``step``: choosing the cells or regions, then the lights' powers
STEPS = ("cells", "powers")


def _no_step(name: str) -> None:
    pass


@dataclass(frozen=True)
class LightMethod:
    """One light-set method: ``build(env, count, seed, step=None)`` returns exactly ``count`` lights.

    ``step(name)``, when given, is called as each of the builder's :data:`STEPS` stages begins
    (a progress bar's tick: :func:`domega.selection.build_lights`)."""

    name: str
    kind: str  # DIRAC or BOX
    build: Callable
    description: str
    colour: str  # matplotlib colour of the method in every report figure

    @property
    def weights(self) -> tuple[str, ...]:
        """The weights (``lightset.WEIGHTS``) this method's lights can carry; the first is the default.

        Dirac methods take ``voronoi`` too. So does ``importance``: its cells are drawn by luminance
        and voronoi replaces the Monte Carlo weights 1 / (L p) by each light's Voronoi region power,
        which is structured importance sampling's assignment (Agarwal et al. 2003, Sec. 4): exact
        total power instead of an unbiased one. Box lights already carry their regions' power.
        """
        return ("transpose", "voronoi") if self.kind == DIRAC else ("region",)


def _dirac(name: str, cells_of: str):
    """The builder of a Dirac method whose cells are ``dirac.<cells_of>(env, count, seed)``."""
    def build(env, count, seed, step=_no_step):
        from . import dirac
        from .lightset import dirac_lights

        step("cells")
        cells = getattr(dirac, cells_of)(env, count, seed)
        step("powers")
        return dirac_lights(cells, env, name, params={"seed": seed})

    return build


def _importance(env, count, seed, step=_no_step):
    from . import dirac
    from .lightset import dirac_lights

    step("cells")
    cells, w = dirac.importance_cells(env, count, seed)
    step("powers")
    return dirac_lights(cells, env, "importance", weights=w, params={"seed": seed})


def _box(name: str, labels_of, power_of=None, params: dict | None = None):
    """The builder of a box method whose regions are ``labels_of(env, count, seed)`` (labels, or
    (labels, a dict of what it computed on the way that ``region_lights`` takes: ``energy``, ``rects``));
    ``power_of(env)``, when given, replaces the regions' R^Delta (the deliberate error of
    ``median_cut_unweighted``)."""
    def build(env, count, seed, step=_no_step):
        from .lightset import region_lights

        step("cells")
        labels = labels_of(env, count, seed)
        labels, extras = labels if isinstance(labels, tuple) else (labels, {})
        step("powers")
        power = None if power_of is None else power_of(env)
        return region_lights(labels, count, env, name, power_irradiance=power, params={"seed": seed, **(params or {})},
                             **extras)

    return build


def _split(rule: str, weighting: str):
    """Region labels by ``regions.split_map`` (median cut or variance, with or without Delta omega)."""
    def labels(env, count, seed):
        from .regions import split_map

        extras = {}  # the regions' rectangles, and max(0, luminance of R^Delta): what region_lights sums too
        labels = split_map(env, count, rule, weighting, extras=extras)
        if weighting != "solid_angle":  # an energy without dOmega: not region_lights' luminance
            extras.pop("energy", None)
        return labels, extras

    return labels


def _kmeans_labels(env, count, seed):
    from .clustering import kmeans_labels

    return kmeans_labels(env, count, seed)


def _equal_area_labels(env, count, seed):
    from .clustering import equal_area_region_labels

    return equal_area_region_labels(env, count)


def _unweighted_power(env):
    import numpy as np

    return np.multiply(env.radiance, 4.0 * np.pi / env.partition.size, dtype=np.float64)  # the common error: seed Eq. 3 with 4 pi / K


#: Every light-set method, in the order the CLI, ``compare`` and the report list them.
LIGHT_METHODS: dict[str, LightMethod] = {m.name: m for m in (
    LightMethod("grid", DIRAC, _dirac("grid", "grid_cells"), "the centres of L equal-area regions", "#1f77b4"),
    LightMethod("stratified", DIRAC, _dirac("stratified", "stratified_cells"),
                "one uniformly random direction in each of L equal-area regions (seeded)", "#aec7e8"),
    LightMethod("importance", DIRAC, _importance,
                "L cells drawn with probability ~ luminance of R^Delta (stratified, seeded), weights 1 / (L p)",
                "#ff7f0e"),
    LightMethod("fibonacci", DIRAC, _dirac("fibonacci", "fibonacci_cells"),
                "the spherical Fibonacci point set (Marques et al. 2013)", "#ffbb78"),
    LightMethod("median_cut", BOX, _box("median_cut", _split("median_cut", "solid_angle")), "median cut of the solid-angle weighted energy (Debevec 2005)",
                "#2ca02c"),
    LightMethod("median_cut_unweighted", BOX,
                _box("median_cut_unweighted", _split("median_cut", "none"), _unweighted_power, {"weighting": "none"}),
                "median cut of raw pixel luminance, the common error (no dOmega; powers R 4 pi / K)", "#98df8a"),
    LightMethod("variance", BOX, _box("variance", _split("variance", "solid_angle")), "variance minimization of the weighted energy (Viriyothai & Debevec 2009)",
                "#d62728"),
    LightMethod("kmeans", BOX, _box("kmeans", _kmeans_labels), "weighted k-means of the cells' directions (structured importance, Agarwal et al. 2003)", "#9467bd"),
    LightMethod("equal_area", BOX, _box("equal_area", _equal_area_labels), "cells grouped by the equal-area region (4 pi / L) holding their centre",
                "#8c564b"),
)}

DIRAC_METHODS = tuple(n for n, m in LIGHT_METHODS.items() if m.kind == DIRAC)
BOX_METHODS = tuple(n for n, m in LIGHT_METHODS.items() if m.kind == BOX)
METHODS = DIRAC_METHODS + BOX_METHODS


def markdown() -> str:
    """The README's table of light-set methods (tests/test_registry.py checks the README holds it)."""
    lines = ["| method | lights | what it builds |", "|---|---|---|"]
    lines += [f"| `{m.name}` | {m.kind} | {m.description} |" for m in LIGHT_METHODS.values()]
    return "\n".join(lines)
