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
"""

from __future__ import annotations

import hashlib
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

__all__ = ["ROW_KEYS", "SweepSpec", "cached_reference", "lights_needed", "run_map", "run_pair", "run_sweep",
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

    @property
    def chosen_count(self) -> int:
        if self.report_count is not None:
            return int(self.report_count)
        c = sorted(self.counts)
        return int(c[len(c) // 2])


def validate(spec: SweepSpec) -> dict:
    """Check every input before any work; return the maps' cell counts. Raises DomegaError."""
    from ..brdf import parse_brdf
    from ..environment.io import load_environment
    from ..estimator.registry import ESTIMATORS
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
    if spec.res < 1 or spec.res > 4096:
        raise DomegaError(f"--res must be between 1 and 4096, got {spec.res}")
    sizes = {}
    names = set()
    for path in spec.maps:
        env = load_environment(path, negative=spec.negative, warn=False)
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
            h.update(np.ascontiguousarray(p).tobytes())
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
    atomic_write(path, lambda tmp: np.save(tmp, est.radiance), mode=0o644)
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


def run_map(map_path: str, spec: SweepSpec, out_dir: str, brdfs: tuple | None = None) -> list[dict]:
    """All rows of one map, BRDF by BRDF (``brdfs``, default the spec's), each BRDF's rows in the
    order :func:`run_pair` gives them; writes the cache entries, images and light sets.

    Each light set is built once per (method, count) and measured for every BRDF (the build is
    deterministic, so the rows are those of one pair at a time); its ``build_seconds`` is that
    one build's time.
    """
    from ..brdf import parse_brdf
    from ..environment.io import load_environment
    from ..estimator.approximations import estimate
    from ..estimator.registry import BOX, REGISTRY
    from ..selection import build_lights
    from ..shading import shading_points

    out = Path(out_dir)
    env = load_environment(map_path, negative=spec.negative, warn=False)
    points = shading_points(spec.camera, spec.res)
    k = env.partition.size
    chosen = spec.chosen_count
    entries = [REGISTRY[name] for name in spec.estimators]
    pairs = []
    for brdf_spec in (spec.brdfs if brdfs is None else brdfs):
        brdf = parse_brdf(brdf_spec)
        ref, hit, ref_seconds = cached_reference(env, brdf, points, spec.model, folder.cache_dir(out))
        pair = _Pair(brdf, ref, hit, ref_seconds, [], {folder.REFERENCE: ref})
        for e in entries:
            if e.per_count:  # regions, samples or nodes per point: a row per count
                for count in spec.counts:
                    est = estimate(e.name, env, brdf, points, model=spec.model, samples=spec.samples, seed=spec.seed,
                                   count=int(count))
                    pair.rows.append(_row(env, brdf, ref, est.radiance, e.name, e.family, count, est.seconds,
                                          est.pairs, None))
                    if int(count) == chosen:
                        pair.images[image_key(e.family, e.name)] = est.radiance
            elif not e.needs_lights:  # independent of the light set: once per pair
                t0 = time.perf_counter()
                est = estimate(e.name, env, brdf, points, model=spec.model)
                pair.rows.append(_row(env, brdf, ref, est.radiance, e.name, ALL_CELLS, k, time.perf_counter() - t0,
                                      est.pairs, None))
                pair.images[image_key(ALL_CELLS, e.name)] = est.radiance
        pairs.append(pair)

    for method in spec.methods:
        for count in spec.counts:
            t0 = time.perf_counter()
            lights = build_lights(env, method, int(count), spec.seed)
            build_seconds = time.perf_counter() - t0
            if int(count) == chosen:
                lights.save(folder.lights_path(out, env.name, method))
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
    rows = []
    for pair in pairs:
        folder.write_images(out, env.name, pair.brdf.spec, points, pair.images)
        for r in pair.rows:
            r["reference_cached"] = pair.cached
            r["reference_seconds"] = pair.ref_seconds
        rows += pair.rows
    return rows


def run_pair(map_path: str, brdf_spec: str, spec: SweepSpec, out_dir: str) -> list[dict]:
    """All rows of one (map, BRDF) pair; writes its cache entry, images and light sets."""
    return run_map(map_path, spec, out_dir, brdfs=(brdf_spec,))


def run_sweep(spec: SweepSpec, out_dir: str | Path, scheduler: str = "local", progress: bool = True) -> list[dict]:
    """Run one task per map (each over every BRDF) and write results.json and results.csv in ``out_dir``."""
    validate(spec)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = list(spec.maps)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="map", desc="compare")
    t0 = time.perf_counter()
    results: dict[str, list] = {}
    if scheduler == "sync":
        for t in tasks:
            results[t] = run_map(t, spec, str(out))
            if bar is not None:
                bar.update()
    else:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler == "local":
            cluster = LocalCluster(n_workers=min(2, len(tasks)), threads_per_worker=1, processes=True,
                                   dashboard_address=":0")  # None still binds 8787
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=10)
            except (OSError, TimeoutError) as e:
                raise DomegaError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})") from None
        try:
            futures = {client.submit(run_map, m, spec, str(out), pure=False): m for m in tasks}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                if bar is not None:
                    bar.update()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    if bar is not None:
        bar.close()
    rows = [r for t in tasks for r in results[t]]  # fixed order, whatever finished first
    meta = {"domega": __version__, "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": platform.platform(),
            "processor": platform.processor(), "cpus": os.cpu_count(), "scheduler": scheduler,
            "wall_seconds": time.perf_counter() - t0, "report_count": spec.chosen_count}
    payload = {"spec": asdict(spec), "meta": meta, "rows": rows}
    folder.write_results(out, payload)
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
