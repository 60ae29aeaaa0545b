"""Box light sets by recursive splitting: median cut and variance minimization.

* Median cut (Debevec 2005, "A Median Cut Algorithm for Light Probe Sampling", SIGGRAPH
  poster): split a region along its longest dimension (azimuthal width scaled by sin theta) at
  the median of its energy.
* Variance minimization (Viriyothai & Debevec 2009, "Variance Minimization Light Probe
  Sampling", SIGGRAPH poster): split where the summed energy-weighted spatial variance of the
  two halves is smallest, over both axes.

Both run on a (u, v) = (phi / 2 pi, theta / pi) grid of bins with summed-area tables, so every
region query is O(1) and the whole build is linear in K. Any partition works: cells are binned
by their centres (a lat-long partition is its own grid, one cell per bin), and a region may only
be split where both halves hold cells. Energy is the luminance of R^Delta (the solid-angle
weighted energy); ``weighting='none'`` reproduces the common error of using raw pixel luminance.
To return exactly L regions, the region with the largest energy (median cut) or the largest
variance (variance minimization) is split next.
"""

from __future__ import annotations

import heapq

import numpy as np

from ..errors import DomegaError


class _Grid:
    """Summed-area tables over a (nv, nu) bin grid of cell count and energy moments."""

    def __init__(self, u: np.ndarray, v: np.ndarray, energy: np.ndarray, nu: int, nv: int,
                 bins: np.ndarray | None = None, moments: bool = True):
        self.nu, self.nv = nu, nv
        if bins is None and u is not None:
            iu = np.minimum((u * nu).astype(np.int64), nu - 1)
            iv = np.minimum((v * nv).astype(np.int64), nv - 1)
            bins = iv * nu + iu
        self.bins = bins  # None: the cells are the bins, one each, in order (a lat-long map)
        uc = (np.arange(nu) + 0.5) / nu * 2.0 * np.pi  # bin centres: phi
        vc = (np.arange(nv) + 0.5) / nv * np.pi  # theta
        self.phi, self.theta = uc, vc
        nb = nu * nv
        identity = bins is None or (len(bins) == nb and bins[0] == 0 and bins[-1] == nb - 1
                                    and np.all(np.diff(bins) == 1))
        if identity:
            cnt = None  # one cell per bin (a lat-long partition is its own grid)
            e = np.asarray(energy, dtype=np.float64).reshape(nv, nu)
        else:
            cnt = np.bincount(bins, minlength=nb).reshape(nv, nu).astype(np.float64)
            e = np.bincount(bins, weights=energy, minlength=nb).reshape(nv, nu)
        from ._stats import summed_area_energy, summed_area_tables

        if moments:
            ones = np.ones((nv, nu)) if cnt is None else cnt
            self.tables = list(summed_area_tables(np.ascontiguousarray(ones), np.ascontiguousarray(e), uc, vc))
        else:  # median cut reads the count and energy tables only
            self.tables = [_CountTable() if cnt is None else summed_area_energy(np.ascontiguousarray(cnt)),
                           summed_area_energy(np.ascontiguousarray(e))]

    def rect(self, i: int, r) -> float:
        s = self.tables[i]
        u0, u1, v0, v1 = r
        return s[v1, u1] - s[v0, u1] - s[v1, u0] + s[v0, u0]

    def cuts(self, i: int, r, axis: int) -> np.ndarray:
        """Sums over the lower part for every cut position along ``axis`` (interior cuts only)."""
        s = self.tables[i]
        u0, u1, v0, v1 = r
        if axis == 0:  # cut in u at c, c in u0+1 .. u1-1
            c = np.arange(u0 + 1, u1)
            return s[v1, c] - s[v0, c] - s[v1, u0] + s[v0, u0]
        c = np.arange(v0 + 1, v1)
        return s[c, u1] - s[c, u0] - s[v0, u1] + s[v0, u0]


class _CountTable:
    """The summed-area table of one cell per bin in closed form: s[v, u] = v u (exact in float64,
    the bits of summing ones), without its (nv+1, nu+1) array."""

    def __getitem__(self, index):
        v, u = index
        return np.multiply(v, u, dtype=np.float64)


def _stats(g: _Grid, r):
    n, e, ep, epp, et, ett = (g.rect(i, r) for i in range(6))
    return n, e, ep, epp, et, ett


def _variance(e, ep, epp, et, ett, sin_t):
    # Energy-weighted spatial variance with azimuth scaled by sin(theta) (a local metric).
    with np.errstate(invalid="ignore", divide="ignore"):
        vp = np.where(e > 0, epp - ep * ep / np.where(e > 0, e, 1.0), 0.0)
        vt = np.where(e > 0, ett - et * et / np.where(e > 0, e, 1.0), 0.0)
    return sin_t * sin_t * vp + vt


def _mean_sin(g: _Grid, r) -> float:
    u0, u1, v0, v1 = r
    return float(np.sin(0.5 * (g.theta[v0] + g.theta[v1 - 1])))


def _split_median(g: _Grid, r):
    u0, u1, v0, v1 = r
    width = (u1 - u0) / g.nu * 2.0 * np.pi * _mean_sin(g, r)
    height = (v1 - v0) / g.nv * np.pi
    axes = (0, 1) if width >= height else (1, 0)
    total = g.rect(1, r)
    for axis in axes:
        n_lo = g.cuts(0, r, axis)
        n_tot = g.rect(0, r)
        ok = (n_lo > 0) & (n_lo < n_tot)
        if not ok.any():
            continue
        if total > 0:
            lo = g.cuts(1, r, axis)
            score = np.abs(lo - 0.5 * total)  # the energy median
        else:
            score = np.abs(np.arange(len(n_lo)) - 0.5 * (len(n_lo) - 1))  # no energy: the middle
        score = np.where(ok, score, np.inf)
        c = int(np.argmin(score)) + (u0 if axis == 0 else v0) + 1
        return ((u0, c, v0, v1), (c, u1, v0, v1)) if axis == 0 else ((u0, u1, v0, c), (u0, u1, c, v1))
    return None


def _split_variance(g: _Grid, r):
    u0, u1, v0, v1 = r
    s = _mean_sin(g, r)
    best, best_cut = np.inf, None
    tot = [g.rect(i, r) for i in range(6)]
    for axis in (0, 1):
        lo = [g.cuts(i, r, axis) for i in range(6)]
        if len(lo[0]) == 0:
            continue
        hi = [t - x for t, x in zip(tot, lo)]
        ok = (lo[0] > 0) & (hi[0] > 0)
        if not ok.any():
            continue
        cost = _variance(*lo[1:], s) + _variance(*hi[1:], s)
        if tot[1] <= 0:  # no energy: split the longer side in the middle
            cost = np.abs(np.arange(len(lo[0])) - 0.5 * (len(lo[0]) - 1)) - (u1 - u0 if axis == 0 else v1 - v0) * 1e6
        cost = np.where(ok, cost, np.inf)
        i = int(np.argmin(cost))
        if cost[i] < best:
            best = cost[i]
            c = i + (u0 if axis == 0 else v0) + 1
            best_cut = ((u0, c, v0, v1), (c, u1, v0, v1)) if axis == 0 else ((u0, u1, v0, c), (u0, u1, c, v1))
    return best_cut


def split_regions(directions: np.ndarray, solid_angles: np.ndarray, weights: np.ndarray, count: int,
                  method: str = "median_cut", weighting: str = "solid_angle", *, grid=None,
                  spec: str = "the", extras: dict | None = None) -> np.ndarray:
    """Per-cell region labels (K,) with exactly ``count`` non-empty regions.

    The cells are given by their world ``directions`` (K, 3) (or a function returning them,
    called only when ``grid`` is None) and ``solid_angles`` (K,) in sr;
    ``weights`` is what each cell holds per steradian: RGB radiance (K, 3), reduced to luminance,
    or one channel (K,). The split balances the energy max(0, weights Delta omega) (luminance of
    R^Delta for a map), or max(0, weights) with ``weighting='none'`` (the common error of
    forgetting the solid angle). ``grid`` is the partition's ``uv_grid(to_world)`` when the cells
    form a lat-long grid (None: cells are binned by their centres); ``spec`` names the partition
    in errors. ``extras``, a dict: receives ``energy``, the per-cell energy split (``region_lights``'
    luminance of R^Delta, so it is computed once), and, when the cells are the grid's bins in order (a
    lat-long map in its own frame), ``rects``, the regions as (count, 4) [u0, u1, v0, v1] rectangles
    of columns and rows (``region_lights``' ``rects``).
    """
    from ..environment.envmap import positive_luminance

    k = len(solid_angles)
    if not 1 <= count <= k:
        raise DomegaError(f"{method}: --count must be between 1 and the number of cells K = {k}, got {count}")
    if weighting not in ("solid_angle", "none"):
        raise DomegaError(f"unknown weighting {weighting!r}; use solid_angle or none")
    # max(0, luminance of weights Delta omega) (seed Eq. 12), block by block: no (K, 3) float64 copy;
    # on every core for a map's (K, 3) float radiance (each cell's value on its own: the same bits)
    sa_or_none = solid_angles if weighting == "solid_angle" else None
    energy = positive_luminance(weights, sa_or_none)
    moments = method != "median_cut"
    if grid is None:
        from ..sphere import uv_from_direction

        nv = max(1, int(np.sqrt(k / 2.0)))
        u, v = uv_from_direction(directions() if callable(directions) else directions)
        g = _Grid(u, v, energy, 2 * nv, nv, moments=moments)
        del u, v
    else:
        nu, nv, bins = grid
        g = _Grid(None, None, energy, nu, nv, bins=bins, moments=moments)
    if extras is not None:
        extras["energy"] = energy
    del energy
    split = _split_median if method == "median_cut" else _split_variance
    root = (0, g.nu, 0, g.nv)

    def key(r):
        if method == "median_cut":
            return -g.rect(1, r)
        return -float(_variance(*(g.rect(i, r) for i in range(1, 6)), _mean_sin(g, r)))

    heap = [(key(root), 0, root)]
    done, serial = [], 1
    while heap and len(heap) + len(done) < count:
        _, _, r = heapq.heappop(heap)
        halves = split(g, r)
        if halves is None:
            done.append(r)
            continue
        for h in halves:
            heapq.heappush(heap, (key(h), serial, h))
            serial += 1
    regions = done + [r for _, _, r in heap]
    if len(regions) != count:
        raise DomegaError(f"{method}: the {spec} map cannot be split into {count} regions "
                          f"(stopped at {len(regions)}); ask for fewer lights or use a finer map")
    g.tables = None  # the summed-area tables go before the labels take their place
    bin_label = np.empty(g.nu * g.nv, dtype=np.int64)
    lab2d = bin_label.reshape(g.nv, g.nu)
    for i, (u0, u1, v0, v1) in enumerate(regions):
        lab2d[v0:v1, u0:u1] = i
    if extras is not None and g.bins is None:
        extras["rects"] = np.array(regions, dtype=np.int64).reshape(-1, 4)
    return bin_label if g.bins is None else bin_label[g.bins]


def split_map(env, count: int, method: str = "median_cut", weighting: str = "solid_angle",
              extras: dict | None = None) -> np.ndarray:
    """``split_regions`` of an environment map's cells by their radiance (the box light sets).

    A lat-long map in its own frame is its own grid, one cell per bin in order: no directions and no
    bin array are formed for it. ``extras``: as for ``split_regions`` (with ``weighting`` solid_angle,
    the energy is ``positive_luminance(env.radiance, solid_angles)``, ``region_lights``' ``energy``)."""
    part = env.partition
    shape = part.grid_shape(env.to_world)
    grid = (shape[0], shape[1], None) if shape is not None else part.uv_grid(env.to_world)
    return split_regions(lambda: env.directions, part.solid_angles, env.radiance, count, method, weighting,
                         grid=grid, spec=part.spec, extras=extras)
