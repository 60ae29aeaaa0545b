"""The block tree of the cut (selection.tree.block_tree): explicit nodes down to leaves of a block.

Oracles:

* its structure: 2 ceil(K / block) - 1 nodes whose ranges nest, leaves of whole blocks (the
  last the remainder), the order a permutation, the points the quadrature's own arrays (no copy);
* its statistics against NumPy twins over each node's cells: power summed exactly from the
  children and equal to the sum over the cells, cones that hold every cell's direction (and the
  centroid when convex), the energy centroid;
* the cut on it: the bound holds at every shading point (the same cases as tests/test_cut.py,
  with tolerances, budgets and buckets), tol = 0 is the reference sum, a budget is never passed;
* a map or a quadrature gets the block tree without a budget and the full tree with one;
* the set-up cache: a block tree read back from disk in a new process (the in-process memo
  cleared) equals the one built.
"""

from __future__ import annotations

import numpy as np
import pytest
from cut_support import MAPS, POINTS, assert_bound_within_tol, assert_within_bound, lamp_env

from domega.brdf import parse_brdf
from domega.environment import LUMINANCE_WEIGHTS, quadrature
from domega.estimator.cut import BUCKET, cut, cut_tree, final_cut
from domega.estimator.grid_tree import GridTree
from domega.estimator.reference import reference
from domega.selection import tree as tree_module
from domega.selection.tree import BLOCK, block_tree, quadrature_tree
from domega.sphere import LatLong

#: the maps, shading points and slack are tests/test_cut.py's (tests/cut_support.py)
BRDFS = ("lambert:albedo=0.2/0.5/0.9", "ggx:alpha=0.1", "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
#: the default suite bounds the block tree for GGX and Lambert + GGX (Lambert, GGX and Schlick: each cut
#: kernel compiles for tens of CPU-s); Lambert alone is slow
BOUND_CASES = [pytest.param(BRDFS[0], marks=pytest.mark.slow), BRDFS[1], BRDFS[2]]
#: tol = 0 is the reference: GGX by default, Lambert slow
EXACT_CASES = [pytest.param(BRDFS[0], marks=pytest.mark.slow), BRDFS[1]]


@pytest.fixture(scope="module", params=[(m, b) for m in MAPS for b in (8, BLOCK)], ids=lambda p: f"{p[0]}-{p[1]}")
def case(request):
    name, block = request.param
    quad = quadrature(MAPS[name]())
    return quad, block_tree(quad.directions, quad.irradiance, block), block


def test_structure_and_statistics(case):
    quad, tree, block = case
    k = quad.size
    assert tree.size == 2 * (-(-k // block)) - 1 and tree.cells == k and tree.leaf == block and tree.indexed
    assert tree.point_directions is quad.directions or np.shares_memory(tree.point_directions, quad.directions)
    np.testing.assert_array_equal(np.sort(tree.order), np.arange(k))
    np.testing.assert_array_equal(tree.directions, quad.directions[tree.order])
    inner = np.flatnonzero(~tree.is_leaf)
    lf, rt = tree.left[inner], tree.right[inner]
    np.testing.assert_array_equal(tree.start[lf], tree.start[inner])
    np.testing.assert_array_equal(tree.end[lf], tree.start[rt])
    np.testing.assert_array_equal(tree.end[rt], tree.end[inner])
    leaves = np.flatnonzero(tree.is_leaf)
    assert np.all(tree.count[leaves] <= block) and np.all(tree.start[leaves] % block == 0)
    assert np.sum(tree.count[leaves] < block) <= 1  # whole blocks, but the last
    np.testing.assert_array_equal(tree.power[inner], tree.power[lf] + tree.power[rt])
    np.testing.assert_array_equal(tree.power_abs[inner], tree.power_abs[lf] + tree.power_abs[rt])
    e = tree.irradiance
    w = np.abs(e) @ LUMINANCE_WEIGHTS
    for node in range(tree.size):
        sl = slice(tree.start[node], tree.end[node])
        np.testing.assert_allclose(tree.power[node], e[sl].sum(axis=0), rtol=1e-12, atol=1e-12 * np.abs(e).max())
        np.testing.assert_allclose(tree.power_abs[node], np.abs(e[sl]).sum(axis=0), rtol=1e-12)
        cos = tree.directions[sl] @ tree.axis[node]
        assert cos.min() >= tree.cos_beta[node]
        if tree.cos_beta[node] > 0.0:
            assert tree.centroid[node] @ tree.axis[node] >= tree.cos_beta[node]
        m = (w[sl, None] * tree.directions[sl]).sum(axis=0)
        if np.linalg.norm(m) > 1e-9 * w[sl].sum():
            np.testing.assert_allclose(tree.centroid[node], m / np.linalg.norm(m), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(tree.axis, axis=1), 1.0, atol=1e-12)
    # The packed record tells a leaf of several points (-2, bounded) from one of a single point (-1).
    rec = tree.packed[:, 15]
    np.testing.assert_array_equal(rec[inner], tree.left[inner])
    np.testing.assert_array_equal(rec[leaves], np.where(tree.count[leaves] > 1, -2.0, -1.0))


@pytest.mark.parametrize("spec", BOUND_CASES)
def test_the_bound_holds_on_the_block_tree(case, spec):
    quad, tree, block = case
    brdf = parse_brdf(spec)
    ref = reference(quad, brdf, POINTS).radiance
    for tol, budget, bucket in [(0.02, None, BUCKET), (0.2, None, BUCKET), (1.0, None, BUCKET), (0.05, None, 0),
                                (0.0, 9, None), (0.05, 60, None), (0.02, None, 500)]:
        est = cut(tree, brdf, POINTS, tol=tol, budget=budget, **({} if bucket is None else {"bucket": bucket}))
        assert_within_bound(est, ref, f"tol {tol}, budget {budget}, bucket {bucket}")
        stopped = est.evaluated + block + 2 <= est.budget  # neither a child pair nor a block was refused
        assert_bound_within_tol(est, tol, stopped)


@pytest.mark.parametrize("spec", EXACT_CASES)
def test_tol_zero_on_the_block_tree_is_the_reference(case, spec):
    quad, tree, _ = case
    brdf = parse_brdf(spec)
    ref = reference(quad, brdf, POINTS).radiance
    for bucket in (0, BUCKET, 10**9):  # a block's points are summed whatever the bucket
        est = cut(tree, brdf, POINTS, tol=0.0, bucket=bucket)
        np.testing.assert_allclose(est.radiance, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())
        assert np.all(est.bound == 0.0) and np.all(est.leaves <= est.evaluated)
        assert np.all(est.evaluated <= tree.size + tree.cells)


def test_the_final_cut_of_a_block_tree_covers_each_cell_once():
    quad = quadrature(MAPS["healpix"]())
    tree = block_tree(quad.directions, quad.irradiance, 8)
    brdf = parse_brdf(BRDFS[1])
    est, ptr, idx, val = final_cut(tree, brdf, POINTS, capacity=4)
    plain = cut(tree, brdf, POINTS)
    assert np.array_equal(est.radiance, plain.radiance)
    sums = np.array([val[ptr[s]:ptr[s + 1]].sum(axis=0) for s in range(POINTS.size)])
    np.testing.assert_allclose(sums, plain.radiance, rtol=1e-12, atol=1e-300)
    for s in range(0, POINTS.size, 5):
        if est.cut_size[s] == 0:  # w_o below the horizon: nothing
            continue
        e = idx[ptr[s]:ptr[s + 1]]
        covered = np.concatenate([np.arange(tree.start[i], tree.end[i]) for i in e[e >= 0]] + [-e[e < 0] - 1])
        assert np.array_equal(np.sort(covered), np.arange(tree.cells))


def test_which_tree_a_map_gets():
    env = lamp_env(LatLong(32, 16), 4)
    # A lat-long map under the box reading gets the grid tree (issue 13: tests/test_cut_grid.py); the
    # same quadrature held as arrays, like every other partition and reading, the block tree.
    assert isinstance(cut_tree(env), GridTree) and cut_tree(env).leaf == BLOCK
    np.testing.assert_array_equal(cut(env, parse_brdf(BRDFS[1]), POINTS, tol=0.1).radiance,
                                  cut(cut_tree(env), parse_brdf(BRDFS[1]), POINTS, tol=0.1).radiance)
    quad = quadrature(env).as_arrays()
    brdf = parse_brdf(BRDFS[1])
    assert cut_tree(quad).leaf == BLOCK and cut_tree(quad, split="midpoint").leaf == 1
    a = cut(quad, brdf, POINTS, tol=0.1)
    np.testing.assert_array_equal(a.radiance, cut(quadrature_tree(quad, block=BLOCK), brdf, POINTS, tol=0.1).radiance)
    b = cut(quad, brdf, POINTS, tol=0.1, budget=40)  # a budget counts nodes: the full tree
    np.testing.assert_array_equal(b.radiance, cut(quadrature_tree(quad), brdf, POINTS, tol=0.1, budget=40).radiance)
    c = cut(quad, brdf, POINTS, tol=0.1, bucket=0)  # every node split: the full tree
    np.testing.assert_array_equal(c.radiance, cut(quadrature_tree(quad), brdf, POINTS, tol=0.1, bucket=0).radiance)


def test_a_block_tree_read_from_the_cache_is_the_one_built(tmp_path, monkeypatch):
    monkeypatch.setenv("DOMEGA_CACHE", str(tmp_path))
    quad = quadrature(lamp_env(LatLong(512, 256), 6))  # past the cache's SMALL: kept on disk
    built = block_tree(quad.directions, quad.irradiance, BLOCK)
    first = quadrature_tree(quad, block=BLOCK)
    assert list((tmp_path / "setup").glob("tree-*"))
    tree_module._trees.clear()  # a new process: nothing in memory
    tree_module._by_digest.clear()
    again = quadrature_tree(quad, block=BLOCK)
    assert again is not first
    for name in ("order", "start", "end", "left", "right", "power", "power_abs", "centroid", "axis", "cos_beta",
                 "sin_beta", "beta"):
        np.testing.assert_array_equal(getattr(again, name), getattr(built, name), err_msg=name)
    assert again.leaf == BLOCK and again.indexed
