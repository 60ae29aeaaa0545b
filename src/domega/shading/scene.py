"""Shading points of a scene seen by a camera: primary rays cast through the pixels (Embree).

One ray through each pixel centre, or with ``spp`` > 1 that many jittered rays per pixel
(seeded; the image averages them, so silhouettes are antialiased). Every hit that faces the
camera becomes a shading point with its position, shading normal, geometric normal and w_o.
Shading is one-sided, as Mitsuba's BSDFs are: a hit seen from the back of its face
(w_o . n_g <= 0) or of its shading normal (w_o . n <= 0) is black, and normals are never
flipped toward the camera. The pixels' AOVs (mask, depth, normal) are kept beside the points.

The default sphere scene under its default cameras gives exactly the points of
:func:`domega.shading.points.shading_points` (the framings domega has always used).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DomegaError
from ..scene import OBJECT, Scene, frame_sphere
from .points import ShadingPoints, shading_points


@dataclass(frozen=True, eq=False)
class ScenePoints:
    """The shading points of a scene image and what each pixel saw."""

    points: ShadingPoints  # facing hits only
    surface: np.ndarray  # (P,) int8: OBJECT or GROUND of each point
    mask: np.ndarray  # (H, W) fraction of the pixel's samples that hit the object or ground
    depth: np.ndarray  # (H, W) mean distance of the hits along their rays (0 where none)
    normal: np.ndarray  # (H, W, 3) mean shading normal of the hits (0 where none)
    eye: tuple | None  # the camera position, or None for the default sphere cameras
    back_facing: int  # hits seen from behind (black)


def scene_points(scene: Scene, res: int, camera: str = "ortho", spp: int = 1, seed: int = 0,
                 tracer=None) -> ScenePoints:
    """The points of a ``res`` x ``res`` image of ``scene`` (module docstring).

    ``camera`` is the kind used when ``scene.camera`` is None (the default framing).
    """
    from ..limits import check_res

    res = check_res(res)
    if spp < 1:
        raise DomegaError(f"--spp must be >= 1, got {spp}")
    if scene.is_sphere and scene.camera is None and scene.plane is None and spp == 1:
        pts = shading_points(camera, res)
        pts = ShadingPoints(pts.normals, pts.view, pts.pixels, pts.image_shape,
                            positions=_sphere_positions(pts, camera), geometric_normals=pts.normals)
        return _sphere_aovs(pts, camera)
    cam = scene.camera or default_camera(scene, camera)
    tracer = tracer or scene.tracer()
    offsets = None
    if spp > 1:
        rng = np.random.default_rng(seed)
        offsets = rng.random((res * res, spp, 2)) - 0.5
    o, d, pix = cam.rays(res, res, offsets)
    hits = tracer.intersect(o, d)
    pixel = pix[hits.ray]
    facing = (np.einsum("nc,nc->n", hits.view, hits.geometric_normals) > 0.0) & \
             (np.einsum("nc,nc->n", hits.view, hits.normals) > 0.0)
    npix = res * res
    mask = np.bincount(pixel, minlength=npix) / spp
    depth = np.bincount(pixel, weights=hits.distance, minlength=npix) / np.maximum(mask * spp, 1)
    normal = np.stack([np.bincount(pixel, weights=hits.normals[:, c], minlength=npix) for c in range(3)], axis=1)
    normal /= np.maximum(mask * spp, 1)[:, None]
    f = facing
    pts = ShadingPoints(hits.normals[f], hits.view[f], pixel[f], (res, res), positions=hits.positions[f],
                        geometric_normals=hits.geometric_normals[f], samples=spp)
    return ScenePoints(pts, hits.surface[f], mask.reshape(res, res), depth.reshape(res, res),
                       normal.reshape(res, res, 3), tuple(cam.look_from), int((~f).sum()))


def default_camera(scene: Scene, kind: str = "persp", fov_deg=None, look_from=None, look_at=None, up=None):
    """The scene's camera of ``kind`` with the given overrides: the sphere keeps domega's framings
    (ortho: film [-1, 1]^2 from +Z; persp: a pinhole at (0, 0, 4), 30 degrees *vertical*, so the
    same horizontally on a square image), a mesh gets its bounding sphere fitted."""
    if scene.is_sphere:
        fov = (30.0 if fov_deg is None else fov_deg) if kind == "persp" else fov_deg
        if kind == "persp" and look_from is None and look_at is None:
            look_from, look_at = (0.0, 0.0, 4.0), (0.0, 0.0, 0.0)
        cam = frame_sphere(kind, np.zeros(3), 1.0 / 1.05, fov, look_from, look_at, up)
        if kind == "ortho" and look_from is None:
            import dataclasses

            cam = dataclasses.replace(cam, look_from=(0.0, 0.0, 5.0), half_width=1.0)
        return cam
    centre, radius = scene.mesh.bounding_sphere()
    return frame_sphere(kind, centre, radius, fov_deg, look_from, look_at, up)


def _sphere_positions(pts: ShadingPoints, camera: str) -> np.ndarray:
    return pts.normals  # on the unit sphere at the origin the position is the normal


def _sphere_aovs(pts: ShadingPoints, camera: str) -> ScenePoints:
    h, w = pts.image_shape
    mask = np.zeros(h * w)
    mask[pts.pixels] = 1.0
    eye = np.array([0.0, 0.0, 5.0 if camera == "ortho" else 4.0])
    if camera == "ortho":
        dist = eye[2] - pts.positions[:, 2]
    else:
        dist = np.linalg.norm(pts.positions - eye, axis=1)
    depth = np.zeros(h * w)
    depth[pts.pixels] = dist
    normal = np.zeros((h * w, 3))
    normal[pts.pixels] = pts.normals
    return ScenePoints(pts, np.full(pts.size, OBJECT, dtype=np.int8), mask.reshape(h, w), depth.reshape(h, w),
                       normal.reshape(h, w, 3), None, 0)
