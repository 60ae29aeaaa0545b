"""The HEALPix equal-area partition (Gorski et al. 2005, ApJ 622:759, doi:10.1086/427976).

Cells are HEALPix pixels in NESTED order at resolution ``nside`` (K = 12 nside^2), computed by
``healpy``. Every cell has the same solid angle 4 pi / K, which is the seed's condition 1 for
omitting the weights (Ben-Artzi 2005, Sec. 2).

Frame: HEALPix's (theta, phi) are our polar angle from +Y and our lat-long azimuth
(CONV-LATLONG), i.e. healpy's vector (x_h, y_h, z_h) is our (d.x, d.y, d.z) = (y_h, z_h, -x_h).
NESTED order makes refinement exact: the children of pixel p at nside * 2^m are
p 4^m ... (p + 1) 4^m - 1.
"""

from __future__ import annotations

import numpy as np

from .partition import Partition


def _healpy():
    """healpy, imported on first use: it pulls in astropy and Matplotlib (0.6 s), which a command
    that never meets a HEALPix partition (``domega --help``, a lat-long map) should not pay."""
    import healpy

    return healpy


def _to_world(hx, hy, hz) -> np.ndarray:
    return np.stack([hy, hz, -hx], axis=-1)


def _from_world(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return -d[..., 2], d[..., 0], d[..., 1]


class HEALPix(Partition):
    """NESTED HEALPix at resolution nside (a power of two)."""

    kind = "healpix"

    def __init__(self, nside: int):
        nside = int(nside)
        if nside < 1 or nside & (nside - 1):
            raise ValueError(f"HEALPix nside must be a power of two >= 1, got {nside}")
        self.nside = nside

    @property
    def size(self) -> int:
        return 12 * self.nside * self.nside

    @property
    def image_shape(self) -> tuple[int]:
        return (self.size,)

    @property
    def spec(self) -> str:
        return f"healpix:{self.nside}"

    def directions_of(self, cells: np.ndarray) -> np.ndarray:
        hp = _healpy()
        hx, hy, hz = hp.pix2vec(self.nside, np.asarray(cells, dtype=np.int64), nest=True)
        return _to_world(hx, hy, hz)

    def solid_angles_of(self, cells: np.ndarray) -> np.ndarray:
        # seed Sec. 2, condition 1: every weight is 4 pi / |k|
        return np.full(np.shape(cells), 4.0 * np.pi / self.size)

    def locate(self, directions: np.ndarray) -> np.ndarray:
        d = np.asarray(directions, dtype=np.float64)
        hx, hy, hz = _from_world(d)
        hp = _healpy()
        return np.asarray(hp.vec2pix(self.nside, hx, hy, hz, nest=True), dtype=np.int64)

    def boundary(self, cell: int, samples_per_edge: int = 8) -> np.ndarray:
        hp = _healpy()
        b = hp.boundaries(self.nside, int(cell), step=samples_per_edge, nest=True)  # (3, 4 step)
        d = _to_world(b[0], b[1], b[2])
        return np.concatenate([d, d[:1]], axis=0)

    def valid_factor(self, factor: int) -> int:
        return 1 << max(0, int(np.ceil(np.log2(max(1, factor)))))

    def refined(self, factor: int) -> "HEALPix":
        if factor != self.valid_factor(factor):
            raise ValueError(f"HEALPix refines by powers of two, got {factor}")
        return HEALPix(self.nside * factor)

    def coarse_index(self, fine_cells: np.ndarray, factor: int) -> np.ndarray:
        return np.asarray(fine_cells, dtype=np.int64) // (factor * factor)
