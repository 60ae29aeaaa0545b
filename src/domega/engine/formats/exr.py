"""OpenEXR files of a bake, through OpenImageIO: one per cube face and mip, lat-long maps, the LUT.

Pixels are linear, ZIP-compressed, half or float per ``--format`` (``rgba16f`` writes HALF,
``rgba32f`` FLOAT). Face files are RGB in the KTX orientation (row 0 at the top, CONV-KTXCUBE);
lat-long files follow CONV-LATLONG; the DFG LUT's four terms are R, G, B, A (CONV-IBLFILES).
"""

from __future__ import annotations

import numpy as np

from ...errors import DomegaError


def write_exr_file(path: str, pixels: np.ndarray, pixel_format: str = "rgba16f", channels: tuple | None = None) -> None:
    """Write (H, W, C) linear pixels to the EXR file ``path`` (a temporary path: no renaming here)."""
    import OpenImageIO as oiio

    arr = np.ascontiguousarray(np.asarray(pixels, dtype=np.float32))
    h, w, c = arr.shape
    spec = oiio.ImageSpec(w, h, c, oiio.HALF if pixel_format == "rgba16f" else oiio.FLOAT)
    spec.attribute("compression", "zip")
    if channels is not None:
        spec.channelnames = tuple(channels)
    out = oiio.ImageOutput.create(path)
    if out is None or not out.open(path, spec):
        raise DomegaError(f"{path}: cannot write ({oiio.geterror().strip()})")
    ok = out.write_image(arr)
    out.close()
    if not ok:
        raise DomegaError(f"{path}: cannot write ({out.geterror().strip()})")
