"""Resampling a KTX-order cubemap into a lat-long map, by bilinear lookup (CONV-KTXCUBE, CONV-LATLONG).

The face and texel coordinates of a direction invert CONV-KTXCUBE's texel directions
(+X (1, -t, -s), -X (-1, -t, s), +Y (s, 1, t), -Y (s, -1, -t), +Z (s, -t, 1), -Z (-s, -t, -1),
s = 2(j + 1/2)/N - 1 along columns, t = 2(i + 1/2)/N - 1 along rows from the top): the face is
the major axis, (s, t) the other two coordinates over its magnitude. The lookup is bilinear and
seamless: filtered across face edges, a tap beyond a corner the mean of the other three (the GL
rule), as engines sample a cube, so the lat-long map has no seam where a face edge crosses it.

The lookup is the cube's own, the one seamless lookup (:func:`domega.sphere.cubemap.ktx_bilinear`,
which the split-sum estimator's trilinear lookup also uses); tests/ibl_readers.py holds an
independent twin of the clamped form written from the issue's formula.
"""

from __future__ import annotations

import numpy as np

from ..sphere.cubemap import ktx_bilinear
from ..sphere.frame import direction_from_angles


def latlong_directions(width: int, height: int) -> np.ndarray:
    """Pixel-centre directions (height, width, 3) of a lat-long map (CONV-LATLONG)."""
    theta = (np.arange(height) + 0.5) * (np.pi / height)
    phi = (np.arange(width) + 0.5) * (2.0 * np.pi / width)
    return direction_from_angles(theta[:, None], phi[None, :])


def cube_to_latlong(faces: np.ndarray, width: int | None = None) -> np.ndarray:
    """A (width/2, width, C) lat-long map of the cube ``faces`` (6, N, N, C); width 4N by default
    (the seamless bilinear lookup at each pixel centre)."""
    faces = np.asarray(faces, dtype=np.float64)
    width = 4 * faces.shape[1] if width is None else int(width)
    return ktx_bilinear(faces, latlong_directions(width, max(1, width // 2))).astype(np.float32)
