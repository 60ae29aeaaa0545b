"""The world frame, the lat-long mapping and tangent frames, shared by every package.

World frame: right-handed, +Y up. The lat-long parameterisation matches Mitsuba 3's ``envmap``
(``src/emitters/envmap.cpp``): for a unit direction d,

    u = atan2(d.x, -d.z) / 2pi  (wrapped to [0, 1)),   v = acos(d.y) / pi,

so u = 0 is -Z, u = 0.25 is +X, u = 0.5 is +Z, u = 0.75 is -X and v = 0 is +Y. The polar angle
theta = pi v and the azimuth phi = 2 pi u. See ``docs/conventions.md`` (label CONV-LATLONG).

Tangent frames (t, b, n), right-handed orthonormal, are built here and nowhere else:

* ``tangent_frame`` (``duff_frame`` for jitted callers): the frame of a unit vector alone
  (Duff et al. 2017), used to sample about a normal or an axis (``around``);
* ``complete_frame``: the frame of a unit vector and a given unit tangent, b = n x t (the
  view-dependent grid frame of ``estimator.local_frame``, the lobes of a box light);
* ``helper_axis_frame``: t from the cross product of a fixed helper axis with n (the vMF
  quadrature of ``estimator.approximations``, whose node azimuths are pinned to it).

``to_local`` and ``from_local`` change the coordinates of vectors between the world and a frame.

Reference: T. Duff, J. Burgess, P. Christensen, C. Hery, A. Kensler, M. Liani and R. Villemin
2017, "Building an Orthonormal Basis, Revisited", JCGT 6(1).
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


def direction_from_cos_angles(cos_theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``direction_from_angles`` with cos(theta) given (CONV-LATLONG), skipping the arccos.

    sin(theta) = sqrt((1 - cos)(1 + cos)), free of cancellation near the poles.
    """
    sin = np.sqrt(np.maximum(0.0, (1.0 - cos_theta) * (1.0 + cos_theta)))
    return np.stack([sin * np.sin(phi), cos_theta, -sin * np.cos(phi)], axis=-1)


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
        t[j, 0], t[j, 1], t[j, 2], b[j, 0], b[j, 1], b[j, 2] = duff_basis(z[j, 0], z[j, 1], z[j, 2])
    return t, b


@njit(inline="always", cache=True)
def duff_basis(x, y, w):
    """(t, b) of one unit vector (x, y, w) as six scalars (tx, ty, tz, bx, by, bz): the one
    formula of ``duff_frame``, for scalar jitted callers (the lobes' samplers, the MIS kernel)."""
    sign = 1.0 if w >= 0.0 else -1.0
    a = -1.0 / (sign + w)
    c = x * y * a
    return 1.0 + sign * x * x * a, sign * c, -sign * x, c, sign + y * y * a, -y


# ---- tangent frames -----------------------------------------------------------------------

def tangent_frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent t and bitangent b (..., 3) with (t, b, n) right-handed orthonormal (Duff et al. 2017)."""
    n = np.asarray(n, dtype=np.float64)
    t, b = duff_frame(np.ascontiguousarray(n.reshape(-1, 3)))
    return t.reshape(n.shape), b.reshape(n.shape)


def complete_frame(n: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The bitangent b = n x t (..., 3) completing unit n and a unit tangent t to a right-handed frame."""
    return np.cross(n, t)


def helper_axis_frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, b) (N, 3) of unit n (N, 3) from a helper axis a: t = a x n / |a x n|, b = n x t.

    a = +Y, or +X where |n.y| >= 0.9 (so a is never nearly parallel to n). Continuous except
    where the helper switches; ``tangent_frame`` is the frame to use in new code. This one is
    kept for the vMF cubature of ``sg-extent`` (:func:`domega.estimator.approximations.vmf_quadrature`,
    lights without lobes): its nodes sit in this frame, and moving them to Duff's frame would
    change those results by the cubature's rotation error.
    """
    a = np.where(np.abs(n[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    t = np.cross(a, n)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return t, complete_frame(n, t)


def to_local(v: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """World vectors v (..., 3) in the frame (t, b, n): (v.t, v.b, v.n)."""
    return np.stack([np.einsum("...k,...k->...", v, t), np.einsum("...k,...k->...", v, b),
                     np.einsum("...k,...k->...", v, n)], axis=-1)


def from_local(v: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Local vectors v (..., 3) of the frame (t, b, n) back in the world frame."""
    return v[..., 0:1] * t + v[..., 1:2] * b + v[..., 2:3] * n


def around(axis: np.ndarray, cos: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit vectors at angle acos(cos) from unit ``axis`` and azimuth phi in its ``tangent_frame``."""
    t, b = tangent_frame(axis)
    sin = np.sqrt(np.maximum(0.0, 1.0 - cos * cos))
    return (sin * np.cos(phi))[..., None] * t + (sin * np.sin(phi))[..., None] * b + cos[..., None] * axis
