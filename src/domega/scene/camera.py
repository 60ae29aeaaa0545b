"""Cameras: pinhole (``persp``) and orthographic (``ortho``), placed by look-from, look-at and up.

The conventions are Mitsuba 3's, so images compare pixel for pixel: ``fov_deg`` is the
*horizontal* field of view (Mitsuba's default ``fov_axis = "x"``); the film's right axis is
``forward x up`` and its up axis ``right x forward``; pixel (column i, row j) of a W x H image
looks through film coordinates

    x = 2 (i + 1/2 + jx) / W - 1,
    y = (1 - 2 (j + 1/2 + jy) / H) H / W,

(jx, jy) the pixel offset of a supersample (0 at the pixel centre), scaled by tan(fov / 2) for
the pinhole; an orthographic camera's film spans ``2 half_width`` in world units horizontally.

The default framing (:func:`frame_sphere`) fits a bounding sphere: the camera looks at its centre
from +Z (along -Z, up +Y, as the sphere scene always has), far enough for the whole sphere to fit
the horizontal and vertical fields of view with a 5% margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DomegaError

CAMERAS = ("ortho", "persp")
#: the default horizontal field of view of a framed pinhole camera (degrees)
DEFAULT_FOV = 40.0
#: margin of the default framing around the bounding sphere
MARGIN = 1.05


@dataclass(frozen=True)
class Camera:
    """A camera: ``kind`` persp or ortho, its placement, ``fov_deg`` (persp) or ``half_width`` (ortho)."""

    kind: str
    look_from: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_deg: float = DEFAULT_FOV
    half_width: float = 1.0

    def __post_init__(self):
        if self.kind not in CAMERAS:
            raise DomegaError(f"unknown --camera {self.kind!r}; use ortho or persp")
        for flag, v in (("--look-from", self.look_from), ("--look-at", self.look_at), ("--up", self.up)):
            if len(v) != 3 or not np.all(np.isfinite(v)):
                raise DomegaError(f"{flag} must be three finite numbers X,Y,Z, got {v!r}")
        if not (0.0 < self.fov_deg < 180.0):
            raise DomegaError(f"--fov must be between 0 and 180 degrees (exclusive), got {self.fov_deg}")
        if not (self.half_width > 0.0 and np.isfinite(self.half_width)):
            raise DomegaError(f"the orthographic film half-width must be > 0, got {self.half_width}")
        f = np.subtract(self.look_at, self.look_from)
        if np.linalg.norm(f) <= 0.0:
            raise DomegaError("--look-from and --look-at are the same point; the camera has no direction")
        if np.linalg.norm(np.cross(f, self.up)) <= 1e-9 * np.linalg.norm(f) * np.linalg.norm(self.up):
            raise DomegaError(f"--up {','.join(map(str, self.up))} is parallel to the viewing direction (or zero); "
                              "give an up vector across it")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) unit vectors, world frame."""
        f = np.subtract(self.look_at, self.look_from).astype(np.float64)
        f /= np.linalg.norm(f)
        r = np.cross(f, self.up)
        r /= np.linalg.norm(r)
        return f, r, np.cross(r, f)

    def rays(self, width: int, height: int, offsets: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Origins (N, 3), unit directions (N, 3) and flat pixel indices (N,) of the camera rays.

        ``offsets`` (S, 2) are sub-pixel offsets in [-1/2, 1/2)^2 from each pixel centre, the same
        for every pixel, or (H*W, S, 2) per pixel; None is the centre alone. Rays come pixel by
        pixel (all of a pixel's samples together), pixels in row-major order.
        """
        if width < 1 or height < 1:
            raise DomegaError(f"--res must be >= 1, got {width}x{height}")
        offsets = np.zeros((1, 2)) if offsets is None else np.asarray(offsets, dtype=np.float64)
        if offsets.ndim == 2:
            offsets = np.broadcast_to(offsets, (height * width,) + offsets.shape)
        s = offsets.shape[1]
        j, i = np.divmod(np.arange(height * width), width)
        px = (i[:, None] + 0.5 + offsets[..., 0]).ravel()
        py = (j[:, None] + 0.5 + offsets[..., 1]).ravel()
        x = 2.0 * px / width - 1.0  # film coordinates (module docstring)
        y = (1.0 - 2.0 * py / height) * height / width
        f, r, u = self.basis()
        eye = np.asarray(self.look_from, dtype=np.float64)
        if self.kind == "persp":
            t = np.tan(np.deg2rad(self.fov_deg) / 2.0)
            d = f + (x * t)[:, None] * r + (y * t)[:, None] * u
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            o = np.broadcast_to(eye, d.shape).copy()
        else:
            o = eye + (x * self.half_width)[:, None] * r + (y * self.half_width)[:, None] * u
            d = np.broadcast_to(f, o.shape).copy()
        return o, d, np.repeat(np.arange(height * width), s)


def frame_sphere(kind: str, centre, radius: float, fov_deg: float | None = None, look_from=None, look_at=None,
                 up=None) -> Camera:
    """A camera of ``kind`` fitting the sphere (centre, radius): the default framing (module
    docstring), with any of fov, look-from, look-at and up replaced by the given ones."""
    centre = np.asarray(centre, dtype=np.float64)
    if kind == "ortho" and fov_deg is not None:
        raise DomegaError("--fov is the field of view of --camera persp; an orthographic camera has none "
                          "(its film fits the object): leave --fov out or use --camera persp")
    fov = DEFAULT_FOV if fov_deg is None else float(fov_deg)
    if not (0.0 < fov < 180.0):
        raise DomegaError(f"--fov must be between 0 and 180 degrees (exclusive), got {fov_deg}")
    target = centre if look_at is None else np.asarray(look_at, dtype=np.float64)
    up = (0.0, 1.0, 0.0) if up is None else tuple(float(c) for c in up)
    if kind == "persp":
        # The smaller of the two fields of view (square images: equal) must hold the sphere.
        dist = MARGIN * radius / np.sin(np.deg2rad(fov) / 2.0)
    else:
        dist = 3.0 * radius
    eye = target + np.array([0.0, 0.0, dist]) if look_from is None else np.asarray(look_from, dtype=np.float64)
    half = MARGIN * radius
    return Camera(kind, tuple(eye), tuple(target), up, fov, half)


def parse_vector(text: str, flag: str) -> tuple[float, float, float]:
    """``X,Y,Z`` as three finite floats, or a DomegaError naming ``flag``."""
    parts = str(text).split(",")
    try:
        v = tuple(float(p) for p in parts)
    except ValueError:
        v = ()
    if len(v) != 3 or not np.all(np.isfinite(v)):
        raise DomegaError(f"{flag} must be three comma-separated finite numbers X,Y,Z (world coordinates), got {text!r}")
    return v
