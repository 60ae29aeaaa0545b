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


def sphere_scene(mi, env_path: str, material: Material, res: int, spp: int, *, mesh_file: str | None = None,
                 camera=None, ground: float | None = None, ground_material: Material | None = None,
                 ground_size: float = 1e3, sampler: str = "independent"):
    """The Mitsuba scene of the module docstring, ``res`` x ``res`` pixels at ``spp``.

    With ``mesh_file`` (a PLY written by :func:`write_ply`, carrying domega's vertex normals) the
    object is that mesh instead of the unit sphere; ``camera`` (a :class:`domega.scene.Camera`)
    replaces the orthographic sensor (``persp``: Mitsuba's ``perspective`` with ``fov_axis = x``;
    ``ortho``: ``orthographic`` scaled to the film's half-width); ``ground`` adds a one-sided
    square of half-size ``ground_size`` at y = ground facing +Y (domega's infinite plane: the
    difference is rays within ~1/ground_size rad of the horizon), shaded by ``ground_material``
    (default ``material``). The integrator hides the emitter (``hide_emitters``), so a miss is 0
    as in domega. ``sampler``: Mitsuba's sampler plugin, ``independent`` or ``multijitter``
    (bench/bench_vs_mitsuba.py).
    """
    T = mi.ScalarTransform4f
    if camera is None:
        sensor = {"type": "orthographic", "to_world": T().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0])}
    elif camera.kind == "persp":
        sensor = {"type": "perspective", "fov": float(camera.fov_deg), "fov_axis": "x", "near_clip": 1e-3,
                  "to_world": T().look_at(origin=list(camera.look_from), target=list(camera.look_at),
                                          up=list(camera.up))}
    else:
        sensor = {"type": "orthographic", "to_world": T().look_at(origin=list(camera.look_from),
                                                                   target=list(camera.look_at), up=list(camera.up))
                  @ T().scale([camera.half_width, camera.half_width, 1.0])}
    sensor["film"] = {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"}, "pixel_format": "rgb"}
    sensor["sampler"] = {"type": sampler, "sample_count": spp}
    scene = {
        "type": "scene",
        "integrator": {"type": "direct", "hide_emitters": mesh_file is not None or camera is not None or ground is not None},
        "sensor": sensor,
        "emitter": {"type": "envmap", "filename": str(env_path)},
    }
    if mesh_file is None:
        scene["sphere"] = {"type": "sphere", "center": [0, 0, 0], "radius": 1.0, "bsdf": material.mitsuba}
    else:
        scene["mesh"] = {"type": "ply", "filename": str(mesh_file), "bsdf": material.mitsuba, "face_normals": False}
    if ground is not None:
        scene["ground"] = {"type": "rectangle", "bsdf": (ground_material or material).mitsuba,
                           "to_world": T().translate([0.0, float(ground), 0.0]) @ T().rotate([1, 0, 0], -90.0)
                           @ T().scale(ground_size)}
    return mi.load_dict(scene)


def write_ply(path, mesh) -> str:
    """A binary PLY of a :class:`domega.scene.Mesh` with its vertex normals (Mitsuba reads them)."""
    v = np.asarray(mesh.vertices, dtype="<f4")
    n = np.asarray(mesh.vertex_normals, dtype="<f4")
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
              "property float nx\nproperty float ny\nproperty float nz\n"
              f"element face {len(mesh.faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    faces = np.zeros(len(mesh.faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = mesh.faces
    with open(path, "wb") as f:
        f.write(header.encode())
        f.write(np.concatenate([v, n], axis=1).tobytes())
        f.write(faces.tobytes())
    return str(path)


@dataclass(frozen=True, eq=False)
class CentreEstimate:
    """Mitsuba at the pixel centres: per-pixel mean (H*W, 3), its standard error, which pixels hit
    the object (first hit on the mesh, not the ground) and which hit anything."""

    mean: np.ndarray
    stderr: np.ndarray
    object_mask: np.ndarray  # (H*W,) bool
    hit_mask: np.ndarray  # (H*W,) bool
    res: int
    spp: int
    variant: str
    seconds: float


def render_mitsuba_centres(mi, scene, res: int, spp: int, seed: int = 0, batch: int = 1 << 20,
                           object_scene=None) -> CentreEstimate:
    """``spp`` rays through every pixel centre of ``scene``'s sensor, each shaded by its integrator
    (``direct``: emitter and BSDF samples, MIS), reduced to the mean and its standard error per
    pixel from the spread of the samples themselves (std / sqrt(spp)).

    ``object_scene`` (the same scene without the ground) tells which pixels see the object first.
    Needs a vectorised variant (``llvm_*``): one wavefront per ``batch`` rays.
    """
    import drjit as dr

    if not mi.variant().startswith(("llvm", "cuda")):
        raise ImportError(f"pixel-centre rendering needs a vectorised Mitsuba variant, not {mi.variant()}")
    sensor = scene.sensors()[0]
    integrator = scene.integrator()
    npix = res * res
    per = max(1, batch // npix)
    j, i = np.divmod(np.arange(npix), res)
    u = ((i + 0.5) / res).astype(np.float32)
    v = ((j + 0.5) / res).astype(np.float32)
    acc = np.zeros((npix, 3))
    acc2 = np.zeros((npix, 3))
    t0 = time.perf_counter()
    done, wave = 0, 0
    sampler = mi.load_dict({"type": "independent"})
    while done < spp:
        k = min(per, spp - done)
        n = npix * k
        sampler.seed(seed * 1000003 + wave, n)
        pos = mi.Point2f(np.tile(u, k), np.tile(v, k))
        ray, weight = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
        spec, _, _ = integrator.sample(scene, sampler, ray)
        x = np.stack([np.asarray(c, dtype=np.float64) for c in (spec * weight)], axis=1).reshape(k, npix, 3)
        acc += x.sum(axis=0)
        acc2 += (x * x).sum(axis=0)
        done += k
        wave += 1
        dr.eval()
    seconds = time.perf_counter() - t0
    mean = acc / spp
    var = np.maximum(acc2 / spp - mean * mean, 0.0) * spp / max(spp - 1, 1)
    pos = mi.Point2f(u, v)
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    hit = np.asarray(si.is_valid(), dtype=bool)
    obj = hit
    if object_scene is not None:
        so = object_scene.ray_intersect(ray)
        t_all, t_obj = np.asarray(si.t, dtype=np.float64), np.asarray(so.t, dtype=np.float64)
        with np.errstate(invalid="ignore"):  # inf - inf where both miss
            obj = hit & np.asarray(so.is_valid(), dtype=bool) & (np.abs(t_all - t_obj) <= 1e-4 * np.maximum(t_obj, 1e-9))
    return CentreEstimate(mean, np.sqrt(var / spp), obj, hit, res, spp, mi.variant(), seconds)


def interior_of(mask: np.ndarray) -> np.ndarray:
    """Pixels (H, W) bool whose whole 3 x 3 neighbourhood is in ``mask`` (edges excluded)."""
    h, w = mask.shape
    out = np.zeros_like(mask)
    inner = np.ones((h - 2, w - 2), dtype=bool)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            inner &= mask[dy:dy + h - 2, dx:dx + w - 2]
    out[1:-1, 1:-1] = inner
    return out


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


# ---- meshes with visibility -------------------------------------------------------------------

@dataclass(frozen=True)
class MeshAgreement:
    """domega's reference with visibility against Mitsuba at the pixel centres of one case."""

    chi_rms: float  # RMS of (domega - Mitsuba mean) / Mitsuba stderr over interior pixels x channels
    mean_z: float
    mean_rel: float  # mean of domega / Mitsuba - 1 over the same values
    silhouette: float  # fraction of pixels where both agree on "the object is hit first"
    pixels: int  # interior pixels compared
    domega_seconds: float
    mitsuba_seconds: float
    shadow_rays: int
    variant: str


def render_domega_scene(env, material: Material, scene, res: int, ground_material: Material | None = None,
                        model: str = "bilinear", samples: int = 1):
    """domega's reference with visibility at the pixel centres of ``scene``: (radiance (H*W, 3),
    object mask (H*W,), seconds, shadow rays)."""
    from domega.estimator.visibility import shade_surfaces
    from domega.scene import GROUND, OBJECT
    from domega.shading.scene import scene_points

    t0 = time.perf_counter()
    tracer = scene.tracer()
    sp = scene_points(scene, res, "persp", tracer=tracer)
    brdf = material.brdf()
    brdfs = {OBJECT: brdf, GROUND: (ground_material or material).brdf()}
    radiance, _, parts = shade_surfaces("eq7-weighted", env, brdfs, sp.points, sp.surface, tracer, model=model,
                                        samples=samples, progress=False)
    img = np.zeros((res * res, 3))
    img[sp.points.pixels] = radiance
    obj = np.zeros(res * res, dtype=bool)
    # Every hit on the object, facing or not (a back-facing hit is black, but it is the object).
    o, d, pix = scene.camera.rays(res, res)
    hits = tracer.intersect(o, d)
    obj[pix[hits.ray[hits.surface == OBJECT]]] = True
    return img, obj, time.perf_counter() - t0, sum(e.shadow_rays for e in parts)


def compare_mesh(mi, env_path, env, mesh, material: Material, *, ground: bool, res: int, spp: int, camera=None,
                 seed: int = 0, workdir=None) -> MeshAgreement:
    """One case of docs/VALIDATION.md's mesh table: domega (bilinear reading, default visibility)
    against Mitsuba (``direct``, pixel centres, ``spp`` samples), over pixels whose 3 x 3
    neighbourhood is on the object in both images."""
    import tempfile

    from domega.scene import Scene
    from domega.shading.scene import default_camera

    scene = Scene(mesh, None, True if ground else None)
    cam = camera or default_camera(scene, "persp")
    scene = Scene(mesh, cam, scene.ground)
    d_img, d_obj, d_sec, rays = render_domega_scene(env, material, scene, res)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        ply = write_ply(os.path.join(tmp, "mesh.ply"), mesh)
        plane = scene.plane.height if scene.plane is not None else None
        full = sphere_scene(mi, env_path, material, res, spp, mesh_file=ply, camera=cam, ground=plane)
        alone = sphere_scene(mi, env_path, material, res, spp, mesh_file=ply, camera=cam) if ground else None
        est = render_mitsuba_centres(mi, full, res, spp, seed=seed, object_scene=alone)
    both = interior_of(d_obj.reshape(res, res)) & interior_of(est.object_mask.reshape(res, res))
    px = np.flatnonzero(both.ravel() & (est.stderr > 0).all(axis=1))
    z = (d_img[px] - est.mean[px]) / est.stderr[px]
    rel = d_img[px] / est.mean[px] - 1.0
    return MeshAgreement(float(np.sqrt(np.mean(z * z))), float(z.mean()), float(rel.mean()),
                         float((d_obj == est.object_mask).mean()), int(len(px)), d_sec, est.seconds, rays,
                         est.variant)
