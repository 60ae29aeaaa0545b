"""Multiple importance sampling of the reflection integral over the lighting and the BRDF.

The seed's abstract suggests "a possible framework for multiple importance sampling on both
lighting and brdf"; this module is that estimator. It estimates the integral of the box reading
(radiance R_k constant over each cell omega_k, seed Eq. 7) against F_r (cosine folded in, seed
Eq. 2):

    I(x, w_o, n) = int_S2 L(w) F_r(w_o, w, n) dw,   L(w) = R_k for w in omega_k.

Note that this is the integral the cell-centre sum ``reference(quadrature(env))`` approximates
by one point per cell; it is the limit of ``quadrature(env, 'box', subdivisions=s)`` as s grows.

Two strategies, one sample of each per iteration (Veach 1997, Sec. 9.2, the one-sample-per-
technique multi-sample model with n_1 = n_2 = 1):

* map: a cell k with probability p_k (a CDF over cells), then a direction uniform in the cell,
  so pdf_sa(w) = p_k / Delta omega_k (the Delta omega Jacobian, seed Eq. 6). p_k is proportional
  to the luminance of R^Delta_k = R_k Delta omega_k (seed Eq. 12), negative cells clamped to 0.
  Uniform sampling within a cell is exact: in closed form on a lat-long partition (phi uniform,
  cos theta uniform over the cell), and by rejection from a bounding spherical cap of the cell,
  keeping the points that ``locate`` puts in the cell, on any other partition.
* BRDF: the lobe mixture of :mod:`domega.brdf.sampling` in the local frame of n (GGX visible
  normals, cosine for Lambert, the cos^n lobes of Phong and Blinn-Phong).

Iteration j combines the two samples X_m, X_b with the balance or the power (beta = 2)
heuristic, f = L F_r:

    balance:  F_j = f(X_m) / (p_m(X_m) + p_b(X_m)) + f(X_b) / (p_m(X_b) + p_b(X_b))
    power:    F_j = f(X_m) p_m / (p_m^2 + p_b^2) |_{X_m} + f(X_b) p_b / (p_m^2 + p_b^2) |_{X_b}

and the estimate is the mean of N iterations, with stderr = std(F_j) / sqrt(N) per point and
channel. Because the BRDF mixture's density is positive wherever F_r is, the estimator stays
unbiased where the map density is zero (negative or black cells, the compensated map).

MIS compensation (Karlik et al. 2019): the map density is flattened to
p_k proportional to max(0, lum R_k - mean) Delta omega_k, the mean being the solid-angle mean of
the clamped luminance radiance, so that the map strategy spends no samples where the BRDF
strategy already does well; when nothing is left above the mean (a constant map) it falls back
to the uniform density p_k = Delta omega_k / 4 pi.

Random numbers come from one stream per block of ``POINT_BLOCK`` consecutive shading points,
``np.random.default_rng(SeedSequence(seed, spawn_key=(block,)))``, drawn ``ITER_BLOCK``
iterations at a time and always for a full block of points (a short last block is padded), so
a point's result depends on (seed, its index, N) only: not on the number of points, on how
they are batched, or on the thread count.

References: E. Veach and L. Guibas 1995, "Optimally Combining Sampling Techniques for Monte
Carlo Rendering", SIGGRAPH, doi:10.1145/218380.218498; E. Veach 1997, PhD thesis, Stanford,
Ch. 9; O. Karlik, M. Sik, P. Vevoda, T. Skrivan and J. Krivanek 2019, "MIS Compensation:
Optimizing Sampling Techniques in Multiple Importance Sampling", ACM TOG 38(6) (SIGGRAPH Asia),
doi:10.1145/3355089.3356565; E. Heitz 2018, JCGT 7(4) (GGX visible normals).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np

from ..brdf import BRDF
from ..brdf import sampling
from ..environment import EnvironmentMap
from ..errors import DomegaError
from ..shading import ShadingPoints
from ..sphere import LatLong
from .build import kernels
from .reference import Estimate

HEURISTICS = ("balance", "power")
#: shading points per random stream (a point's stream is keyed by its index // POINT_BLOCK)
POINT_BLOCK = 64
#: iterations drawn per step within a stream
ITER_BLOCK = 256
#: bounding caps of cells: relative and absolute margin on the largest angle to the boundary
CAP_MARGIN = (0.05, 1e-6)
#: rejection rounds before declaring a cell's cap wrong (acceptance is >= 50% on sane cells)
MAX_REJECTION_ROUNDS = 200


@dataclass(frozen=True, eq=False)
class MISEstimate(Estimate):
    """An :class:`Estimate` with the standard error (P, 3) of its Monte Carlo mean."""

    stderr: np.ndarray
    samples: int  # N, iterations per point
    seed: int  # the SeedSequence entropy: passing it as ``seed`` reproduces the estimate


# ---- the map strategy ---------------------------------------------------------------------

def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def cell_probabilities(env: EnvironmentMap, compensation: bool = False) -> np.ndarray:
    """p_k (K,) of the map strategy, summing to 1 (module docstring)."""
    solid = env.partition.solid_angles
    lum = np.maximum(0.0, env.luminance)  # negative cells: no samples, the BRDF strategy covers them
    if compensation:
        mean = float(lum @ solid) / (4.0 * np.pi)  # solid-angle mean of the luminance radiance
        w = np.maximum(0.0, lum - mean) * solid  # Karlik et al. 2019: flatten by the mean
    else:
        w = lum * solid  # luminance of R^Delta (seed Eq. 12)
    total = w.sum()
    if not total > 0.0:
        w, total = solid, solid.sum()  # nothing above zero: uniform in solid angle
    return w / total


class _Caps:
    """Bounding spherical caps (axis, cos of half-angle) of cells, computed on first use."""

    def __init__(self, partition):
        self.partition = partition
        self.axis = np.zeros((partition.size, 3))
        self.cos = np.full(partition.size, np.nan)

    def get(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        missing = np.unique(cells[np.isnan(self.cos[cells])])
        for k in missing:
            c = self.partition.directions_of(np.array([k]))[0]
            edge = self.partition.boundary(int(k))
            # The farthest point of a cell from its centre lies on its boundary.
            angle = np.arccos(np.clip(edge @ c, -1.0, 1.0)).max()
            angle = min(np.pi, angle * (1.0 + CAP_MARGIN[0]) + CAP_MARGIN[1])
            self.axis[k], self.cos[k] = c, np.cos(angle)
        return self.axis[cells], self.cos[cells]


def _uniform_latlong(partition: LatLong, cells, rng, caps=None):
    """Uniform directions in lat-long cells (map frame): phi and cos theta uniform over the cell."""
    u = rng.random((2,) + cells.shape)
    j, i = np.divmod(cells, partition.width)
    phi = (i + u[0]) * (2.0 * np.pi / partition.width)
    c0 = np.cos(j * (np.pi / partition.height))
    c1 = np.cos((j + 1) * (np.pi / partition.height))
    cos = c0 + u[1] * (c1 - c0)
    sin = np.sqrt(np.maximum(0.0, (1.0 - cos) * (1.0 + cos)))
    # direction_from_angles (CONV-LATLONG) written with cos theta, skipping the arccos
    return np.stack([sin * np.sin(phi), cos, -sin * np.cos(phi)], axis=-1)


def _uniform_rejection(partition, cells, rng, caps: _Caps):
    """Uniform directions in arbitrary cells (map frame): uniform in the cell's bounding cap,
    kept where ``locate`` returns the cell. A uniform density restricted to a subset is uniform."""
    flat = cells.ravel()
    out = np.empty((flat.size, 3))
    todo = np.arange(flat.size)
    for _ in range(MAX_REJECTION_ROUNDS):
        if todo.size == 0:
            return out.reshape(cells.shape + (3,))
        axis, cmax = caps.get(flat[todo])
        u = rng.random((2, todo.size))
        cos = 1.0 - u[0] * (1.0 - cmax)  # uniform in the cap's solid angle
        d = sampling.around(axis, cos, 2.0 * np.pi * u[1])
        ok = partition.locate(d) == flat[todo]
        out[todo[ok]] = d[ok]
        todo = todo[~ok]
    raise AssertionError(f"rejection sampling in cells of {partition.spec} did not finish; a bounding cap is wrong")


_WITHIN_CELL = {LatLong: _uniform_latlong}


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
        object.__setattr__(self, "_caps", _Caps(self.env.partition))
        object.__setattr__(self, "_pdf_per_sr", _frozen(self.cell_pdf / self.env.partition.solid_angles))

    def sample_cells(self, u: np.ndarray) -> np.ndarray:
        """Cells drawn by inverting the CDF at uniforms u."""
        k = np.searchsorted(self.cdf, u, side="right")
        return np.minimum(k, self.cdf.size - 1)

    def sample(self, rng: np.random.Generator, shape) -> np.ndarray:
        """World directions (*shape, 3) with density ``pdf_sa``."""
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        cells = self.sample_cells(rng.random(shape))
        within = _WITHIN_CELL.get(type(self.env.partition), _uniform_rejection)
        d = within(self.env.partition, cells, rng, self._caps)
        return d @ self.env.to_world.T

    def pdf_sa_cells(self, cells: np.ndarray) -> np.ndarray:
        """Density per steradian p_k / Delta omega_k inside cells k."""
        return self._pdf_per_sr[cells]

    def pdf_sa(self, world_directions: np.ndarray) -> np.ndarray:
        """Density per steradian of ``sample`` at world directions."""
        return self.pdf_sa_cells(self.env.locate(world_directions))


# ---- the estimator ------------------------------------------------------------------------

def _rng(entropy: int, block: int) -> np.random.Generator:
    """The stream of one block of points: the block-th child of SeedSequence(entropy)."""
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(block,)))


def mis_estimate(env: EnvironmentMap, brdf: BRDF, points: ShadingPoints, samples: int, seed: int | None = 0,
                 heuristic: str = "balance", compensation: bool = False) -> MISEstimate:
    """MIS estimate of the reflection integral at ``points`` with N = ``samples`` iterations.

    Each iteration draws one map and one BRDF sample per point (module docstring). Returns a
    :class:`MISEstimate` named ``mis-<heuristic>`` (``-compensated`` appended with MIS
    compensation) with the mean radiance (P, 3) and its standard error (P, 3); the standard
    error is NaN when N = 1. ``seed=None`` draws fresh entropy, recorded in the result's ``seed``.
    """
    if heuristic not in HEURISTICS:
        raise DomegaError(f"unknown MIS heuristic {heuristic!r}; use one of {', '.join(HEURISTICS)}")
    if not isinstance(samples, (int, np.integer)) or isinstance(samples, bool) or samples < 1:
        raise DomegaError(f"--samples must be a positive integer, got {samples!r}")
    if seed is not None and (not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0):
        raise DomegaError(f"--seed must be a non-negative integer or None, got {seed!r}")
    name = f"mis-{heuristic}" + ("-compensated" if compensation else "")
    brdf.require("sampling", name)
    samples = int(samples)
    power = heuristic == "power"
    entropy = np.random.SeedSequence(seed).entropy  # seed None: fresh entropy, kept in the result
    t0 = time.perf_counter()
    mapper = MapSampler.build(env, compensation)
    k = kernels(brdf)
    params = brdf.params()
    lobe_c = sampling.mixture_weights(brdf)
    mean = np.zeros((points.size, 3))
    m2 = np.zeros((points.size, 3))
    # The BRDF kernel runs on the calling thread: each call is short (one block of pairs), and
    # opening a parallel region per call costs more than it saves, badly so on a loaded machine.
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        _accumulate(env, brdf, points, samples, entropy, power, mapper, k, params, lobe_c, mean, m2)
    finally:
        numba.set_num_threads(threads)
    with np.errstate(invalid="ignore", divide="ignore"):
        stderr = np.sqrt(m2 / (samples - 1)) / np.sqrt(samples) if samples > 1 else np.full_like(mean, np.nan)
    return MISEstimate(mean, name, "box", brdf.spec, time.perf_counter() - t0, points.size * samples * 2,
                       stderr, samples, entropy)


def _accumulate(env, brdf, points, samples, entropy, power, mapper, k, params, lobe_c, mean, m2) -> None:
    """Running mean and sum of squared deviations (P, 3) of the per-iteration MIS values."""
    radiance = env.radiance
    for block, start in enumerate(range(0, points.size, POINT_BLOCK)):
        sl = slice(start, min(points.size, start + POINT_BLOCK))
        rng = _rng(entropy, block)
        n = points.normals[sl]
        w_o = points.view[sl]
        t, b = sampling.local_frame(n)
        wo_local = sampling.to_local(w_o, t, b, n)
        active = wo_local[:, 2] > 0.0  # F_r vanishes for w_o below the horizon
        wo_local[~active] = (0.0, 0.0, 1.0)  # keep the samplers finite there; values are zeroed
        # Pad to a full block so the stream does not depend on how many points share it.
        pad = POINT_BLOCK - n.shape[0]
        n_p, wo_p, t_p, b_p, wol_p = (np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]) if pad else a
                                      for a in (n, w_o, t, b, wo_local))
        count = 0
        for it in range(0, samples, ITER_BLOCK):
            m = min(ITER_BLOCK, samples - it)
            shape = (POINT_BLOCK, m)
            # Draw both strategies' directions for the full block of points, keep the real rows.
            x_map = mapper.sample(rng, shape)
            u = rng.random((3,) + shape)
            xl_brdf = sampling.sample_brdf(brdf, wol_p[:, None, :], u[0], u[1], u[2], lobe_c)
            x_brdf = sampling.from_local(xl_brdf, t_p[:, None, :], b_p[:, None, :], n_p[:, None, :])
            rows = n.shape[0]
            values = np.zeros((rows, m, 3))
            x_map = x_map[:rows]
            xl_map = sampling.to_local(x_map, t[:, None, :], b[:, None, :], n[:, None, :])
            for x, x_local, own_is_map in ((x_map, xl_map, True), (x_brdf[:rows], xl_brdf[:rows], False)):
                cells = env.locate(x)
                p_map = mapper.pdf_sa_cells(cells)
                p_brdf = sampling.pdf_sa_brdf(brdf, wo_local[:, None, :], x_local, lobe_c)
                f = radiance[cells] * _brdf_values(k, params, x_local, wo_local)  # integrand L F_r
                own = p_map if own_is_map else p_brdf
                # MIS weight over the own density: balance 1/(p_m + p_b), power p_s/(p_m^2 + p_b^2).
                den = p_map * p_map + p_brdf * p_brdf if power else p_map + p_brdf
                num = own if power else 1.0
                with np.errstate(divide="ignore", invalid="ignore"):
                    wgt = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), 0.0)
                values += f * wgt[..., None]
            values[~active] = 0.0
            # Merge this step's mean and squared deviations (Chan et al.), fixed order.
            bm = values.mean(axis=1)
            bm2 = ((values - bm[:, None, :]) ** 2).sum(axis=1)
            delta = bm - mean[sl]
            tot = count + m
            mean[sl] += delta * (m / tot)
            m2[sl] += bm2 + delta * delta * (count * m / tot)
            count = tot


def _brdf_values(k, params, x_local: np.ndarray, wo_local: np.ndarray) -> np.ndarray:
    """F_r (..., 3) from the compiled kernel, for local directions x and w_o (n = +z)."""
    shape = x_local.shape[:-1]
    ci = np.ascontiguousarray(x_local[..., 2]).ravel()
    co = np.ascontiguousarray(np.broadcast_to(wo_local[:, None, 2], shape)).ravel()
    cio = np.ascontiguousarray(np.einsum("...k,...k->...", x_local, wo_local[:, None, :])).ravel()
    out = np.zeros((ci.size, 3))
    k.evaluate(params, ci, co, cio, out)
    return out.reshape(shape + (3,))


__all__ = ["HEURISTICS", "MISEstimate", "MapSampler", "cell_probabilities", "mis_estimate"]
