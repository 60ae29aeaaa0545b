"""Multiple importance sampling of the reflection integral over the lighting and the BRDF.

Estimates the integral of the box reading of the map it is given (radiance R_k constant over
each cell, seed Eq. 7; under another reading, the reading's map of its points:
:func:`domega.environment.read`, so the bilinear reading is sampled through its sub-cells)
against F_r (seed Eq. 2) with one map sample (:mod:`domega.environment.sampling`) and one BRDF
sample (:mod:`domega.brdf.sampling`) per iteration, combined by the balance or the power
heuristic, optionally with MIS compensation of the map density; the mean of N iterations and its
standard error per point and channel. Signed maps are sampled from |R| with signed weights.

Two paths (CONV-MIS): on a lat-long map with lobes that have Numba samplers, a generated Numba
kernel (``templates/mis.py``, one per lobe structure, ``cache=True``) runs every point on its own
thread-independent SplitMix64 stream keyed by (seed, point), on every core; otherwise a NumPy
path with seeded streams per block of points, on one thread. Either way a point's result depends
on (seed, its index, N) only. The derivation, the heuristics' formulas and the stream layouts are
docs/conventions.md, CONV-MIS (the map strategy: CONV-MAPSAMPLING).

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
from numba import njit

from ..brdf import BRDF
from ..brdf import sampling
from ..environment import EnvironmentMap
from ..environment.sampling import MapSampler, row_cos_edges
from ..errors import DomegaError
from ..shading import ShadingPoints
from ..sphere.frame import from_local, tangent_frame, to_local
from .build import kernels
from .reference import Estimate

HEURISTICS = ("balance", "power")
#: shading points per random stream (a point's stream is keyed by its index // POINT_BLOCK)
POINT_BLOCK = 64
#: iterations drawn per step within a stream
ITER_BLOCK = 256


@dataclass(frozen=True, eq=False)
class MISEstimate(Estimate):
    """An :class:`Estimate` with the standard error (P, 3) of its Monte Carlo mean."""

    stderr: np.ndarray
    samples: int  # N, iterations per point
    seed: int  # the SeedSequence entropy: passing it as ``seed`` reproduces the estimate


# ---- the random streams of the Numba path (CONV-MIS) ----------------------------------------

_GAMMA = np.uint64(0x9E3779B97F4A7C15)  # SplitMix64's increment (the golden ratio in 64 bits)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 2.0 ** -53


@njit(inline="always", cache=True)
def _mix64(z):
    """SplitMix64's output function (Steele, Lea and Flood 2014; Stafford's variant 13)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(inline="always", cache=True)
def point_stream(key0, key1, s):
    """The starting state of shading point s's stream: a hash of (key0, key1, s)."""
    return _mix64(key0 ^ _mix64(np.uint64(s) * _GAMMA + key1))


@njit(inline="always", cache=True)
def uniform(state):
    """(next state, a uniform in [0, 1) with 53 random bits): one SplitMix64 step."""
    state = state + _GAMMA
    return state, (_mix64(state) >> _S11) * _TO_UNIT


@njit(inline="always", cache=True)
def uniform_ahead(state, n):
    """The uniform that the n-th call of :func:`uniform` from ``state`` returns, ``state`` unchanged
    (the stream is counter-based: its n-th state is state + n gamma). Lets a kernel start the
    memory reads of a later draw early without changing the numbers it draws."""
    return (_mix64(state + np.uint64(n) * _GAMMA) >> _S11) * _TO_UNIT


def stream_keys(entropy) -> tuple[np.uint64, np.uint64]:
    """The two 64-bit keys of every point's stream, from the estimate's SeedSequence entropy."""
    k = np.random.SeedSequence(entropy).generate_state(2, np.uint64)
    return np.uint64(k[0]), np.uint64(k[1])


_KERNELS: dict = {}


def _mis_kernels(brdf: BRDF, source: str):
    """The generated MIS module for ``brdf`` (its emitted source and mixture source), once per process.

    Keyed by the emitted source, not the lobe types: one lobe type emits different code for
    different options (GGX's Fresnel and Smith forms), and a key by type alone handed one BRDF the
    kernel of another (a biased MIS for ``ggx:f0=0.04`` after plain ``ggx`` had run)."""
    from .build import generate

    key = (brdf.source(), source)
    if key not in _KERNELS:
        _KERNELS[key] = generate(brdf, "mis", extra_sources=(source,))
    return _KERNELS[key]


def numba_path(env: EnvironmentMap, brdf: BRDF) -> str | None:
    """The Numba kernel's mixture source if it can run (a lat-long map, every lobe with a Numba
    sampler), else None (the NumPy path runs)."""
    if env.partition.kind != "latlong":
        return None
    return sampling.mixture_source(brdf)


# ---- the estimator ------------------------------------------------------------------------

def _map_sampler(env: EnvironmentMap, compensation: bool):
    """(MapSampler, its packed tables or None) of ``env``, built once per map while it lives.

    The map's arrays are read-only, so the tables (O(K), 10-20 ms at 512x256) stay valid; repeated
    estimates on one map (a renderer's frames, the bench's spp) pay for them once, as Mitsuba
    builds its emitter's tables once per scene. They are kept on the map itself (as the split
    sum keeps its bakes), so they go with it: a cache beside the map would keep every map alive,
    since a MapSampler holds its map."""
    per_env = env.__dict__.setdefault("_mis_samplers", {})
    key = bool(compensation)
    if key not in per_env:
        mapper = MapSampler.build(env, compensation)
        per_env[key] = (mapper, mapper.packed() if env.partition.kind == "latlong" else None)
    return per_env[key]


def _rng(entropy: int, block: int) -> np.random.Generator:
    """The stream of one block of points: the block-th child of SeedSequence(entropy)."""
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(block,)))


def mis_estimate(env: EnvironmentMap, brdf: BRDF, points: ShadingPoints, samples: int, seed: int | None = 0,
                 heuristic: str = "balance", compensation: bool = False) -> MISEstimate:
    """MIS estimate of the reflection integral at ``points`` with N = ``samples`` iterations.

    Each iteration draws one map and one BRDF sample per point (CONV-MIS). Returns a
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
    mapper, packed = _map_sampler(env, compensation)
    params = brdf.params()
    lobe_c = sampling.mixture_weights(brdf)
    mean = np.zeros((points.size, 3))
    m2 = np.zeros((points.size, 3))
    source = numba_path(env, brdf)
    if source is not None:
        # The Numba kernel: every point on its own stream, one thread per point (CONV-MIS).
        slots, cells = packed
        key0, key1 = stream_keys(entropy)
        part = env.partition
        _mis_kernels(brdf, source).mis_latlong(
            params, sampling.mixture_array(lobe_c), np.ascontiguousarray(points.normals, dtype=np.float64),
            np.ascontiguousarray(points.view, dtype=np.float64), np.ascontiguousarray(env.to_world),
            part.width, part.height, row_cos_edges(part.height), slots, cells, key0, key1, samples, power,
            mean, m2)
    else:
        # The NumPy path's BRDF kernel runs on one thread: each call is short (one block of pairs),
        # and opening a parallel region per call costs more than it saves, badly so on a loaded
        # machine. Numba's thread count is per thread, so a worker of our own runs with 1 and the
        # caller's is left as it was. Its values do not depend on the thread count.
        k = kernels(brdf)
        _serial(_accumulate, env, brdf, points, samples, entropy, power, mapper, k, params, lobe_c, mean, m2)
    with np.errstate(invalid="ignore", divide="ignore"):
        stderr = np.sqrt(m2 / (samples - 1)) / np.sqrt(samples) if samples > 1 else np.full_like(mean, np.nan)
    return MISEstimate(mean, name, "box", brdf.spec, time.perf_counter() - t0, points.size * samples * 2,
                       stderr, samples, entropy)


def _serial(fn, *args) -> None:
    """``fn(*args)`` with this thread's Numba parallel regions on one thread, the count restored after.

    Each BRDF kernel call is too short for a parallel region to pay off. ``numba.set_num_threads``
    is a per-thread setting, so other threads never see the change, and the caller's count is
    restored however ``fn`` ends (an exception or Ctrl-C included).
    """
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        fn(*args)
    finally:
        numba.set_num_threads(old)


def _accumulate(env, brdf, points, samples, entropy, power, mapper, k, params, lobe_c, mean, m2) -> None:
    """Running mean and sum of squared deviations (P, 3) of the per-iteration MIS values."""
    radiance = env.radiance
    for block, start in enumerate(range(0, points.size, POINT_BLOCK)):
        sl = slice(start, min(points.size, start + POINT_BLOCK))
        rng = _rng(entropy, block)
        n = points.normals[sl]
        w_o = points.view[sl]
        t, b = tangent_frame(n)
        wo_local = to_local(w_o, t, b, n)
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
            x_brdf = from_local(xl_brdf, t_p[:, None, :], b_p[:, None, :], n_p[:, None, :])
            rows = n.shape[0]
            values = np.zeros((rows, m, 3))
            x_map = x_map[:rows]
            xl_map = to_local(x_map, t[:, None, :], b[:, None, :], n[:, None, :])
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


__all__ = ["HEURISTICS", "MISEstimate", "mis_estimate"]
