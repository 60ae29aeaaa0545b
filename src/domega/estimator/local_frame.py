"""BRDF-based aggregation in a local frame (seed Sec. 4, second paragraph).

The selection is built from the BRDF, once per view elevation bin, and shared by every shading
point: a lat-long grid in each point's frame G = (t towards w_o, b = n x t, n) with its pole on
b; the grid split into L regions of equal defensive BRDF mass by median cut; the regions turned
into the world by G and about b by gamma to follow the point's lobe. ``exact=True``
(``brdf-aggregate-exact``, O(K) per point) aggregates every map cell into its region (seed
Eq. 13 with the solid-angle filter of the point's F_r); ``exact=False`` (``brdf-aggregate``,
O(L) per point) sums the L brightest cells exactly and reads the rest from a box pyramid
(:mod:`domega.environment.pyramid`) at stratified draws of each region, with the footprint rule
of filtered importance sampling. The steps, both forms and their convergence are derived in
docs/conventions.md, CONV-BRDFSEL.

References: Ben-Artzi 2005 (the seed), Secs. 3-4; Hesterberg 1995, "Weighted average importance
sampling and defensive mixture distributions", Technometrics 37(2); Krivanek and Colbert 2008.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap, Quadrature
from ..environment.pyramid import Pyramid
from ..environment.resample import resample
from ..errors import DomegaError
from ..sphere import LatLong
from ..sphere.frame import complete_frame, direction_from_angles
from .build import generate
from .parallel import run_slabs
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
    """The defensive mass w_c (sums to 1) of CONV-BRDFSEL step 2 from F_r on the grid.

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
    """(w_c, F_r) on the grid ``part`` for view elevation acos(cos_o): CONV-BRDFSEL step 2."""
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
    # The mass to split, w per steradian as grey RGB: its luminance times Delta omega is w, rounded
    # as the labels have always been (the median's ties between symmetric cells follow that rounding).
    density = np.repeat((w / sa)[:, None], 3, axis=1)
    labels = split_regions(part.directions, sa, density, count, "median_cut", "solid_angle",
                           grid=part.uv_grid(np.eye(3)), spec=part.spec).astype(np.int32)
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
    # A uniform point of the cell: phi uniform, cos(theta) uniform (LatLong.cell_angles), all
    # the phi uniforms first, then all the cos(theta) ones (as LatLong.sample_in_cells draws them).
    u = rng.random((2,) + pick.shape)
    phi, cos_t = part.cell_angles(pick, u[0], u[1])
    dirs = direction_from_angles(np.arccos(np.clip(cos_t, -1.0, 1.0)), phi)
    pdf_sa = w[pick] / part.solid_angles[pick]  # density per steradian of the draw, over the whole sphere
    foot = np.where(live[:, None], region_w[:, None] / (m * np.maximum(pdf_sa, 1e-300)), 0.0)
    return dirs, foot


def _frames(n: np.ndarray, w_o: np.ndarray) -> np.ndarray:
    """(P, 3, 3) grid frames G with rows t (towards w_o), b = n x t, n (CONV-BRDFSEL step 1)."""
    t = w_o - (w_o * n).sum(axis=1, keepdims=True) * n
    tn = np.linalg.norm(t, axis=1, keepdims=True)
    alt = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    alt = alt - (alt * n).sum(axis=1, keepdims=True) * n
    t = np.where(tn > 1e-9, t / np.maximum(tn, 1e-300), alt / np.linalg.norm(alt, axis=1, keepdims=True))
    return np.stack([t, complete_frame(n, t), n], axis=1)


def brdf_aggregate(env: EnvironmentMap, brdf, points, count: int = 64, samples: int = 4, bins: int | None = None,
                   seed: int = 0, res: int | None = None, exact: bool = False,
                   defensive: float = DEFENSIVE) -> Estimate:
    """The BRDF-selection estimator of CONV-BRDFSEL ('brdf-aggregate[-exact]').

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
    if not isinstance(part, LatLong) or _coarsest_height(part.width, part.height) > 16:
        # The pyramid needs a lat-long map that halves down to a few rows (a bilinear reading's
        # map is s (H - 1) high, 510 for 512 x 256, which halves once): resample to one of at least
        # as many cells (a power of two wide, for the 2 x 2 blocks), capped at 4096 x 2048.
        w = int(min(4096, max(256, 2 ** int(np.ceil(np.log2(np.sqrt(2.0 * part.size)))))))
        # A lat-long map of about as many cells only needs a few sub-cells per cell (the default
        # refinement, made for any partition, is 37 for 1024 x 510 onto 1024 x 512).
        factor = 4 if isinstance(part, LatLong) else None
        moved = resample(EnvironmentMap(part, rest / part.solid_angles[:, None], to_world=env.to_world), LatLong(w, w // 2),
                         factor=factor)
        part, rest, to_map = moved.partition, moved.irradiance, np.eye(3)
    pyr = Pyramid(part, rest)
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


def _coarsest_height(w: int, h: int) -> int:
    """The height of the coarsest level of a :class:`Pyramid` over a w x h lat-long map."""
    while w % 2 == 0 and h % 2 == 0 and h > 2:
        w, h = w // 2, h // 2
    return h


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

    def run(sl):
        k.exact_region_sum(p, fr[sl], co[sl], cg[sl], sg[sl], bi[sl], labels, grid.width, grid.height, count,
                           d, e, sa, res[sl])

    run_slabs(run, len(idx), SLAB)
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
    """The generated module (the BRDF and the template ``templates/local_frame.py``) for ``brdf``."""
    return generate(brdf, "local_frame")
