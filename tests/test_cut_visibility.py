"""The light-tree cut with visibility, Lightcuts-style (issue 15 item 3; CONV-CUT, CONV-VISIBILITY).

Oracles: the plain cut (nothing to occlude: the cut with visibility is it to rounding; the final
cut's elements sum to it), the same cut recorded with a capacity too small (grown: the same
elements), and the visibility reference ``eq7-weighted`` on Spot and a ground plane, which the
cut approximates (each element's V is its representative's) within a measured tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import LUMINANCE_WEIGHTS, read
from domega.environment.procedural import sky
from domega.errors import DomegaError
from domega.estimator.cut import cut, cut_tree, final_cut
from domega.estimator.visibility import VISIBLE_ESTIMATORS, cut_visible, estimate_visible
from domega.scene import Scene, Tracer, mesh_from_arrays
from domega.shading import ShadingPoints
from domega.shading.scene import scene_points
from test_scene import shared_mesh

#: the cut with visibility on Spot + ground (sky 64x32, 12x12 pixels) against the visibility
#: reference, relative L2 error of the luminance over the 78 points: measured 1.5% (Lambert) and
#: 0.16% (GGX 0.2) at this size (1.6% and 1.0% at 24x24); the plain cut there errs 39% and 12%
CUT_VIS_RTOL = 0.04
#: the same terms summed in another order (the final cut's elements against the cut's own sums)
ORDER_RTOL = 1e-12
SPECS = ("lambert:albedo=0.5", "ggx:alpha=0.2")
#: the properties that hold whatever the lobe (nothing to occlude is the plain cut; the final cut sums
#: to it): GGX by default, Lambert slow (each cut kernel compiles for tens of CPU-s; the default suite
#: runs the Lambert cut with visibility against its reference below, on the shared Spot mesh)
PLAIN_SPECS = [pytest.param(SPECS[0], marks=pytest.mark.slow), SPECS[1]]


def open_points(n: int = 40, seed: int = 3) -> tuple[ShadingPoints, Tracer]:
    """Points on one triangle facing +Y with nothing above it: every shadow ray escapes."""
    tri = mesh_from_arrays([[-1.0, 0, 1], [1, 0, 1], [0, 0, -1]], [[0, 1, 2]])
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(-0.2, 0.2, n), np.zeros(n), rng.uniform(-0.2, 0.2, n)])
    view = rng.normal(size=(n, 3))
    view[:, 1] = np.abs(view[:, 1]) + 0.2
    up = np.tile([0.0, 1.0, 0.0], (n, 1))
    return ShadingPoints(up, view, positions=pos, geometric_normals=up), Tracer(tri)


def lum(x):
    return x @ LUMINANCE_WEIGHTS


@pytest.mark.parametrize("spec", PLAIN_SPECS)
def test_nothing_to_occlude_gives_the_plain_cut(spec):
    pts, tracer = open_points()
    env, brdf = sky(64, 32), parse_brdf(spec)
    est, aov = cut_visible(env, brdf, pts, tracer, aov=True)
    plain = cut(read(env).quadrature, brdf, pts)
    assert np.allclose(est.radiance, plain.radiance, rtol=ORDER_RTOL, atol=0)
    assert est.shadow_rays > 0 and np.allclose(aov, 1.0, rtol=ORDER_RTOL, atol=0)
    assert "cut" in VISIBLE_ESTIMATORS


def test_coherent_points_in_chunks_give_the_plain_cut(monkeypatch):
    """More than a slab of points with smoothly varying views (so each point's cut starts from its
    predecessor's, CONV-CUT "Coherence"), on a map whose K makes a ray budget's chunk smaller than a
    slab: the chunks are whole slabs, so cut_visible with nothing in the way is still the plain cut
    (a 16-point first chunk had moved the slabs' seeds: 4.8e-4 relative, found in review)."""
    from domega.estimator import visibility
    from domega.estimator.cut import SLAB

    pts0, tracer = open_points(n=3 * SLAB + 20)
    t = np.linspace(0.0, 1.2, pts0.size)
    view = np.column_stack([np.sin(t), np.cos(t) + 0.3, 0.2 * np.sin(3 * t)])
    pts = ShadingPoints(pts0.normals, view / np.linalg.norm(view, axis=1, keepdims=True), positions=pts0.positions,
                        geometric_normals=pts0.geometric_normals)
    env, brdf = sky(512, 256), parse_brdf("ggx:alpha=0.2")
    plain = cut(read(env).quadrature, brdf, pts)
    monkeypatch.setattr(visibility, "RAYS_PER_CHUNK", 16 * 512 * 256)  # the old first chunk: 16 points
    est, _ = cut_visible(env, brdf, pts, tracer)
    assert np.allclose(est.radiance, plain.radiance, rtol=ORDER_RTOL, atol=0)


@pytest.mark.parametrize("spec", PLAIN_SPECS)
def test_the_final_cut_sums_to_the_cut_and_recording_leaves_it_unchanged(spec):
    pts, _ = open_points(seed=5)
    env, brdf = sky(64, 32), parse_brdf(spec)
    tree = cut_tree(read(env).quadrature)
    plain = cut(tree, brdf, pts)
    est, ptr, idx, val = final_cut(tree, brdf, pts, capacity=4)  # too small: redone wider
    assert np.array_equal(est.radiance, plain.radiance) and np.array_equal(est.evaluated, plain.evaluated)
    assert np.array_equal(np.diff(ptr), est.cut_size) and est.cut_size.max() > 4
    sums = np.array([val[ptr[s]:ptr[s + 1]].sum(axis=0) for s in range(pts.size)])
    assert np.allclose(sums, plain.radiance, rtol=ORDER_RTOL, atol=0)
    # Nodes index the tree, bucket points its positions; each cell is covered once per point.
    assert (idx < tree.size).all() and (-idx - 1 < tree.cells).all()
    for s in range(0, pts.size, 7):
        e = idx[ptr[s]:ptr[s + 1]]
        covered = np.concatenate([np.arange(tree.start[i], tree.end[i]) for i in e[e >= 0]] + [-e[e < 0] - 1])
        assert np.array_equal(np.sort(covered), np.arange(tree.cells))
    for cap in (1, int(est.cut_size.max())):
        _, ptr2, idx2, val2 = final_cut(tree, brdf, pts, capacity=cap)
        assert np.array_equal(ptr, ptr2) and np.array_equal(idx, idx2) and np.array_equal(val, val2)


@pytest.fixture(scope="module")
def spot_points():
    scene = Scene(shared_mesh("spot"), ground=True)
    tracer = scene.tracer()
    return scene_points(scene, 12, "persp", tracer=tracer).points, tracer


@pytest.mark.parametrize("spec", SPECS)
def test_cut_with_visibility_approximates_the_visibility_reference(spot_points, spec):
    pts, tracer = spot_points
    env, brdf = sky(64, 32), parse_brdf(spec)
    ref, _ = estimate_visible("eq7-weighted", env, brdf, pts, tracer)
    est, aov = estimate_visible("cut", env, brdf, pts, tracer, aov=True)
    plain = cut(read(env).quadrature, brdf, pts)

    def err(x):
        return np.linalg.norm(lum(x) - lum(ref.radiance)) / np.linalg.norm(lum(ref.radiance))

    assert err(est.radiance) < CUT_VIS_RTOL, err(est.radiance)
    assert err(plain.radiance) > 5 * err(est.radiance)  # the shadows are what it gets right
    assert (est.radiance <= plain.radiance * (1 + ORDER_RTOL) + 1e-300).all()  # V <= 1 on a positive map
    assert aov.min() < 0.5 and aov.max() <= 1.0 + ORDER_RTOL


def test_budget_and_tol_reach_the_cut(spot_points):
    pts, tracer = spot_points
    env, brdf = sky(64, 32), parse_brdf("ggx:alpha=0.2")
    a, _ = estimate_visible("cut", env, brdf, pts, tracer, count=8)
    assert a.pairs <= 8 * pts.size
    b, _ = estimate_visible("cut", env, brdf, pts, tracer, tol=0.0)  # every cell: the reference's rays
    ref, _ = estimate_visible("eq7-weighted", env, brdf, pts, tracer)
    assert np.allclose(b.radiance, ref.radiance, rtol=1e-9, atol=1e-14)
    with pytest.raises(DomegaError, match="visibility-samples"):  # one ray per element: s cannot be honoured
        estimate_visible("cut", env, brdf, pts, tracer, samples=4)


@pytest.mark.parametrize("budget", [None, 40])
def test_with_nothing_to_occlude_a_budget_gives_the_plain_cut_too(budget):
    """The cut with visibility runs on the tree the plain cut picks (tree_block): with a budget the
    full tree, whose cut spends the budget on nodes, not on a block's points."""
    pts, tracer = open_points()
    env, brdf = sky(64, 32), parse_brdf("ggx:alpha=0.2")
    plain = cut(env, brdf, pts, budget=budget)
    seen, _ = cut_visible(env, brdf, pts, tracer, budget=budget)
    np.testing.assert_allclose(seen.radiance, plain.radiance, rtol=1e-12, atol=1e-300)


def test_a_slab_of_wide_cuts_traces_its_rays_in_batches_of_the_ray_bound(spot_points, monkeypatch):
    """A chunk is whole slabs of the cut's coherence, so its elements may outnumber RAYS_PER_CHUNK (a
    slab of 64 cuts of up to K elements each): its rays go to the tracer in batches of at most
    RAYS_PER_CHUNK, and the result, with shadows, is the one-batch result to the bit."""
    from domega.estimator import visibility

    pts, tracer = spot_points
    env, brdf = sky(64, 32), parse_brdf("ggx:alpha=0.2")
    whole, whole_aov = cut_visible(env, brdf, pts, tracer, aov=True)
    limit = 100  # far below a slab's rays (64 points x cuts of tens of elements)
    batches = []
    occluded = tracer.occluded

    def recording(origins, directions):
        batches.append(len(origins))
        return occluded(origins, directions)

    monkeypatch.setattr(visibility, "RAYS_PER_CHUNK", limit)
    monkeypatch.setattr(tracer, "occluded", recording)
    split, split_aov = cut_visible(env, brdf, pts, tracer, aov=True)
    assert max(batches) <= limit and len(batches) > 2 * 2  # several batches per chunk (a chunk is one slab here)
    assert sum(batches) == split.shadow_rays == whole.shadow_rays
    assert np.array_equal(split.radiance, whole.radiance) and np.array_equal(split_aov, whole_aov)
    assert (whole.radiance < cut(read(env).quadrature, brdf, pts).radiance).any()  # there are shadows
