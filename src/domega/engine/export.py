"""Writing a :class:`~domega.engine.types.Bake` to a folder in every engine format (CONV-IBLFILES).

Two steps, so that nothing is half-written and every problem shows before the work:

1. :class:`Export` (made before the bake) checks the folder and every output file through
   :func:`domega.files.prepare_output` (each gets its temporary file next to it; a file that
   cannot be written is an error naming ``-o`` now, not after minutes of baking);
2. :meth:`Export.write` fills every temporary file, then renames them all over their targets,
   ``ibl.json`` last: a folder whose ``ibl.json`` is there holds a whole bake. On any failure (or
   Ctrl-C) no temporary file stays and the targets keep their old contents.

Under ``rgba16f`` a texel above 65504 (the largest half float) is an error naming
``--format rgba32f`` and ``--sun auto``, raised before any file is renamed.

Files, relative to the folder (:func:`output_files`): ``specular.ktx2``, ``irradiance.ktx2``,
``dfg.ktx2`` (2D), ``specular.dds``, ``irradiance.dds``, ``dfg.exr``,
``faces/specular_m{k}_{face}.exr``, ``faces/irradiance_{face}.exr``, ``latlong/specular_m{k}.exr``,
``latlong/irradiance.exr``, ``ibl.gltf``, ``ibl.json`` and, with a sun, ``lights.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import DomegaError
from .formats import FACE_TAGS, HALF_MAX, PIXEL_FORMATS
from .formats.dds import dds_bytes
from .formats.exr import write_exr_file
from .formats.gltf import gltf_document
from .formats.ibl_json import ibl_document, jsonable
from .formats.ktx2 import ktx2_bytes

#: dfg.exr's channels R, G, B, A hold these terms of the LUT (CONV-DFG); EXR sorts named channels
#: alphabetically, so the file keeps the standard names and this order
LUT_CHANNELS = ("single-scatter scale", "single-scatter bias", "multiscatter scale", "multiscatter bias")


def output_files(mips: int, sun: bool) -> dict:
    """Every file of a bake with ``mips`` levels, by role: a relative path or a list of them."""
    files = {
        "specular_ktx2": "specular.ktx2", "irradiance_ktx2": "irradiance.ktx2", "lut_ktx2": "dfg.ktx2",
        "specular_dds": "specular.dds", "irradiance_dds": "irradiance.dds", "lut_exr": "dfg.exr",
        "specular_faces": [[f"faces/specular_m{k}_{tag}.exr" for tag in FACE_TAGS] for k in range(mips)],
        "irradiance_faces": [f"faces/irradiance_{tag}.exr" for tag in FACE_TAGS],
        "specular_latlong": [f"latlong/specular_m{k}.exr" for k in range(mips)],
        "irradiance_latlong": "latlong/irradiance.exr",
        "gltf": "ibl.gltf",
    }
    if sun:
        files["lights_json"] = "lights.json"
    files["ibl_json"] = "ibl.json"  # last: written last
    return files


def _flat(files: dict) -> list[str]:
    out = []
    for v in files.values():
        if isinstance(v, str):
            out.append(v)
        else:
            for x in v:
                out.extend([x] if isinstance(x, str) else x)
    return out


def check_half_range(bake) -> None:
    """A DomegaError if a texel of ``bake`` is above the largest half float (module docstring)."""
    for name, arrays in (("specular", bake.specular), ("irradiance", [bake.irradiance]), ("DFG LUT", [bake.lut])):
        for k, a in enumerate(arrays):
            peak = float(np.max(a)) if np.size(a) else 0.0
            if peak > HALF_MAX:
                where = f"{name} mip {k}" if name == "specular" else name
                raise DomegaError(f"the {where} has a texel of {peak:.6g}, above {HALF_MAX:g}, the largest value of "
                                  f"--format rgba16f (it would be stored as infinity); use --format rgba32f, or "
                                  f"--sun auto to cut the sun out of the map into a directional light")


def sun_lightset(bake):
    """The cut-out sun as a one-light :class:`~domega.selection.lightset.LightSet` (lights.json schema)."""
    from ..selection.lightset import LightSet
    from ..selection.matrix import DiracSelection

    sun = bake.sun
    rho = math.radians(float(sun.angular_diameter)) / 2.0
    omega = 2.0 * math.pi * (1.0 - math.cos(rho))  # the solid angle of a cap of angular radius rho
    spread = rho / math.sqrt(2.0)  # RMS angle from the centre of a small uniform disc of radius rho
    meta = bake.meta
    env_power = np.asarray(meta.get("env_power", meta.get("power", sun.irradiance)), dtype=np.float64)  # the map's sum of R^Delta
    params = {"angular_diameter_deg": float(sun.angular_diameter), "illuminance_lux": float(sun.illuminance),
              "cells": int(sun.cells)}
    return LightSet(np.asarray(sun.direction, dtype=np.float64)[None], np.asarray(sun.irradiance, dtype=np.float64)[None],
                    np.array([omega]), np.array([spread]), DiracSelection(0, 1, cells=np.zeros(1, dtype=np.int64)),
                    "sun", meta.get("partition"), str(meta.get("model", "box")), env_power, params)


class Export:
    """The checked output files of one bake in ``folder`` (module docstring, step 1)."""

    def __init__(self, folder, mips: int, sun: bool, pixel_format: str = "rgba16f", flag: str | None = "-o"):
        from ..files import prepare_folder, prepare_output

        if pixel_format not in PIXEL_FORMATS:
            raise DomegaError(f"--format {pixel_format}: unknown; use one of {', '.join(PIXEL_FORMATS)}")
        self.folder = prepare_folder(folder, flag)
        self.mips, self.sun, self.pixel_format = int(mips), bool(sun), pixel_format
        self.files = output_files(self.mips, self.sun)
        self.previous = previous_files(self.folder)
        self.outputs = {}
        try:
            for rel in _flat(self.files):
                self.outputs[rel] = prepare_output(self.folder / rel, flag)
        except BaseException:
            self.discard()
            raise

    def discard(self) -> None:
        """Remove every temporary file; the targets stay as they were."""
        for out in self.outputs.values():
            if not out.done:
                out.discard()

    def write(self, bake, run_key: str | None = None, extras: dict | None = None) -> list[Path]:
        """Write every file of ``bake``; the paths written, ``ibl.json`` last (module docstring, step 2)."""
        try:
            return self._write(bake, run_key, extras or {})
        finally:
            self.discard()

    def _write(self, bake, run_key, extras) -> list[Path]:
        if bake.mips != self.mips:
            raise ValueError(f"the bake has {bake.mips} mips, the export was prepared for {self.mips}")
        if bake.sun is not None and not self.sun:
            raise ValueError("the bake has a sun, the export was prepared without one")
        f = dict(self.files)
        if self.sun and bake.sun is None:  # --sun auto found no compact source: no lights.json
            self.outputs.pop(f.pop("lights_json")).discard()
        if self.pixel_format == "rgba16f":
            check_half_range(bake)
        fmt = self.pixel_format
        tmp = {rel: str(out.tmp) for rel, out in self.outputs.items()}

        def put(rel: str, data: bytes) -> None:
            Path(tmp[rel]).write_bytes(data)

        # Cubes and the LUT as KTX2 and DDS (CONV-IBLFILES)
        put(f["specular_ktx2"], ktx2_bytes(bake.specular, fmt, cube=True, writer=_writer()))
        put(f["irradiance_ktx2"], ktx2_bytes([bake.irradiance], fmt, cube=True, writer=_writer()))
        put(f["lut_ktx2"], ktx2_bytes([bake.lut], fmt, cube=False, writer=_writer()))
        put(f["specular_dds"], dds_bytes(bake.specular, fmt, cube=True))
        put(f["irradiance_dds"], dds_bytes([bake.irradiance], fmt, cube=True))
        # EXR: the LUT (16-bit float, as the issue asks, whatever --format), faces, lat-long maps
        write_exr_file(tmp[f["lut_exr"]], bake.lut, "rgba16f")
        from .cube_latlong import cube_to_latlong

        for k, level in enumerate(bake.specular):
            for face, rel in enumerate(f["specular_faces"][k]):
                write_exr_file(tmp[rel], level[face], fmt)
            write_exr_file(tmp[f["specular_latlong"][k]], cube_to_latlong(level), fmt)
        for face, rel in enumerate(f["irradiance_faces"]):
            write_exr_file(tmp[rel], bake.irradiance[face], fmt)
        write_exr_file(tmp[f["irradiance_latlong"]], cube_to_latlong(bake.irradiance), fmt)
        # The sun: lights.json (domega's schema) and KHR_lights_punctual in the glTF
        sun_gltf = None
        if bake.sun is not None:
            lights = sun_lightset(bake)
            put(f["lights_json"], json.dumps(lights.to_dict()).encode())
            sun_gltf = lights.to_gltf()
            sun_gltf["extensions"]["KHR_lights_punctual"]["lights"][0]["name"] = "sun"
            sun_gltf["extensions"]["KHR_lights_punctual"]["lights"][0]["extras"] = {
                "angular_diameter_deg": float(bake.sun.angular_diameter), "illuminance_lux": float(bake.sun.illuminance)}
        gltf_extras = {"ktx2": {"specular": f["specular_ktx2"], "irradiance": f["irradiance_ktx2"], "lut": f["lut_ktx2"]},
                       "dds": {"specular": f["specular_dds"], "irradiance": f["irradiance_dds"]},
                       "ibl_json": f["ibl_json"], "yaw_deg": jsonable(bake.meta.get("yaw", 0.0)),
                       "face_orientation": "KTX/Vulkan (CONV-KTXCUBE), not flipped", **extras}
        put(f["gltf"], json.dumps(gltf_document(bake, f["specular_faces"], gltf_extras, sun_gltf), indent=1).encode())
        put(f["ibl_json"], json.dumps(ibl_document(bake, f, fmt, run_key), indent=1).encode())
        written = [self.outputs[rel].commit() for rel in _flat(f)]  # ibl.json last
        # A rerun with fewer mips (or no sun) leaves files of the old bake: remove those that the old
        # ibl.json lists as domega's own and this bake did not write, and only those.
        keep = set(_flat(f))
        root = self.folder.resolve()
        for rel in self.previous:
            if rel not in keep:
                path = self.folder / rel
                # Never through a link: not the file's, nor a folder's on its way (faces/ -> elsewhere).
                if path.is_file() and not path.is_symlink() and path.resolve().parent == (root / rel).parent:
                    path.unlink()
        return written


def previous_files(folder: Path) -> list[str]:
    """The files that an earlier bake in ``folder`` wrote, as its ``ibl.json`` lists them (relative
    paths inside the folder only; none when there is no readable domega ibl.json)."""
    try:
        doc = json.loads((Path(folder) / "ibl.json").read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(doc, dict) or doc.get("format") != "domega-ibl" or not isinstance(doc.get("files"), dict):
        return []
    out = []
    for rel in _flat({k: v for k, v in doc["files"].items() if isinstance(v, (str, list))}):
        if not isinstance(rel, str):
            continue
        p = Path(rel)
        if p.is_absolute() or ".." in p.parts or not rel:
            continue
        out.append(rel)
    return out


def _writer() -> str:
    from .. import __version__

    return f"domega {__version__}"
