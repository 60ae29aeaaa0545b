"""Resampling a KTX-order cubemap into a lat-long map, by bilinear lookup (CONV-KTXCUBE, CONV-LATLONG).

The face and texel coordinates of a direction invert CONV-KTXCUBE's texel directions
(+X (1, -t, -s), -X (-1, -t, s), +Y (s, 1, t), -Y (s, -1, -t), +Z (s, -t, 1), -Z (-s, -t, -1),
s = 2(j + 1/2)/N - 1 along columns, t = 2(i + 1/2)/N - 1 along rows from the top): the face is
the major axis, (s, t) the other two coordinates over its magnitude. The lookup is bilinear within
the face, clamped at its edges (as a GPU without seamless filtering does); at a face edge this
differs from a seamless lookup by at most half a texel's variation.

Written against the formula of issue 14 in this branch; the bake's own lookup
(``domega.sphere.cubemap``) implements the same convention and may replace :func:`ktx_face_st`.
"""

from __future__ import annotations

import numpy as np

from ..sphere.frame import direction_from_angles


def ktx_face_st(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(face, s, t) of world directions ``d`` (..., 3) under CONV-KTXCUBE; s, t in [-1, 1]."""
    d = np.asarray(d, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    face = np.where((ax >= ay) & (ax >= az), np.where(x > 0, 0, 1),
                    np.where(ay >= az, np.where(y > 0, 2, 3), np.where(z > 0, 4, 5)))
    with np.errstate(divide="ignore", invalid="ignore"):
        # Invert each face's texel direction (module docstring)
        s = np.select([face == 0, face == 1, face == 2, face == 3, face == 4, face == 5],
                      [-z / ax, z / ax, x / ay, x / ay, x / az, -x / az])
        t = np.select([face == 0, face == 1, face == 2, face == 3, face == 4, face == 5],
                      [-y / ax, -y / ax, z / ay, -z / ay, -y / az, -y / az])
    return face, s, t


def ktx_texel_directions(n: int) -> np.ndarray:
    """Unit directions (6, n, n, 3) of the texel centres of an n x n KTX cube (CONV-KTXCUBE)."""
    c = 2.0 * (np.arange(n) + 0.5) / n - 1.0
    t, s = np.meshgrid(c, c, indexing="ij")  # t along rows (i), s along columns (j)
    one = np.ones_like(s)
    faces = [(one, -t, -s), (-one, -t, s), (s, one, t), (s, -one, -t), (s, -t, one), (-s, -t, -one)]
    d = np.stack([np.stack(f, axis=-1) for f in faces])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def lookup_bilinear(faces: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The cube ``faces`` (6, N, N, C) at directions ``d`` (..., 3), bilinear within a face."""
    n = faces.shape[1]
    face, s, t = ktx_face_st(d)
    # Continuous texel coordinates: texel j's centre is at s = 2(j + 1/2)/N - 1
    cx = np.clip((s + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0)
    cy = np.clip((t + 1.0) * 0.5 * n - 0.5, 0.0, n - 1.0)
    j0 = np.minimum(np.floor(cx).astype(np.int64), n - 1)
    i0 = np.minimum(np.floor(cy).astype(np.int64), n - 1)
    j1, i1 = np.minimum(j0 + 1, n - 1), np.minimum(i0 + 1, n - 1)
    fx, fy = (cx - j0)[..., None], (cy - i0)[..., None]
    top = faces[face, i0, j0] * (1.0 - fx) + faces[face, i0, j1] * fx
    bottom = faces[face, i1, j0] * (1.0 - fx) + faces[face, i1, j1] * fx
    return top * (1.0 - fy) + bottom * fy


def latlong_directions(width: int, height: int) -> np.ndarray:
    """Pixel-centre directions (height, width, 3) of a lat-long map (CONV-LATLONG)."""
    theta = (np.arange(height) + 0.5) * (np.pi / height)
    phi = (np.arange(width) + 0.5) * (2.0 * np.pi / width)
    return direction_from_angles(theta[:, None], phi[None, :])


def cube_to_latlong(faces: np.ndarray, width: int | None = None) -> np.ndarray:
    """A (width/2, width, C) lat-long map of the cube ``faces`` (6, N, N, C); width 4N by default."""
    faces = np.asarray(faces, dtype=np.float64)
    width = 4 * faces.shape[1] if width is None else int(width)
    return lookup_bilinear(faces, latlong_directions(width, max(1, width // 2))).astype(np.float32)
