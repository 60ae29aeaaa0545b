"""The layout of a ``domega compare`` folder: what ``compare`` writes and ``domega report`` reads.

One home for the file names and formats, so the writer and the reader cannot drift apart::

    DIR/results.json            {"spec": SweepSpec fields, "meta": machine and timing, "rows": [row, ...]}
    DIR/results.csv             the rows, ROW_KEYS first, then any other keys in sorted order
    DIR/cache/ref_<hash>.npy    reference radiance (P, 3) by content hash of its inputs
    DIR/images/<pair>.npz       pixels (P,), shape (H, W) and one (P, 3) radiance per image key
    DIR/lights/<map>_<method>.json  the light set of each method at the report count
    DIR/partial/<key>.json      while a run is unfinished: the rows of each map done so far, under a
                                key hashing the spec, the map's path and bytes and domega's version;
                                a rerun with the same arguments reuses them; removed at the end

``<pair>`` is :func:`pair_name` of the map name and the BRDF spec. An image key is ``reference``,
an all-cells estimator's name (e.g. ``eq7-weighted``), or ``<method>__<estimator>``
(:func:`image_key`, :func:`split_image_key`). Every file is written whole (:mod:`domega.files`).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..errors import DomegaError
from ..files import atomic_write, write_text

RESULTS, CSV, CACHE, IMAGES, LIGHTS, PARTIAL = "results.json", "results.csv", "cache", "images", "lights", "partial"
#: the columns of every row, in results.csv's order (rows may hold more, e.g. build_seconds)
ROW_KEYS = ("map", "brdf", "method", "estimator", "count", "rel_l2", "max_rel", "energy_ratio",
            "ssplus_energy_lost", "ssplus_diagonal_deficit", "ssplus_off_diagonal", "seconds", "pairs")
#: the row label (method) of the estimators that use every cell and no light set
ALL_CELLS = "all-cells"
REFERENCE = "reference"
_SEP = "__"


def pair_name(map_name: str, brdf_spec: str) -> str:
    """The file stem of a (map, BRDF) pair: the spec with every character outside [A-Za-z0-9-_.] as '_'."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in brdf_spec)
    return f"{map_name}__{safe}"


def image_key(method: str, estimator: str) -> str:
    """The key of an estimator's image: its name for all-cells rows, else ``method__estimator``."""
    return estimator if method == ALL_CELLS else f"{method}{_SEP}{estimator}"


def split_image_key(key: str) -> tuple[str, str]:
    """(method, estimator) of an image key other than ``reference`` (inverse of :func:`image_key`)."""
    if _SEP in key:
        method, est = key.split(_SEP, 1)
        return method, est
    return ALL_CELLS, key


def cache_dir(folder: str | Path) -> Path:
    return Path(folder) / CACHE


def images_path(folder: str | Path, map_name: str, brdf_spec: str) -> Path:
    return Path(folder) / IMAGES / f"{pair_name(map_name, brdf_spec)}.npz"


def lights_path(folder: str | Path, map_name: str, method: str) -> Path:
    return Path(folder) / LIGHTS / f"{map_name}_{method}.json"


def partial_path(folder: str | Path, key: str) -> Path:
    return Path(folder) / PARTIAL / f"{key}.json"


def write_partial(folder: str | Path, key: str, rows: list[dict]) -> Path:
    """Keep one finished map's rows until the run ends (so that an interrupted run can resume)."""
    return write_text(partial_path(folder, key), json.dumps({"key": key, "rows": rows}))


def read_partial(folder: str | Path, key: str) -> list[dict] | None:
    """The rows an unfinished run kept under ``key``, or None (missing, unreadable or another key)."""
    path = partial_path(folder, key)
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("key") != key or not isinstance(data.get("rows"), list):
        return None
    return data["rows"]


def remove_partial(folder: str | Path) -> None:
    """Remove the rows an unfinished run kept (the run is complete)."""
    import shutil

    shutil.rmtree(Path(folder) / PARTIAL, ignore_errors=True)


def write_images(folder: str | Path, map_name: str, brdf_spec: str, points, images: dict) -> Path:
    """Write a pair's images (``{image key: (P, 3) radiance}``) with the points' pixel placement."""
    path = images_path(folder, map_name, brdf_spec)
    arrays = {"pixels": points.pixels, "shape": np.array(points.image_shape), **images}
    return atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays))


def read_images(folder: str | Path, map_name: str, brdf_spec: str):
    """(pixels, shape, {image key: radiance}) of a pair, or None when its file is missing."""
    path = images_path(folder, map_name, brdf_spec)
    if not path.is_file():
        return None
    with np.load(path) as z:
        return z["pixels"], z["shape"], {k: z[k] for k in z.files if k not in ("pixels", "shape")}


def write_results(folder, payload: dict) -> None:
    """results.json (the whole payload) and results.csv (its rows). ``folder`` is the folder, or
    the two :class:`~domega.files.OutputFile` (results.json, results.csv) prepared before the work."""
    if isinstance(folder, (list, tuple)):
        json_out, csv_out = folder
    else:
        json_out, csv_out = Path(folder) / RESULTS, Path(folder) / CSV
    rows = payload["rows"]
    write_text(json_out, json.dumps(payload, indent=1))
    keys = list(ROW_KEYS) + sorted({k for r in rows for k in r} - set(ROW_KEYS))

    def write_csv(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            for r in rows:
                w.writerow(r)

    atomic_write(csv_out, write_csv)


def read_results(folder: str | Path) -> dict:
    """The parsed ``results.json`` of a compare folder, or a DomegaError saying what is missing."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DomegaError(f"{folder}: no such folder; give a folder written by `domega compare -o DIR`")
    path = folder / RESULTS
    if not path.is_file():
        raise DomegaError(f"{folder}: has no results.json; run `domega compare ... -o {folder}` first")
    try:
        data = json.loads(path.read_text())
        rows, spec = data["rows"], data["spec"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DomegaError(f"{path}: not a domega results file ({type(e).__name__}: {e})") from None
    if not isinstance(rows, list) or not rows:
        raise DomegaError(f"{path}: holds no rows; rerun `domega compare`")
    data.setdefault("meta", {})
    if (folder / PARTIAL).is_dir():
        import warnings

        from ..errors import DomegaWarning

        warnings.warn(f"{folder}: a later `domega compare` in this folder was interrupted, so its images may not "
                      f"match results.json; run that compare again to finish it", DomegaWarning, stacklevel=2)
    if not isinstance(spec, dict):
        raise DomegaError(f"{path}: not a domega results file (no spec)")
    return data
