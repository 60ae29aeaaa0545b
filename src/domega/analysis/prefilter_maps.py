"""``domega prefilter`` over many maps: one bake per map, one Dask task per map, resumable.

Each map is baked (:func:`domega.engine.prefilter.bake`) and written by
:class:`domega.engine.export.Export` into its own folder: ``DIR`` itself for one map, ``DIR/<name>``
for several (``<name>`` the file's stem; two maps with one stem are an error). Every folder and
file is checked before any bake starts.

Resuming. A folder's ``ibl.json`` is written last and records the run key: a hash of the bake's
arguments, the map's path and bytes and domega's version (:func:`domega.analysis.compare._map_key`,
as ``compare`` keys its partial rows). A map whose ``ibl.json`` carries the key of this run is
done; every other map is baked again whole, so a run stopped by Ctrl-C resumes where it stopped
and gives the files of an uninterrupted run.

Schedulers as in ``compare`` (its connection handling is reused): ``sync`` (this process),
``local`` (Dask local processes; one map runs in this process, without starting a cluster) or a
Dask scheduler address. Warnings raised in a task are raised again here.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import DomegaError


@dataclass(frozen=True)
class PrefilterSpec:
    """The arguments of one bake (everything but the map)."""

    size: int = 256
    mips: int = 7
    pixel_format: str = "rgba16f"
    roughness_map: str = "linear"
    brdf: str = "ggx"
    model: str = "box"
    subdivisions: int | None = None
    layout: str = "auto"
    negative: str = "absorb"
    nonfinite: str = "error"
    yaw: float = 0.0
    sun: str = "none"
    sh_order: int = 2
    sh_window: float | None = None
    lut: int = 128
    tol: float = 0.005


def map_name(path: str) -> str:
    """The subfolder name of a map: its file stem, without a ``{face}`` placeholder."""
    stem = Path(path.replace("{face}", "")).stem.strip("_-.")
    return stem or "map"


def map_folders(maps: list[str], out: str | Path) -> dict[str, Path]:
    """The output folder of each map (module docstring); a DomegaError for two maps of one name."""
    out = Path(out)
    if len(maps) == 1:
        return {maps[0]: out}
    seen: dict[str, str] = {}
    for m in maps:
        name = map_name(m)
        if name in seen:
            raise DomegaError(f"{seen[name]} and {m} would both be written to -o {out / name}; "
                              f"give maps with different file names, or run them one by one")
        seen[name] = m
    return {m: out / map_name(m) for m in maps}


def run_key(spec: PrefilterSpec, map_path: str) -> str:
    from .compare import _map_key

    return _map_key(spec, map_path)


def is_done(folder: Path, key: str) -> bool:
    """Whether ``folder`` holds the whole bake of this run (its ibl.json records ``key``)."""
    try:
        return json.loads((Path(folder) / "ibl.json").read_text()).get("run_key") == key
    except (OSError, ValueError, AttributeError):
        return False


def bake_map(map_path: str, spec: PrefilterSpec, folder: str, key: str, progress: bool = False) -> dict:
    """Bake one map and write its folder; a summary (map, folder, files, seconds, sun)."""
    from ..engine.export import Export
    from ..engine.prefilter import bake
    from ..environment.io import load_environment

    from ..progress import bar as progress_bar

    t0 = time.perf_counter()
    export = Export(folder, spec.mips, spec.sun == "auto", spec.pixel_format)
    try:
        env = load_environment(map_path, layout=spec.layout, negative=spec.negative, nonfinite=spec.nonfinite,
                               yaw=spec.yaw)
        with progress_bar(None, "prefilter", unit="stage", show=progress) as bar:
            def stage(done: int, total: int) -> None:  # the bake calls progress(done, total) after each stage
                bar.total = total
                bar.update(done - bar.n)

            result = bake(env, size=spec.size, mips=spec.mips, roughness_map=spec.roughness_map, brdf=spec.brdf,
                          model=spec.model, subdivisions=spec.subdivisions, sun=spec.sun, sh_order=spec.sh_order,
                          sh_window=spec.sh_window, lut=spec.lut, tol=spec.tol, progress=stage if progress else None)
        written = export.write(result, run_key=key, extras={"yaw_deg": spec.yaw, "map": map_path})
    finally:
        export.discard()
    return {"map": map_path, "folder": str(folder), "files": len(written), "seconds": time.perf_counter() - t0,
            "sun": result.sun is not None}


def _task(map_path: str, spec: PrefilterSpec, folder: str, key: str) -> tuple[dict, list]:
    from .scheduler import with_warnings

    return with_warnings(bake_map, map_path, spec, folder, key)


def run_prefilter(maps: list[str], spec: PrefilterSpec, out: str | Path, scheduler: str = "local",
                  progress: bool = True) -> list[dict]:
    """Bake every map (module docstring); one summary per map, in the order given (``resumed`` True
    for a map this run found done)."""
    from ..engine.export import Export
    from ..progress import bar as progress_bar
    from .scheduler import check_scheduler, dask_client, rewarn

    check_scheduler(scheduler)  # a bad address fails before any folder is touched
    folders = map_folders(list(maps), out)
    for m in maps:  # every output checked before any work
        if "{face}" not in m and not Path(m).is_file():
            raise DomegaError(f"{m}: no such file")
        Export(folders[m], spec.mips, spec.sun == "auto", spec.pixel_format).discard()
    keys = {m: run_key(spec, m) for m in maps}
    results = {m: {"map": m, "folder": str(folders[m]), "resumed": True} for m in maps if is_done(folders[m], keys[m])}
    todo = [m for m in maps if m not in results]

    def finish(m, summary, caught):
        rewarn(caught)
        results[m] = dict(summary, resumed=False)

    in_process = scheduler == "sync" or (scheduler == "local" and len(todo) <= 1)
    if in_process and len(todo) == 1:  # one map: the bake's own progress bar
        m = todo[0]
        results[m] = dict(bake_map(m, spec, str(folders[m]), keys[m], progress=progress), resumed=False)
    elif todo:
        with progress_bar(len(todo), "prefilter", unit="map", show=progress) as bar:
            if in_process:
                for m in todo:
                    finish(m, *_task(m, spec, str(folders[m]), keys[m]))
                    bar.update(1)
            else:
                from dask.distributed import as_completed

                with dask_client(scheduler, len(todo)) as client:
                    futures = {client.submit(_task, m, spec, str(folders[m]), keys[m], pure=False): m for m in todo}
                    for fut in as_completed(futures):
                        finish(futures[fut], *fut.result())
                        bar.update(1)
    return [results[m] for m in maps]

