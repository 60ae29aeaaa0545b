"""Shading points: normals n and view directions w_o (towards the viewer), world frame.

Cameras follow Mitsuba 3 so that images compare pixel for pixel:

* ``orthographic_sphere``: a unit sphere at the origin seen from +Z looking at -Z, up +Y, film
  extent [-1, 1]^2 (Mitsuba's ``orthographic`` sensor with a ``look_at`` and no scale). Pixel
  (column i, row j) looks along -Z through x = -1 + (2i + 1)/W, y = 1 - (2j + 1)/H; on the
  sphere n = (x, y, sqrt(1 - x^2 - y^2)) and w_o = +Z. Pixels off the sphere are 0.
* ``perspective_sphere``: a pinhole at (0, 0, distance) looking at the origin with a vertical
  field of view ``fov_deg``; w_o points from the hit back to the pinhole.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DomegaError
from ..sphere import normalize


@dataclass(frozen=True, eq=False)
class ShadingPoints:
    """P shading points; ``pixels`` places them in an image of ``image_shape`` (or None).

    Points on a scene (:mod:`domega.shading.scene`) also carry their ``positions`` and
    ``geometric_normals`` (the face's, for shadow rays), and, with ``samples`` > 1 supersamples
    per pixel, several points share a pixel: :meth:`to_image` averages them (a sample that hit
    nothing counts as 0).
    """

    normals: np.ndarray  # (P, 3) unit
    view: np.ndarray  # (P, 3) unit w_o
    pixels: np.ndarray | None = None  # (P,) flat pixel index
    image_shape: tuple | None = None  # (H, W)
    positions: np.ndarray | None = None  # (P, 3) world frame, or None
    geometric_normals: np.ndarray | None = None  # (P, 3) unit, or None (then the shading normals)
    samples: int = 1  # points per pixel the image averages over

    def __post_init__(self):
        n = np.ascontiguousarray(self.normals, dtype=np.float64)
        v = np.ascontiguousarray(self.view, dtype=np.float64)
        if n.ndim != 2 or n.shape[1] != 3 or v.shape != n.shape:
            raise DomegaError(f"normals and view directions must both be (P, 3), got {n.shape} and {v.shape}")
        if not (np.all(np.isfinite(n)) and np.all(np.isfinite(v))):
            raise DomegaError("normals and view directions must be finite")
        object.__setattr__(self, "normals", normalize(n))
        object.__setattr__(self, "view", normalize(v))
        for name in ("positions", "geometric_normals"):
            a = getattr(self, name)
            if a is not None:
                a = np.ascontiguousarray(a, dtype=np.float64)
                if a.shape != n.shape or not np.all(np.isfinite(a)):
                    raise DomegaError(f"{name} must be finite and (P, 3) like the normals, got {a.shape}")
                object.__setattr__(self, name, normalize(a) if name == "geometric_normals" else a)

    @property
    def size(self) -> int:
        return len(self.normals)

    def to_image(self, values: np.ndarray) -> np.ndarray:
        """Scatter per-point values (P, C) into an (H, W, C) image, 0 elsewhere."""
        if self.image_shape is None:
            raise DomegaError("these shading points have no image layout")
        h, w = self.image_shape
        img = np.zeros((h * w,) + values.shape[1:], dtype=np.float64)
        if self.samples == 1:
            img[self.pixels] = values
        else:  # supersamples: the mean over the pixel's samples, misses counting 0
            np.add.at(img, self.pixels, values)
            img /= self.samples
        return img.reshape((h, w) + values.shape[1:])


def orthographic_sphere(width: int, height: int | None = None) -> ShadingPoints:
    """The unit sphere under Mitsuba's orthographic camera (module docstring)."""
    height = width if height is None else height
    if width < 1 or height < 1:
        raise DomegaError(f"--res must be >= 1, got {width}x{height}")
    i, j = np.meshgrid(np.arange(width), np.arange(height))
    x = -1.0 + (2 * i + 1) / width
    y = 1.0 - (2 * j + 1) / height
    r2 = x * x + y * y
    on = (r2 < 1.0).ravel()
    n = np.stack([x.ravel(), y.ravel(), np.sqrt(np.maximum(0.0, 1.0 - r2)).ravel()], axis=1)[on]
    wo = np.broadcast_to([0.0, 0.0, 1.0], n.shape)
    return ShadingPoints(n, wo, np.flatnonzero(on), (height, width))


def perspective_sphere(width: int, height: int | None = None, fov_deg: float = 30.0, distance: float = 4.0) -> ShadingPoints:
    """The unit sphere under a pinhole camera on +Z looking at the origin (module docstring)."""
    height = width if height is None else height
    if width < 1 or height < 1:
        raise DomegaError(f"--res must be >= 1, got {width}x{height}")
    if distance <= 1.0:
        raise DomegaError("the perspective camera must be outside the unit sphere (distance > 1)")
    t = np.tan(np.deg2rad(fov_deg) / 2.0)
    i, j = np.meshgrid(np.arange(width), np.arange(height))
    x = (-1.0 + (2 * i + 1) / width) * t * width / height
    y = (1.0 - (2 * j + 1) / height) * t
    d = normalize(np.stack([x, y, -np.ones_like(x)], axis=-1).reshape(-1, 3))
    o = np.array([0.0, 0.0, distance])
    # Intersect o + t d with the unit sphere: t^2 + 2 (o.d) t + |o|^2 - 1 = 0.
    b = d @ o
    disc = b * b - (o @ o - 1.0)
    hit = disc > 0.0
    tt = -b[hit] - np.sqrt(disc[hit])
    pts = o + tt[:, None] * d[hit]
    return ShadingPoints(pts, -d[hit], np.flatnonzero(hit), (height, width))


#: the cameras of :func:`shading_points`
CAMERAS = ("ortho", "persp")


def shading_points(camera: str, res: int) -> ShadingPoints:
    """The points of a ``res`` x ``res`` image of the unit sphere: ``ortho`` or ``persp`` camera."""
    from ..limits import check_res

    res = check_res(res)
    if camera == "ortho":
        return orthographic_sphere(res)
    if camera == "persp":
        return perspective_sphere(res)
    raise DomegaError(f"unknown --camera {camera!r}; use ortho or persp")
