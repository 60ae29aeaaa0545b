"""Sampling directions from an environment map: a cell by its probability, then uniform inside it.

The map strategy of :mod:`domega.estimator.mis` (docs/conventions.md, CONV-MAPSAMPLING): a cell
k with probability p_k, then a direction uniform in solid angle inside the cell
(``Partition.sample_in_cells``), so the density per steradian is pdf_sa(w) = p_k / Delta omega_k
(the Delta omega Jacobian, seed Eq. 6). p_k is proportional to the luminance of
|R^Delta_k| = |R_k| Delta omega_k (seed Eq. 12; the absolute value per channel, so a signed map
is sampled where it is large either way and the estimator's signed weights f / pdf stay
bounded); with MIS compensation (Karlik et al. 2019) the solid-angle mean of that luminance is
subtracted first.

Two ways to draw, one density: ``MapSampler.sample`` inverts the CDF over cells with NumPy's
generators (any partition; the NumPy path of the estimator), and the Numba kernel of
:mod:`domega.estimator.mis` draws a cell from the Walker/Vose alias table of the same p_k
(``MapSampler.alias``, O(1) per draw) and a point inside a lat-long cell in closed form
(:func:`latlong_point`), and finds the cell of any direction with :func:`latlong_cell`, the
inline twin of ``LatLong.locate`` for jitted callers (:func:`latlong_cell_fast`: the same cell,
without libm's atan2 and acos). :func:`alias_prefetch` starts the memory reads of a later draw.

References: Ben-Artzi 2005 (the seed), Eqs. 6, 12; O. Karlik, M. Sik, P. Vevoda, T. Skrivan and
J. Krivanek 2019, "MIS Compensation: Optimizing Sampling Techniques in Multiple Importance
Sampling", ACM TOG 38(6), doi:10.1145/3355089.3356565.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from numba import njit

from ..intrinsics import prefetch
from .envmap import LUMINANCE_WEIGHTS, EnvironmentMap


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def cell_probabilities(env: EnvironmentMap, compensation: bool = False) -> np.ndarray:
    """p_k (K,) of the map strategy, summing to 1 (CONV-MAPSAMPLING)."""
    solid = env.partition.solid_angles
    # |R| per channel: a signed map is sampled from its magnitude, its sign kept in the weights
    lum = np.abs(env.radiance) @ LUMINANCE_WEIGHTS
    if compensation:
        mean = float(lum @ solid) / (4.0 * np.pi)  # solid-angle mean of the luminance radiance
        w = np.maximum(0.0, lum - mean) * solid  # Karlik et al. 2019: flatten by the mean
    else:
        w = lum * solid  # luminance of R^Delta (seed Eq. 12)
    total = w.sum()
    if not total > 0.0:
        w, total = solid, solid.sum()  # nothing above zero: uniform in solid angle
    return w / total


@dataclass(frozen=True, eq=False)
class MapSampler:
    """Piecewise-constant sampling of a map: a cell by p_k, then uniform within it."""

    env: EnvironmentMap
    cell_pdf: np.ndarray  # p_k (K,)
    cdf: np.ndarray  # cumulative p_k (K,), last entry 1
    compensated: bool

    @classmethod
    def build(cls, env: EnvironmentMap, compensation: bool = False) -> "MapSampler":
        p = cell_probabilities(env, compensation)
        cdf = np.cumsum(p)
        cdf /= cdf[-1]
        return cls(env, _frozen(p), _frozen(cdf), bool(compensation))

    def __post_init__(self):
        object.__setattr__(self, "_pdf_per_sr", _frozen(self.cell_pdf / self.env.partition.solid_angles))

    def sample_cells(self, u: np.ndarray) -> np.ndarray:
        """Cells drawn by inverting the CDF at uniforms u."""
        k = np.searchsorted(self.cdf, u, side="right")
        return np.minimum(k, self.cdf.size - 1)

    def sample(self, rng: np.random.Generator, shape) -> np.ndarray:
        """World directions (*shape, 3) with density ``pdf_sa``.

        Draws ``shape`` uniforms for the cells, then what ``Partition.sample_in_cells`` draws.
        """
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        cells = self.sample_cells(rng.random(shape))
        d = self.env.partition.sample_in_cells(cells, rng)
        return d @ self.env.to_world.T

    @property
    def alias(self) -> tuple[np.ndarray, np.ndarray]:
        """The Walker/Vose alias table (prob (K,), alias (K,)) of p_k, built once (:func:`alias_table`)."""
        table = self.__dict__.get("_alias")
        if table is None:
            table = alias_table(self.cell_pdf)
            object.__setattr__(self, "_alias", table)
        return table

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(slots (K, 2) = (prob, alias), cells (K, 4) = (p_k / Delta omega_k, R_k rgb)): the
        alias table and the per-cell values of the Numba kernel, one row per draw."""
        prob, alias = self.alias
        slots = np.stack([prob, alias.astype(np.float64)], axis=1)
        cells = np.concatenate([self._pdf_per_sr[:, None], self.env.radiance], axis=1)
        return slots, np.ascontiguousarray(cells)

    @property
    def pdf_per_sr(self) -> np.ndarray:
        """p_k / Delta omega_k (K,)."""
        return self._pdf_per_sr

    def pdf_sa_cells(self, cells: np.ndarray) -> np.ndarray:
        """Density per steradian p_k / Delta omega_k inside cells k."""
        return self._pdf_per_sr[cells]

    def pdf_sa(self, world_directions: np.ndarray) -> np.ndarray:
        """Density per steradian of ``sample`` at world directions."""
        return self.pdf_sa_cells(self.env.locate(world_directions))


# ---- the jitted draws ---------------------------------------------------------------------------

@njit(cache=True)
def alias_table(p: np.ndarray):
    """Vose's alias table of probabilities p (K,) summing to 1: (prob (K,), alias (K,) int64).

    Cell i = floor(u0 K) is kept if u1 < prob[i], else alias[i] is taken: P(k) = p_k (to
    rounding). A cell with p_k = 0 is never kept (prob 0) and is nobody's alias. O(K), fixed order.
    """
    n = p.shape[0]
    q = p * n
    prob = np.ones(n)
    alias = np.arange(n)
    small = np.empty(n, np.int64)
    large = np.empty(n, np.int64)
    ns = 0
    nl = 0
    for i in range(n):
        if q[i] < 1.0:
            small[ns] = i
            ns += 1
        else:
            large[nl] = i
            nl += 1
    while ns > 0 and nl > 0:
        ns -= 1
        sm = small[ns]
        lg = large[nl - 1]
        prob[sm] = q[sm]
        alias[sm] = lg
        q[lg] = (q[lg] + q[sm]) - 1.0
        if q[lg] < 1.0:
            nl -= 1
            small[ns] = lg
            ns += 1
    # What is left holds q = 1 up to rounding: kept with probability 1 (prob, alias preset).
    return prob, alias


@njit(inline="always", cache=True)
def alias_draw(slots, u0, u1):
    """The cell drawn by uniforms u0, u1 in [0, 1) from an alias table packed as ``slots`` (K, 2)
    = (prob, alias) (:meth:`MapSampler.packed`)."""
    n = slots.shape[0]
    i = min(int(u0 * n), n - 1)
    return i if u1 < slots[i, 0] else int(slots[i, 1])


@njit(inline="always", cache=True)
def alias_prefetch(slots, cells, u0):
    """Start loading the rows that :func:`alias_draw` with this ``u0`` reads: its slot, and the
    slot's own cell in ``cells`` (:meth:`MapSampler.packed`). The slot is a uniformly random row
    of a table larger than the L2 cache at 512x256 and up, so a draw that waits for it stalls on
    memory (a quarter of the MIS kernel's time at 512x256, measured); a caller that knows the next
    draw's ``u0`` (a counter-based stream) issues this one iteration early. The alias's own cell is
    not fetched: it is one of the few heavy cells, already in cache."""
    n = slots.shape[0]
    i = min(int(u0 * n), n - 1)
    prefetch(slots, i, 0)
    prefetch(cells, i, 0)


@njit(inline="always", cache=True)
def latlong_point(k, width, cos_edges, u_phi, u_cos):
    """A point uniform in solid angle in lat-long cell k, in the map's frame (CONV-MAPSAMPLING):
    phi and cos(theta) uniform over the cell's ranges (``LatLong.cell_angles``), then
    CONV-FRAME's direction with sin(theta) = sqrt((1 - cos)(1 + cos)). ``cos_edges`` (H + 1,)
    holds cos(j pi / H) (:func:`row_cos_edges`)."""
    phi = latlong_azimuth(k, width, u_phi) * (2.0 * math.pi)
    return latlong_point_at(k, width, cos_edges, math.cos(phi), math.sin(phi), u_cos)


@njit(inline="always", cache=True)
def latlong_azimuth(k, width, u_phi):
    """phi / (2 pi) of :func:`latlong_point` (in turns, in [0, 1]): (i + u_phi) / W, i the cell's column.
    A kernel with a cheaper sine and cosine of turns (the MIS kernel) takes them itself and calls
    :func:`latlong_point_at`."""
    j = k // width
    i = k - j * width
    return (i + u_phi) / width


@njit(inline="always", cache=True)
def latlong_point_at(k, width, cos_edges, cos_phi, sin_phi, u_cos):
    """:func:`latlong_point` given cos and sin of its azimuth (:func:`latlong_azimuth`)."""
    j = k // width
    c0 = cos_edges[j]
    cos = c0 + u_cos * (cos_edges[j + 1] - c0)
    sin = math.sqrt(max(0.0, (1.0 - cos) * (1.0 + cos)))
    return sin * sin_phi, cos, -sin * cos_phi


def row_cos_edges(height: int) -> np.ndarray:
    """cos(j pi / H) for j = 0 .. H, as ``LatLong.cell_angles`` computes them."""
    j = np.arange(height + 1)
    return np.cos(j * (np.pi / height))


@njit(inline="always", cache=True)
def latlong_cell(x, y, z, width, height):
    """The lat-long cell of direction (x, y, z) in the map's frame: ``LatLong.locate``
    (u = atan2(x, -z) / 2 pi wrapped to [0, 1), v = acos(y / |d|) / pi, CONV-LATLONG)."""
    r = math.sqrt(x * x + y * y + z * z)
    c = min(1.0, max(-1.0, y / r))
    phi = math.atan2(x, -z)
    if phi < 0.0:
        phi += 2.0 * math.pi
    u = phi / (2.0 * math.pi)
    if u >= 1.0:
        u = 0.0
    v = math.acos(c) / math.pi
    i = min(int(u * width), width - 1)
    j = min(int(v * height), height - 1)
    return j * width + i


#: odd minimax-like polynomial of atan on |t| <= tan(pi/8): atan(t) = t P(t^2), max error 8.1e-12
#: (least squares on Chebyshev nodes, checked on 400001 points)
_ATAN_C = (0.9999999999791278, -0.3333333212787664, 0.19999885898491845, -0.14281639254432363,
           0.11041054100946163, -0.08459108840606105, 0.04712996608521945)
_TAN_PI_8 = 0.41421356237309503
#: a fast cell is trusted where its angle is this far (radians) from a cell edge; 1000x the
#: polynomial's error, and far above the rounding of a few dozen float64 operations
_CELL_MARGIN = 1e-8


@njit(inline="always", cache=True)
def _atan2_approx(y, x):
    """atan2(y, x) in [-pi, pi] to about 1e-11 (``_ATAN_C``), no libm call: |y|/|x| or its inverse
    to [0, 1], then tan(pi/8) split; every branch a select. 0 where x = y = 0 (as atan2)."""
    ax, ay = abs(x), abs(y)
    m = max(ax, ay)
    t = min(ax, ay) / m if m > 0.0 else 0.0
    big = t > _TAN_PI_8
    r = (t - 1.0) / (t + 1.0) if big else t
    r2 = r * r
    c = _ATAN_C
    a = r * (c[0] + r2 * (c[1] + r2 * (c[2] + r2 * (c[3] + r2 * (c[4] + r2 * (c[5] + r2 * c[6]))))))
    if big:
        a += 0.25 * math.pi
    if ay > ax:
        a = 0.5 * math.pi - a
    if x < 0.0:
        a = math.pi - a
    return -a if y < 0.0 else a


@njit(inline="always", cache=True)
def latlong_cell_fast(x, y, z, width, height):
    """:func:`latlong_cell`, the same cell for every direction, at a fraction of its cost.

    Both angles by :func:`_atan2_approx` (azimuth atan2(x, -z), polar atan2(sqrt(x^2 + z^2), y),
    which is acos(y / |d|)); where either lands within ``_CELL_MARGIN`` radians of a cell edge,
    or is not finite, the exact :func:`latlong_cell` decides (about 3e-6 of the directions on a
    512x256 map, 1e-4 at 16384x8192). Elsewhere the approximation's error (1e-11) cannot move the
    floor, so the cell is latlong_cell's."""
    phi = _atan2_approx(x, -z)
    if phi < 0.0:
        phi += 2.0 * math.pi
    theta = _atan2_approx(math.sqrt(x * x + z * z), y)
    u = phi * (width / (2.0 * math.pi))
    v = theta * (height / math.pi)
    i = int(u) if u >= 0.0 else -1  # NaN and negatives go to the exact path below
    j = int(v) if v >= 0.0 else -1
    mu = _CELL_MARGIN * (width / (2.0 * math.pi))
    mv = _CELL_MARGIN * (height / math.pi)
    if (i >= 0 and j >= 0 and i < width and j < height and u - i >= mu and i + 1 - u >= mu
            and v - j >= mv and j + 1 - v >= mv):
        return j * width + i
    return latlong_cell(x, y, z, width, height)


__all__ = ["MapSampler", "alias_draw", "alias_prefetch", "alias_table", "cell_probabilities", "latlong_azimuth",
           "latlong_cell", "latlong_cell_fast", "latlong_point", "latlong_point_at", "row_cos_edges"]
