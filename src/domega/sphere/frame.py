"""The world frame and the lat-long mapping, shared by every partition.

World frame: right-handed, +Y up. The lat-long parameterisation matches Mitsuba 3's ``envmap``
(``src/emitters/envmap.cpp``): for a unit direction d,

    u = atan2(d.x, -d.z) / 2pi  (wrapped to [0, 1)),   v = acos(d.y) / pi,

so u = 0 is -Z, u = 0.25 is +X, u = 0.5 is +Z, u = 0.75 is -X and v = 0 is +Y. The polar angle
theta = pi v and the azimuth phi = 2 pi u. See ``docs/conventions.md`` (label CONV-LATLONG).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def direction_from_angles(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit world directions (..., 3) for polar angle theta (from +Y) and azimuth phi (CONV-LATLONG)."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    theta, phi = np.broadcast_arrays(theta, phi)
    s = np.sin(theta)
    return np.stack([s * np.sin(phi), np.cos(theta), -s * np.cos(phi)], axis=-1)


def angles_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(theta, phi) of world directions d (..., 3), phi in [0, 2pi); d need not be unit length."""
    d = np.asarray(d, dtype=np.float64)
    r = np.linalg.norm(d, axis=-1)
    theta = np.arccos(np.clip(d[..., 1] / r, -1.0, 1.0))
    phi = np.arctan2(d[..., 0], -d[..., 2])
    phi = np.where(phi < 0.0, phi + 2.0 * np.pi, phi)
    return theta, phi


def uv_from_direction(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mitsuba-compatible lat-long (u, v) in [0, 1) x [0, 1] of world directions d (..., 3)."""
    theta, phi = angles_from_direction(d)
    u = phi / (2.0 * np.pi)
    u = np.where(u >= 1.0, 0.0, u)
    return u, theta / np.pi


def normalize(d: np.ndarray) -> np.ndarray:
    """Directions scaled to unit length along the last axis."""
    d = np.asarray(d, dtype=np.float64)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def rotation_yaw(degrees: float) -> np.ndarray:
    """Rotation about +Y by ``degrees`` (right-handed: +Z turns towards +X for positive angles)."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def check_rotation(m: np.ndarray, name: str = "rotation") -> np.ndarray:
    """Validate a 3x3 proper rotation matrix and return it as float64."""
    from ..errors import DomegaError

    m = np.asarray(m, dtype=np.float64)
    if m.shape != (3, 3):
        raise DomegaError(f"{name} must be a 3x3 matrix, got shape {m.shape}")
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-9) or np.linalg.det(m) < 0:
        raise DomegaError(f"{name} must be a proper rotation (orthonormal, det +1)")
    return m


@njit(cache=True)
def duff_frame(z: np.ndarray):
    """Tangents t and bitangents b (N, 3) with (t, b, z) right-handed orthonormal for unit z (N, 3).

    Duff et al. 2017, "Building an Orthonormal Basis, Revisited", JCGT 6(1): branchless, continuous
    except across the plane z[2] = 0. One Numba function for both NumPy callers and jitted kernels.
    (Numba's on-disk cache of a jitted caller in another file is keyed on the caller's file only:
    when this body changes, touch its cached callers too, ``selection/_stats.py`` (``_lobe_fit``).)
    """
    t = np.empty_like(z)
    b = np.empty_like(z)
    for j in range(z.shape[0]):
        x, y, w = z[j, 0], z[j, 1], z[j, 2]
        sign = 1.0 if w >= 0.0 else -1.0
        a = -1.0 / (sign + w)
        c = x * y * a
        t[j, 0], t[j, 1], t[j, 2] = 1.0 + sign * x * x * a, sign * c, -sign * x
        b[j, 0], b[j, 1], b[j, 2] = c, sign + y * y * a, -y
    return t, b
