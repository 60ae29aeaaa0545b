"""BRDF-based aggregation in a local frame (seed Sec. 4, second paragraph).

"An alternative would be to use a local frame-of-reference and a global view-direction. In that
case, there is a global brdf that is shared among all the surfaces, and the same approximations
can be made by aggregating directions based on the brdf, instead of the lighting."

Here the selection is built from the BRDF, once, and shared by every shading point:

1. In the local frame (n = +Y), for the view elevation theta_o of each of ``bins`` bins in
   cos(theta_o), F_r is tabulated on a lat-long grid of the local sphere and the grid is split
   into L regions of (nearly) equal BRDF mass by median cut on the mass F_r Delta omega
   (:func:`domega.selection.regions.split_regions`): S_brdf, K_local x L.
2. Each region keeps its BRDF mass M_l = sum F_r Delta omega (RGB) and m directions drawn by
   stratified sampling of the mass inside it (an importance sample of the BRDF restricted to
   the region), and the solid angle Omega_l / m each of them stands for.
3. Per shading point, the regions of its theta_o bin are turned into the world (local +Y to n,
   local -Z to the tangent direction of w_o: isotropy makes the azimuth free), and the lighting
   is aggregated into them: each direction reads a power-conserving box pyramid of the map
   (lat-long, sums of R^Delta over 2^j x 2^j blocks) at the level whose cells are closest to
   Omega_l / m. Then I = sum_l M_l mean_j L_pyr(omega_lj), the reduced product of Eq. 13 with
   the selection taken from the BRDF.

The cost per point is L m lookups, independent of K. Errors come from the theta_o binning, the
m-sample estimate of each region's lighting and the pyramid's box footprints; on maps whose
power sits in a sun or lamps the lookups miss or smear it (measured in docs/RESULTS.md).

``exact=True`` aggregates the lighting exactly instead: every cell of the map is located in the
point's local grid and its R^Delta summed into its BRDF region, Rbar_l = (R^Delta S_brdf)_l, and
I = sum_l Rbar_l M_l / Omega_l (the solid-angle pseudo-inverse as the BRDF filter). That is the
seed's construction itself, at O(K) per point: it isolates the error of choosing the selection
from the BRDF.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap
from ..environment.resample import resample
from ..errors import DomegaError
from ..sphere import LatLong
from .reference import Estimate, evaluate_brdf


@dataclass(frozen=True)
class BRDFRegions:
    """The BRDF selection for one view elevation, in the local frame (n = +Y, w_o towards -Z)."""

    cos_o: float
    mass: np.ndarray  # (L, 3) sum F_r dw per region
    directions: np.ndarray  # (L, m, 3) local sample directions
    footprint: np.ndarray  # (L,) solid angle per sample, Omega_l / m
    labels: np.ndarray  # (K_local,) region of each local grid cell: S_brdf
    omega: np.ndarray  # (L,) solid angle of each region
    grid: LatLong  # the local grid


def brdf_regions(brdf, cos_o: float, count: int, samples: int, res: int = 64, seed: int = 0) -> BRDFRegions:
    """L equal-BRDF-mass regions of the local sphere for view elevation acos(cos_o)."""
    from ..selection.regions import split_regions

    part = LatLong(2 * res, res)
    sin_o = np.sqrt(max(0.0, 1.0 - cos_o * cos_o))
    w_o = np.array([0.0, cos_o, -sin_o])
    f = evaluate_brdf(brdf, w_o[None, :], part.directions, np.array([[0.0, 1.0, 0.0]]))
    f = np.maximum(f, 0.0)
    table = EnvironmentMap(part, f)  # "irradiance" = F_r dw: the BRDF mass per local cell
    labels = split_regions(table, count, "median_cut", "solid_angle")
    mass_cell = table.irradiance
    mass = np.stack([np.bincount(labels, weights=mass_cell[:, c], minlength=count) for c in range(3)], axis=1)
    omega = np.bincount(labels, weights=part.solid_angles, minlength=count)
    lum = mass_cell @ LUMINANCE_WEIGHTS
    rng = np.random.default_rng(seed)
    dirs = np.empty((count, samples, 3))
    order = np.argsort(labels, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(labels, minlength=count))])
    for r in range(count):
        cells = order[ptr[r]:ptr[r + 1]]
        w = lum[cells]
        if w.sum() <= 0:
            w = part.solid_angles[cells]
        cdf = np.cumsum(w) / w.sum()
        u = (np.arange(samples) + rng.random(samples)) / samples
        pick = cells[np.minimum(np.searchsorted(cdf, u, side="right"), len(cells) - 1)]
        dirs[r] = part.directions[pick]
    return BRDFRegions(float(cos_o), mass, dirs, omega / samples, labels, omega, part)


class _Pyramid:
    """Box pyramid of a lat-long map: level j sums R^Delta over 2^j x 2^j blocks."""

    def __init__(self, env: EnvironmentMap):
        if not isinstance(env.partition, LatLong) or not np.array_equal(env.to_world, np.eye(3)):
            w = 512 if env.partition.size >= 512 * 256 else 256
            env = resample(env, LatLong(w, w // 2))
        h, w = env.partition.height, env.partition.width
        e = env.partition.to_image(env.irradiance)
        sa = env.partition.to_image(env.partition.solid_angles)
        self.levels = []
        while True:
            part = LatLong(w, h)
            self.levels.append((part, part.from_image(e) / part.from_image(sa)[:, None]))
            if w % 2 or h % 2 or h <= 2:
                break
            e = e.reshape(h // 2, 2, w // 2, 2, 3).sum(axis=(1, 3))
            sa = sa.reshape(h // 2, 2, w // 2, 2).sum(axis=(1, 3))
            h, w = h // 2, w // 2
        self.cell_sa = np.array([4.0 * np.pi / p.size for p, _ in self.levels])

    def level_for(self, footprint: np.ndarray) -> np.ndarray:
        return np.argmin(np.abs(np.log(self.cell_sa[None, :]) - np.log(footprint[:, None])), axis=1)

    def lookup(self, level: int, directions: np.ndarray) -> np.ndarray:
        part, rad = self.levels[level]
        return rad[part.locate(directions)]


def _frames(n: np.ndarray, w_o: np.ndarray) -> np.ndarray:
    """(P, 3, 3) rows e_x, e_y = n, e_z = -(tangent of w_o)."""
    t = w_o - (w_o * n).sum(axis=1, keepdims=True) * n
    tn = np.linalg.norm(t, axis=1, keepdims=True)
    alt = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    alt = alt - (alt * n).sum(axis=1, keepdims=True) * n
    t = np.where(tn > 1e-9, t / np.maximum(tn, 1e-300), alt / np.linalg.norm(alt, axis=1, keepdims=True))
    ez = -t
    ex = np.cross(n, ez)
    return np.stack([ex, n, ez], axis=1)


def _exact_region_lighting(env, reg: BRDFRegions, frames: np.ndarray, chunk: int = 16) -> np.ndarray:
    """(P, L, 3) lighting R^Delta S_brdf aggregated into each point's BRDF regions."""
    count = len(reg.omega)
    out = np.zeros((len(frames), count, 3))
    d, e = env.directions, env.irradiance
    for s0 in range(0, len(frames), chunk):
        f = frames[s0:s0 + chunk]
        local = np.einsum("pcd,kd->pkc", f, d)  # world -> local (rows of f are the local axes)
        lab = reg.labels[reg.grid.locate(local)]  # (p, K)
        flat = (np.arange(len(f))[:, None] * count + lab).ravel()
        for c in range(3):
            out[s0:s0 + chunk, :, c] = np.bincount(flat, weights=np.tile(e[:, c], len(f)),
                                                   minlength=len(f) * count).reshape(len(f), count)
    return out


def brdf_aggregate(env: EnvironmentMap, brdf, points, count: int = 64, samples: int = 4, bins: int = 16,
                   seed: int = 0, res: int = 64, exact: bool = False) -> Estimate:
    """The BRDF-selection estimator of the module docstring ('brdf-aggregate[-exact]')."""
    if count < 1 or samples < 1 or bins < 1:
        raise DomegaError("brdf-aggregate needs --count, --samples and bins >= 1")
    if count > 2 * res * res:
        raise DomegaError(f"brdf-aggregate: at most {2 * res * res} regions at res {res}")
    t0 = time.perf_counter()
    pyr = _Pyramid(env)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view)
    edges = np.linspace(0.0, 1.0, bins + 1)
    b = np.clip(np.searchsorted(edges, cos_o, side="right") - 1, 0, bins - 1)
    out = np.zeros((points.size, 3))
    regions = _cached_regions(brdf, tuple(0.5 * (edges[:-1] + edges[1:])), count, samples, res, seed)
    for i in np.unique(b[cos_o > 0]):
        sel = np.flatnonzero((b == i) & (cos_o > 0))
        reg = regions[i]
        levels = pyr.level_for(reg.footprint)
        frames = _frames(points.normals[sel], points.view[sel])
        if exact:
            rbar = _exact_region_lighting(env, reg, frames)
            fbar = np.where(reg.omega[:, None] > 0, reg.mass / np.maximum(reg.omega, 1e-300)[:, None], 0.0)
            out[sel] = np.einsum("plc,lc->pc", rbar, fbar)  # seed Eq. 13 with S from the BRDF
            continue
        acc = np.zeros((len(sel), 3))
        for r in range(count):
            if not reg.mass[r].any():
                continue
            world = np.einsum("mc,pcd->pmd", reg.directions[r], frames)  # local -> world
            rad = pyr.lookup(int(levels[r]), world.reshape(-1, 3)).reshape(len(sel), samples, 3)
            acc += reg.mass[r] * rad.mean(axis=1)  # M_l x the lighting aggregated into region l
        out[sel] = acc
    name = "brdf-aggregate-exact" if exact else "brdf-aggregate"
    pairs = points.size * (env.partition.size if exact else count * samples)
    return Estimate(out, name, "box", brdf.spec, time.perf_counter() - t0, pairs)


@lru_cache(maxsize=32)
def _cached_regions_key(spec, cos_bins, count, samples, res, seed):
    from ..brdf import parse_brdf

    brdf = parse_brdf(spec)
    return [brdf_regions(brdf, c, count, samples, res, seed) for c in cos_bins]


def _cached_regions(brdf, cos_bins, count, samples, res, seed):
    return _cached_regions_key(brdf.spec, cos_bins, count, samples, res, seed)
