"""Mitsuba 3 twins of domega's sphere renders, and the statistics that compare the two.

The one definition of the validation scene, used by ``tests/test_mitsuba.py`` (small, CI),
``bench/validate_mitsuba.py`` (larger, writes ``docs/VALIDATION.md``) and ``bench/bench_mis.py``
(error against time). Mitsuba is an optional dependency (the ``test`` extra): it is imported only
by ``load_mitsuba``, so importing this module needs no Mitsuba.

Mitsuba is an independent Monte Carlo renderer; domega's reference sum is deterministic. Agreement is judged pixel by pixel in units of Mitsuba's own standard error:

    z = (domega - mean_k X_k) / (std_k X_k / sqrt(K))

over K renders X_k with independent seeds. If domega is exact and the K renders are independent
and near-normal, z follows Student's t with K - 1 degrees of freedom, so RMS(z) tends to
sqrt((K - 1) / (K - 3)) (``null_rms_z``); a bias of b standard errors raises it to about
sqrt(null^2 + b^2).

The scene: a unit sphere at the origin; Mitsuba's ``direct`` integrator, an ``envmap``
emitter (default frame: lat-long u = atan2(d.x, -d.z) / 2 pi, v = acos(d.y) / pi, the same as
domega's ``LatLong`` with no ``to_world``), an ``orthographic`` sensor at (0, 0, 5) looking at the
origin, up +Y (film [-1, 1]^2, column i at x = -1 + (2i + 1)/W, row j at y = 1 - (2j + 1)/H, the
same as ``domega.shading.orthographic_sphere``), an ``hdrfilm`` with a ``box`` filter.

Pixel footprint. Mitsuba's box filter with ``sample_border`` off places each sample uniformly
inside its pixel and averages, so its expectation is the radiance averaged over the pixel's
footprint on the film, not the radiance at the pixel centre. domega is therefore shaded at the
nodes of a tensor Gauss-Legendre rule over each pixel square (``footprint_points``) and the nodes
are averaged with the rule's weights. Only pixels whose whole square lies inside radius
``interior`` < 1 are compared, so no pixel is partly covered by the silhouette.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from domega.brdf import BRDF, parse_brdf
from domega.environment import Quadrature
from domega.estimator.reference import reference
from domega.shading import ShadingPoints

#: Variants tried in order: the vectorised LLVM back end, then the plain scalar one.
VARIANTS = ("llvm_ad_rgb", "scalar_rgb")

#: Where Debian puts LLVM 19, which Dr.Jit's LLVM back end needs (DRJIT_LIBLLVM_PATH).
LIBLLVM_CANDIDATES = (
    "/usr/lib/llvm-19/lib/libLLVM.so.1",
    "/usr/lib/llvm-19/lib/libLLVM.so",
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1",
    "/usr/lib/x86_64-linux-gnu/libLLVM-19.so",
)


@dataclass(frozen=True)
class Material:
    """One BRDF in both spellings: a domega spec string and a Mitsuba BSDF dict."""

    domega: str
    mitsuba: dict

    def brdf(self) -> BRDF:
        return parse_brdf(self.domega)


def _ggx(alpha: float) -> Material:
    # Mitsuba's ``roughconductor`` with ``material=none`` has F = 1 and the separable Smith
    # G1(w_i) G1(w_o), which is domega's ``ggx:alpha=..`` (no f0).
    return Material(f"ggx:alpha={alpha}",
                    {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "material": "none"})


#: Every BRDF the comparisons use, by name.
LIBRARY = {
    "diffuse": Material("lambert:albedo=0.5",
                        {"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5, 0.5, 0.5]}}),
    "ggx-0.1": _ggx(0.1),
    "ggx-0.2": _ggx(0.2),
    "ggx-0.3": _ggx(0.3),
}
#: The three BRDFs domega's reference is validated on against Mitsuba (a Lambertian and two GGX
#: lobes, one sharp enough to notice a half-pixel shift of the map).
MATERIALS = {name: LIBRARY[name] for name in ("diffuse", "ggx-0.1", "ggx-0.3")}


# ---- Mitsuba side -----------------------------------------------------------------------------

def load_mitsuba(variants: tuple[str, ...] = VARIANTS):
    """Import Mitsuba and set the first variant that evaluates; raise ImportError saying why not."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        found = next((p for p in LIBLLVM_CANDIDATES if os.path.exists(p)), None)
        if found is not None:
            os.environ["DRJIT_LIBLLVM_PATH"] = found  # read by Dr.Jit when its LLVM back end starts
    try:
        import mitsuba as mi
    except Exception as exc:  # ImportError, or a missing shared library underneath it
        raise ImportError(f"cannot import mitsuba ({type(exc).__name__}: {exc}); pip install mitsuba") from exc
    errors = []
    for variant in variants:
        if variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
            # Without LLVM 19 Dr.Jit falls back to whatever libLLVM the system has; an older one
            # (Debian 12 ships 14 and 15) aborts the process in code generation, past any except.
            errors.append(f"{variant}: no LLVM 19 found ({', '.join(LIBLLVM_CANDIDATES)}); apt-get install libllvm19")
            continue
        if variant not in mi.variants():
            errors.append(f"{variant}: not built")
            continue
        try:
            mi.set_variant(variant)
            float(np.asarray(mi.Float(1.0) + 1.0).ravel()[0])  # forces the back end to start
            return mi
        except Exception as exc:
            errors.append(f"{variant}: {type(exc).__name__}: {exc}")
    raise ImportError("no usable Mitsuba variant (" + "; ".join(errors) + ")")


def sphere_scene(mi, env_path: str, material: Material, res: int, spp: int, sampler: str = "independent"):
    """The Mitsuba scene of the module docstring, ``res`` x ``res`` pixels at ``spp`` (``sampler``:
    Mitsuba's sampler plugin, ``independent`` or ``multijitter`` (bench/bench_vs_mitsuba.py))."""
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "direct"},
        "sensor": {
            "type": "orthographic",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"},
                     "pixel_format": "rgb"},
            "sampler": {"type": sampler, "sample_count": spp},
        },
        "emitter": {"type": "envmap", "filename": str(env_path)},
        "sphere": {"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "bsdf": material.mitsuba},
    })


@dataclass(frozen=True, eq=False)
class MitsubaEstimate:
    """Mean and standard error of the mean over independent seeds, at ``pixels`` (P, 3)."""

    mean: np.ndarray
    stderr: np.ndarray
    pixels: np.ndarray
    res: int
    spp: int
    seeds: tuple[int, ...]
    variant: str
    seconds: float

    @property
    def relative_stderr(self) -> np.ndarray:
        return self.stderr / np.abs(self.mean)


def render_mitsuba(mi, env_path: str, material: Material, res: int, spp: int, seeds, pixels: np.ndarray
                   ) -> MitsubaEstimate:
    """Render once per seed and reduce to the per-pixel, per-channel mean and its stderr."""
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) < 4:
        raise ValueError("need at least 4 seeds for a usable standard error")
    scene = sphere_scene(mi, env_path, material, res, spp)
    t0 = time.perf_counter()
    stack = np.stack([np.asarray(mi.render(scene, seed=s), dtype=np.float64).reshape(res * res, -1)[pixels, :3]
                      for s in seeds])
    seconds = time.perf_counter() - t0
    # Standard error of the mean of K independent renders (unbiased sample variance).
    stderr = stack.std(axis=0, ddof=1) / np.sqrt(len(seeds))
    return MitsubaEstimate(stack.mean(axis=0), stderr, pixels, res, spp, seeds, mi.variant(), seconds)


# ---- domega side ------------------------------------------------------------------------------

def pixel_centres(res: int) -> tuple[np.ndarray, np.ndarray]:
    """Film coordinates (x, y) of every pixel centre, flat in row-major order (Mitsuba's layout)."""
    i, j = np.meshgrid(np.arange(res), np.arange(res))
    return (-1.0 + (2 * i + 1) / res).ravel(), (1.0 - (2 * j + 1) / res).ravel()


def interior_pixels(res: int, interior: float) -> np.ndarray:
    """Flat indices of the pixels whose whole square lies within radius ``interior`` of the centre."""
    x, y = pixel_centres(res)
    half = 1.0 / res
    far = np.hypot(np.abs(x) + half, np.abs(y) + half)  # farthest corner of the pixel square
    return np.flatnonzero(far < interior)


def footprint_points(res: int, pixels: np.ndarray, order: int) -> tuple[ShadingPoints, np.ndarray]:
    """Shading points at an order x order Gauss-Legendre rule over each pixel, and its weights.

    Points are grouped per pixel (P * order^2 in pixel order); the weights (order^2,) sum to 1.
    """
    nodes, weights = np.polynomial.legendre.leggauss(order)
    # Map the rule from [-1, 1] onto the pixel square of side 2/res.
    offset = nodes / res
    ox, oy = np.meshgrid(offset, offset)
    w = np.outer(weights / 2.0, weights / 2.0).ravel()
    x, y = pixel_centres(res)
    sx = (x[pixels, None] + ox.ravel()[None, :]).ravel()
    sy = (y[pixels, None] + oy.ravel()[None, :]).ravel()
    n = np.stack([sx, sy, np.sqrt(1.0 - sx * sx - sy * sy)], axis=1)  # unit sphere seen along -Z
    return ShadingPoints(n, np.broadcast_to([0.0, 0.0, 1.0], n.shape)), w


def render_domega(quad: Quadrature, brdf: BRDF, res: int, pixels: np.ndarray, order: int) -> np.ndarray:
    """domega's reference sum averaged over each pixel's footprint (P, 3); order 1 = pixel centre."""
    points, w = footprint_points(res, pixels, order)
    radiance = reference(quad, brdf, points, progress=False).radiance
    return np.einsum("psc,s->pc", radiance.reshape(len(pixels), w.size, 3), w)


# ---- comparison -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Agreement:
    """How far a deterministic image is from a Mitsuba estimate, over P pixels x 3 channels."""

    rms_z: float  # RMS of (domega - mean) / stderr
    mean_z: float  # its mean: a common bias shows here
    mean_rel: float  # mean of domega / mean - 1
    max_abs_rel: float  # largest |domega / mean - 1|
    values: int  # pixels x channels compared


def agreement(domega: np.ndarray, est: MitsubaEstimate) -> Agreement:
    z = (domega - est.mean) / est.stderr
    rel = domega / est.mean - 1.0
    return Agreement(float(np.sqrt(np.mean(z * z))), float(z.mean()), float(rel.mean()),
                     float(np.abs(rel).max()), int(z.size))


def null_rms_z(seeds: int) -> float:
    """RMS(z) expected when domega is exact: Student's t with K - 1 dof has variance (K-1)/(K-3)."""
    return float(np.sqrt((seeds - 1) / (seeds - 3)))


def rotation_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about +Y (the lat-long map's pole axis)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
