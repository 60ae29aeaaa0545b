"""``ibl.json``: what a bake holds, in numbers and words, for an engine or a person (CONV-IBLFILES).

Keys (version 1): ``format`` ("domega-ibl"), ``version``; ``files`` (every file written, by role);
``pixel_format``; ``faces`` (order and CONV-KTXCUBE's texel directions); ``specular`` (size,
mips, ``roughness_map`` and the table of mip level, face size, perceptual roughness and GGX
alpha = roughness^2); ``irradiance`` (face size); ``sh`` (order, domega's coefficients of
CONV-SH and the same coefficients in other engines' conventions, by name); ``lut`` (size, the
meaning of its channels, rows and columns, CONV-DFG); ``sun`` (null, or direction, irradiance in
W m^-2, illuminance in lux, angular diameter in degrees, cells cut out); ``units``;
``provenance`` (the bake's ``meta``: map, layout, yaw, reading, policies, BRDF, bounds, timings).
"""

from __future__ import annotations

import math

import numpy as np

from . import FACE_TAGS

FORMAT = "domega-ibl"
VERSION = 1

FACE_DIRECTIONS = {"px": "(1, -t, -s)", "nx": "(-1, -t, s)", "py": "(s, 1, t)", "ny": "(s, -1, -t)",
                   "pz": "(s, -t, 1)", "nz": "(-s, -t, -1)"}


def jsonable(v):
    """``v`` with NumPy arrays and scalars as lists and numbers, non-finite floats as None."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        return jsonable(v.item())
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if v is None or isinstance(v, (str, int, bool)):
        return v
    return str(v)


def sun_record(sun) -> dict | None:
    if sun is None:
        return None
    return {"direction": [float(v) for v in sun.direction], "irradiance": [float(v) for v in sun.irradiance],
            "illuminance": float(sun.illuminance), "angular_diameter": float(sun.angular_diameter),
            "cells": int(sun.cells)}


def ibl_document(bake, files: dict, pixel_format: str, run_key: str | None = None) -> dict:
    """The ibl.json document of ``bake`` whose files are ``files`` (role -> path or list of paths)."""
    table = [{"level": k, "size": int(bake.specular[k].shape[1]), "roughness": float(r), "alpha": float(r) ** 2}
             for k, r in enumerate(np.asarray(bake.roughness, dtype=np.float64))]
    order = int(round(math.sqrt(len(bake.sh)))) - 1
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "files": files,
        "pixel_format": pixel_format,
        "faces": {"order": list(FACE_TAGS), "convention": "CONV-KTXCUBE",
                  "texel": "row i, column j of an N x N face: s = 2(j + 1/2)/N - 1, t = 2(i + 1/2)/N - 1, row 0 at the top",
                  "directions": FACE_DIRECTIONS, "frame": "domega world frame, +Y up, right-handed (CONV-FRAME)"},
        "specular": {"size": bake.size, "mips": bake.mips, "roughness_map": bake.roughness_map,
                     "brdf": "GGX, alpha = roughness^2", "levels": table},
        "irradiance": {"size": int(bake.irradiance.shape[1]), "what": "irradiance E (W m^-2), the exact Lambert sum"},
        "sh": {"order": order, "coefficients": jsonable(np.asarray(bake.sh)), "basis": "domega (CONV-SH)",
               "what": "SH coefficients of the irradiance (CONV-SH)",
               "conventions": jsonable({k: np.asarray(v) for k, v in bake.sh_conventions.items()})},
        "lut": {"size": int(bake.lut.shape[0]), "rows": "roughness (perceptual), row 0 first",
                "columns": "n.v", "channels": ["single-scatter scale", "single-scatter bias",
                                               "multiscatter scale", "multiscatter bias"], "convention": "CONV-DFG",
                "smith": bake.meta.get("lut_smith", "correlated")},
        "sun": sun_record(bake.sun),
        "units": {"specular": "radiance (the map's units, CONV-UNITS)", "irradiance": "W m^-2 (radiance x sr)",
                  "sun_irradiance": "W m^-2 on a surface facing the sun", "sun_illuminance": "lux (photopic weights)",
                  "angular_diameter": "degrees"},
        "provenance": jsonable(bake.meta),
    }
    if run_key is not None:
        doc["run_key"] = run_key
    return doc
