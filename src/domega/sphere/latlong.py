"""The lat-long (equirectangular) partition: W x H cells of equal d(theta) and d(phi).

Cell (i, j), column i and row j, spans u in [i/W, (i+1)/W] and theta in [j pi/H, (j+1) pi/H]
(CONV-LATLONG in ``docs/conventions.md``). Its solid angle is the seed's Eqs. 5-6 integrated
exactly over the cell:

    Delta omega_ij = (2 pi / W) (cos theta_0 - cos theta_1)
                   = (2 pi / W) 2 sin((theta_0 + theta_1)/2) sin((theta_1 - theta_0)/2),

the second form being free of cancellation near the poles. Cell index k = j W + i.
"""

from __future__ import annotations

import re
from functools import cached_property

import numpy as np

from .frame import direction_from_angles, direction_from_cos_angles, uv_from_direction
from .partition import Partition


class LatLong(Partition):
    """Equirectangular partition of width W (azimuth) and height H (polar angle)."""

    kind = "latlong"

    def __init__(self, width: int, height: int):
        if int(width) < 1 or int(height) < 1:
            raise ValueError(f"lat-long partition needs width, height >= 1, got {width}x{height}")
        self.width = int(width)
        self.height = int(height)

    @property
    def size(self) -> int:
        return self.width * self.height

    @property
    def image_shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def spec(self) -> str:
        return f"latlong:{self.width}x{self.height}"

    @classmethod
    def from_spec(cls, text: str) -> "LatLong":
        m = re.fullmatch(r"(\d+)x(\d+)", text)
        if not m:
            raise ValueError(f"lat-long size must look like 512x256, got {text!r}")
        return cls(int(m[1]), int(m[2]))

    def _rows_cols(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cells = np.asarray(cells, dtype=np.int64)
        return cells // self.width, cells % self.width

    def directions_of(self, cells: np.ndarray) -> np.ndarray:
        j, i = self._rows_cols(cells)
        theta = (j + 0.5) * (np.pi / self.height)
        phi = (i + 0.5) * (2.0 * np.pi / self.width)
        return direction_from_angles(theta, phi)

    def direction_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(sin theta (H,), cos theta (H,), sin phi (W,), cos phi (W,)) of the cell centres: cell
        (i, j)'s direction is (st[j] sp[i], ct[j], -st[j] cp[i]), the products ``directions_of``
        forms (CONV-LATLONG), so the same bits from H + W sines instead of 4 K."""
        theta = (np.arange(self.height) + 0.5) * (np.pi / self.height)
        phi = (np.arange(self.width) + 0.5) * (2.0 * np.pi / self.width)
        return np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)

    @cached_property
    def directions(self) -> np.ndarray:
        """Centre directions (K, 3) of all cells, from :meth:`direction_tables`; read-only."""
        st, ct, sp, cp = self.direction_tables()
        d = np.empty((self.height, self.width, 3))
        np.multiply(st[:, None], sp[None, :], out=d[..., 0])
        d[..., 1] = ct[:, None]
        np.multiply(-st[:, None], cp[None, :], out=d[..., 2])
        d = d.reshape(-1, 3)
        d.setflags(write=False)
        return d

    @cached_property
    def solid_angles(self) -> np.ndarray:
        """Exact solid angles (K,) of all cells, row by row (``row_solid_angles``); read-only."""
        sa = np.repeat(self.row_solid_angles(), self.width)
        sa.setflags(write=False)
        return sa

    def grid_shape(self, to_world: np.ndarray):
        return (self.width, self.height) if np.array_equal(to_world, np.eye(3)) else None

    def row_solid_angles(self) -> np.ndarray:
        """Solid angle (H,) of one cell in each row."""
        j = np.arange(self.height)
        t0 = j * (np.pi / self.height)
        t1 = (j + 1) * (np.pi / self.height)
        # seed Eq. 6 integrated exactly: (2pi/W)(cos t0 - cos t1), in product form
        return (2.0 * np.pi / self.width) * 2.0 * np.sin(0.5 * (t0 + t1)) * np.sin(0.5 * (t1 - t0))

    def solid_angles_of(self, cells: np.ndarray) -> np.ndarray:
        j, _ = self._rows_cols(cells)
        return self.row_solid_angles()[j]

    def locate(self, directions: np.ndarray) -> np.ndarray:
        u, v = uv_from_direction(directions)
        i = np.minimum((u * self.width).astype(np.int64), self.width - 1)
        j = np.minimum((v * self.height).astype(np.int64), self.height - 1)
        return j * self.width + i

    def boundary(self, cell: int, samples_per_edge: int = 8) -> np.ndarray:
        j, i = divmod(int(cell), self.width)
        t0, t1 = j * np.pi / self.height, (j + 1) * np.pi / self.height
        p0, p1 = i * 2 * np.pi / self.width, (i + 1) * 2 * np.pi / self.width
        s = np.linspace(0.0, 1.0, samples_per_edge, endpoint=False)
        theta = np.concatenate([np.full_like(s, t0), t0 + s * (t1 - t0), np.full_like(s, t1), t1 - s * (t1 - t0)])
        phi = np.concatenate([p0 + s * (p1 - p0), np.full_like(s, p1), p1 - s * (p1 - p0), np.full_like(s, p0)])
        return direction_from_angles(np.append(theta, t0), np.append(phi, p0))

    def cell_angles(self, cells: np.ndarray, u_phi: np.ndarray, u_cos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(phi, cos theta) of the point of each cell at uniforms (u_phi, u_cos) in [0, 1).

        A cell's solid angle is d(phi) d(cos theta) over a rectangle (CONV-LATLONG), so phi and
        cos theta each uniform over the cell's ranges give a point uniform in solid angle, exactly.
        """
        j, i = np.divmod(cells, self.width)
        phi = (i + u_phi) * (2.0 * np.pi / self.width)
        c0 = np.cos(j * (np.pi / self.height))
        c1 = np.cos((j + 1) * (np.pi / self.height))
        return phi, c0 + u_cos * (c1 - c0)

    def sample_in_cells(self, cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Directions (*cells.shape, 3) uniform in solid angle inside each cell, in closed form.

        Draws (2, *cells.shape) uniforms from ``rng``: the first half for phi, the second for cos theta.
        """
        u = rng.random((2,) + np.shape(cells))
        phi, cos = self.cell_angles(cells, u[0], u[1])
        return direction_from_cos_angles(cos, phi)

    def uv_grid(self, to_world: np.ndarray):
        if not np.array_equal(to_world, np.eye(3)):
            return None
        return self.width, self.height, np.arange(self.size)

    def refined(self, factor: int) -> "LatLong":
        return LatLong(self.width * factor, self.height * factor)

    def coarse_index(self, fine_cells: np.ndarray, factor: int) -> np.ndarray:
        fw = self.width * factor
        fine_cells = np.asarray(fine_cells, dtype=np.int64)
        return (fine_cells // fw // factor) * self.width + (fine_cells % fw) // factor
