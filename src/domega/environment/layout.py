"""Image layouts of environment maps: lat-long, cubemap crosses and six face files.

Cross layouts place faces as in CONV-CUBE (``docs/conventions.md``); faces are stored upright in
their own (R, U) axes:

    horizontal cross (4N x 3N)      vertical cross (3N x 4N)
        .  +Y  .   .                   .  +Y  .
       -X  -Z  +X  +Z                 -X  -Z  +X
        .  -Y  .   .                   .  -Y  .
                                       .  +Z  .     (+Z turned 180 degrees)
"""

from __future__ import annotations

import numpy as np

from ..errors import DomegaError

LAYOUTS = ("auto", "latlong", "cross-h", "cross-v", "faces")

# (face index, block row, block column) for each cross layout.
_CROSS_H = {2: (0, 1), 1: (1, 0), 5: (1, 1), 0: (1, 2), 4: (1, 3), 3: (2, 1)}
_CROSS_V = {2: (0, 1), 1: (1, 0), 5: (1, 1), 0: (1, 2), 3: (2, 1), 4: (3, 1)}


def detect_layout(width: int, height: int, source: str) -> str:
    """The layout implied by an image's aspect ratio, or a clear error."""
    if width <= 0 or height <= 0:
        raise DomegaError(f"{source}: the image is empty ({width}x{height})")
    if width == 2 * height:
        return "latlong"
    if 3 * width == 4 * height:
        return "cross-h"
    if 4 * width == 3 * height:
        return "cross-v"
    raise DomegaError(
        f"{source}: a {width}x{height} image is not lat-long (2:1) or a cubemap cross (4:3, 3:4); "
        "pass --layout to say which it is"
    )


def check_layout(layout: str, width: int, height: int, source: str) -> None:
    """Raise if the image's size cannot hold ``layout``."""
    if width <= 0 or height <= 0:
        raise DomegaError(f"{source}: the image is empty ({width}x{height})")
    ok = {"latlong": width == 2 * height, "cross-h": 3 * width == 4 * height, "cross-v": 4 * width == 3 * height}
    if layout in ok and not ok[layout]:
        want = {"latlong": "2:1", "cross-h": "4:3", "cross-v": "3:4"}[layout]
        raise DomegaError(f"{source}: a {width}x{height} image has the wrong aspect ratio for --layout {layout} ({want})")


def faces_from_cross(image: np.ndarray, layout: str) -> np.ndarray:
    """(6, N, N, C) faces cut out of a cross image."""
    h, w = image.shape[:2]
    n = w // 4 if layout == "cross-h" else w // 3
    table = _CROSS_H if layout == "cross-h" else _CROSS_V
    faces = np.empty((6, n, n) + image.shape[2:], dtype=image.dtype)
    for f, (r, c) in table.items():
        block = image[r * n:(r + 1) * n, c * n:(c + 1) * n]
        faces[f] = block[::-1, ::-1] if (layout == "cross-v" and f == 4) else block
    return faces


def cross_from_faces(faces: np.ndarray, layout: str = "cross-h") -> np.ndarray:
    """A cross image (zeros outside the faces) from (6, N, N, C) faces."""
    n = faces.shape[1]
    table = _CROSS_H if layout == "cross-h" else _CROSS_V
    shape = (3 * n, 4 * n) if layout == "cross-h" else (4 * n, 3 * n)
    image = np.zeros(shape + faces.shape[3:], dtype=faces.dtype)
    for f, (r, c) in table.items():
        block = faces[f][::-1, ::-1] if (layout == "cross-v" and f == 4) else faces[f]
        image[r * n:(r + 1) * n, c * n:(c + 1) * n] = block
    return image
