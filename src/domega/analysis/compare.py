"""The comparison harness behind ``domega compare``: every shortcut measured against the reference.

For each (map, BRDF) pair the reference R^Delta F_r^T is computed once (and cached on disk by
content hash); then, for each light-set method and count, every requested estimator is run and
measured: relative L2 error, max relative error, energy ratio, the energy lost by S S^+ (the
seed's diagnostic: 1 - R^Delta S S^+ 1 / R^Delta 1, and the lighting-weighted diagonal deficit),
and the time. One task per map: it loads the map once, builds each light set once per (method,
count) and measures it for every BRDF. Tasks run on Dask (local processes by default, or an
existing cluster), or in this process with ``scheduler='sync'``. Results do not depend on where
they ran: every kernel is deterministic.

Outputs in DIR, laid out by :mod:`.folder`: ``results.json`` (the spec, machine and rows),
``results.csv``, ``cache/`` (references), ``images/<pair>.npz`` (reference and approximations at
the report count, for ``domega report``) and ``lights/<map>_<method>.json`` (light sets at the
report count). Which estimators run, and how (per light set, per count, once per pair), is read
from :mod:`domega.estimator.registry`.

Long runs. The folder and its results files are checked before any work. Progress counts the
steps inside each map's task (:func:`map_steps`), from Dask workers too (worker events). Each
finished map's rows are kept in ``DIR/partial/`` until the run ends, so that a run stopped by
Ctrl-C resumes when started again with the same arguments. Warnings raised in a task (a worker
process included) are raised again in the caller's process, where the user sees them.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import DomegaError
from ..files import atomic_write
from . import folder
from .folder import ALL_CELLS, ROW_KEYS, image_key
from .metrics import energy_ratio, max_relative, relative_l2
from .scheduler import check_scheduler, dask_client, rewarn, with_warnings, worker_tick

__all__ = ["ROW_KEYS", "SweepSpec", "cached_reference", "lights_needed", "run_map", "run_sweep",
           "validate"]


@dataclass(frozen=True)
class SweepSpec:
    maps: tuple
    brdfs: tuple
    methods: tuple
    estimators: tuple
    counts: tuple
    res: int = 64
    camera: str = "ortho"
    model: str = "box"
    seed: int = 0
    samples: int = 4
    negative: str = "absorb"
    report_count: int | None = None
    layout: str = "auto"
    nonfinite: str = "error"
    yaw: float = 0.0
    tol: float | None = None  # the cut's --tol (None: its default, registry.CUT_TOL)

    def load(self, path: str, warn: bool = False):
        """The map at ``path`` read as the spec's map flags say (--layout, --negative, --nonfinite, --yaw)."""
        from ..environment.io import load_environment

        return load_environment(path, layout=self.layout, negative=self.negative, nonfinite=self.nonfinite,
                                yaw=self.yaw, warn=warn)

    @property
    def chosen_count(self) -> int:
        if self.report_count is not None:
            return int(self.report_count)
        c = sorted(self.counts)
        return int(c[len(c) // 2])


def validate(spec: SweepSpec) -> dict:
    """Check every input before any work; return the maps' cell counts. Raises DomegaError."""
    from ..brdf import parse_brdf
    from ..environment.envmap import has_power, no_power_message
    from ..environment.io import check_yaw
    from ..estimator.registry import ESTIMATORS
    from ..limits import MAX_COMPARE_RES, check_count, check_res, check_samples
    from ..selection import METHODS

    if not spec.maps:
        raise DomegaError("compare needs at least one ENV map")
    if not spec.brdfs:
        raise DomegaError("compare needs at least one --brdf")
    for b in spec.brdfs:
        parse_brdf(b)
    for m in spec.methods:
        if m not in METHODS:
            raise DomegaError(f"unknown method {m!r} in --methods; use {', '.join(METHODS)}")
    for e in spec.estimators:
        if e not in ESTIMATORS:
            raise DomegaError(f"unknown estimator {e!r} in --estimators; use {', '.join(ESTIMATORS)}")
    if not spec.counts or any(int(c) < 1 for c in spec.counts):
        raise DomegaError(f"--counts must be positive integers, got {list(spec.counts)}")
    check_res(spec.res, limit=MAX_COMPARE_RES)
    check_samples(spec.samples)
    if spec.tol is not None:
        from ..estimator.registry import REGISTRY

        if not (isinstance(spec.tol, (int, float)) and math.isfinite(spec.tol) and spec.tol >= 0):
            raise DomegaError(f"--tol must be a finite number >= 0, got {spec.tol!r}")
        if not any(REGISTRY[e].tol is not None for e in spec.estimators):
            raise DomegaError("--tol is the cut's error bound: add cut to --estimators or leave --tol out")
    for c in spec.counts:
        check_count(c, "--counts", points=int(0.785 * spec.res * spec.res))
    if spec.report_count is not None:
        check_count(spec.report_count, "--report-count")
    check_yaw(spec.yaw)
    sizes = {}
    names = set()
    for path in spec.maps:
        env = spec.load(path)
        if not has_power(env):  # every relative error would be 0 / 0
            raise DomegaError(no_power_message(env, path) + "; compare measures relative errors against the "
                              "reference, which are undefined for a map without power: leave it out")
        sizes[path] = env.partition.size
        if max(spec.counts) > env.partition.size:
            raise DomegaError(f"{path}: --counts up to {max(spec.counts)} but the map has {env.partition.size} cells")
        if env.name in names:
            raise DomegaError(f"{path}: two maps are both named {env.name!r}; rename one")
        names.add(env.name)
    return sizes


def _hash_arrays(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(str(p.shape).encode())
            h.update(memoryview(np.ascontiguousarray(p).reshape(-1)).cast("B"))  # tobytes' bytes, no copy
        else:
            h.update(repr(p).encode())
    return h.hexdigest()[:24]


def cached_reference(env, brdf, points, model: str, cache_dir: Path):
    """The reference radiance (P, 3), from the cache when the same inputs were seen before."""
    from ..environment import quadrature
    from ..estimator.reference import reference

    key = _hash_arrays(env.radiance, env.to_world, env.partition.spec, brdf.spec, points.normals,
                       points.view, model, "reference-v1")
    path = cache_dir / f"ref_{key}.npy"
    if path.exists():
        return np.load(path), True, 0.0
    est = reference(quadrature(env, model), brdf, points, progress=False)
    atomic_write(path, lambda tmp: np.save(tmp, est.radiance))
    return est.radiance, False, est.seconds


def _ssplus(lights, name, env) -> tuple[float, float, float]:
    from ..environment import LUMINANCE_WEIGHTS
    from ..estimator.registry import REGISTRY

    if lights is None:
        return 0.0, 0.0, 0.0
    sel = lights.selection
    if sel.kind == "dirac":
        pinv = "count"
    else:
        pinv = REGISTRY[name].filter  # None: box lighting with a point BRDF, S_box S_delta^T (Eq. 18)
    d = sel.diagnostics(env.irradiance @ LUMINANCE_WEIGHTS, env.partition.solid_angles, pinv)
    return 1.0 - d["energy_kept"], d["diagonal_deficit"], d["off_diagonal_mass"]


def _row(env, brdf, ref, approx, name, method, count, seconds, pairs, lights) -> dict:
    """One measurement of ``approx`` against the reference ``ref``."""
    lost, deficit, off = _ssplus(lights, name, env)
    return {"map": env.name, "brdf": brdf.spec, "method": method, "estimator": name, "count": int(count),
            "rel_l2": relative_l2(approx, ref), "max_rel": max_relative(approx, ref),
            "energy_ratio": energy_ratio(approx, ref), "ssplus_energy_lost": lost,
            "ssplus_diagonal_deficit": deficit, "ssplus_off_diagonal": off,
            "seconds": float(seconds), "pairs": int(pairs)}


@dataclass
class _Pair:
    """The work in progress of one (map, BRDF) pair inside a map's task."""

    brdf: object
    ref: np.ndarray
    cached: bool
    ref_seconds: float
    rows: list
    images: dict


def map_steps(spec: SweepSpec, brdfs: tuple | None = None) -> int:
    """How many times :func:`run_map` calls ``tick``: per BRDF its reference, each per-count
    estimator at each count and each all-cells estimator; per (method, count) the build and each BRDF."""
    from ..estimator.registry import REGISTRY

    entries = [REGISTRY[name] for name in spec.estimators]
    per_count = sum(1 for e in entries if e.per_count)
    all_cells = sum(1 for e in entries if not e.per_count and not e.needs_lights)
    b, c = len(spec.brdfs if brdfs is None else brdfs), len(spec.counts)
    return b * (1 + per_count * c + all_cells) + len(spec.methods) * c * (1 + b)


def _no_tick(n: int = 1) -> None:
    pass


def run_map(map_path: str, spec: SweepSpec, out_dir: str, brdfs: tuple | None = None, tick=None) -> list[dict]:
    """All rows of one map, BRDF by BRDF (``brdfs``, default the spec's), each BRDF's rows in the
    order they are measured in; writes the cache entries, images and light sets.
    ``tick()`` is called after each of its :func:`map_steps` steps (progress).

    Each light set is built once per (method, count) and measured for every BRDF (the build is
    deterministic, so the rows are those of one pair at a time); its ``build_seconds`` is that
    one build's time.
    """
    from ..brdf import parse_brdf
    from ..estimator.approximations import estimate
    from ..estimator.registry import BOX, REGISTRY
    from ..selection import build_lights
    from ..shading import shading_points

    tick = tick or _no_tick
    out = Path(out_dir)
    env = spec.load(map_path, warn=True)  # its warnings reach the user (run_sweep)
    points = shading_points(spec.camera, spec.res)
    k = env.partition.size
    chosen = spec.chosen_count
    entries = [REGISTRY[name] for name in spec.estimators]
    pairs = []
    for brdf_spec in (spec.brdfs if brdfs is None else brdfs):
        brdf = parse_brdf(brdf_spec)
        ref, hit, ref_seconds = cached_reference(env, brdf, points, spec.model, folder.cache_dir(out))
        tick()
        pair = _Pair(brdf, ref, hit, ref_seconds, [], {folder.REFERENCE: ref})
        for e in entries:
            if e.per_count:  # regions, samples or nodes per point: a row per count
                for count in spec.counts:
                    est = estimate(e.name, env, brdf, points, model=spec.model, samples=spec.samples, seed=spec.seed,
                                   count=int(count), tol=spec.tol if e.tol is not None else None)
                    pair.rows.append(_row(env, brdf, ref, est.radiance, e.name, e.family, count, est.seconds,
                                          est.pairs, None))
                    if int(count) == chosen:
                        pair.images[image_key(e.family, e.name)] = est.radiance
                    tick()
            elif not e.needs_lights:  # independent of the light set: once per pair
                t0 = time.perf_counter()
                est = estimate(e.name, env, brdf, points, model=spec.model)
                pair.rows.append(_row(env, brdf, ref, est.radiance, e.name, ALL_CELLS, k, time.perf_counter() - t0,
                                      est.pairs, None))
                pair.images[image_key(ALL_CELLS, e.name)] = est.radiance
                tick()
        pairs.append(pair)

    for method in spec.methods:
        for count in spec.counts:
            t0 = time.perf_counter()
            lights = build_lights(env, method, int(count), spec.seed)
            build_seconds = time.perf_counter() - t0
            if int(count) == chosen:
                lights.save(folder.lights_path(out, env.name, method))
            tick()
            for pair in pairs:
                for e in entries:
                    if not e.needs_lights or (e.needs == BOX and lights.selection.kind != "box"):
                        continue
                    est = estimate(e.name, env, pair.brdf, points, lights, model=spec.model, samples=spec.samples,
                                   seed=spec.seed)
                    row = _row(env, pair.brdf, pair.ref, est.radiance, e.name, method, count, est.seconds,
                               est.pairs, lights)
                    row["build_seconds"] = build_seconds
                    pair.rows.append(row)
                    if int(count) == chosen:
                        pair.images[image_key(method, e.name)] = est.radiance
                tick()
    rows = []
    for pair in pairs:
        folder.write_images(out, env.name, pair.brdf.spec, points, pair.images)
        for r in pair.rows:
            r["reference_cached"] = pair.cached
            r["reference_seconds"] = pair.ref_seconds
        rows += pair.rows
    return rows


def _map_key(spec: SweepSpec, map_path: str) -> str:
    """The key of one map's rows in an unfinished run: a hash of everything they depend on (the
    spec but its list of maps, the map's path and bytes, domega's version)."""
    import json

    from ..sphere.cubemap import FACE_FILE_TAGS

    fields = {k: v for k, v in asdict(spec).items() if k != "maps"}
    h = hashlib.sha256(json.dumps({"spec": fields, "map": map_path, "domega": __version__}, sort_keys=True).encode())
    files = [map_path.replace("{face}", tag) for tag in FACE_FILE_TAGS] if "{face}" in map_path else [map_path]
    for name in files:
        with open(name, "rb") as f:
            for block in iter(lambda: f.read(1 << 22), b""):
                h.update(block)
    return h.hexdigest()[:24]


def _map_task(map_path: str, spec: SweepSpec, out_dir: str, tick=None) -> tuple[list[dict], list[tuple[str, str]]]:
    """:func:`run_map` and the warnings it raised, as (category name, message): a worker process
    cannot show them, so :func:`run_sweep` raises them again where the user sees them."""
    return with_warnings(run_map, map_path, spec, out_dir, tick=tick)


def run_sweep(spec: SweepSpec, out_dir: str | Path, scheduler: str = "local", progress: bool = True) -> list[dict]:
    """Run one task per map (each over every BRDF) and write results.json and results.csv in ``out_dir``.

    The folder is checked (made, and a file created in it) before any work. Each finished map's
    rows are kept in ``out_dir/partial/`` until the end, so that a run interrupted (Ctrl-C) and
    started again with the same arguments reuses the maps it finished and computes the rest: the
    rows are those of an uninterrupted run. Warnings of the tasks (worker processes included) are
    raised here. ``progress`` shows a bar of every task's steps (:func:`map_steps`), on a
    terminal only.
    """
    import uuid

    from ..files import prepare_folder, prepare_output
    from ..progress import bar as progress_bar

    validate(spec)
    check_scheduler(scheduler)  # a bad address fails before the folder is touched
    out = prepare_folder(out_dir, "-o")
    outputs = [prepare_output(out / folder.RESULTS, "-o"), prepare_output(out / folder.CSV, "-o")]
    t0 = time.perf_counter()
    keys = {m: _map_key(spec, m) for m in spec.maps}
    results: dict[str, list] = {}
    for m in spec.maps:
        rows = folder.read_partial(out, keys[m])
        if rows is not None:
            results[m] = rows
    todo = [m for m in spec.maps if m not in results]

    def finish(m, rows, caught):
        rewarn(caught)
        folder.write_partial(out, keys[m], rows)
        results[m] = rows

    try:
        with progress_bar(map_steps(spec) * len(todo), "compare", show=progress) as bar:
            if scheduler == "sync":
                for m in todo:
                    finish(m, *_map_task(m, spec, str(out), tick=bar.update))
            elif todo:
                from dask.distributed import as_completed

                with dask_client(scheduler, len(todo)) as client:
                    topic = f"domega-progress-{uuid.uuid4().hex}"
                    client.subscribe_topic(topic, lambda event: bar.update(event[1]))
                    tick = functools.partial(worker_tick, topic)
                    futures = {client.submit(_map_task, m, spec, str(out), tick, pure=False): m for m in todo}
                    for fut in as_completed(futures):
                        finish(futures[fut], *fut.result())
        rows = [r for t in spec.maps for r in results[t]]  # fixed order, whatever finished first
        meta = {"domega": __version__, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": platform.platform(),
                "processor": platform.processor(), "cpus": os.cpu_count(), "scheduler": scheduler,
                "wall_seconds": time.perf_counter() - t0, "report_count": spec.chosen_count,
                "resumed_maps": [m for m in spec.maps if m not in todo]}
        payload = {"spec": asdict(spec), "meta": meta, "rows": rows}
        folder.write_results(outputs, payload)
    finally:
        for o in outputs:
            if not o.done:  # interrupted or failed: no temporary file stays
                o.discard()
    folder.remove_partial(out)
    return rows


def lights_needed(rows: list[dict], target: float = 0.01) -> dict:
    """Smallest count with rel_l2 <= target, per (map, brdf, method, estimator); None if never."""
    best: dict = {}
    for r in rows:
        if r["method"] == ALL_CELLS:
            continue
        key = (r["map"], r["brdf"], r["method"], r["estimator"])
        cur = best.get(key)
        if r["rel_l2"] <= target and (cur is None or r["count"] < cur):
            best[key] = r["count"]
        else:
            best.setdefault(key, None)
    return best
