"""The reflection sum with visibility: the seed's footnote 1, F_r a function of x that includes
the scene's visibility.

    I(x, w_o) = sum_k R^Delta_k F_r(w_o, omega_k, n) V_k(x)                  (reference)
    I(x, w_o) = sum_l Rbar^Delta_l F_r(w_o, omega_l, n) V_l(x)              (a light set)

V comes from shadow rays against the scene (the mesh and the ground; :class:`domega.scene.Tracer`),
cast from x moved off its surface along the geometric normal. docs/conventions.md CONV-VISIBILITY
defines V over a cell of finite extent: with ``samples`` s = m^2 (``--visibility-samples``), V_k is
the solid-angle weighted mean of V at the centres of the m x m sub-cells of cell k
(``partition.refined(m)``: deterministic strata); s = 1 is one ray through the cell's centre.
Every quadrature point of a reading (the bilinear reading's sub-cells, a box reading's
sub-cells) takes the V of the map cell it lies in (``Reading.cells``). A light takes one ray
toward the direction its BRDF is evaluated at, or, for a box light with s > 1, s rays toward
member cells of its region picked at the (i + 1/2)/s quantiles of the region's luminance
R^Delta, each weighted 1/s: soft shadows from region lights, a hard one from a point light.
The light-tree ``cut`` (:func:`cut_visible`) takes one ray per element of each point's final cut,
Lightcuts-style (CONV-CUT): a node's centroid stands for the node, a bucket's cells are exact.

Memory stays bounded: points are taken in chunks of C, with C x G x s (G groups: cells or
lights) at most :data:`RAYS_PER_CHUNK` rays; the P x K visibility is never stored whole. Groups
wholly below a point's shading horizon cast no ray (every lobe is zero there). The sum itself is
the generated kernel of ``templates/visibility.py`` for the BRDF: the same lobe sources as the
reference, with V as a weight per (point, group). Deterministic: the rays of a chunk do not
depend on the thread count, and each point is summed by one thread in a fixed order.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..environment import LUMINANCE_WEIGHTS, Quadrature, read
from ..errors import DomegaError
from ..progress import bar as progress_bar
from .build import generate
from .reference import TILE, Estimate, _tiling, tiled

#: shadow rays per chunk of points (memory: about 60 bytes per ray)
RAYS_PER_CHUNK = 1 << 21
#: the estimators that have a visibility path
VISIBLE_ESTIMATORS = ("eq7-weighted", "eq16-dirac", "eq18-box-point", "cut")


@dataclass(frozen=True, eq=False)
class VisibilityGroups:
    """G groups of shadow-ray directions, each with weights summing to 1, and the group of every
    quadrature point. A group is tested at a point with normal n only if n . axis > -reach."""

    directions: np.ndarray  # (R, 3) unit, world frame
    weights: np.ndarray  # (R,)
    ptr: np.ndarray  # (G + 1,) rays of group g: ptr[g] .. ptr[g + 1] - 1
    axis: np.ndarray  # (G, 3) unit
    reach: np.ndarray  # (G,) >= |d - axis| for every quadrature direction d of the group
    group_of: np.ndarray  # (M,) the group of each quadrature point

    @property
    def size(self) -> int:
        return len(self.ptr) - 1


def check_samples(samples: int) -> int:
    """``--visibility-samples`` as a perfect square >= 1 (the m x m strata of a cell)."""
    s = int(samples)
    m = int(round(np.sqrt(s)))
    if s < 1 or m * m != s:
        raise DomegaError(f"--visibility-samples must be a square number (1, 4, 9, 16, ...: m x m strata per cell), "
                          f"got {samples}")
    if s > 256:
        raise DomegaError(f"--visibility-samples {s} casts {s} rays per cell and point; at most 256")
    return s


def cell_groups(env, reading, samples: int = 1) -> VisibilityGroups:
    """One group per cell of ``env``: its centre ray, or the centres of its m x m sub-cells."""
    s = check_samples(samples)
    p = env.partition
    quad = reading.quadrature
    group_of = np.asarray(reading.cells, dtype=np.int64)
    axis = env.directions
    if s == 1:
        dirs, w, ptr = axis, np.ones(p.size), np.arange(p.size + 1)
    else:
        m = p.valid_factor(int(round(np.sqrt(s))))
        fine = p.refined(m)
        cells = np.arange(fine.size)
        parent = p.coarse_index(cells, m)
        order = np.argsort(parent, kind="stable")
        sa = fine.solid_angles_of(cells[order])
        dirs = fine.directions_of(cells[order]) @ env.to_world.T
        counts = np.bincount(parent, minlength=p.size)
        ptr = np.concatenate([[0], np.cumsum(counts)])
        w = sa / np.repeat(np.add.reduceat(sa, ptr[:-1]), counts)
    reach = np.zeros(p.size)
    np.maximum.at(reach, group_of, np.linalg.norm(quad.directions - axis[group_of], axis=1))
    return VisibilityGroups(np.ascontiguousarray(dirs), w, ptr, axis, reach + 1e-9, group_of)


def light_groups(lights, directions: np.ndarray, env, samples: int = 1) -> VisibilityGroups:
    """One group per light: a ray toward ``directions[l]`` (where its BRDF is evaluated), or for a
    box light with s > 1, s rays over its region (module docstring)."""
    s = check_samples(samples)
    n = len(directions)
    sel = lights.selection
    if s == 1 or sel.kind != "box":
        return VisibilityGroups(np.ascontiguousarray(directions), np.ones(n), np.arange(n + 1), directions,
                                np.full(n, 1e-9), np.arange(n))
    lum = np.maximum(env.irradiance @ LUMINANCE_WEIGHTS, 0.0)
    order = np.lexsort((np.arange(len(sel.labels)), sel.labels))
    labels = sel.labels[order]
    starts = np.searchsorted(labels, np.arange(n))
    ends = np.searchsorted(labels, np.arange(n), side="right")
    dirs, ptr = [], [0]
    for l in range(n):
        members = order[starts[l]:ends[l]]
        cum = np.cumsum(lum[members])
        if len(members) == 0:
            picks = np.zeros(0, dtype=np.int64)
        elif cum[-1] <= 0.0:
            picks = members[np.minimum((np.arange(s) + 0.5) * len(members) / s, len(members) - 1).astype(np.int64)]
        else:
            q = (np.arange(s) + 0.5) / s * cum[-1]
            picks = members[np.minimum(np.searchsorted(cum, q), len(members) - 1)]
        if len(picks) == 0:
            picks = np.zeros(0, dtype=np.int64)
            dirs.append(directions[l][None])
        else:
            dirs.append(env.directions[picks])
        ptr.append(ptr[-1] + len(dirs[-1]))
    ptr = np.asarray(ptr)
    d = np.concatenate(dirs)
    w = 1.0 / np.repeat(np.diff(ptr), np.diff(ptr))
    return VisibilityGroups(np.ascontiguousarray(d), w, ptr, directions, np.full(n, 1e-9), np.arange(n))


def visible_reference(quad: Quadrature, brdf, points, tracer, groups: VisibilityGroups, *, name: str = "reference",
                      model: str | None = None, progress: bool | None = None, aov: bool = False):
    """sum_k e_k F_r(w_o, d_k, n) V_{group(k)}(x) for every point (module docstring).

    Returns the :class:`Estimate` and, with ``aov``, the visibility AOV per point (the
    unshadowed fraction of the cosine-weighted irradiance, in luminance), else None.
    """
    if points.positions is None:
        raise DomegaError("visibility needs shading points with positions (points on a scene)")
    k = generate(brdf, "visibility")
    p = brdf.params().astype(np.float64)
    d, e, axis, sin = tiled(quad, TILE, np.float64)
    order = _tiling(quad, TILE)[0]
    group = np.zeros(len(d[0]), dtype=np.int64)
    group[:quad.size] = groups.group_of[order]
    gn = points.geometric_normals if points.geometric_normals is not None else points.normals
    origins = tracer.shadow_origins(points.positions, gn)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view)
    out = np.zeros((points.size, 3))
    vis_aov = np.zeros(points.size) if aov else None
    if aov:
        from ..brdf import parse_brdf

        lam = generate(parse_brdf("lambert:albedo=1"), "visibility")
        lam_p = parse_brdf("lambert:albedo=1").params().astype(np.float64)
    rays_per_point = max(1.0, len(groups.directions) * 0.5)
    chunk = int(max(1, min(4096, RAYS_PER_CHUNK // rays_per_point)))
    t0 = time.perf_counter()
    rays = 0
    show = (points.size * rays_per_point > 2e8) if progress is None else progress
    with progress_bar(points.size, f"visibility ({len(groups.directions)} rays per point at most)", "pt",
                      show=show) as bar:
        for start in range(0, points.size, chunk):
            sl = slice(start, min(points.size, start + chunk))
            vis = block_visibility(points.normals[sl], origins[sl], cos_o[sl], tracer, groups)
            rays += vis[1]
            k.visible_sum(p, points.normals[sl], points.view[sl], cos_o[sl], *d, *e, group, vis[0], axis, sin,
                          TILE, 0.0, out[sl])
            if aov:
                lit = np.zeros((sl.stop - sl.start, 3))
                full = np.zeros_like(lit)
                lam.visible_sum(lam_p, points.normals[sl], points.normals[sl], np.ones(sl.stop - sl.start), *d, *e,
                                group, vis[0], axis, sin, TILE, 0.0, lit)
                lam.visible_sum(lam_p, points.normals[sl], points.normals[sl], np.ones(sl.stop - sl.start), *d, *e,
                                group, np.ones_like(vis[0]), axis, sin, TILE, 0.0, full)
                a, b = lit @ LUMINANCE_WEIGHTS, full @ LUMINANCE_WEIGHTS
                vis_aov[sl] = np.where(b > 0.0, a / np.where(b > 0.0, b, 1.0), 1.0)
            bar.update(sl.stop - sl.start)
    seconds = time.perf_counter() - t0
    est = VisibleEstimate(out, name, model or quad.model, brdf.spec, seconds, points.size * quad.size,
                          shadow_rays=rays)
    return est, vis_aov


@dataclass(frozen=True, eq=False)
class VisibleEstimate(Estimate):
    """An :class:`Estimate` with the number of shadow rays it cast."""

    shadow_rays: int = 0


def block_visibility(normals, origins, cos_o, tracer, groups: VisibilityGroups) -> tuple[np.ndarray, int]:
    """V (C, G) for a chunk of points (0 where a group was not needed) and the rays cast."""
    o, d, point, group, weight = _rays(normals, origins, cos_o, groups.axis, groups.reach, groups.ptr,
                                       groups.directions, groups.weights)
    occluded = tracer.occluded(o, d)
    vis = np.zeros((len(normals), groups.size))
    _scatter(point, group, weight, occluded, vis)
    return vis, len(o)


@njit(cache=True)
def _rays(normals, origins, cos_o, axis, reach, ptr, dirs, weights):
    """The shadow rays of a chunk: for every (point, group) above the horizon, the group's rays
    (float32 origins and directions for Embree), with the point, group and weight of each."""
    c, g = normals.shape[0], axis.shape[0]
    n = 0
    for i in range(c):
        if cos_o[i] <= 0.0:
            continue
        for j in range(g):
            if normals[i, 0] * axis[j, 0] + normals[i, 1] * axis[j, 1] + normals[i, 2] * axis[j, 2] > -reach[j]:
                n += ptr[j + 1] - ptr[j]
    o = np.empty((n, 3), np.float32)
    d = np.empty((n, 3), np.float32)
    point = np.empty(n, np.int64)
    group = np.empty(n, np.int64)
    weight = np.empty(n)
    r = 0
    for i in range(c):
        if cos_o[i] <= 0.0:
            continue
        for j in range(g):
            if normals[i, 0] * axis[j, 0] + normals[i, 1] * axis[j, 1] + normals[i, 2] * axis[j, 2] > -reach[j]:
                for q in range(ptr[j], ptr[j + 1]):
                    o[r, 0], o[r, 1], o[r, 2] = origins[i, 0], origins[i, 1], origins[i, 2]
                    d[r, 0], d[r, 1], d[r, 2] = dirs[q, 0], dirs[q, 1], dirs[q, 2]
                    point[r], group[r], weight[r] = i, j, weights[q]
                    r += 1
    return o, d, point, group, weight


@njit(cache=True)
def _scatter(point, group, weight, occluded, vis):
    """vis[point, group] += weight where the ray is not occluded (fixed order)."""
    for r in range(point.shape[0]):
        if not occluded[r]:
            vis[point[r], group[r]] += weight[r]


def estimate_visible(name: str, env, brdf, points, tracer, lights=None, *, model: str = "box",
                     subdivisions: int | None = None, samples: int = 1, progress: bool | None = None,
                     aov: bool = False, tol: float | None = None, count: int | None = None):
    """Estimator ``name`` with visibility (one of :data:`VISIBLE_ESTIMATORS`), on the reading;
    ``tol`` and ``count`` (its node budget) are the cut's."""
    from ..selection.reading import read_lights

    if name == "cut":
        if samples != 1:  # a flag the cut cannot honour is refused, not ignored
            raise DomegaError(f"--visibility-samples {samples} is for cells and lights; the cut casts one ray per "
                              "element of its final cut (CONV-CUT): leave it out, or use --estimator eq7-weighted")
        return cut_visible(env, brdf, points, tracer, model=model, subdivisions=subdivisions, tol=tol, budget=count,
                           progress=progress, aov=aov)
    if name not in VISIBLE_ESTIMATORS:
        raise DomegaError(f"--estimator {name} has no visibility path yet, and this scene shadows itself; use one of "
                          f"{', '.join(VISIBLE_ESTIMATORS)} (or the sphere without --ground)")
    reading = read(env, model, subdivisions)
    if name == "eq7-weighted":
        groups = cell_groups(env, reading, samples)
        return visible_reference(reading.quadrature, brdf, points, tracer, groups, name=name, model=reading.model,
                                 progress=progress, aov=aov)
    if lights is None:
        raise DomegaError(f"--estimator {name} needs a light set (--lights lights.json)")
    lights = read_lights(lights, reading)
    rmap = reading.map
    if name == "eq16-dirac":
        dirs = lights.directions  # seed Eq. 16
    else:
        if lights.selection.kind != "box":
            raise DomegaError(f"--estimator {name} needs a box light set (median_cut, variance, kmeans, equal_area); "
                              f"{lights.method} is a Dirac set")
        dirs = rmap.directions[lights.selection.representative]  # seed Eq. 18
    q = Quadrature(np.ascontiguousarray(dirs), np.ascontiguousarray(lights.power), "lights", lights.method)
    groups = light_groups(lights, dirs, rmap, samples)
    return visible_reference(q, brdf, points, tracer, groups, name=name, model=reading.model, progress=progress,
                             aov=aov)


def shade_surfaces(name: str, env, brdfs: dict, points, surface: np.ndarray, tracer, lights=None, *,
                   model: str = "box", subdivisions: int | None = None, samples: int = 1,
                   progress: bool | None = None, tol: float | None = None, count: int | None = None):
    """Estimator ``name`` with visibility at points on several surfaces, each with its BRDF
    (``brdfs``: surface id -> BRDF; ``surface`` (P,) the id of each point). Returns the radiance
    (P, 3), the visibility AOV (P,) and the estimates of the surfaces."""
    import dataclasses

    radiance = np.zeros((points.size, 3))
    visibility = np.ones(points.size)
    estimates = []
    for sid, brdf in brdfs.items():
        idx = np.flatnonzero(surface == sid)
        if len(idx) == 0:
            continue
        sub = dataclasses.replace(points, normals=points.normals[idx], view=points.view[idx],
                                  pixels=None if points.pixels is None else points.pixels[idx],
                                  positions=points.positions[idx],
                                  geometric_normals=None if points.geometric_normals is None
                                  else points.geometric_normals[idx])
        est, vis = estimate_visible(name, env, brdf, sub, tracer, lights, model=model, subdivisions=subdivisions,
                                    samples=samples, progress=progress, aov=True, tol=tol, count=count)
        radiance[idx] = est.radiance
        visibility[idx] = vis
        estimates.append(est)
    return radiance, visibility, estimates


def cut_visible(env, brdf, points, tracer, *, model: str = "box", subdivisions: int | None = None,
                tol: float | None = None, budget: int | None = None, progress: bool | None = None,
                aov: bool = False):
    """The light-tree cut with visibility, Lightcuts-style (CONV-VISIBILITY, CONV-CUT).

    The cut of each point is chosen as without visibility (its node bound assumes V <= 1, so
    the bound and the cut are those of the unshadowed sum); then every element of its final cut
    (:func:`domega.estimator.cut.final_cut`) takes one shadow ray from the point's offset origin:
    a node toward its energy centroid (where its F_r is evaluated: the representative's
    visibility stands for the node's), a point of a bucket toward its own direction (exact per
    point). Each term is multiplied by its V and the terms summed per point. Elements with a
    zero term (below the horizon) cast no ray. Points in chunks of whole slabs of about
    :data:`RAYS_PER_CHUNK` elements (the first chunk one slab, the next sized from the widest cut
    seen), their rays traced in batches of at most :data:`RAYS_PER_CHUNK` (a slab of wide cuts holds
    more). With nothing in the way it is the plain cut to rounding. Returns the
    :class:`VisibleEstimate` and, with ``aov``, the visibility AOV (the same cut for Lambert of
    albedo 1 seen along the normal: shadowed over unshadowed luminance).
    """
    from .cut import DEFAULT_TOL, SLAB, cut_tree, tree_block

    if points.positions is None:
        raise DomegaError("visibility needs shading points with positions (points on a scene)")
    reading = read(env, model, subdivisions)
    tree = cut_tree(reading.quadrature, block=tree_block(budget))  # the plain cut's tree, budget or not
    tol = DEFAULT_TOL if tol is None else tol
    gn = points.geometric_normals if points.geometric_normals is not None else points.normals
    origins = tracer.shadow_origins(points.positions, gn)
    out = np.zeros((points.size, 3))
    vis_aov = np.zeros(points.size) if aov else None
    if aov:
        from ..brdf import parse_brdf

        lam = parse_brdf("lambert:albedo=1")
    evaluated = 0
    rays = 0
    # Chunks of whole slabs of the cut's coherence (cut.SLAB points, aligned to the first point), so that
    # each point's cut starts from the same shared cut as in the plain cut (CONV-CUT, "Coherence"); the
    # first chunk is one slab (a cut has at most K elements), the later ones sized by the widest cut seen.
    chunk = SLAB
    t0 = time.perf_counter()
    show = (points.size > 200_000) if progress is None else progress
    with progress_bar(points.size, "cut with visibility", "pt", show=show) as bar:
        start = 0
        while start < points.size:
            sl = slice(start, min(points.size, start + chunk))
            est, n_rays, widest = _cut_visible_chunk(tree, brdf, points.normals[sl], points.view[sl], origins[sl],
                                                     tracer, tol, budget, out[sl])
            evaluated += int(est.evaluated.sum())
            rays += n_rays
            if aov:
                c = sl.stop - sl.start
                lit, full = np.zeros((c, 3)), np.zeros((c, 3))
                _, n_lam, _ = _cut_visible_chunk(tree, lam, points.normals[sl], points.normals[sl], origins[sl],
                                                 tracer, tol, budget, lit, full)
                rays += n_lam
                a, b = lit @ LUMINANCE_WEIGHTS, full @ LUMINANCE_WEIGHTS
                vis_aov[sl] = np.where(b > 0.0, a / np.where(b > 0.0, b, 1.0), 1.0)
            bar.update(sl.stop - sl.start)
            start = sl.stop
            chunk = SLAB * int(max(1, min(4096, RAYS_PER_CHUNK // max(1, widest)) // SLAB))
    seconds = time.perf_counter() - t0
    est = VisibleEstimate(out, "cut", reading.model, brdf.spec, seconds, evaluated, shadow_rays=rays)
    return est, vis_aov


def _cut_visible_chunk(tree, brdf, normals, view, origins, tracer, tol, budget, out, unshadowed=None):
    """One chunk of :func:`cut_visible`: its final cuts, their shadow rays, out = sum V x term
    (and ``unshadowed`` = sum of the terms, if given). Returns (CutEstimate, rays, widest cut).

    The chunk is whole slabs of the cut's coherence, so its elements may outnumber
    :data:`RAYS_PER_CHUNK` (up to a slab of cuts of K elements); its rays are traced in batches of at
    most that many, in element order (each ray's V is its own, so the batches do not change it).
    """
    from types import SimpleNamespace

    from .cut import final_cut

    pts = SimpleNamespace(normals=normals, view=view, size=len(normals))
    est, ptr, idx, val = final_cut(tree, brdf, pts, tol, budget)
    live = np.flatnonzero(np.any(val != 0.0, axis=1))  # a zero term needs no ray
    v = np.zeros(len(idx))
    for a in range(0, len(live), RAYS_PER_CHUNK):
        batch = live[a:a + RAYS_PER_CHUNK]
        e = idx[batch]
        dirs = np.where((e >= 0)[:, None], tree.centroid[np.maximum(e, 0)], tree.directions[np.maximum(-e - 1, 0)])
        point = np.searchsorted(ptr, batch, side="right") - 1  # element ptr[s] .. ptr[s + 1] - 1 is point s's
        v[batch] = ~tracer.occluded(origins[point], dirs)
    _segment_sums(ptr, val, v, out)
    if unshadowed is not None:
        _segment_sums(ptr, val, np.ones(len(idx)), unshadowed)
    return est, len(live), int(est.cut_size.max(initial=0))


@njit(cache=True)
def _segment_sums(ptr, val, v, out):
    """out[s] = sum of v[e] val[e] over point s's elements ptr[s]:ptr[s + 1], in order."""
    for s in range(out.shape[0]):
        r, g, b = 0.0, 0.0, 0.0
        for e in range(ptr[s], ptr[s + 1]):
            r += v[e] * val[e, 0]
            g += v[e] * val[e, 1]
            b += v[e] * val[e, 2]
        out[s, 0], out[s, 1], out[s, 2] = r, g, b
