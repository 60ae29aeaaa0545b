"""BRDF-based aggregation in a local frame (seed Sec. 4, second paragraph).

"An alternative would be to use a local frame-of-reference and a global view-direction. In that
case, there is a global brdf that is shared among all the surfaces, and the same approximations
can be made by aggregating directions based on the brdf, instead of the lighting."

The selection is built from the BRDF, once per view elevation, and shared by every shading point:

1. **The local grid.** Each point has the frame G = (t, b, n): n its normal, t the unit tangent
   towards w_o, b = n x t. A lat-long grid of ``2 res x res`` cells is laid in G with its pole on
   b (CONV-LATLONG read in G), so the plane of incidence is the grid's equator: n, w_o, the mirror
   direction and the whole upper hemisphere (u in (1/4, 3/4)) lie away from the grid's poles,
   and the horizon falls on cell edges. Isotropy makes the azimuth of t free.
2. **The regions.** For the view elevation theta_b at the centre of each of ``bins`` bins
   (uniform in theta_o on [0, pi/2)), F_r is tabulated on the grid and the grid is split into L
   regions by median cut (:func:`domega.selection.regions.split_regions`) on the *defensive*
   BRDF mass w_c = (1 - beta) |F_r Delta omega_c| / |M| + beta [c in U] Delta omega_c / |U|
   (luminance; Hesterberg 1995), U the upper hemisphere widened by a band of max |gamma| below
   its horizon (step 3; ``_support``): a fraction 1 - beta of the regions follows the lobe, beta
   of them tile U evenly, so no region above the horizon stays wider than about |U| / (beta L)
   (|U| a little over 2 pi) however small F_r is there. That is S_brdf, K_local x L.
3. **Per shading point** the regions of its bin are turned into the world by its frame G, and
   the lighting is aggregated into them (R^Delta S_brdf), with the BRDF for the point's *own*
   w_o as the filter (F_r S^+T), so the bin only shapes the regions. They are first turned about
   b by gamma, the bin's lobe axis minus the point's, to follow the point's lobe; the even part of
   w_c reaches max |gamma| (over the bin's views) below the bin's horizon, so the turned draws
   still cover the point's whole upper hemisphere.

``exact=True`` (``brdf-aggregate-exact``, O(K) per point) aggregates the lighting exactly, the
seed's Eq. 13 with S from the BRDF and the solid-angle pseudo-inverse as the filter: every cell
k of the map is located in the point's grid, and

    I = sum_l Rbar_l Fbar_l,  Rbar_l = sum_{k in l+} R^Delta_k,
    Fbar_l = sum_{k in l+} F_r(w_o, omega_k, n) Delta omega_k / sum_{k in l+} Delta omega_k,

l+ the map cells of region l above the point's horizon (below it F_r = 0, and those cells are
skipped: they would only dilute Fbar_l).

Its only error is the variation of F_r inside a region, which vanishes as L grows (every region
becomes a few map cells; the grid, tied to L, becomes as fine as the map).

``exact=False`` (``brdf-aggregate``) costs O(L) per point, independent of K:

    I = sum_{k in B} R^Delta_k F_r(omega_k)                      (B: the L brightest cells)
      + sum_l sum_{j<m} F_r(w_o, d_lj, n) Ltilde(d_lj) a_lj        (the rest, region by region)

* The L cells of largest luminance R^Delta are their own singleton regions, summed exactly: a
  sun or a lamp of a few cells is never smeared or missed by lookups (seed Sec. 3: a box light
  with a point BRDF fails where the lighting is concentrated; here the concentrated part is
  not boxed at all).
* The remaining lighting is read from a box pyramid of the map with those cells removed. In
  region l the m directions d_lj are stratified draws from the defensive mass inside l (a grid
  cell chosen with probability w_c / W_l, a uniform point in it), so a_lj = W_l / (m pdf_c),
  pdf_c = w_c / Delta omega_c, is the solid angle each stands for; the sum over j is an
  unbiased estimate of the region's integral of F_r Ltilde for the point's own w_o (importance
  sampling restricted to the region), and the regions together cover the point's upper
  hemisphere (step 3). The estimate of the integral of F_r L is biased only by the filtering,
  Ltilde in place of L, which vanishes as the footprints shrink to single cells. With beta = 0
  and the point's view at the bin's centre it is M_l times the mean lookup: the region's BRDF mass times the lighting aggregated into it.
* Ltilde is the pyramid read at the level whose cells match a_lj, trilinearly (bilinear in
  (u, theta) on two levels): the footprint rule of filtered importance sampling (Krivanek and
  Colbert 2008, "Real-time shading with filtered importance sampling", EGSR), so the lookups
  of a region together cover it once.

As L grows the lookups shrink to single map cells and their number grows, so the fast form
converges to the reference like a stratified estimate with L m samples; the draws are seeded.
A lat-long map is looked up in its own frame (the lookups turned by ``to_world``, exactly); other
layouts are resampled first to a lat-long map of at least as many cells (at most 4096 x 2048).

The bin count, the grid resolution and the number of bright cells are tied to the budget L
(:func:`budget_settings`), so both forms converge as L grows.

References: Ben-Artzi 2005 (the seed), Secs. 3-4; Hesterberg 1995, "Weighted average importance
sampling and defensive mixture distributions", Technometrics 37(2); Krivanek and Colbert 2008.
"""

from __future__ import annotations

import hashlib
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np

from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap, Quadrature
from ..environment.resample import resample
from ..errors import DomegaError
from ..sphere import LatLong
from ..sphere.frame import direction_from_angles, uv_from_direction
from .build import _dependency_digest, load_generated
from .reference import Estimate, evaluate_brdf, reference

#: the defensive fraction beta of the region mass spread evenly over the upper hemisphere
DEFENSIVE = 0.25
#: the finest local grid: 2 MAX_RES^2 cells
MAX_RES = 512
#: shading points per task of the exact form's thread pool
SLAB = 16


def budget_settings(brdf, count: int, defensive: float = DEFENSIVE) -> tuple[int, int]:
    """(view bins, grid resolution res) for a budget of ``count`` regions.

    The bins narrow like 1/sqrt(L), in step with the regions' width. The grid (2 res^2 cells, res
    a power of two from 64 to MAX_RES) is refined until no cell holds more than 1/(8 L) of the
    defensive mass at any bin's view, so a median cut can place every region's edges inside the
    lobe however sharp it is (a GGX alpha = 0.05 lobe spans two cells of the 64 grid).
    """
    bins = int(np.clip(round(2.0 * np.sqrt(count)), 8, 64))
    res = 64
    while res < MAX_RES:
        part = LatLong(2 * res, res)
        heaviest = max(float(_defensive_mass(brdf, part, np.cos(c), defensive)[0].max()) for c in _bin_centres(bins))
        if heaviest <= 1.0 / (8.0 * count):
            break
        res *= 2
    return bins, res


def _bin_centres(bins: int) -> np.ndarray:
    """View elevations theta_b at the centres of ``bins`` bins uniform on [0, pi/2)."""
    return (np.arange(bins) + 0.5) * (0.5 * np.pi / bins)


def _brdf_table(brdf, part: LatLong, cos_o: float) -> np.ndarray:
    """F_r (K, 3), clipped at 0, on the grid ``part`` for view elevation acos(cos_o)."""
    g = part.directions  # grid-frame directions: component 2 is n . w_i
    return np.maximum(evaluate_brdf(brdf, grid_view(cos_o), g, np.array([0.0, 0.0, 1.0])), 0.0)


def _support(part: LatLong, band: float) -> np.ndarray:
    """Cells of the grid reaching above the horizon of the grid turned by any |gamma| <= band about b.

    A turn about b (the grid's pole) shifts u, so it moves cells along their row: cell column i
    spans the angle psi = pi - 2 pi u from n towards t over [pi - 2 pi (i + 1) / W, pi - 2 pi i / W],
    and is kept when that interval meets (-pi/2 - band, pi/2 + band). band = 0 keeps the upper
    hemisphere (its horizon falls on cell edges when W is a multiple of 4).
    """
    w = part.width
    i = np.arange(part.size) % w
    lo, hi = np.pi - 2.0 * np.pi * (i + 1) / w, np.pi - 2.0 * np.pi * i / w
    return (hi > -0.5 * np.pi - band) & (lo < 0.5 * np.pi + band)


def _defensive_weights(part: LatLong, f: np.ndarray, defensive: float, band: float = 0.0) -> np.ndarray:
    """The defensive mass w_c (sums to 1) of step 2 of the docstring from F_r on the grid.

    The even part covers ``_support(part, band)``: the upper hemisphere and a band of ``band``
    below it, so the draws turned by a point's gamma (|gamma| <= band) still cover the point's
    whole upper hemisphere, and no direction where its F_r is nonzero has zero density.
    """
    sa = part.solid_angles
    f_mass = (f @ LUMINANCE_WEIGHTS) * sa
    total = f_mass.sum()
    even = np.where(_support(part, band), sa, 0.0)
    even = even / even.sum()
    w = defensive * even + (1.0 - defensive) * (f_mass / total if total > 0 else even)
    return w / w.sum()


def _defensive_mass(brdf, part: LatLong, cos_o: float, defensive: float, band: float = 0.0):
    """(w_c, F_r) on the grid ``part`` for view elevation acos(cos_o): step 2 of the docstring."""
    f = _brdf_table(brdf, part, cos_o)
    return _defensive_weights(part, f, defensive, band), f


def _lobe_axis(part: LatLong, f: np.ndarray) -> float:
    """The lobe's mean direction in the plane of incidence: its angle from n towards t (radians)."""
    g = part.directions
    fm = (f @ LUMINANCE_WEIGHTS) * part.solid_angles
    return float(np.arctan2(fm @ g[:, 0], fm @ g[:, 2])) if fm.sum() > 0 else 0.0


def _bin_bands(axes: np.ndarray) -> np.ndarray:
    """max |gamma| over each bin's views: gamma = axes[b] - interp(theta_o, centres, axes).

    The interpolant is linear between bin centres (and constant beyond the outer ones), so over
    a bin [edge_b, edge_b+1) the largest |gamma| is at one of its two edges.
    """
    bins = len(axes)
    edges = np.arange(bins + 1) * (0.5 * np.pi / bins)
    at = np.interp(edges, _bin_centres(bins), axes)
    return np.maximum(np.abs(axes - at[:-1]), np.abs(axes - at[1:]))


@dataclass(frozen=True)
class BRDFRegions:
    """The BRDF selection for one view elevation, in the local grid frame G = (t, b, n).

    ``weight`` is the defensive mass w_c per grid cell (sums to 1) and ``region_weight`` its sum
    W_l per region; ``mass`` the BRDF mass M_l = sum F_r Delta omega (RGB) at this view.
    ``directions`` (L, m, 3) are the stratified draws (grid frame) and ``footprint`` (L, m) the
    solid angle a_lj = W_l / (m pdf_c) each stands for (0 where the region holds no mass).
    ``band`` is how far (radians) the even part of w_c reaches below the horizon (``_support``).
    The arrays are read-only: one instance is cached and shared by every call.
    """

    cos_o: float
    mass: np.ndarray
    omega: np.ndarray
    labels: np.ndarray
    weight: np.ndarray
    region_weight: np.ndarray
    directions: np.ndarray
    footprint: np.ndarray
    grid: LatLong
    axis: float = 0.0  # angle of the lobe's mean direction from n towards t (radians)
    band: float = 0.0

    def __post_init__(self):
        for name in ("mass", "omega", "labels", "weight", "region_weight", "directions", "footprint"):
            getattr(self, name).setflags(write=False)


def grid_view(cos_o: float) -> np.ndarray:
    """w_o in the grid frame (t, b, n) for a view of elevation acos(cos_o)."""
    return np.array([np.sqrt(max(0.0, 1.0 - cos_o * cos_o)), 0.0, cos_o])


def brdf_regions(brdf, cos_o: float, count: int, samples: int, res: int = 64, seed: int = 0,
                 defensive: float = DEFENSIVE, band: float = 0.0) -> BRDFRegions:
    """L regions of the local grid of equal defensive BRDF mass for view elevation acos(cos_o).

    ``band`` (radians) widens the even part of the mass below the horizon (``_support``).
    """
    from ..selection.regions import split_regions

    part = LatLong(2 * res, res)
    f = _brdf_table(brdf, part, cos_o)
    w = _defensive_weights(part, f, defensive, band)
    sa = part.solid_angles
    table = EnvironmentMap(part, np.repeat((w / sa)[:, None], 3, axis=1))  # R^Delta = w: the mass to split
    labels = split_regions(table, count, "median_cut", "solid_angle").astype(np.int32)
    mass = np.stack([np.bincount(labels, weights=f[:, c] * sa, minlength=count) for c in range(3)], axis=1)
    omega = np.bincount(labels, weights=sa, minlength=count)
    region_w = np.bincount(labels, weights=w, minlength=count)
    dirs, foot = _stratified_draws(part, labels, w, region_w, count, samples, seed)
    # The lobe's direction in the plane of incidence (angle from n towards t), for alignment.
    return BRDFRegions(float(cos_o), mass, omega, labels, w, region_w, dirs, foot, part, _lobe_axis(part, f),
                       float(band))


def _stratified_draws(part: LatLong, labels, w, region_w, count, m, seed):
    """m stratified draws per region from the cell weights w, uniform inside the chosen cell."""
    rng = np.random.default_rng(seed)
    order = np.argsort(labels, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(labels, minlength=count))])
    pick = np.zeros((count, m), dtype=np.int64)
    live = region_w > 0
    for r in np.flatnonzero(live):
        cells = order[ptr[r]:ptr[r + 1]]
        cdf = np.cumsum(w[cells])
        u = (np.arange(m) + rng.random(m)) / m * cdf[-1]
        pick[r] = cells[np.minimum(np.searchsorted(cdf, u, side="right"), len(cells) - 1)]
    # A uniform point of the cell: phi uniform, cos(theta) uniform (CONV-LATLONG cells).
    j, i = np.divmod(pick, part.width)
    phi = (i + rng.random(pick.shape)) * (2.0 * np.pi / part.width)
    c0, c1 = np.cos(j * np.pi / part.height), np.cos((j + 1) * np.pi / part.height)
    cos_t = c0 + rng.random(pick.shape) * (c1 - c0)
    dirs = direction_from_angles(np.arccos(np.clip(cos_t, -1.0, 1.0)), phi)
    pdf_sa = w[pick] / part.solid_angles[pick]  # density per steradian of the draw, over the whole sphere
    foot = np.where(live[:, None], region_w[:, None] / (m * np.maximum(pdf_sa, 1e-300)), 0.0)
    return dirs, foot


class _Pyramid:
    """Box pyramid of a lat-long map: level j holds the mean radiance of 2^j x 2^j blocks."""

    def __init__(self, part: LatLong, irradiance: np.ndarray):
        h, w = part.height, part.width
        e = part.to_image(irradiance)
        sa = part.to_image(part.solid_angles)
        self.levels = []
        while True:
            self.levels.append(e / sa[..., None])
            if w % 2 or h % 2 or h <= 2:
                break
            e = e.reshape(h // 2, 2, w // 2, 2, 3).sum(axis=(1, 3))
            sa = sa.reshape(h // 2, 2, w // 2, 2).sum(axis=(1, 3))
            h, w = h // 2, w // 2
        self.cell_sa0 = 4.0 * np.pi / part.size  # mean solid angle of a level-0 cell

    def _bilinear(self, level: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        img = self.levels[level]
        h, w = img.shape[:2]
        x = u * w - 0.5  # cell centres at (i + 1/2) / w, periodic in u
        y = np.clip(v * h - 0.5, 0.0, h - 1.0)  # clamped in theta
        i0 = np.floor(x).astype(np.int64)
        j0 = np.minimum(np.floor(y).astype(np.int64), h - 1)
        fx, fy = (x - i0)[:, None], (y - j0)[:, None]
        i0, i1 = i0 % w, (i0 + 1) % w
        j1 = np.minimum(j0 + 1, h - 1)
        top = img[j0, i0] * (1.0 - fx) + img[j0, i1] * fx
        bot = img[j1, i0] * (1.0 - fx) + img[j1, i1] * fx
        return top * (1.0 - fy) + bot * fy

    def lookup(self, directions: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """Radiance (N, 3) averaged over about ``footprint`` sr around each direction."""
        u, v = uv_from_direction(directions)
        # Level of matching cell area: each level quadruples it (filtered importance sampling).
        lod = np.clip(0.5 * np.log2(np.maximum(footprint, 1e-300) / self.cell_sa0), 0.0, len(self.levels) - 1.0)
        lo = np.floor(lod).astype(np.int64)
        t = (lod - lo)[:, None]
        out = np.zeros((len(u), 3))
        for lev in np.unique(lo):
            s = lo == lev
            a = self._bilinear(int(lev), u[s], v[s])
            if lev + 1 < len(self.levels):
                a = a * (1.0 - t[s]) + self._bilinear(int(lev) + 1, u[s], v[s]) * t[s]
            out[s] = a
        return out


def _frames(n: np.ndarray, w_o: np.ndarray) -> np.ndarray:
    """(P, 3, 3) grid frames G with rows t (towards w_o), b = n x t, n (step 1 of the docstring)."""
    t = w_o - (w_o * n).sum(axis=1, keepdims=True) * n
    tn = np.linalg.norm(t, axis=1, keepdims=True)
    alt = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    alt = alt - (alt * n).sum(axis=1, keepdims=True) * n
    t = np.where(tn > 1e-9, t / np.maximum(tn, 1e-300), alt / np.linalg.norm(alt, axis=1, keepdims=True))
    return np.stack([t, np.cross(n, t), n], axis=1)


def brdf_aggregate(env: EnvironmentMap, brdf, points, count: int = 64, samples: int = 4, bins: int | None = None,
                   seed: int = 0, res: int | None = None, exact: bool = False,
                   defensive: float = DEFENSIVE) -> Estimate:
    """The BRDF-selection estimator of the module docstring ('brdf-aggregate[-exact]').

    ``bins`` and ``res`` default to :func:`budget_settings` of ``count``.
    """
    if count < 1 or samples < 1 or (bins is not None and bins < 1):
        raise DomegaError("brdf-aggregate needs --count, --samples and bins >= 1")
    if not 0.0 < defensive <= 1.0:
        raise DomegaError(f"brdf-aggregate: the defensive fraction must be in (0, 1], got {defensive}")
    t0 = time.perf_counter()
    auto_bins, auto_res = _cached_settings(brdf, count, defensive)
    bins = auto_bins if bins is None else bins
    res = auto_res if res is None else res
    if count > res * res:
        raise DomegaError(f"brdf-aggregate: at most {res * res} regions at grid resolution {res}")
    cos_o = np.einsum("pc,pc->p", points.normals, points.view)
    theta_o = np.arccos(np.clip(cos_o, -1.0, 1.0))
    b = np.minimum((theta_o / (0.5 * np.pi) * bins).astype(np.int64), bins - 1)
    regions = _cached_regions(brdf, bins, count, samples, res, seed, defensive)
    frames = _frames(points.normals, points.view)
    # Align each bin's regions with the point's own lobe: turn them about b by gamma, the lobe
    # axis of the bin's view minus that of the point's (interpolated between bin centres).
    axes = np.array([r.axis for r in regions])
    gamma = axes[b] - np.interp(theta_o, _bin_centres(bins), axes)
    live = cos_o > 0.0  # lobes vanish when w_o is below the horizon
    out = np.zeros((points.size, 3))
    if exact:
        _exact_sum(env, brdf, regions, b, frames, cos_o, gamma, live, out)
    else:
        _fast_sum(env, brdf, regions, b, frames, cos_o, gamma, live, count, points, out)
    name = "brdf-aggregate-exact" if exact else "brdf-aggregate"
    pairs = points.size * (env.partition.size if exact else count * (samples + 1))
    return Estimate(out, name, "box", brdf.spec, time.perf_counter() - t0, pairs)


def _fast_sum(env, brdf, regions, b, frames, cos_o, gamma, live, count, points, out):
    """The O(L) form: the L brightest cells exactly, the rest by filtered lookups per region."""
    # The brightest cells: their own regions, summed exactly.
    lum = env.irradiance @ LUMINANCE_WEIGHTS
    bright = np.argpartition(-lum, min(count, lum.size) - 1)[:count] if count < lum.size else np.arange(lum.size)
    q = Quadrature(env.directions[bright], env.irradiance[bright], "box", env.partition.spec)
    out += reference(q, brdf, points).radiance
    rest = env.irradiance.copy()
    rest[bright] = 0.0
    part = env.partition
    to_map = env.to_world  # world -> map frame, for row vectors: d_map = d_world @ to_world
    if not isinstance(part, LatLong):
        # The pyramid needs a lat-long map: resample to one of at least as many cells (a power
        # of two wide, for the 2 x 2 blocks), capped at 4096 x 2048.
        w = int(min(4096, max(256, 2 ** int(np.ceil(np.log2(np.sqrt(2.0 * part.size)))))))
        moved = resample(EnvironmentMap(part, rest / part.solid_angles[:, None], to_world=env.to_world), LatLong(w, w // 2))
        part, rest, to_map = moved.partition, moved.irradiance, np.eye(3)
    pyr = _Pyramid(part, rest)
    for i in np.unique(b[live]):
        sel = np.flatnonzero((b == i) & live)
        reg = regions[i]
        d = reg.directions.reshape(-1, 3)  # grid frame, shared by the bin
        a = reg.footprint.ravel()
        keep = a > 0.0
        d, a = d[keep], a[keep]
        for s0 in range(0, len(sel), 64):
            s = sel[s0:s0 + 64]
            # The bin's draws turned by -gamma about b, into each point's grid frame (rigidly:
            # the solid angles a_lj are unchanged).
            cg, sg = np.cos(gamma[s])[:, None], np.sin(gamma[s])[:, None]
            g = np.empty((len(s), len(d), 3))
            g[..., 0] = cg * d[None, :, 0] - sg * d[None, :, 2]
            g[..., 1] = d[None, :, 1]
            g[..., 2] = sg * d[None, :, 0] + cg * d[None, :, 2]
            # F_r for each point's own view, in its grid frame: n = (0, 0, 1), w_o = (sin_o, 0, cos_o).
            w_o = np.stack([np.sqrt(np.maximum(0.0, 1.0 - cos_o[s] ** 2)), np.zeros(len(s)), cos_o[s]], axis=1)
            f = evaluate_brdf(brdf, w_o[:, None, :], g, np.array([0.0, 0.0, 1.0])).reshape(-1, 3)
            # Grid frame -> world -> the map's own frame (a rotation of the lookups, exact).
            world = np.einsum("pmc,pcd->pmd", g, frames[s]).reshape(-1, 3)
            rad = pyr.lookup(world @ to_map, np.tile(a, len(s)))
            out[s] += ((f * rad).reshape(len(s), len(d), 3) * a[None, :, None]).sum(axis=1)


def _exact_sum(env, brdf, regions, b, frames, cos_o, gamma, live, out):
    """The O(K) form: every map cell aggregated into its region, the filter from the point's F_r."""
    k = _local_kernels(brdf)
    p = brdf.params()
    grid = regions[0].grid
    labels = np.ascontiguousarray(np.stack([r.labels for r in regions]))
    count = len(regions[0].omega)
    d = np.ascontiguousarray(env.directions)
    e = np.ascontiguousarray(env.irradiance)
    sa = np.ascontiguousarray(env.partition.solid_angles)
    idx = np.flatnonzero(live)
    fr = np.ascontiguousarray(frames[idx])
    co = np.ascontiguousarray(cos_o[idx])
    bi = np.ascontiguousarray(b[idx])
    cg = np.ascontiguousarray(np.cos(gamma[idx]))
    sg = np.ascontiguousarray(np.sin(gamma[idx]))
    res = np.zeros((len(idx), 3))

    def run(s0):
        sl = slice(s0, min(len(idx), s0 + SLAB))
        k.exact_region_sum(p, fr[sl], co[sl], cg[sl], sg[sl], bi[sl], labels, grid.width, grid.height, count,
                           d, e, sa, res[sl])

    with ThreadPoolExecutor(max_workers=max(1, numba.get_num_threads())) as pool:
        list(pool.map(run, range(0, len(idx), SLAB)))
    out[idx] = res


class _Keyed:
    """A BRDF for the caches below, hashed and compared by what it computes (its generated source
    and its parameters), so that a user's lobe, which has no spec string to parse back, is cached too."""

    def __init__(self, brdf):
        self.brdf = brdf
        self.key = (brdf.source(), brdf.params().tobytes())

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Keyed) and self.key == other.key


def _cached_settings(brdf, count, defensive):
    return _cached_settings_key(_Keyed(brdf), count, defensive)


@lru_cache(maxsize=64)
def _cached_settings_key(keyed, count, defensive):
    return budget_settings(keyed.brdf, count, defensive)


@lru_cache(maxsize=32)
def _cached_regions_key(keyed, bins, count, samples, res, seed, defensive):
    brdf = keyed.brdf
    part = LatLong(2 * res, res)
    centres = _bin_centres(bins)
    # First the lobe axes of every bin (gamma's ingredients), then each bin's regions with its
    # even mass reaching max |gamma| below the horizon (unbiased coverage, _defensive_weights).
    axes = np.array([_lobe_axis(part, _brdf_table(brdf, part, float(np.cos(c)))) for c in centres])
    bands = _bin_bands(axes)
    return tuple(brdf_regions(brdf, float(np.cos(c)), count, samples, res, seed + i, defensive, float(bands[i]))
                 for i, c in enumerate(centres))


def _cached_regions(brdf, bins, count, samples, res, seed, defensive):
    return _cached_regions_key(_Keyed(brdf), bins, count, samples, res, seed, defensive)


def _local_kernels(brdf):
    """The generated module (the BRDF and ``_KERNEL``) for ``brdf``, built on first use."""
    digest = hashlib.sha256(_dependency_digest(brdf).encode() + _KERNEL.encode()).hexdigest()[:16]
    lobes = "+".join(type(lobe).__name__ for lobe in brdf.lobes)
    source = (f"# generated by domega.estimator.local_frame for the lobes {lobes}\n# sources: {digest}\n"
              + brdf.source() + "\n\n" + _KERNEL)
    return load_generated(source, "lf", "domega_local_frame")


_KERNEL = '''
import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, error_model="numpy")
def exact_region_sum(p, frames, cos_o, cos_g, sin_g, bins, labels, width, height, count, d, e, sa, out):
    """out[s] = sum_l Rbar_l Fbar_l over the BRDF regions of point s (local_frame docstring).

    frames (S, 3, 3): rows t, b, n of each point's grid frame; (cos_g, sin_g) (S,): the turn
    gamma about b that aligns its bin's regions with its lobe; bins (S,): its view bin; labels
    (bins, width * height): the region of each grid cell; d (K, 3), e (K, 3), sa (K,): the map's
    cell directions, R^Delta and solid angles. Each point sums its cells in order (deterministic).
    """
    rbar = np.zeros((count, 3))
    fw = np.zeros((count, 3))
    om = np.zeros(count)
    inv2pi = 0.5 / math.pi
    for s in range(frames.shape[0]):
        rbar[:] = 0.0
        fw[:] = 0.0
        om[:] = 0.0
        tx, ty, tz = frames[s, 0, 0], frames[s, 0, 1], frames[s, 0, 2]
        bx, by, bz = frames[s, 1, 0], frames[s, 1, 1], frames[s, 1, 2]
        nx, ny, nz = frames[s, 2, 0], frames[s, 2, 1], frames[s, 2, 2]
        co = cos_o[s]
        so = math.sqrt(max(0.0, 1.0 - co * co))
        cg = cos_g[s]
        sg = sin_g[s]
        lab = labels[bins[s]]
        for k in range(d.shape[0]):
            gn = nx * d[k, 0] + ny * d[k, 1] + nz * d[k, 2]
            if gn <= 0.0:  # below the horizon: every lobe is zero (and so is its region's filter)
                continue
            gt = tx * d[k, 0] + ty * d[k, 1] + tz * d[k, 2]
            gb = bx * d[k, 0] + by * d[k, 1] + bz * d[k, 2]
            # CONV-LATLONG in the bin's grid frame (t, b, n turned by gamma about b): pole on b,
            # u = atan2(x, -z) / 2 pi.
            u = math.atan2(cg * gt + sg * gn, sg * gt - cg * gn) * inv2pi
            if u < 0.0:
                u += 1.0
            v = math.acos(min(1.0, max(-1.0, gb))) / math.pi
            i = min(int(u * width), width - 1)
            j = min(int(v * height), height - 1)
            r = lab[j * width + i]
            fr, fg, fb = brdf(p, gn, co, so * gt + co * gn)
            rbar[r, 0] += e[k, 0]
            rbar[r, 1] += e[k, 1]
            rbar[r, 2] += e[k, 2]
            fw[r, 0] += fr * sa[k]
            fw[r, 1] += fg * sa[k]
            fw[r, 2] += fb * sa[k]
            om[r] += sa[k]
        ar = 0.0
        ag = 0.0
        ab = 0.0
        for r in range(count):
            if om[r] > 0.0:
                # seed Eq. 13 with S from the BRDF: Rbar_l times the solid-angle filter of F_r.
                ar += rbar[r, 0] * fw[r, 0] / om[r]
                ag += rbar[r, 1] * fw[r, 1] / om[r]
                ab += rbar[r, 2] * fw[r, 2] / om[r]
        out[s, 0] = ar
        out[s, 1] = ag
        out[s, 2] = ab
'''
