"""The comparison harness behind ``domega compare``: every shortcut measured against the reference.

For each (map, BRDF) pair the reference R^Delta F_r^T is computed once (and cached on disk by
content hash); then, for each light-set method and count, every requested estimator is run and
measured: relative L2 error, max relative error, energy ratio, the energy lost by S S^+ (the
seed's diagnostic: 1 - R^Delta S S^+ 1 / R^Delta 1, and the lighting-weighted diagonal deficit),
and the time. One task per (map, BRDF) pair; tasks run on Dask (local processes by default, or
an existing cluster), or in this process with ``scheduler='sync'``. Results do not depend on
where they ran: every kernel is deterministic.

Outputs in DIR: ``results.json`` (the spec, machine and rows), ``results.csv``, ``cache/``
(references), ``images/<pair>.npz`` (reference and approximations at the report count, for
``domega report``) and ``lights/<map>_<method>.json`` (light sets at the report count).
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import DomegaError
from .metrics import energy_ratio, max_relative, relative_l2

ROW_KEYS = ("map", "brdf", "method", "estimator", "count", "rel_l2", "max_rel", "energy_ratio",
            "ssplus_energy_lost", "ssplus_diagonal_deficit", "ssplus_off_diagonal", "seconds", "pairs")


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
    from ..estimator.approximations import ESTIMATORS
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
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
    np.save(tmp, est.radiance)
    os.replace(tmp, path)
    return est.radiance, False, est.seconds


def _ssplus(lights, name, env) -> tuple[float, float, float]:
    from ..environment import LUMINANCE_WEIGHTS

    if lights is None:
        return 0.0, 0.0, 0.0
    sel = lights.selection
    if sel.kind == "dirac":
        pinv = "count"
    elif name.startswith("sec4-filter-"):
        pinv = {"count": "count", "solid-angle": "solid_angle", "lighting": "lighting"}[
            name.removeprefix("sec4-filter-").removesuffix("-cheap")]
    else:
        pinv = None  # box lighting with a point BRDF: S_box S_delta^T (Eq. 18)
    d = sel.diagnostics(env.irradiance @ LUMINANCE_WEIGHTS, env.partition.solid_angles, pinv)
    return 1.0 - d["energy_kept"], d["diagonal_deficit"], d["off_diagonal_mass"]


def run_pair(map_path: str, brdf_spec: str, spec: SweepSpec, out_dir: str) -> list[dict]:
    """All rows of one (map, BRDF) pair; writes its cache entry, images and light sets."""
    from ..brdf import parse_brdf
    from ..cli_render import shading_points
    from ..environment.io import load_environment
    from ..estimator.approximations import ADAPTIVE, FROM_BRDF, MONTE_CARLO, NEEDS_BOX, NEEDS_LIGHTS, estimate
    from ..selection import build_lights

    out = Path(out_dir)
    env = load_environment(map_path, negative=spec.negative, warn=False)
    brdf = parse_brdf(brdf_spec)
    points = shading_points(spec.camera, spec.res)
    ref, hit, ref_seconds = cached_reference(env, brdf, points, spec.model, out / "cache")
    rows, images = [], {"reference": ref}
    base = {"map": env.name, "brdf": brdf.spec}

    def measure(approx, name, method, count, seconds, pairs, lights):
        lost, deficit, off = _ssplus(lights, name, env)
        return {**base, "method": method, "estimator": name, "count": int(count),
                "rel_l2": relative_l2(approx, ref), "max_rel": max_relative(approx, ref),
                "energy_ratio": energy_ratio(approx, ref), "ssplus_energy_lost": lost,
                "ssplus_diagonal_deficit": deficit, "ssplus_off_diagonal": off,
                "seconds": float(seconds), "pairs": int(pairs)}

    k = env.partition.size
    for name in spec.estimators:
        if name in FROM_BRDF + MONTE_CARLO + ADAPTIVE:  # regions, samples or nodes per point: a row per count
            method = "brdf-regions" if name in FROM_BRDF else "monte-carlo" if name in MONTE_CARLO else "light-tree"
            for count in spec.counts:
                est = estimate(name, env, brdf, points, samples=spec.samples, seed=spec.seed, count=int(count))
                rows.append(measure(est.radiance, name, method, count, est.seconds, est.pairs, None))
                if int(count) == spec.chosen_count:
                    images[f"{method}|{name}"] = est.radiance
            continue
        if name not in NEEDS_LIGHTS:  # independent of the light set: once per pair
            t0 = time.perf_counter()
            est = estimate(name, env, brdf, points, model=spec.model)
            rows.append(measure(est.radiance, name, "all-cells", k, time.perf_counter() - t0, est.pairs, None))
            images[name] = est.radiance
    for method in spec.methods:
        for count in spec.counts:
            t0 = time.perf_counter()
            lights = build_lights(env, method, int(count), spec.seed)
            build_seconds = time.perf_counter() - t0
            if int(count) == spec.chosen_count:
                (out / "lights").mkdir(parents=True, exist_ok=True)
                lights.save(out / "lights" / f"{env.name}_{method}.json")
            for name in spec.estimators:
                if name not in NEEDS_LIGHTS or (name in NEEDS_BOX and lights.selection.kind != "box"):
                    continue
                est = estimate(name, env, brdf, points, lights, samples=spec.samples, seed=spec.seed)
                row = measure(est.radiance, name, method, count, est.seconds, est.pairs, lights)
                row["build_seconds"] = build_seconds
                rows.append(row)
                if int(count) == spec.chosen_count:
                    images[f"{method}|{name}"] = est.radiance
    (out / "images").mkdir(parents=True, exist_ok=True)
    pair = _pair_name(env.name, brdf.spec)
    np.savez_compressed(out / "images" / f"{pair}.npz", pixels=points.pixels, shape=np.array(points.image_shape),
                        **{k_.replace("|", "__"): v for k_, v in images.items()})
    for r in rows:
        r["reference_cached"] = hit
        r["reference_seconds"] = ref_seconds
    return rows


def _pair_name(map_name: str, brdf_spec: str) -> str:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in brdf_spec)
    return f"{map_name}__{safe}"


def run_sweep(spec: SweepSpec, out_dir: str | Path, scheduler: str = "local", progress: bool = True) -> list[dict]:
    """Run every (map, BRDF) task and write results.json and results.csv in ``out_dir``."""
    validate(spec)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = [(m, b) for m in spec.maps for b in spec.brdfs]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), unit="pair", desc="compare")
    t0 = time.perf_counter()
    results: dict[tuple, list] = {}
    if scheduler == "sync":
        for t in tasks:
            results[t] = run_pair(t[0], t[1], spec, str(out))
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
            futures = {client.submit(run_pair, m, b, spec, str(out), pure=False): (m, b) for m, b in tasks}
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
    (out / "results.json").write_text(json.dumps(payload, indent=1))
    with open(out / "results.csv", "w", newline="") as f:
        keys = list(ROW_KEYS) + sorted({k for r in rows for k in r} - set(ROW_KEYS))
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    return rows


def lights_needed(rows: list[dict], target: float = 0.01) -> dict:
    """Smallest count with rel_l2 <= target, per (map, brdf, method, estimator); None if never."""
    best: dict = {}
    for r in rows:
        if r["method"] == "all-cells":
            continue
        key = (r["map"], r["brdf"], r["method"], r["estimator"])
        cur = best.get(key)
        if r["rel_l2"] <= target and (cur is None or r["count"] < cur):
            best[key] = r["count"]
        else:
            best.setdefault(key, None)
    return best
