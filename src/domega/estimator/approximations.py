"""The seed's estimators of the reflection sum, each named after its equation.

Each is an entry of :mod:`.registry` (what it needs, what ``count`` and ``samples`` mean, its run
function); :func:`estimate` checks the entry's needs and runs it. All of them run the same generated BRDF kernels as the reference (``templates/reference.py``), on reduced
inputs:

=====================  =======================================================================
``eq3-unweighted``     sum_k R_k F_r(omega_k) * 4 pi / K: the common sum with the weights
                       omitted and an arbitrary constant (seed Eq. 3); exact only when every
                       Delta omega_k = 4 pi / K (seed Sec. 2, condition 1).
``eq7-weighted``       sum_k R_k F_r(omega_k) Delta omega_k: the reference (Eq. 7 / 12).
``eq16-dirac``         sum_l Rbar^Delta_l F_r(omega_l): point lights of a light set, each
                       evaluated at its direction (Eq. 16; for a box set, its energy centroid).
``eq18-box-point``     R^Delta S_box S_delta^T F_r: box-aggregated lighting with the BRDF
                       sampled at one representative cell per region (Eq. 18, the common
                       flawed form).
``sec4-filter-P``      (R^Delta S_box)(F_r S^{+T})^T: the BRDF filtered over each region by the
                       pseudo-inverse P = count | solid-angle | lighting (Sec. 4), exactly over
                       every cell of the region, or ``-cheap`` with m cells per region drawn by
                       stratified sampling of the filter weights (each with weight 1/m).
``brdf-aggregate``     the selection built from the BRDF in a local frame (Sec. 4): L regions of
                       equal (defensive) BRDF mass; the L brightest cells summed exactly, the
                       rest aggregated into the regions by m filtered pyramid lookups each,
                       weighted by F_r for the point's own view (``-exact``: every cell summed
                       into its region, the solid-angle filter of F_r), see :mod:`.local_frame`.
``mis-H[-compensated]`` multiple importance sampling of the map and the BRDF, balance or power
                       heuristic H, optionally with MIS compensation (:mod:`.mis`); seeded.
``cut``                the joint lighting-and-BRDF selection (Sec. 4): a per-point adaptive cut
                       through a light tree with a rigorous error bound (:mod:`.cut`); tolerance
                       ``tol`` (default 0.2), budget ``count`` nodes per point.
``sg-extent``          lights that know their extent: each light's power spread over the lobes
                       fitted to its region's energy (``LightSet.lobes``: its bright cells and the
                       rest, each an anisotropic Gaussian, docs/conventions.md CONV-LOBES); the BRDF
                       is integrated over each lobe by a fixed cubature of ``count`` nodes (default
                       SG_NODES). Lights without lobes (Dirac sets, older lights.json) use the von
                       Mises-Fisher lobe of ``LightSet.sharpness`` and ``vmf_quadrature``. Needs a
                       few numbers per light, no per-cell data.
=====================  =======================================================================

With L = K (every cell its own region or sample), every estimator but Eq. 3 equals the
reference of the box reading with one point per cell.

Each runs on the reading it is given (``model``, ``subdivisions``): :func:`estimate` reads the
map (:func:`domega.environment.read`, a box map of the reading's M points) and hands it, and the
light set read through it (:mod:`domega.selection.reading`), to the entry's run function; Eq. 3
weights each of the M points 4 pi / M, the cut's tree is built on the M points, brdf-aggregate
and mis-* run on the reading's map (Monte Carlo converges to the integral of its piecewise
constant radiance, of which Eq. 7 is the midpoint rule). A light set built on the reading
(``domega.build_lights(..., model=...)``) is exact at L = M wherever a box set is at L = K. A set
built on the map's cells is read through the reading by its cells: its powers are the reading's;
the lighting filter and ``sg-extent`` resolve the reading inside each cell, while the point forms
(Eqs. 16, 18) keep one direction per cell (at L = K on domega's sky at 64 x 32, GGX alpha 0.1,
bilinear: Eq. 16 errs 22%, the lighting filter 0.05%).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..environment import LUMINANCE_WEIGHTS, Quadrature, read
from ..errors import DomegaError
from ..sphere.frame import complete_frame, helper_axis_frame
from . import registry
from .build import kernels
from .reference import Estimate, _chunks, reference

#: the names, derived from the registry (kept here for the callers that import them from this module)
ESTIMATORS, DEFAULT_ESTIMATORS = registry.ESTIMATORS, registry.DEFAULT_ESTIMATORS
NEEDS_LIGHTS, NEEDS_BOX = registry.NEEDS_LIGHTS, registry.NEEDS_BOX
MONTE_CARLO, FROM_BRDF, ADAPTIVE = registry.MONTE_CARLO, registry.FROM_BRDF, registry.ADAPTIVE
FILTERS, SG_NODES = registry.FILTERS, registry.SG_NODES


def estimate(name: str, env, brdf, points, lights=None, model: str = "box", samples: int = 4,
             seed: int | None = 0, progress: bool | None = None, count: int | None = None,
             subdivisions: int | None = None, tol: float | None = None) -> Estimate:
    """Evaluate estimator ``name`` (a name in :data:`.registry.REGISTRY`) for ``points``.

    The registry entry says what ``count`` and ``samples`` mean for it: the number of BRDF
    regions for brdf-aggregate (default: the light set's count, else 64), the samples per point
    of each strategy for mis-* (default 64), the node budget for cut and the cubature nodes per
    lobe for ``sg-extent`` (default SG_NODES). ``tol`` is the relative error bound per point of
    the estimators whose entry takes one (cut: default :data:`.registry.CUT_TOL`); given to
    another, it is refused. An estimator that needs a (box) light set refuses to run without one.

    Every estimator runs on the map read under ``model`` with ``subdivisions``
    (:func:`domega.environment.read`): it is given the reading's map, and the light set read
    through it (:func:`domega.selection.reading.read_lights`); the result names the reading.
    """
    from ..selection.reading import read_lights

    e = registry.entry(name)
    if tol is not None and e.tol is None:
        raise DomegaError(f"--estimator {name} takes no --tol (it would be ignored); leave it out, or use "
                          + ", ".join(n for n, x in registry.REGISTRY.items() if x.tol is not None))
    if e.needs_lights and lights is None:
        raise DomegaError(f"--estimator {name} needs a light set (--lights lights.json)")
    if e.needs == registry.BOX and lights.selection.kind != "box":
        raise DomegaError(f"--estimator {name} needs a box light set (median_cut, variance, kmeans, equal_area); "
                          f"{lights.method} is a Dirac set")
    reading = read(env, model, subdivisions)
    if e.needs == registry.BOX and lights.selection.size not in (env.partition.size, reading.map.partition.size):
        raise DomegaError(f"--estimator {name}: the light set was built on {lights.partition}, the map is {env.partition.spec}")
    if lights is not None and e.needs_lights:
        lights = read_lights(lights, reading)
    extra = {} if e.tol is None else {"tol": tol}
    est = e.run(reading.map, brdf, points, lights, reading=reading, samples=samples, seed=seed, progress=progress,
                count=count, **extra)
    return est if est.model == reading.model else dataclasses.replace(est, model=reading.model)


def all_cells(env, brdf, points, reading, progress, weighted: bool) -> Estimate:
    """The sum over every point of ``reading`` (its map ``env``): the reference (Eq. 7) or,
    unweighted, the common sum of Eq. 3 (each point's radiance times 4 pi / M)."""
    if weighted:
        return _renamed(reference(reading.quadrature, brdf, points, progress), "eq7-weighted")
    k = env.partition.size
    q = Quadrature(env.directions, np.multiply(env.radiance, 4.0 * np.pi / k, dtype=np.float64), reading.model, env.partition.spec)  # seed Eq. 3
    return _renamed(reference(q, brdf, points, progress), "eq3-unweighted")


def point_lights(lights, brdf, points, progress) -> Estimate:
    """Every light of a set as a point light at its direction."""
    q = Quadrature(lights.directions, lights.power, "lights", lights.method)  # seed Eq. 16
    return _renamed(reference(q, brdf, points, progress), "eq16-dirac")


def box_point(env, lights, brdf, points, progress) -> Estimate:
    """Box lighting with the BRDF at each region's representative cell."""
    sel = lights.selection
    q = Quadrature(env.directions[sel.representative], lights.power, "lights", lights.method)  # seed Eq. 18
    return _renamed(reference(q, brdf, points, progress), "eq18-box-point")


def sg_extent(lights, brdf, points, m: int) -> Estimate:
    """Each light's power over its lobes (or its vMF lobe), the BRDF integrated by ``m`` nodes per lobe."""
    lobes = lights.lobes
    if lobes is None:
        dirs, w, ptr = vmf_quadrature(lights.directions, lights.sharpness, m)
        return _grouped("sg-extent", dirs, w, lights.power, ptr, brdf, points)
    dirs, w, ptr = lobe_quadrature(lobes.direction, lobes.tangent, lobes.sigma, m)
    return _grouped("sg-extent", dirs, w, lobes.power, ptr, brdf, points)


def filtered(name: str, env, lights, brdf, points, pinv: str, cheap: bool, samples: int, seed) -> Estimate:
    """Sec. 4: the pseudo-inverse ``pinv`` as a filter on the BRDF over every cell of each region,
    or, ``cheap``, over ``samples`` cells per region drawn by stratified sampling."""
    sel = lights.selection
    w = sel.member_weights(pinv, env.partition.solid_angles, env.irradiance @ LUMINANCE_WEIGHTS)
    order = np.argsort(sel.labels, kind="stable")
    members, weights = order, w[order]
    ptr = np.concatenate([[0], np.cumsum(np.bincount(sel.labels, minlength=sel.count))])
    if cheap:
        members, weights, ptr = _subsample(members, weights, ptr, samples, seed)
    return _grouped(name, env.directions[members], weights, lights.power, ptr, brdf, points)


def lobe_quadrature(directions: np.ndarray, tangents: np.ndarray, sigma: np.ndarray, m: int):
    """About m weighted directions per lobe integrating against its Gaussian (CONV-LOBES).

    The standard planar Gaussian is integrated by a product rule: n_r rings at the Gauss-Laguerre
    nodes of s = r^2 / 2 (weight e^-s, exact for polynomials in r^2 of degree 2 n_r - 1) times
    n_phi equally spaced azimuths (staggered ring to ring), n_r = round(sqrt(m) / 2). Node (x, y)
    is scaled by sigma along (tangent, direction x tangent) and put on the sphere by the
    exponential map about the lobe's direction. A point lobe (sigma = 0), or any lobe when m < 3,
    keeps one direction, its centre.
    Returns (directions, weights summing to 1 per lobe, lobe pointers).
    """
    if m < 1:
        raise DomegaError(f"sg-extent needs --count (or --samples) >= 1 nodes per lobe, got {m}")
    n_r = max(1, int(round(np.sqrt(m) / 2.0)))
    n_phi = max(1, m // n_r)
    s, w_s = np.polynomial.laguerre.laggauss(n_r)
    ring = np.repeat(np.arange(n_r), n_phi)
    phi = (np.tile(np.arange(n_phi), n_r) + 0.5 * (ring % 2)) * (2.0 * np.pi / n_phi)
    r = np.sqrt(2.0 * s)[ring]
    unit = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)  # nodes of the standard 2D Gaussian
    unit_w = w_s[ring] / n_phi
    if n_phi < 3:  # fewer than 3 azimuths bias the mean: keep the lobe's centre only
        unit, unit_w = np.zeros((1, 2)), np.ones(1)
    point = sigma[:, 0] <= 0.0
    per = np.where(point, 1, len(unit_w))
    ptr = np.concatenate([[0], np.cumsum(per)])
    lobe = np.repeat(np.arange(len(directions)), per)
    j = np.arange(ptr[-1]) - ptr[lobe]
    x = np.where(point[lobe], 0.0, unit[np.minimum(j, len(unit_w) - 1), 0] * sigma[lobe, 0])
    y = np.where(point[lobe], 0.0, unit[np.minimum(j, len(unit_w) - 1), 1] * sigma[lobe, 1])
    w = np.where(point[lobe], 1.0, unit_w[np.minimum(j, len(unit_w) - 1)])
    # Exponential map: angle rho = |(x, y)| from the axis, towards x t + y (d x t).
    z, t = directions[lobe], tangents[lobe]
    b = complete_frame(z, t)
    rho = np.hypot(x, y)
    sinc = np.where(rho > 0.0, np.sin(rho) / np.where(rho > 0.0, rho, 1.0), 1.0)
    d = np.cos(rho)[:, None] * z + (sinc * x)[:, None] * t + (sinc * y)[:, None] * b
    return d, w, ptr


def vmf_quadrature(directions: np.ndarray, kappa: np.ndarray, m: int):
    """m equal-weight directions per light spread like a vMF lobe of concentration kappa.

    Point j of a light has cos(theta) at the lobe's (j + 1/2)/m quantile,
    cos = 1 + log(1 - u (1 - exp(-2 kappa))) / kappa, and a golden-angle azimuth, so the set is
    deterministic and the BRDF average converges to the lobe integral as m grows. A point light
    (kappa = inf) keeps its single direction.
    """
    if m < 1:
        raise DomegaError(f"sg-extent needs --count (or --samples) >= 1 points per light, got {m}")
    n = len(directions)
    kappa = np.asarray(kappa, dtype=np.float64)
    point = ~np.isfinite(kappa)
    per = np.where(point, 1, m)
    ptr = np.concatenate([[0], np.cumsum(per)])
    light = np.repeat(np.arange(n), per)
    j = np.arange(ptr[-1]) - ptr[light]
    u = (j + 0.5) / per[light]
    kk = np.where(point, 1.0, kappa)[light]
    cos = np.where(point[light], 1.0, 1.0 + np.log1p(-u * -np.expm1(-2.0 * kk)) / kk)
    cos = np.clip(cos, -1.0, 1.0)
    sin = np.sqrt(1.0 - cos * cos)
    phi = j * (np.pi * (3.0 - np.sqrt(5.0)))
    # Orthonormal frame around each light direction.
    z = directions[light]
    x, y = helper_axis_frame(z)
    d = cos[:, None] * z + (sin * np.cos(phi))[:, None] * x + (sin * np.sin(phi))[:, None] * y
    return d, 1.0 / per[light], ptr


def _renamed(est: Estimate, name: str) -> Estimate:
    return Estimate(est.radiance, name, est.model, est.brdf, est.seconds, est.pairs)


def _subsample(members, weights, ptr, m: int, seed):
    """m members per region by stratified sampling of the filter weights, each weighted 1/m."""
    if m < 1:
        raise DomegaError(f"--samples must be >= 1, got {m}")
    rng = np.random.default_rng(seed)
    new_m, new_w, new_ptr = [], [], [0]
    for g in range(len(ptr) - 1):
        mem, wt = members[ptr[g]:ptr[g + 1]], weights[ptr[g]:ptr[g + 1]]
        if len(mem) <= m:
            new_m.append(mem)
            new_w.append(wt)
        else:
            cdf = np.cumsum(wt)
            cdf /= cdf[-1]
            u = (np.arange(m) + rng.random(m)) / m
            pick = np.minimum(np.searchsorted(cdf, u, side="right"), len(mem) - 1)
            new_m.append(mem[pick])
            new_w.append(np.full(m, 1.0 / m))
        new_ptr.append(new_ptr[-1] + len(new_m[-1]))
    return np.concatenate(new_m), np.concatenate(new_w), np.array(new_ptr)


def _grouped(name, directions, weights, power, ptr, brdf, points) -> Estimate:
    k = kernels(brdf)
    p = brdf.params()
    qd = np.ascontiguousarray(directions.T)
    qw = np.ascontiguousarray(weights, dtype=np.float64)
    qe = np.ascontiguousarray(power.T)
    ptr = np.ascontiguousarray(ptr, dtype=np.int64)
    out = np.zeros((points.size, 3))
    t0 = time.perf_counter()
    for sl in _chunks(points.size, 4096):
        k.grouped_sum(p, points.normals[sl], points.view[sl], qd, qw, qe, ptr, out[sl])
    return Estimate(out, name, "box", brdf.spec, time.perf_counter() - t0, points.size * len(qw))
