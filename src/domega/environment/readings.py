"""Two readings of the pixels of a map, each turned into a quadrature (directions, R^Delta).

* ``box``: radiance is constant over each cell, the seed's omega_k (Ben-Artzi 2005, Eq. 7).
  One point per cell at its centre, weighted by its exact solid angle, or, with
  ``subdivisions = s``, s^2 points per cell at the centres of its exact sub-cells.
* ``bilinear``: Mitsuba 3's ``envmap`` model (``src/emitters/envmap.cpp``): pixel (i, j) is a node
  at u_i = (i + 1/2)/W and theta_j = j pi / (H - 1); radiance is bilinear in (u, theta) between
  nodes and periodic in u. Each node patch is split into s x s sub-cells (s even, so sub-cell
  edges fall on node lines) and every sub-cell receives the exact integral of the bilinear
  radiance over it (docs/conventions.md, label CONV-BILINEAR):

      int L sin(theta) dtheta dphi = dphi [w0 L(theta_j) + w1 L(theta_j+1)],
      w1 = (S1 - theta_j S0) / dtheta_node,  w0 = S0 - w1,
      S0 = cos a - cos b,  S1 = [sin t - t cos t]_a^b,

  using that the u-average of a function linear in u is its value at the sub-cell's centre.
  So sum R^Delta equals the power of Mitsuba's model to rounding.

A deterministic sum only matches Mitsuba when it reads the map as Mitsuba does; every result
names its reading.

The bilinear quadrature of a lat-long map is a :class:`BilinearQuadrature`: the map and the
O(sH + sW) sub-row and sub-column tables (:func:`bilinear_rows`, :func:`bilinear_columns`), each
sub-cell's R^Delta formed from four pixels by ``environment.bilinear.bilinear_value`` (the one
home of the sum above) where it is needed: the reference stages it a tile at a time (CONV-STREAM), and the (M, 3)
arrays are formed only when another estimator asks for them.

Both readings are themselves box maps on a finer partition: the box reading with s sub-cells is
the map on ``partition.refined(s)``, the bilinear one the map on ``LatLong(s W, s (H - 1))`` (its
sub-cells are exactly that grid's cells, their centres and solid angles the same), each sub-cell
with radiance R^Delta / Delta omega. :func:`read` returns that map as a :class:`Reading`, with
the cell of the original map each sub-cell's centre lies in, so that every estimator runs on
the reading it was given: a light set built on the map's cells is read through it by grouping
the sub-cells by their cell (:mod:`domega.selection.reading`; docs/conventions.md, CONV-READING).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from ..errors import DomegaError
from ..sphere import Cubemap, LatLong, direction_from_angles
from .bilinear import bilinear_value
from .envmap import EnvironmentMap

MODELS = ("box", "bilinear")


@dataclass(frozen=True, eq=False)
class Quadrature:
    """Points on the sphere with the irradiance R^Delta they carry (world frame)."""

    directions: np.ndarray  # (M, 3) unit, world frame
    irradiance: np.ndarray  # (M, 3) W m^-2, R^Delta per point
    model: str
    source: str
    #: the points' layout where they are the cells of a grid in storage order, ("cubemap", n): six
    #: n x n faces, point = face n^2 + row n + column (the reference tiles them by face rectangles)
    layout: tuple | None = field(default=None, kw_only=True)

    @property
    def size(self) -> int:
        return len(self.directions)

    @property
    def power(self) -> np.ndarray:
        return self.irradiance.sum(axis=0)

    def as_arrays(self) -> "Quadrature":
        """This quadrature as a plain one of arrays (itself)."""
        return self


class MapQuadrature(Quadrature):
    """The box reading of a lat-long map, one point per cell, held as the map itself (CONV-STREAM).

    The same quadrature as :func:`quadrature` gave before as arrays (the reference's own staged
    directions of a turned map are within an ulp of these): its ``directions`` and
    ``irradiance`` are the map's ``env.directions`` and ``env.irradiance``, formed only when asked
    for (and then kept). The reference never asks: it reads ``env`` in place, a tile of cells at a
    time, the directions from the partition's per-row and per-column tables turned by
    ``env.to_world`` and R^Delta = R Delta omega cell by cell (:mod:`domega.estimator.reference`), so
    this reading costs no per-cell array (issue 13, item 7).
    """

    def __init__(self, env: EnvironmentMap):
        if not isinstance(env.partition, LatLong):
            raise ValueError(f"a MapQuadrature reads a lat-long map, not {env.partition.spec}")
        object.__setattr__(self, "env", env)  # frozen like its base
        object.__setattr__(self, "model", "box")
        object.__setattr__(self, "source", env.partition.spec)

    def __repr__(self) -> str:
        return f"MapQuadrature({self.source}, model='box')"

    @cached_property
    def directions(self) -> np.ndarray:
        return np.ascontiguousarray(self.env.directions)

    @cached_property
    def irradiance(self) -> np.ndarray:
        return np.ascontiguousarray(self.env.irradiance)

    @property
    def size(self) -> int:
        return self.env.partition.size

    @property
    def power(self) -> np.ndarray:
        return self.env.power  # the bits of irradiance.sum(axis=0), without forming it

    def as_arrays(self) -> Quadrature:
        """The same quadrature as a plain :class:`Quadrature` of arrays (which the reference sums in
        its k-d tiles)."""
        return Quadrature(self.directions, self.irradiance, self.model, self.source)


def quadrature(env: EnvironmentMap, model: str = "box", subdivisions: int | None = None) -> Quadrature:
    """The quadrature of ``env`` under reading ``model`` ('box' or 'bilinear')."""
    from ..limits import check_subdivisions

    subdivisions = check_subdivisions(subdivisions, env.partition.size)
    if model != "bilinear":
        _check_memory(env, model, subdivisions)  # the bilinear reading checks when its arrays are asked for
    if model == "box":
        s = 1 if subdivisions is None else int(subdivisions)
        return _box(env, s)
    if model == "bilinear":
        s = 2 if subdivisions is None else int(subdivisions)
        return _bilinear(env, s)
    raise DomegaError(f"unknown reading --model {model!r}; use one of {', '.join(MODELS)}")


@dataclass(frozen=True, eq=False)
class Reading:
    """A map read under ``model`` with ``subdivisions``, as a box map of its own (module docstring).

    ``map`` holds one cell per point of the reading (radiance R^Delta / Delta omega, the source's
    frame); ``cells`` (M,) is the cell of ``source`` each of them lies in. ``identity``: the box
    reading with one point per cell, whose ``map`` is ``source`` itself.
    """

    source: EnvironmentMap
    map: EnvironmentMap
    cells: np.ndarray  # (M,) int64, index into source.partition
    model: str
    subdivisions: int

    @property
    def identity(self) -> bool:
        return self.map is self.source

    @cached_property
    def quadrature(self) -> Quadrature:
        """The reading's quadrature, as :func:`quadrature` gives it."""
        return quadrature(self.source, self.model, self.subdivisions)

    @cached_property
    def cell_irradiance(self) -> np.ndarray:
        """(K, 3) R^Delta of each cell of ``source`` under the reading: its points' sum."""
        k = self.source.partition.size
        e = self.map.irradiance
        out = np.stack([np.bincount(self.cells, weights=e[:, c], minlength=k) for c in range(3)], axis=1)
        out.setflags(write=False)
        return out


def read(env: EnvironmentMap, model: str = "box", subdivisions: int | None = None) -> Reading:
    """``env`` under reading ``model`` ('box' or 'bilinear') as a :class:`Reading`, kept while
    ``env`` lives (every estimate of a map under one reading shares it, and its quadrature)."""
    if model not in MODELS:
        raise DomegaError(f"unknown reading --model {model!r}; use one of {', '.join(MODELS)}")
    key = (model, subdivisions)
    per_env = env.__dict__.setdefault("_readings", {})  # lives and dies with env, like its cached properties
    if key not in per_env:
        per_env[key] = _read(env, model, subdivisions)
    return per_env[key]


def _check_memory(env: EnvironmentMap, model: str, subdivisions: int | None, read: bool = False) -> None:
    """Refuse a reading whose points do not fit in the memory available (before allocating)."""
    from ..limits import READ_BYTES_PER_POINT, READING_BYTES_PER_POINT, check_reading_memory

    p = env.partition
    if model == "box":
        s = 1 if subdivisions is None else max(1, int(subdivisions))
        if s == 1:
            return  # the map's own cells: nothing new beyond directions and R^Delta
        points = p.size * s * s
    else:
        s = 2 if subdivisions is None else max(2, int(subdivisions))
        shape = p.image_shape
        points = s * s * shape[-1] * max(1, shape[0] - 1) if len(shape) == 2 else p.size * s * s
    per = READ_BYTES_PER_POINT if (read and model == "bilinear") else READING_BYTES_PER_POINT
    check_reading_memory(points, f"the {model} reading ({s}x{s} sub-cells) of {p.spec}", per)


def _read(env: EnvironmentMap, model: str, subdivisions: int | None) -> Reading:
    p = env.partition
    _check_memory(env, model, subdivisions, read=True)
    if model == "box":
        s = 1 if subdivisions is None else int(subdivisions)
        if s < 1:
            raise DomegaError(f"--subdivisions must be >= 1 for the box reading, got {s}")
        if s == 1:
            cells = np.arange(p.size)
            cells.setflags(write=False)
            return Reading(env, env, cells, "box", 1)
        s = p.valid_factor(s)
        fine = p.refined(s)
        parent = p.coarse_index(np.arange(fine.size), s)
        fine_map = EnvironmentMap(fine, env.radiance[parent], to_world=env.to_world, name=env.name, report=env.report)
        parent.setflags(write=False)
        return Reading(env, fine_map, parent, "box", s)
    s = 2 if subdivisions is None else int(subdivisions)
    q = _bilinear(env, s)  # validates the partition and s
    fine = LatLong(s * p.width, s * (p.height - 1))  # the sub-cells of CONV-BILINEAR, cell for cell
    sa = fine.solid_angles
    fine_map = EnvironmentMap(fine, q.irradiance / sa[:, None], to_world=env.to_world, name=env.name, report=env.report)
    cells = p.locate(fine.directions)  # both in the map's own frame
    cells.setflags(write=False)
    return Reading(env, fine_map, cells, "bilinear", s)


def _box(env: EnvironmentMap, s: int) -> Quadrature:
    if s < 1:
        raise DomegaError(f"--subdivisions must be >= 1 for the box reading, got {s}")
    p = env.partition
    if s == 1 and isinstance(p, LatLong):
        return MapQuadrature(env)  # no per-cell array until one is asked for
    if s == 1:
        d, e = env.directions, env.irradiance
    else:
        s = p.valid_factor(s)
        fine = p.refined(s)
        cells = np.arange(fine.size)
        parent = p.coarse_index(cells, s)
        d = fine.directions_of(cells) @ env.to_world.T
        e = env.radiance[parent] * fine.solid_angles_of(cells)[:, None]  # seed Eq. 12 on sub-cells
    layout = None
    if isinstance(p, Cubemap):
        layout = ("cubemap", p.n * s)  # the cells of p.refined(s), in its storage order
    return Quadrature(np.ascontiguousarray(d), np.ascontiguousarray(e), "box", p.spec, layout=layout)


def bilinear_rows(height: int, s: int):
    """The sub-rows of the bilinear reading of a map ``height`` pixels high, ``s`` per node interval
    (CONV-BILINEAR): (node interval j (s(H-1),) int64, centre polar angle, w0, w1), with
    ``dphi [w0 L_j + w1 L_j+1]`` the exact integral of the model over a sub-cell of the row."""
    dt_node = np.pi / (height - 1)
    b = np.arange(s * (height - 1))
    j = b // s
    ta = j * dt_node + (b % s) * (dt_node / s)
    tb = ta + dt_node / s
    s0 = 2.0 * np.sin(0.5 * (ta + tb)) * np.sin(0.5 * (tb - ta))  # cos ta - cos tb
    s1 = (np.sin(tb) - np.sin(ta)) - (tb * np.cos(tb) - ta * np.cos(ta))
    w1 = (s1 - j * dt_node * s0) / dt_node
    w0 = s0 - w1
    return j, 0.5 * (ta + tb), w0, w1


def bilinear_columns(width: int, s: int):
    """The sub-columns of the bilinear reading of a map ``width`` pixels wide, ``s`` per node
    interval (CONV-BILINEAR): (centre u (sW,), left node i0, right node i1 (periodic), their weights
    1 - fu and fu at the centre), the model's u-interpolation being i0 (1 - fu) + i1 fu there."""
    a = np.arange(s * width)
    u_mid = (a + 0.5) / (s * width)
    t = u_mid * width - 0.5
    i0 = np.floor(t).astype(np.int64)
    fu = t - i0
    i0 %= width
    i1 = (i0 + 1) % width
    return u_mid, i0, i1, 1.0 - fu, fu


@njit(cache=True, error_model="numpy")
def _bilinear_irradiance(radiance, width, node_j, w0, w1, i0, i1, gu, fu, dphi, out):
    # out[b * sW + a, c]: every sub-cell's R^Delta (bilinear_value), row by row
    ncol = i0.shape[0]
    for b in range(node_j.shape[0]):
        for a in range(ncol):
            for c in range(3):
                out[b * ncol + a, c] = bilinear_value(radiance, width, node_j[b], c, w0[b], w1[b], i0[a], i1[a],
                                                      gu[a], fu[a], dphi)


class BilinearQuadrature(Quadrature):
    """The bilinear reading of a lat-long map with ``s`` x ``s`` sub-cells per node patch, held as the
    map itself and O(H + W) tables (CONV-BILINEAR, CONV-STREAM).

    Its points are the cells of ``grid`` = LatLong(s W, s (H - 1)), in that grid's order; the
    reference sums them in place, a tile of sub-cells at a time, each sub-cell's direction from the
    sub-row and sub-column tables (:func:`bilinear_rows`, :func:`bilinear_columns`) and its R^Delta
    from the pixels by ``environment.bilinear.bilinear_value``, so the reading costs no per-sub-cell array (issue 13,
    items 1 and 7: 25.8 GB at 16384 x 8192, 2 x 2). ``directions`` and ``irradiance`` (float64,
    48 bytes a sub-cell) are formed only if asked for, and refused first if they do not fit.
    """

    def __init__(self, env: EnvironmentMap, s: int):
        p = env.partition
        if not isinstance(p, LatLong):
            raise DomegaError(f"the bilinear reading is Mitsuba's lat-long model; {p.spec} has none, use --model box")
        if s < 2 or s % 2:
            raise DomegaError(f"--subdivisions must be even and >= 2 for the bilinear reading, got {s}")
        if p.height < 2:
            raise DomegaError("the bilinear reading needs a map at least 2 pixels high")
        object.__setattr__(self, "env", env)
        object.__setattr__(self, "subdivisions", int(s))
        object.__setattr__(self, "model", "bilinear")
        object.__setattr__(self, "source", p.spec)

    def __repr__(self) -> str:
        return f"BilinearQuadrature({self.source}, subdivisions={self.subdivisions})"

    @property
    def grid(self) -> LatLong:
        """The lat-long grid whose cells are the sub-cells (same centres, same solid angles)."""
        p = self.env.partition
        return LatLong(self.subdivisions * p.width, self.subdivisions * (p.height - 1))

    @property
    def size(self) -> int:
        return self.grid.size

    def tables(self):
        """(rows, columns, dphi): :func:`bilinear_rows`, :func:`bilinear_columns` and 2 pi / (s W)."""
        p, s = self.env.partition, self.subdivisions
        return bilinear_rows(p.height, s), bilinear_columns(p.width, s), 2.0 * np.pi / (s * p.width)

    @cached_property
    def directions(self) -> np.ndarray:
        _check_memory(self.env, "bilinear", self.subdivisions)
        (_, theta, _, _), (u_mid, *_), _ = self.tables()
        d = direction_from_angles(theta[:, None], (2.0 * np.pi * u_mid)[None, :])
        return np.ascontiguousarray(d.reshape(-1, 3) @ self.env.to_world.T)

    @cached_property
    def irradiance(self) -> np.ndarray:
        _check_memory(self.env, "bilinear", self.subdivisions)
        (j, _, w0, w1), (_, i0, i1, gu, fu), dphi = self.tables()
        out = np.empty((self.size, 3))
        radiance = np.ascontiguousarray(self.env.radiance)
        _bilinear_irradiance(radiance, np.int64(self.env.partition.width), j, w0, w1, i0, i1, gu, fu, dphi, out)
        return out

    @cached_property
    def power(self) -> np.ndarray:
        """Sum R^Delta, from the arrays if formed, else row by row without them (to rounding)."""
        if "irradiance" in self.__dict__:
            return self.irradiance.sum(axis=0)
        (j, _, w0, w1), (_, i0, i1, gu, fu), dphi = self.tables()
        return _bilinear_power(np.ascontiguousarray(self.env.radiance), np.int64(self.env.partition.width),
                               j, w0, w1, i0, i1, gu, fu, dphi)

    def as_arrays(self) -> Quadrature:
        """The same quadrature as a plain :class:`Quadrature` of arrays (which the reference sums in
        its k-d tiles)."""
        return Quadrature(self.directions, self.irradiance, self.model, self.source)


@njit(cache=True, error_model="numpy")
def _bilinear_power(radiance, width, node_j, w0, w1, i0, i1, gu, fu, dphi):
    # sum of every sub-cell's R^Delta: a float64 sum per sub-row, then the rows' sums
    total = np.zeros(3)
    row = np.zeros(3)
    for b in range(node_j.shape[0]):
        row[:] = 0.0
        for a in range(i0.shape[0]):
            for c in range(3):
                row[c] += bilinear_value(radiance, width, node_j[b], c, w0[b], w1[b], i0[a], i1[a], gu[a], fu[a], dphi)
        total += row
    return total


def _bilinear(env: EnvironmentMap, s: int) -> BilinearQuadrature:
    return BilinearQuadrature(env, s)
