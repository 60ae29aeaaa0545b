"""A glTF 2.0 document carrying the bake as ``EXT_lights_image_based`` (and the sun, if cut out).

``EXT_lights_image_based`` (Khronos glTF repository, extensions/2.0/Vendor/EXT_lights_image_based):
one light with

* ``irradianceCoefficients``: 9 x 3, the l <= 2 SH coefficients of the *irradiance*
  E_lm = A_l L_lm (A_0 = pi, A_1 = 2 pi / 3, A_2 = pi / 4; Ramamoorthi and Hanrahan 2001) in the
  real SH basis order (0,0), (1,-1), (1,0), (1,1), (2,-2) ... (2,2) of three.js and Babylon.js,
  from the bake's ``sh_conventions["gltf"]`` when the bake gives it, else from its
  ``sh_conventions["threejs"]`` (three.js ``SphericalHarmonics3``: radiance coefficients L_lm in
  that order) scaled by A_l;
* ``specularImages``: per mip, six glTF images (the per-face EXR files, +X, -X, +Y, -Y, +Z, -Z);
  ``specularImageSize`` the mip-0 face size;
* ``rotation``: the identity quaternion, because the bake is already in domega's world frame with
  ``--yaw`` applied (``extras.domega.yaw_deg`` records it); an engine must not rotate it again;
* ``intensity``: 1 (the texels are the map's radiance units, CONV-UNITS).

The extension's own images are JPEG or RGBD PNG and flipped about the vertical axis; domega
references float EXR faces in the KTX orientation instead (``mimeType`` ``image/x-exr``) and
names the KTX2 and DDS files in ``extras.domega`` (CONV-IBLFILES). The sun, when cut out, is a
``KHR_lights_punctual`` directional light built by :meth:`domega.selection.lightset.LightSet.to_gltf`.
"""

from __future__ import annotations

import math

import numpy as np

#: the cosine lobe's SH band factors A_l (Ramamoorthi and Hanrahan 2001, Eq. 8), l = 0, 1, 2
COSINE_BANDS = (math.pi, 2.0 * math.pi / 3.0, math.pi / 4.0)
_BAND_OF_INDEX = (0, 1, 1, 1, 2, 2, 2, 2, 2)


def irradiance_coefficients(sh_conventions: dict) -> list[list[float]]:
    """The 9 x 3 ``irradianceCoefficients`` from a bake's SH conventions (module docstring)."""
    if "gltf" in sh_conventions:
        c = np.asarray(sh_conventions["gltf"], dtype=np.float64)[:9]
    elif "threejs" in sh_conventions:
        L = np.asarray(sh_conventions["threejs"], dtype=np.float64)[:9]
        c = L * np.array([COSINE_BANDS[b] for b in _BAND_OF_INDEX[:len(L)]])[:, None]
    else:
        raise ValueError(f"the bake's SH conventions {sorted(sh_conventions)} have neither 'gltf' nor 'threejs'")
    c = np.vstack([c, np.zeros((9 - len(c), 3))])  # an order below 2: the higher bands are 0
    return [[float(v) for v in row] for row in c]


def quat_yaw(deg: float) -> list[float]:
    """The unit quaternion (x, y, z, w) of ``rotation_yaw(deg)`` (CONV-FRAME: about +Y, right-handed)."""
    h = math.radians(deg) / 2.0
    return [0.0, math.sin(h), 0.0, math.cos(h)]


def gltf_document(bake, face_images: list[list[str]], extras: dict, sun_gltf: dict | None = None) -> dict:
    """The glTF document: ``face_images[k][f]`` is the URI of mip k, face f (relative to the .gltf)."""
    images = [{"uri": uri, "mimeType": "image/x-exr"} for mip in face_images for uri in mip]
    indices = [[6 * k + f for f in range(6)] for k in range(len(face_images))]
    light = {
        "name": str(bake.meta.get("map", "environment")),
        "intensity": 1.0,
        "rotation": [0.0, 0.0, 0.0, 1.0],
        "irradianceCoefficients": irradiance_coefficients(bake.sh_conventions),
        "specularImageSize": bake.size,
        "specularImages": indices,
    }
    doc = {
        "asset": {"version": "2.0", "generator": "domega prefilter"},
        "extensionsUsed": ["EXT_lights_image_based"],
        "extensions": {"EXT_lights_image_based": {"lights": [light]}},
        "images": images,
        "scenes": [{"nodes": [], "extensions": {"EXT_lights_image_based": {"light": 0}}}],
        "scene": 0,
        "extras": {"domega": extras},
    }
    if sun_gltf is not None:
        doc["extensionsUsed"].append("KHR_lights_punctual")
        doc["extensions"]["KHR_lights_punctual"] = sun_gltf["extensions"]["KHR_lights_punctual"]
        doc["nodes"] = sun_gltf["nodes"]
        doc["scenes"][0]["nodes"] = list(range(len(sun_gltf["nodes"])))
    return doc
