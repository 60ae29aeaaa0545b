"""The ``split-sum`` estimator: what an engine computes from the bake (CONV-SPLITSUM).

For a GGX lobe (alpha, Schlick F0 or no Fresnel, ks) at a shading point (n, w_o), with
r = 2 (n.w_o) n - w_o and perceptual roughness sqrt(alpha):

    L_spec = ks * prefiltered(r, lod(sqrt(alpha))) * (F0 A + B)(n.w_o, sqrt(alpha)),

the prefiltered chain read trilinearly at the fractional mip of that roughness (the inverse of
the bake's roughness mapping, :func:`~.prefilter.roughness_to_lod`) and the DFG LUT (its own
Smith term) read bilinearly, as an engine's shader does (Karis 2013). F = 1 uses A + B. A Lambert
lobe of albedo rho adds rho / pi E(n), E from the SH (``diffuse="sh"``, the order the bake has)
or the irradiance cube (``"cube"``, bilinear). Other lobes (Phong, Blinn-Phong, conductor
Fresnel, user lobes) have no split sum here and are refused.

The bake of a map is made once per (reading, size, mips, tol) and kept while the map lives.
Its error against the exact reference, per roughness, is in RESULTS.md (bench/make_results_bake.py).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from ..brdf import GGX, BRDF, Lambert
from ..errors import DomegaError, DomegaWarning
from ..estimator.reference import Estimate
from ..sphere.cubemap import ktx_bilinear, ktx_trilinear
from . import dfg, prefilter, sh

#: the estimator's defaults: mip 0's face size, and the mips: the whole chain down to 1^2 (8 levels,
#: roughness steps of 1/7 under the linear map), so that the trilinear lookup interpolates between
#: close roughnesses and the error measured is mostly the split sum's own (RESULTS.md)
FACE_SIZE = 128
MIPS = 8


def check_brdf(brdf: BRDF) -> None:
    """Refuse, naming it, any lobe the split sum does not cover."""
    for lobe in brdf.lobes:
        if isinstance(lobe, GGX):
            if lobe.fresnel not in ("none", "schlick"):
                raise DomegaError(f"estimator split-sum: the lobe {lobe.spec} has conductor Fresnel, which does not "
                                  "split into F0 A + B; use f0=... (Schlick) or no Fresnel")
            continue
        if type(lobe) is Lambert:
            continue
        raise DomegaError(f"estimator split-sum covers GGX and Lambert lobes only, not {lobe.spec} "
                          f"({type(lobe).__name__}); use another --estimator for it")


def bake_of(env, model: str, subdivisions, size: int = FACE_SIZE, mips: int | None = MIPS, tol: float = 0.005,
            roughness_map: str = "linear"):
    """The bake of ``env`` under the reading, made once and kept with ``env`` (``mips`` None: the
    bake's default; at most log2(size) + 1)."""
    if mips is not None:
        mips = min(int(mips), int(np.log2(max(size, 1))) + 1)
    key = ("split-sum", model, subdivisions, size, mips, tol, roughness_map)
    per_env = env.__dict__.setdefault("_bakes", {})
    if key not in per_env:
        per_env[key] = prefilter.bake(env, size=size, mips=mips, model=model, subdivisions=subdivisions, tol=tol,
                                      roughness_map=roughness_map, lut=0)
    return per_env[key]


def shade(bake, brdf: BRDF, normals: np.ndarray, view: np.ndarray, diffuse: str = "sh", lut_size: int = 128,
          luts: dict | None = None, prefiltered=None) -> np.ndarray:
    """(P, 3) outgoing radiance of ``brdf`` at (normals, view) from ``bake`` (module docstring).

    ``prefiltered(r, alpha)`` (P, 3), if given, replaces the mip lookup: e.g. the exact quotient at
    each r (:func:`~.prefilter.prefilter_cut`), which leaves only the split sum's own approximation
    (RESULTS.md separates the two)."""
    check_brdf(brdf)
    n = np.asarray(normals, dtype=np.float64)
    v = np.asarray(view, dtype=np.float64)
    nv = np.einsum("ij,ij->i", n, v)
    out = np.zeros((len(n), 3))
    up = nv > 0.0
    mu = np.clip(nv, 1e-4, 1.0)
    r = 2.0 * nv[:, None] * n - v
    luts = {} if luts is None else luts
    for lobe in brdf.lobes:
        if isinstance(lobe, GGX):
            rough = np.sqrt(lobe.alpha)
            if prefiltered is None:
                lod = prefilter.roughness_to_lod(rough, bake.mips, bake.roughness_map)
                spec = ktx_trilinear(bake.specular, r, np.full(len(n), lod))  # seamless, as engines sample
            else:
                spec = prefiltered(r, lobe.alpha)
            if lobe.smith not in luts:
                luts[lobe.smith] = dfg.dfg_lut(lut_size, lobe.smith)
            ab = dfg.lut_lookup(luts[lobe.smith], mu, np.full(len(n), rough))
            a, b = ab[:, 0:1], ab[:, 1:2]
            f0 = np.asarray(lobe.f0) if lobe.fresnel == "schlick" else np.ones(3)
            out += np.asarray(lobe.ks) * spec * (f0[None, :] * a + b)  # Karis 2013: the split sum
        else:
            if diffuse == "sh":
                e = sh.evaluate(bake.sh, n)
            elif diffuse == "cube":
                e = ktx_bilinear(bake.irradiance.astype(np.float64), n)  # seamless
            else:
                raise DomegaError(f"split-sum: diffuse must be sh or cube, got {diffuse!r}")
            out += np.asarray(lobe.albedo) / np.pi * e
    out[~up] = 0.0
    return out


def sun_term(sun, brdf: BRDF, points) -> np.ndarray:
    """(P, 3) the sun as a directional light: F_r(w_o, sun, n) E_sun (the exact reference sum over
    one point carrying the sun's irradiance)."""
    from ..environment import Quadrature
    from ..estimator.reference import reference

    if sun is None:
        return np.zeros((points.size, 3))
    q = Quadrature(sun.direction[None, :].astype(np.float64), np.asarray(sun.irradiance, dtype=np.float64)[None, :],
                   "box", "sun")
    return reference(q, brdf, points, progress=False).radiance


def run(env, brdf, points, lights, *, reading, samples, seed, progress, count):
    """The registry's run function (``count``: mip 0's face size, rounded up to a power of two with a
    DomegaWarning naming --count; default FACE_SIZE)."""
    check_brdf(brdf)
    t0 = time.perf_counter()
    size = FACE_SIZE if count is None else 1 << max(0, int(np.ceil(np.log2(max(int(count), 1)))))  # a power of two
    if count is not None and size != int(count):
        warnings.warn(f"estimator split-sum: --count is mip 0's face size and must be a power of two; "
                      f"{int(count)} is rounded up to {size} (give --count {size} to silence this)", DomegaWarning,
                      stacklevel=2)
    bake = bake_of(reading.source, reading.model, None if reading.identity else reading.subdivisions, size)
    rad = shade(bake, brdf, points.normals, points.view)
    return Estimate(rad, "split-sum", reading.model, brdf.spec, time.perf_counter() - t0, 0)
