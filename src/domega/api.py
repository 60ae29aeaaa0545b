"""domega's public Python API: the functions behind the CLI's commands, with the CLI's defaults.

``import domega`` resolves these names lazily (``domega.render`` imports this module on first
use), so importing the package stays cheap. The CLI calls them too: one home per command.
Examples: docs/api.md (each one is run by tests/test_api.py).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .errors import DomegaError

__all__ = ["RenderResult", "build_lights", "compare", "estimate", "load_environment", "parse_brdf", "render",
           "resolve_estimator"]


def load_environment(path, *, layout: str = "auto", negative: str = "absorb", nonfinite: str = "error",
                     yaw: float = 0.0):
    """Load an environment map from an image file.

    Parameters
    ----------
    path : str or os.PathLike
        An EXR, HDR or PFM file, or a path with ``{face}`` naming six face files.
    layout : str
        ``auto`` (from the aspect ratio), ``latlong``, ``cross-h``, ``cross-v`` or ``faces``.
    negative : str
        Negative pixels: ``absorb`` into positive neighbours (power-preserving), ``clamp``,
        ``keep`` or ``error``.
    nonfinite : str
        NaN/Inf pixels: ``error`` or another policy of :mod:`domega.environment.policies`.
    yaw : float
        Turn the environment about +Y by this many degrees (``domega --yaw``).

    Returns
    -------
    EnvironmentMap
        The map: its partition of the sphere, radiance per cell and a load report.

    Raises
    ------
    DomegaError
        The file is missing, unreadable or has bad pixels under the chosen policy.
    """
    from .environment.io import load_environment as _load

    return _load(path, layout=layout, negative=negative, nonfinite=nonfinite, yaw=yaw)


def parse_brdf(spec: str):
    """A BRDF from a spec string, e.g. ``lambert:albedo=0.8+ggx:alpha=0.2,f0=0.04``.

    Parameters
    ----------
    spec : str
        Lobes joined by ``+``, each ``name:key=value,...`` (the CLI's ``--brdf``).

    Returns
    -------
    BRDF
        The parsed BRDF; ``.spec`` is its canonical spec string.

    Raises
    ------
    DomegaError
        An unknown lobe or key, or a value out of range; the message lists what is accepted.
    """
    from .brdf import parse_brdf as _parse

    return _parse(spec)


def _brdf(brdf):
    return parse_brdf(brdf) if isinstance(brdf, str) else brdf


def resolve_estimator(estimator: str | None, with_lights: bool, precision: str = "float64", *, model: str = "box",
                      subdivisions: int | None = None, count: int | None = None, samples: int | None = None,
                      tol: float | None = None, seed: int | None = None, spp: int = 1):
    """The registry entry ``render`` runs: ``estimator``, or its default (the reference without
    lights, point lights with them); a DomegaError if it cannot honour the inputs (an input its
    entry does not honour, given a value other than its default, is refused: never ignored). A
    light set is refused by an entry that reads none; a ``seed`` (None: not given) by a deterministic
    entry, unless ``spp`` > 1 (the seed jitters the camera rays)."""
    from .estimator import registry

    name = estimator or ("eq16-dirac" if with_lights else "eq7-weighted")
    entry = registry.entry(name)
    if precision != "float64" and "precision" not in entry.honours:
        raise DomegaError(f"--precision {precision} applies to the reference sum only "
                          f"(--estimator eq7-weighted), not to --estimator {name}")
    for flag, value in (("model", model), ("subdivisions", subdivisions)):
        if value != registry.HONOURABLE[flag] and flag not in entry.honours:
            raise DomegaError(f"--estimator {name} cannot honour --{flag} {value}; leave --{flag} out, "
                              f"or use --estimator eq7-weighted (the reference sum of that reading)")
    for flag, value in (("count", count), ("samples", samples), ("tol", tol)):
        if value is not None and getattr(entry, flag) is None:
            users = [e.name for e in registry.REGISTRY.values() if getattr(e, flag) is not None]
            raise DomegaError(f"--estimator {name} takes no --{flag} (it would be ignored); leave it out, "
                              f"or use one of {', '.join(users)}")
    if entry.needs_lights and not with_lights:
        raise DomegaError(f"--estimator {name} needs --lights lights.json (made by `domega lights`)")
    _refuse_unread(entry, with_lights, seed, spp)
    return entry


def _refuse_unread(entry, with_lights: bool, seed: int | None, spp: int = 1) -> None:
    """Refuse a light set given to an entry that reads none, and a seed (None: not given) given to
    a deterministic entry (unless ``spp`` > 1, whose jitter it seeds): both would be ignored."""
    from .estimator import registry

    if with_lights and not entry.takes_lights:
        users = [e.name for e in registry.REGISTRY.values() if e.takes_lights]
        raise DomegaError(f"--estimator {entry.name} uses no light set (--lights would be ignored); leave --lights "
                          f"out, or use one of {', '.join(users)}")
    if seed is not None and not entry.seeded and int(spp) == 1:
        users = [e.name for e in registry.REGISTRY.values() if e.seeded]
        raise DomegaError(f"--estimator {entry.name} is deterministic: it takes no --seed (it would be ignored); "
                          f"leave it out, or use one of {', '.join(users)} (or --spp > 1, whose jitter it seeds)")


def check_render_counts(res: int, count: int | None = None, samples: int | None = None,
                        subdivisions: int | None = None) -> None:
    """Refuse, before any work, a ``render`` count above its limit (:mod:`domega.limits`)."""
    from .limits import check_count, check_res, check_samples, check_subdivisions

    points = int(0.785 * check_res(res) ** 2)
    check_count(count, points=points)
    check_samples(samples, points=points)
    check_subdivisions(subdivisions)


@dataclass(frozen=True, eq=False)
class RenderResult:
    """A rendered scene: ``image`` (res, res, 3) linear radiance (0 off the object), the
    :class:`~domega.estimator.reference.Estimate` it came from, its shading points, and the
    pixels' AOVs (``normal`` (H, W, 3), ``depth``, ``visibility``, ``mask`` (H, W); see
    :func:`render`)."""

    image: np.ndarray
    estimate: object
    points: object
    aovs: dict | None = None


def render(env, brdf, *, res: int = 256, camera: str | None = None, model: str = "box", estimator: str | None = None,
           lights=None, precision: str = "float64", subdivisions: int | None = None, count: int | None = None,
           samples: int | None = None, seed: int | None = None, progress: bool | None = None, scene=None, spp: int = 1,
           visibility_samples: int = 1, ground_brdf=None, tol: float | None = None) -> RenderResult:
    """Render a scene (default: the unit sphere) under ``env``: what ``domega render`` writes.

    Parameters
    ----------
    env : EnvironmentMap
        The lighting, e.g. from :func:`load_environment`.
    brdf : BRDF or str
        The sphere's BRDF, or its spec string (see :func:`parse_brdf`).
    res : int
        Image width and height in pixels (1 to 8192).
    camera : str or None
        ``ortho`` (Mitsuba's orthographic sensor on the unit sphere) or ``persp``: the kind of the
        default framing when ``scene.camera`` is None; None: ``ortho`` for the sphere, ``persp``
        for a mesh.
    model : str
        Reading of the map's pixels: ``box`` or ``bilinear``. Every estimator runs on it (its
        quadrature, light tree and light set are read through it); the result's ``model`` names it.
    estimator : str or None
        A name in :data:`domega.estimator.registry.REGISTRY`; default ``eq7-weighted`` (the
        reference) without ``lights``, ``eq16-dirac`` with them.
    lights : LightSet, str, os.PathLike or None
        A light set (:func:`build_lights`) or a lights.json written by ``domega lights``.
    precision : str
        ``float64`` or ``float32``: the type the reference evaluates F_r in (reference only).
    subdivisions : int or None
        Sub-cells per cell edge of the reading (box: default 1; bilinear: even, default 2).
    count, samples : int or None
        What the estimator's registry entry says they mean (regions, samples per point, nodes).
    seed : int or None
        Seed of the randomized estimators (registry ``seeded``) and of the ``spp`` jitter; None: 0.
        Given to a deterministic estimator with ``spp`` 1, it is refused.
    progress : bool or None
        Show a progress bar (None: when the sum is large).
    scene : Scene or None
        What is rendered (:class:`domega.scene.Scene`: mesh, camera, ground); None is
        :data:`domega.scene.SPHERE`, the unit sphere under the default ``camera`` framings. A
        scene that can shadow itself (a mesh, or a ground) is rendered with visibility
        (:mod:`domega.estimator.visibility`) by ``eq7-weighted`` (the reference), ``eq16-dirac``
        or ``eq18-box-point``, in float64.
    spp : int
        Camera rays per pixel: 1 through the centre, more jittered (seeded by ``seed``) and averaged.
    visibility_samples : int
        Shadow rays per cell (a square number: m x m strata) or per box light (``--visibility-samples``).
    ground_brdf : BRDF, str or None
        The ground's BRDF (default ``brdf``).
    tol : float or None
        The relative error bound per point of the estimators that take one (``cut``; None: its
        default, :data:`domega.estimator.registry.CUT_TOL`, within 1% relative L2 of the
        reference on the shared maps); refused for the others.

    Returns
    -------
    RenderResult
        ``.image`` (res, res, 3), ``.estimate`` (its radiance per point, estimator, timing),
        ``.aovs`` (normal, depth, visibility: the unshadowed fraction of the cosine-weighted
        irradiance in luminance, 1 where nothing shadows; mask: the pixel's coverage).

    Raises
    ------
    DomegaError
        An unknown estimator, a missing light set, or an option the estimator cannot honour.
    """
    from .environment import quadrature
    from .estimator.approximations import estimate as _estimate
    from .estimator.reference import reference
    from .selection import check_map, load_lights
    from .shading import shading_points

    brdf = _brdf(brdf)
    entry = resolve_estimator(estimator, lights is not None, precision, model=model, subdivisions=subdivisions,
                              count=count, samples=samples, tol=tol, seed=seed, spp=spp)
    seed = 0 if seed is None else seed
    check_render_counts(res, count, samples, subdivisions)
    from .limits import check_samples as _check_spp

    _check_spp(spp, "--spp")
    if int(spp) < 1:
        raise DomegaError(f"--spp must be >= 1, got {spp}")
    if camera is None:  # the sphere's framing is orthographic, a mesh's a pinhole
        camera = "persp" if scene is not None and scene.mesh is not None else "ortho"
    occludes = scene is not None and scene.occludes
    if visibility_samples != 1 and not occludes:
        raise DomegaError(f"--visibility-samples {visibility_samples}: nothing shadows this scene (no --mesh, no "
                          "--ground), so there is no shadow ray to sample; leave it out")
    if ground_brdf is not None and (scene is None or scene.plane is None):
        raise DomegaError("--ground-brdf needs --ground (there is no ground to shade)")
    if scene is not None and (scene.mesh is not None or scene.camera is not None or scene.plane is not None) \
            or spp != 1:
        return _render_scene(env, brdf, entry, scene, res=res, camera=camera, model=model, lights=lights,
                             precision=precision, subdivisions=subdivisions, count=count, samples=samples, seed=seed,
                             progress=progress, spp=spp, visibility_samples=visibility_samples,
                             ground_brdf=ground_brdf, tol=tol)
    points = shading_points(camera, res)
    if isinstance(lights, (str, os.PathLike)):
        lights = load_lights(lights, _lights_map(lights, env, model, subdivisions))  # warns for another map
    elif lights is not None:
        check_map(lights, env)
    if entry.reference:  # the reference sum over the map's quadrature
        est = reference(quadrature(env, model, subdivisions), brdf, points, progress=progress, precision=precision)
    else:
        if entry.samples_is_count and samples is not None:
            # --samples set sg-extent's lobe points before --count did: honour it as nodes per lobe.
            if count is not None and count != samples:
                raise DomegaError(f"--estimator {entry.name}: --samples {samples} and --count {count} both give "
                                  "the cubature nodes per lobe; give one of them")
            count = samples
        est = _estimate(entry.name, env, brdf, points, lights, model=model, subdivisions=subdivisions,
                        samples=4 if samples is None else samples, seed=seed, count=count, progress=progress,
                        tol=tol)
    return RenderResult(est.image(points), est, points, _sphere_aovs(points, camera))


def _sphere_aovs(points, camera: str) -> dict:
    from .shading.scene import _sphere_aovs as aovs

    import dataclasses

    sp = aovs(dataclasses.replace(points, positions=points.normals, geometric_normals=points.normals), camera)
    return {"normal": sp.normal, "depth": sp.depth, "visibility": sp.mask.copy(), "mask": sp.mask}


def _render_scene(env, brdf, entry, scene, *, res, camera, model, lights, precision, subdivisions, count, samples,
                  seed, progress, spp, visibility_samples, ground_brdf, tol=None) -> RenderResult:
    """:func:`render` of a scene other than the default sphere (a mesh, a camera, a ground, spp > 1)."""
    import time
    import warnings

    from .errors import DomegaWarning
    from .estimator.approximations import estimate as _estimate
    from .environment import quadrature
    from .estimator.reference import reference
    from .estimator.visibility import VisibleEstimate, shade_surfaces
    from .estimator.visibility import check_samples as check_visibility_samples
    from .scene import GROUND, SPHERE, OBJECT
    from .scene.trace import check_camera_outside
    from .selection import check_map, load_lights
    from .shading.scene import scene_points

    scene = SPHERE if scene is None else scene
    check_visibility_samples(visibility_samples)
    ground = brdf if ground_brdf is None else _brdf(ground_brdf)
    if isinstance(lights, (str, os.PathLike)):
        lights = load_lights(lights, _lights_map(lights, env, model, subdivisions))
    elif lights is not None:
        check_map(lights, env)
    tracer = scene.tracer()
    sp = scene_points(scene, res, camera, spp=spp, seed=seed, tracer=tracer)
    if sp.eye is not None and scene.mesh is not None and check_camera_outside(tracer, sp.eye):
        warnings.warn(DomegaWarning(f"the camera at {','.join(f'{c:g}' for c in sp.eye)} is inside the mesh "
                                    f"{scene.mesh.name}: it sees the inside of its faces, which are black "
                                    "(one-sided); move --look-from outside"), stacklevel=3)
    if scene.mesh is not None and scene.mesh.degenerate_normals:
        warnings.warn(DomegaWarning(f"{scene.mesh.name}: {scene.mesh.degenerate_normals} vertices have degenerate "
                                    "normals (their faces cancel or have no area); they use a face normal"),
                      stacklevel=3)
    points = sp.points
    t0 = time.perf_counter()
    spec = brdf.spec if ground is brdf else f"{brdf.spec} (ground {ground.spec})"
    if scene.occludes:
        if precision != "float64":
            raise DomegaError("--precision float32 is for the sphere without a ground; a scene with visibility "
                              "is summed in float64")
        radiance, visibility, parts = shade_surfaces(entry.name, env, {OBJECT: brdf, GROUND: ground}, points,
                                                     sp.surface, tracer, lights, model=model,
                                                     subdivisions=subdivisions, samples=visibility_samples,
                                                     progress=progress, tol=tol, count=count)
        est = VisibleEstimate(radiance, parts[0].estimator if parts else entry.name,
                              parts[0].model if parts else model, spec, time.perf_counter() - t0,
                              sum(e.pairs for e in parts), shadow_rays=sum(e.shadow_rays for e in parts))
    else:  # the sphere seen by another camera or with supersamples: nothing shadows it
        if entry.reference:
            est = reference(quadrature(env, model, subdivisions), brdf, points, progress=progress,
                            precision=precision)
        else:
            est = _estimate(entry.name, env, brdf, points, lights, model=model, subdivisions=subdivisions,
                            samples=4 if samples is None else samples, seed=seed, count=count, progress=progress,
                            tol=tol)
        radiance, visibility = est.radiance, np.ones(points.size)
    vis_img = points.to_image(visibility[:, None])[..., 0]
    aovs = {"normal": sp.normal, "depth": sp.depth, "visibility": vis_img, "mask": sp.mask}
    return RenderResult(points.to_image(radiance), est, points, aovs)


def _lights_map(path, env, model: str, subdivisions):
    """The map a lights.json selects cells of: ``env``, or ``env`` under the reading when the set
    was built on that reading (``domega lights --model``)."""
    from .environment import read
    from .selection import load_lights

    ls = load_lights(path)
    if ls.partition in (env.partition.spec, "?"):
        return env
    reading = read(env, model, subdivisions)
    if ls.partition == reading.map.partition.spec:
        return reading.map
    if ls.model != "box" or model != "box":
        raise DomegaError(f"{path}: was built on the {ls.model} reading's points ({ls.partition}); this map under "
                          f"--model {model} has {reading.map.partition.spec}: give the --model and --subdivisions "
                          "it was built with, or rebuild it with `domega lights`")
    return env


def build_lights(env, method: str, count: int, *, seed: int | None = 0, weights: str | None = None,
                 model: str = "box", subdivisions: int | None = None, progress: bool = False):
    """Reduce ``env`` to exactly ``count`` lights (``domega lights``).

    Parameters
    ----------
    env : EnvironmentMap
        The map.
    method : str
        A name in :data:`domega.selection.LIGHT_METHODS` (Dirac: grid, stratified, importance,
        fibonacci; box: median_cut, median_cut_unweighted, variance, kmeans, equal_area).
    count : int
        The number of lights L, 1 to the map's cell count.
    seed : int or None
        Seed of the randomized methods.
    weights : str or None
        What a Dirac light's power is: ``transpose`` (None, the default: its own cell's R^Delta,
        seed Eq. 16 with S^+ = S^T, about L / K of the map's power) or ``voronoi`` (the R^Delta of
        its Voronoi region on the sphere: the whole map's power). Box methods take neither.
    progress : bool
        Show the builder's stages on a progress bar (drawn only when stderr is a terminal).
    model, subdivisions : str, int or None
        Build on the map under this reading (see :func:`render`): the set's cells are the
        reading's points (at most their number of lights), and every estimator given the same
        reading uses it as it is. The default, the box reading with one point per cell, builds on
        the map's cells; such a set is read through any other reading by its cells
        (:mod:`domega.selection.reading`).

    Returns
    -------
    LightSet
        Directions, power and the selection matrix; ``.save(path)`` writes lights.json;
        ``.power_fraction`` is the share of the map's power the lights carry.

    Raises
    ------
    DomegaError
        An unknown method, a count out of range, or weights the method does not take.
    """
    import dataclasses

    from .environment import read
    from .limits import check_lights
    from .selection import build_lights as _build

    reading = read(env, model, subdivisions)
    lights = _build(reading.map, method, check_lights(count), seed, weights=weights, progress=progress)
    return lights if reading.identity else dataclasses.replace(lights, model=reading.model)


def estimate(name: str, env, brdf, points, lights=None, *, model: str = "box", samples: int = 4,
             seed: int | None = None, count: int | None = None, progress: bool | None = None,
             subdivisions: int | None = None, tol: float | None = None):
    """Evaluate one estimator of the reflection sum at given shading points.

    Parameters
    ----------
    name : str
        A name in :data:`domega.estimator.registry.REGISTRY`.
    env : EnvironmentMap
        The lighting.
    brdf : BRDF or str
        The BRDF, or its spec string.
    points : ShadingPoints
        Normals and view directions (e.g. :func:`domega.shading.orthographic_sphere`).
    lights : LightSet or None
        The light set, for the estimators whose entry needs one.
    model, subdivisions
        The reading of the map the estimator runs on (see :func:`render`).
    samples, seed, count, progress, tol
        As the estimator's registry entry declares (see :func:`render`).

    Returns
    -------
    Estimate
        ``.radiance`` (P, 3), ``.estimator``, ``.seconds``, ``.pairs``; ``.image(points)``.

    Raises
    ------
    DomegaError
        An unknown estimator, a light set missing or of the wrong kind, or a light set or a
        ``seed`` that the estimator would ignore (as :func:`render` refuses them).
    """
    from .estimator import registry
    from .estimator.approximations import estimate as _estimate
    from .limits import check_count, check_samples

    check_count(count, points=points.size)
    check_samples(samples, points=points.size)
    _refuse_unread(registry.entry(name), lights is not None, seed)
    seed = 0 if seed is None else seed
    return _estimate(name, env, _brdf(brdf), points, lights, model=model, samples=samples, seed=seed,
                     progress=progress, count=count, subdivisions=subdivisions, tol=tol)


def compare(maps, brdfs, output, *, methods=None, estimators=None, counts=(4, 16, 64, 256, 1024), res: int = 64,
            model: str = "box", seed: int = 0, samples: int = 4, negative: str = "absorb",
            report_count: int | None = None, scheduler: str = "sync", progress: bool = False,
            layout: str = "auto", nonfinite: str = "error", yaw: float = 0.0, tol: float | None = None) -> list[dict]:
    """Measure estimators and light sets against the reference into a folder (``domega compare``).

    Parameters
    ----------
    maps : sequence of str or os.PathLike
        Environment map files.
    brdfs : sequence of str
        BRDF spec strings.
    output : str or os.PathLike
        The folder to write (results.json, results.csv, images/, lights/, cache/;
        :mod:`domega.analysis.folder`); ``domega report`` reads it.
    methods : sequence of str or None
        Light-set methods (default: all of :data:`domega.selection.LIGHT_METHODS`).
    estimators : sequence of str or None
        Estimators (default: those whose registry entry is ``in_compare``).
    counts : sequence of int
        Light counts (and, for estimators without lights, regions, samples or node budgets).
    res, model, seed, samples, negative, report_count, layout, nonfinite, yaw
        As ``domega compare``'s flags (the last four read every map, as in :func:`load_environment`).
    scheduler : str
        ``sync`` (this process, the default here), ``local`` (Dask local processes, the CLI's
        default) or a Dask scheduler address.
    progress : bool
        Show a progress bar.
    tol : float or None
        The cut's relative error bound per point (None: its default, as in :func:`render`).

    Returns
    -------
    list of dict
        The rows of results.json, one per (map, BRDF, method, estimator, count).

    Raises
    ------
    DomegaError
        Any bad input, before any work.
    """
    from .analysis.compare import SweepSpec, run_sweep
    from .environment.io import check_yaw
    from .estimator.registry import DEFAULT_ESTIMATORS
    from .selection import METHODS

    spec = SweepSpec(maps=tuple(str(m) for m in maps), brdfs=tuple(brdfs), methods=tuple(methods or METHODS),
                     estimators=tuple(estimators or DEFAULT_ESTIMATORS), counts=tuple(counts), res=res, model=model,
                     seed=seed, samples=samples, negative=negative, report_count=report_count, layout=layout,
                     nonfinite=nonfinite, yaw=check_yaw(yaw), tol=tol)
    return run_sweep(spec, output, scheduler=scheduler, progress=progress)
