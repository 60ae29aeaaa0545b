"""The abstract partition of the sphere: K cells omega_k with exact solid angles Delta omega_k.

A partition is the seed's set {omega_k} (Ben-Artzi 2005, Eqs. 4-7): box functions that tile the
sphere, each with the solid angle it subtends, so that sum_k Delta omega_k = 4 pi (seed Eq. 4).
Concrete partitions live in one module each (``latlong``, ``cubemap``, ``healpix``); nothing
outside them tests which kind a partition is.
"""

from __future__ import annotations

import abc
from functools import cached_property

import numpy as np

from .frame import around


#: bounding caps of cells: relative and absolute margin on the largest angle to the boundary
CAP_MARGIN = (0.05, 1e-6)
#: rejection rounds before declaring a cell's cap wrong (acceptance is >= 50% on sane cells)
MAX_REJECTION_ROUNDS = 200


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


class Partition(abc.ABC):
    """K cells on the unit sphere, each with a centre direction and an exact solid angle.

    Cell indices run 0..K-1 in the order of the partition's image layout (``image_shape``), so
    a per-cell array reshaped to ``image_shape`` is the picture of the map.
    """

    #: short name used in specs and results, e.g. ``"latlong"``
    kind: str = "partition"

    @property
    @abc.abstractmethod
    def size(self) -> int:
        """Number of cells K."""

    @property
    @abc.abstractmethod
    def image_shape(self) -> tuple[int, ...]:
        """Shape of the per-cell image, e.g. (H, W) or (6, N, N)."""

    @abc.abstractmethod
    def directions_of(self, cells: np.ndarray) -> np.ndarray:
        """Centre directions (n, 3), unit, world frame, of the given cell indices."""

    @abc.abstractmethod
    def solid_angles_of(self, cells: np.ndarray) -> np.ndarray:
        """Exact solid angles (n,) in steradians of the given cell indices."""

    @abc.abstractmethod
    def locate(self, directions: np.ndarray) -> np.ndarray:
        """Index of the cell containing each direction (..., 3) -> (...,) int64."""

    @abc.abstractmethod
    def boundary(self, cell: int, samples_per_edge: int = 8) -> np.ndarray:
        """Closed polygon of unit directions (m, 3) tracing the edge of one cell, for plotting."""

    @abc.abstractmethod
    def refined(self, factor: int) -> "Partition":
        """The same kind of partition with every cell split into ``factor**2`` sub-cells."""

    @abc.abstractmethod
    def coarse_index(self, fine_cells: np.ndarray, factor: int) -> np.ndarray:
        """Index in this partition of cells of ``self.refined(factor)``."""

    @property
    @abc.abstractmethod
    def spec(self) -> str:
        """A short, parseable description, e.g. ``latlong:512x256``."""

    # ---- derived, cached and read-only --------------------------------------------------

    @cached_property
    def directions(self) -> np.ndarray:
        """Centre directions (K, 3) of all cells; read-only."""
        return _frozen(self.directions_of(np.arange(self.size)))

    @cached_property
    def solid_angles(self) -> np.ndarray:
        """Exact solid angles (K,) of all cells in steradians; read-only. Sums to 4 pi."""
        return _frozen(self.solid_angles_of(np.arange(self.size)))

    def to_image(self, values: np.ndarray) -> np.ndarray:
        """Per-cell values (K, ...) reshaped to the partition's image layout."""
        values = np.asarray(values)
        return values.reshape(self.image_shape + values.shape[1:])

    def from_image(self, image: np.ndarray) -> np.ndarray:
        """Image (``image_shape`` + channels) flattened to per-cell values (K, ...)."""
        image = np.asarray(image)
        n = len(self.image_shape)
        if image.shape[:n] != self.image_shape:
            raise ValueError(f"image of shape {image.shape} does not match {self.spec}")
        return image.reshape((self.size,) + image.shape[n:])

    # ---- uniform sampling inside cells ------------------------------------------------------

    def bounding_caps(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounding spherical caps of cells: axes (n, 3) and cosines of the half-angles (n,).

        The farthest point of a cell from its centre lies on its boundary; the cap's half-angle
        is that distance widened by ``CAP_MARGIN``. Computed on first use per cell and kept.
        """
        cells = np.asarray(cells, dtype=np.int64)
        caps = self.__dict__.get("_bounding_caps")
        if caps is None:
            caps = self.__dict__["_bounding_caps"] = (np.zeros((self.size, 3)), np.full(self.size, np.nan))
        axis, cos = caps
        for k in np.unique(cells[np.isnan(cos[cells])]):
            c = self.directions_of(np.array([k]))[0]
            edge = self.boundary(int(k))
            angle = np.arccos(np.clip(edge @ c, -1.0, 1.0)).max()
            angle = min(np.pi, angle * (1.0 + CAP_MARGIN[0]) + CAP_MARGIN[1])
            axis[k], cos[k] = c, np.cos(angle)
        return axis[cells], cos[cells]

    def sample_in_cells(self, cells: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Directions (*cells.shape, 3), partition frame, uniform in solid angle inside each cell.

        Here by rejection: uniform in the cell's bounding cap, kept where ``locate`` returns the
        cell (a uniform density restricted to a subset is uniform on it). Each round draws
        (2, cells left) uniforms from ``rng``. Partitions with a closed form override it.
        """
        flat = np.asarray(cells).ravel()
        out = np.empty((flat.size, 3))
        todo = np.arange(flat.size)
        for _ in range(MAX_REJECTION_ROUNDS):
            if todo.size == 0:
                return out.reshape(np.shape(cells) + (3,))
            axis, cmax = self.bounding_caps(flat[todo])
            u = rng.random((2, todo.size))
            cos = 1.0 - u[0] * (1.0 - cmax)  # uniform in the cap's solid angle
            d = around(axis, cos, 2.0 * np.pi * u[1])
            ok = self.locate(d) == flat[todo]
            out[todo[ok]] = d[ok]
            todo = todo[~ok]
        raise AssertionError(f"rejection sampling in cells of {self.spec} did not finish; a bounding cap is wrong")

    def uv_grid(self, to_world: np.ndarray) -> tuple[int, int, np.ndarray] | None:
        """(nu, nv, bin of each cell) if the cells, turned by ``to_world``, form a lat-long grid.

        Partitions that are not a lat-long grid return None and callers bin cell centres.
        """
        return None

    def grid_shape(self, to_world: np.ndarray) -> tuple[int, int] | None:
        """(nu, nv) if the cells, turned by ``to_world``, are that lat-long grid's bins one each in
        index order (``uv_grid``'s bins would be 0..K-1), else None."""
        return None

    def default_refinement(self, target: "Partition", oversample: float = 2.0) -> int:
        """A sub-cell factor small enough that sub-cells of self are finer than target's cells."""
        ratio = float(self.solid_angles.max() / target.solid_angles.min())
        return self.valid_factor(max(1, int(np.ceil(oversample * np.sqrt(ratio)))))

    def valid_factor(self, factor: int) -> int:
        """The smallest refinement factor >= ``factor`` that this partition supports."""
        return int(factor)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.spec} K={self.size}>"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Partition) and other.spec == self.spec

    def __hash__(self) -> int:
        return hash(self.spec)
