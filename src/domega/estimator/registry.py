"""The estimators of the reflection sum, one registry entry each.

An entry declares everything the rest of domega needs to know about an estimator: what it needs
(nothing, a light set, or a box light set), what ``--count`` and ``--samples`` mean for it (None:
it ignores them), its default count, the row label ``compare`` gives it (its family; None: the
light-set method), whether ``compare`` runs it by default, which other inputs it honours, and its
run function. :func:`domega.estimator.approximations.estimate`, ``compare``, ``domega render``'s
help, the report's colours and the README read :data:`REGISTRY` (the tuples of names below are
derived from it). Adding an estimator is one entry here (and its tests); its numerics live in
their own module, imported by the run function when it runs; ``python docs/make_tables.py``
regenerates the README's table from this registry.

Cheap to import: no NumPy kernels, no Numba, no SciPy, no Matplotlib (``domega --help`` reads it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

NONE, LIGHTS, BOX = "none", "lights", "box"
#: the inputs that say how the map's pixels are read (``--model``, ``--subdivisions``): every
#: estimator honours them (its lights, tree and quadrature are built on the reading)
READING = frozenset({"model", "subdivisions"})
#: the inputs an entry may honour, with the value that means "not given"
HONOURABLE = {"model": "box", "subdivisions": None, "precision": "float64"}


@dataclass(frozen=True)
class Family:
    """A ``compare`` row label for estimators that use no light set, and its colour in figures."""

    name: str
    description: str
    colour: str


#: Row labels of estimators that take no light set (the rest are labelled by the light-set method).
FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("all-cells", "every cell of the map, once per (map, BRDF): the reference and Eq. 3", "#bcbd22"),
    Family("brdf-regions", "the selection built from the BRDF (seed Sec. 4); a row per --count", "#e377c2"),
    Family("monte-carlo", "multiple importance sampling; a row per --count (samples per point)", "#17becf"),
    Family("light-tree", "the adaptive cut through a light tree; a row per --count (node budget)", "#dbdb8d"),
    Family("split-sum", "an engine's split sum: prefiltered mips x DFG LUT (+ SH diffuse)", "#393b79"),
)}


@dataclass(frozen=True)
class EstimatorEntry:
    """One estimator: what it needs and honours, and how to run it.

    ``run(env, brdf, points, lights, *, reading, samples, seed, progress, count)`` returns an
    :class:`~domega.estimator.reference.Estimate`; :func:`~.approximations.estimate` checks
    ``needs`` before calling it, reads the map (``reading``, a
    :class:`~domega.environment.readings.Reading`) and passes its map as ``env`` and the light set
    read through it (:func:`domega.selection.reading.read_lights`) as ``lights``. ``count`` and ``samples`` say what those inputs mean (None: not
    used); ``default_count`` is used when no count is given (None: the run function decides, or
    no count). ``family`` is the compare row label (a key of FAMILIES) for estimators that need
    no light set; ``per_count`` means compare runs it once per light count of the sweep.
    ``reference``: it is the reference sum, which ``render`` evaluates over the map's quadrature
    with ``model``, ``subdivisions`` and ``precision``; ``honours``: the inputs besides its count
    and samples that it takes into account (a :data:`READING` of the map, ``precision``), any
    other given a value besides its default is refused (:func:`domega.api.resolve_estimator`);
    ``samples_is_count``: ``--samples`` is another name for its ``--count``; ``uses_lights``: it
    reads a light set it does not need (a given set that it does not read is refused); ``seeded``: its
    result depends on ``--seed`` (a seed given to a deterministic entry is refused); ``filter``: the
    pseudo-inverse of its box light set (for the S S^+ diagnostics; None: S_delta^T). ``tol``:
    what ``--tol`` means for it; only such an entry's run function is given ``tol=`` (None: the
    entry's default).
    """

    name: str
    needs: str  # NONE, LIGHTS or BOX
    description: str
    run: Callable
    count: str | None = None
    samples: str | None = None
    default_count: int | None = None
    family: str | None = None
    per_count: bool = False
    in_compare: bool = True
    reference: bool = False
    samples_is_count: bool = False
    filter: str | None = None
    honours: frozenset = READING
    uses_lights: bool = False  # reads a light set it does not need (brdf-aggregate: its count)
    seeded: bool = False  # draws random numbers from --seed
    tol: str | None = None  # what ``--tol`` means for it (None: it takes none; run gets ``tol=``)

    @property
    def needs_lights(self) -> bool:
        return self.needs in (LIGHTS, BOX)

    @property
    def takes_lights(self) -> bool:
        """It uses a light set when given one (it needs one, or reads its count)."""
        return self.needs_lights or self.uses_lights


# ---- run functions: thin, each imports its numerics when called ------------------------------

def _run_reference(env, brdf, points, lights, *, reading, samples, seed, progress, count):
    from . import approximations

    return approximations.all_cells(env, brdf, points, reading, progress, weighted=True)


def _run_unweighted(env, brdf, points, lights, *, reading, samples, seed, progress, count):
    from . import approximations

    return approximations.all_cells(env, brdf, points, reading, progress, weighted=False)


def _run_dirac(env, brdf, points, lights, *, reading, samples, seed, progress, count):
    from . import approximations

    return approximations.point_lights(lights, brdf, points, progress)


def _run_box_point(env, brdf, points, lights, *, reading, samples, seed, progress, count):
    from . import approximations

    return approximations.box_point(env, lights, brdf, points, progress)


def _filter(name: str, pinv: str, cheap: bool):
    def run(env, brdf, points, lights, *, reading, samples, seed, progress, count):
        from . import approximations

        return approximations.filtered(name, env, lights, brdf, points, pinv, cheap, samples, seed)

    return run


def _run_sg_extent(env, brdf, points, lights, *, reading, samples, seed, progress, count):
    from . import approximations

    return approximations.sg_extent(lights, brdf, points, count if count is not None else SG_NODES)


def _brdf_aggregate(exact: bool):
    def run(env, brdf, points, lights, *, reading, samples, seed, progress, count):
        from .local_frame import brdf_aggregate

        n = count if count is not None else (lights.count if lights is not None else 64)
        return brdf_aggregate(env, brdf, points, n, samples, seed=seed or 0, exact=exact)

    return run


def _mis(heuristic: str, compensation: bool):
    def run(env, brdf, points, lights, *, reading, samples, seed, progress, count):
        from .mis import mis_estimate

        n = count if count is not None else 64
        return mis_estimate(env, brdf, points, n, seed, heuristic=heuristic, compensation=compensation)

    return run


def _run_cut(env, brdf, points, lights, *, reading, samples, seed, progress, count, tol=None):
    from .cut import cut

    return cut(reading.quadrature, brdf, points, tol=CUT_TOL if tol is None else tol, budget=count)


#: the cut's default ``--tol``, the relative error bound per point (luminance). The bound is
#: first order in a node's angle while the error of a point light at the energy centroid is second
#: order, so the real error is far below it: on the 12 shared maps (512x256, 48x48 sphere) with GGX
#: alpha 0.1 and 0.3 and Lambert, tol = 0.2 gives at most 0.57% relative L2 error over the image (dawn, GGX 0.1, grid tree and coherence)
#: (docs/BENCHMARKS.md, section cut), within the 1% that ``domega render --estimator cut`` promises
CUT_TOL = 0.2


def _dotted(path: str):
    """A run function named by ``module:function``, imported when it runs (the registry stays
    cheap to import and imports no layer above the estimators: the engine's split sum)."""
    def run(env, brdf, points, lights, *, reading, samples, seed, progress, count):
        import importlib

        module, _, name = path.partition(":")
        return getattr(importlib.import_module(module), name)(
            env, brdf, points, lights, reading=reading, samples=samples, seed=seed, progress=progress, count=count)

    run.__qualname__ = f"dotted({path})"
    return run


#: sg-extent's cubature nodes per lobe (``count``). On the 12 shared maps (median cut, L = 16, 64,
#: 256; GGX alpha 0.05, 0.1, 0.2 with F = 1 or f0 = 0.04, and Lambert + GGX; 32x32 sphere) the
#: point-light error / sg-extent error is below 2 in 8 of 324 cases with 16 nodes, in none with
#: 32 (smallest 2.04) or 64 (smallest 2.56, median 8.7)
SG_NODES = 64

#: The seed's filters (Sec. 4): estimator suffix -> pseudo-inverse of :class:`~domega.selection.Selection`.
FILTERS = {"count": "count", "solid-angle": "solid_angle", "lighting": "lighting"}
_CHEAP = "cells per region, drawn by stratified sampling of the filter weights (default 4)"
_MIS = ("samples per point of each strategy (default 64)", 64)


def _entries():
    yield EstimatorEntry("eq3-unweighted", NONE, "sum_k R_k F_r(omega_k) 4 pi / K: the weights omitted (seed Eq. 3)",
                         _run_unweighted, family="all-cells")
    yield EstimatorEntry("eq7-weighted", NONE, "the reference, sum_k R_k F_r(omega_k) Delta omega_k (seed Eq. 7 / 12)",
                         _run_reference, family="all-cells", reference=True,
                         honours=READING | {"precision"})
    yield EstimatorEntry("eq16-dirac", LIGHTS, "point lights of a light set, each at its direction (seed Eq. 16)",
                         _run_dirac)
    yield EstimatorEntry("eq18-box-point", BOX, "box lighting, BRDF at one representative cell per region (seed Eq. 18)",
                         _run_box_point)
    for suffix, pinv in FILTERS.items():
        yield EstimatorEntry(f"sec4-filter-{suffix}", BOX,
                             f"the BRDF filtered over each region by the {suffix} pseudo-inverse (seed Sec. 4)",
                             _filter(f"sec4-filter-{suffix}", pinv, False), filter=pinv)
    for suffix, pinv in FILTERS.items():
        yield EstimatorEntry(f"sec4-filter-{suffix}-cheap", BOX,
                             f"sec4-filter-{suffix} on m cells per region (stratified, seeded)",
                             _filter(f"sec4-filter-{suffix}-cheap", pinv, True), samples=_CHEAP, filter=pinv,
                             seeded=True)
    yield EstimatorEntry("sg-extent", LIGHTS, "lights that know their extent: each light's power spread over up to four anisotropic "
                         "Gaussian lobes fitted to its region (docs/conventions.md CONV-LOBES)",
                         _run_sg_extent, count="cubature nodes per lobe (default 64, SG_NODES)",
                         samples="the same as --count (cubature nodes per lobe)", default_count=SG_NODES,
                         samples_is_count=True)
    for exact in (False, True):
        yield EstimatorEntry(
            "brdf-aggregate" + ("-exact" if exact else ""), NONE,
            "the selection built from the BRDF in a local frame (seed Sec. 4)"
            + (": every cell summed into its region" if exact else ""),
            _brdf_aggregate(exact), count="BRDF regions (default the light set's count, else 64)",
            samples=None if exact else "filtered pyramid lookups per region (default 4)",
            family="brdf-regions", per_count=True, in_compare=not exact, uses_lights=True,  # -exact is O(K) per point
            seeded=True)  # the regions are drawn from the BRDF, seeded, with or without -exact
    for compensation in (False, True):
        for heuristic in ("balance", "power"):
            yield EstimatorEntry(
                f"mis-{heuristic}" + ("-compensated" if compensation else ""), NONE,
                f"MIS of the map and the BRDF, {heuristic} heuristic" + (", MIS compensation" if compensation else ""),
                _mis(heuristic, compensation), count=_MIS[0], default_count=_MIS[1], family="monte-carlo",
                per_count=True, seeded=True)
    yield EstimatorEntry("cut", NONE, "an adaptive cut through a light tree per point, a bound of --tol "
                         f"(default {CUT_TOL:.0%}) of the estimate per point (seed Sec. 4)",
                         _run_cut, count="node budget per point (default none)", family="light-tree", per_count=True,
                         tol=f"the relative error bound per point, luminance (default {CUT_TOL:g})")
    yield EstimatorEntry("split-sum", NONE, "an engine's split sum: the bake's prefiltered mips (trilinear) x the DFG LUT, "
                         "+ SH irradiance for Lambert; GGX and Lambert lobes only (docs/conventions.md CONV-SPLITSUM)",
                         _dotted("domega.engine.split_sum:run"), count="face size of the bake's mip 0, up to a power of two (default 128)",
                         family="split-sum", in_compare=False)


#: Every estimator by name, in the order the CLI, ``compare`` and the report list them.
REGISTRY: dict[str, EstimatorEntry] = {e.name: e for e in _entries()}
#: the estimators' names
ESTIMATORS = tuple(REGISTRY)
#: what ``compare`` runs by default: all but the O(K)-per-point exact BRDF aggregation
DEFAULT_ESTIMATORS = tuple(n for n, e in REGISTRY.items() if e.in_compare)
#: the estimators that take a light set (Dirac or box), and those that need a box set
NEEDS_LIGHTS = tuple(n for n, e in REGISTRY.items() if e.needs_lights)
NEEDS_BOX = tuple(n for n, e in REGISTRY.items() if e.needs == BOX)
#: estimators by family (compare's row label)
MONTE_CARLO = tuple(n for n, e in REGISTRY.items() if e.family == "monte-carlo")
FROM_BRDF = tuple(n for n, e in REGISTRY.items() if e.family == "brdf-regions")
ADAPTIVE = tuple(n for n, e in REGISTRY.items() if e.family == "light-tree")


def entry(name: str) -> EstimatorEntry:
    """The registry entry of ``name``, or a DomegaError listing the estimators."""
    from ..errors import DomegaError

    if name not in REGISTRY:
        raise DomegaError(f"unknown --estimator {name!r}; use one of {', '.join(ESTIMATORS)}")
    return REGISTRY[name]


def help_text() -> str:
    """``domega render --estimator`` help: every estimator name with its needs."""
    parts = []
    for e in REGISTRY.values():
        note = {LIGHTS: " (needs --lights)", BOX: " (needs box --lights)"}.get(e.needs, "")
        parts.append(e.name + note)
    return ("estimator (default eq7-weighted, the reference, without --lights; eq16-dirac with --lights): "
            + ", ".join(parts))


def option_help(option: str) -> str:
    """``--count`` / ``--samples`` help: what the option means for each estimator that uses it."""
    users: dict[str, list[str]] = {}
    for e in REGISTRY.values():
        meaning = getattr(e, option)
        if meaning is not None:
            users.setdefault(meaning, []).append(e.name)
    return "; ".join(f"{', '.join(names)}: {meaning}" for meaning, names in users.items())


def markdown() -> str:
    """The README's table of estimators (tests/test_registry.py checks the README holds it)."""
    needs = {NONE: "", LIGHTS: "a light set", BOX: "a box light set"}
    lines = ["| estimator | needs | `--count` | `--samples` | compare row | what it computes |",
             "|---|---|---|---|---|---|"]
    for e in REGISTRY.values():
        row = e.family or "the light-set method"
        if not e.in_compare:
            row += " (not by default)"
        lines.append(f"| `{e.name}` | {needs[e.needs]} | {e.count or ''} | {e.samples or ''} | {row} | {e.description} |")
    return "\n".join(lines)
