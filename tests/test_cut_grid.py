"""The grid tree of the cut (estimator.grid_tree): a lat-long map's tiles as leaves, read in place.

* its invariants: N = 2T - 1 nodes, every tile one leaf, node counts and powers the sums of their
  children's (float32 records: within the stated rounding), every cell's direction inside its
  node's cone as stored (the float32 axis and cos beta, CONV-CUT "the grid tree"), leaf powers the
  staged cells' own sums;
* the float32 slack: ``cap_range_eps`` and ``half_range`` from a float32-rounded (not unit) axis
  enclose the exact ranges over the cone at every sampled direction;
* the cut over it: the bound holds at every shading point against the reference, on small maps
  with a yaw, negative pixels kept and ragged widths; ``tol = 0`` is the reference to rounding;
  the final cut covers each cell once; bitwise the same for 1 or 2 threads;
* the set-up cache: a tree read back is the one built; a corrupt entry, another map or another
  yaw is rebuilt, never trusted.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from test_cut import BRDFS, POINTS, SLACK, cap_directions

from domega.brdf import parse_brdf
from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap, quadrature
from domega.environment import cache as setup_cache
from domega.environment.readings import MapQuadrature
from domega.estimator import grid_tree as gt
from domega.estimator.cut import cap_range, cap_range_eps, cut, cut_tree, final_cut, half_range
from domega.estimator.grid_tree import CONE_EPS, GridTree, grid_tree
from domega.estimator.reference import grid_tiles, reference
from domega.sphere import LatLong, rotation_yaw


def signed_map(w: int, h: int, seed: int, yaw: float = 0.0, negative: bool = True) -> EnvironmentMap:
    """A float32 map (as loaded) with a few bright cells, negative pixels kept when ``negative``."""
    rng = np.random.default_rng(seed)
    r = np.exp(rng.normal(0.0, 1.0, (w * h, 3)))
    r[rng.choice(w * h, 3, replace=False)] *= 300.0
    if negative:
        r[rng.choice(w * h, (w * h) // 8, replace=False)] *= -0.4
    r = r.astype(np.float32)
    r.setflags(write=False)
    env = EnvironmentMap(LatLong(w, h), r)
    return env.rotated(rotation_yaw(yaw)) if yaw else env


MAPS = {"32x16": (32, 16, 0.0), "37x18-yaw": (37, 18, 33.0), "61x29-yaw": (61, 29, -71.0), "24x12": (24, 12, 0.0)}


@pytest.fixture(scope="module", params=list(MAPS))
def case(request):
    w, h, yaw = MAPS[request.param]
    env = signed_map(w, h, seed=w + h, yaw=yaw)
    quad = quadrature(env)
    assert isinstance(quad, MapQuadrature)
    return env, quad, grid_tree(quad)


def test_structure_and_statistics(case):
    env, quad, tree = case
    tiles = grid_tiles(env.partition.width, env.partition.height)
    t = len(tiles)
    assert isinstance(tree, GridTree) and tree.size == 2 * t - 1 and tree.cells == quad.size
    assert tree.packed.dtype == np.float32 and tree.packed.shape == (tree.size, 16)
    assert tree.packed.ctypes.data % 64 == 0  # one cache line per record
    leaf = tree.is_leaf
    assert np.array_equal(np.sort(tree.leaf_tile[leaf]), np.arange(t))  # every tile one leaf
    inner = np.flatnonzero(~leaf)
    lk = tree.left[inner]
    assert np.all(lk > inner)  # children after their parent, siblings side by side
    assert np.array_equal(tree.start[inner], tree.start[lk]) and np.array_equal(tree.end[inner], tree.end[lk + 1])
    assert np.array_equal(tree.end[lk], tree.start[lk + 1])
    assert np.array_equal(tree.count[inner], tree.count[lk] + tree.count[lk + 1])
    cells = tiles[tree.leaf_tile[leaf], 1].astype(np.int64) * tiles[tree.leaf_tile[leaf], 3]
    assert np.array_equal(tree.count[leaf], cells) and tree.start[0] == 0 and tree.end[0] == quad.size
    # Powers: float32 records of float64 sums, so a parent is its children's sum within the rounding.
    pa = tree.power_abs
    for name in ("power", "power_abs"):
        x = getattr(tree, name)
        assert np.all(np.abs(x[inner] - x[lk] - x[lk + 1]) <= 4 * 2.0**-24 * (pa[inner] + pa[lk] + pa[lk + 1]))
    # A leaf's power is its staged cells' sum; the root's is the map's.
    e = tree.irradiance
    for i in np.flatnonzero(leaf):
        seg = e[tree.start[i]:tree.end[i]]
        assert np.allclose(tree.power[i], seg.sum(0), rtol=1e-6, atol=1e-6 * np.abs(seg).sum())
        assert np.all(tree.power_abs[i] >= np.abs(seg).sum(0))  # rounded up: the bound's |P|
    np.testing.assert_allclose(tree.power[0], quad.irradiance.sum(0), rtol=1e-6)
    # The staged cells are the quadrature's own (a permutation of its cells).
    np.testing.assert_allclose(np.sort(tree.irradiance[:, 0]), np.sort(quad.irradiance[:, 0]), rtol=1e-15)


def test_every_cell_is_inside_its_nodes_cone_as_stored(case):
    env, quad, tree = case
    a = tree.axis
    a /= np.linalg.norm(a, axis=1, keepdims=True)  # the cone's axis is the stored axis' direction
    cb = tree.cos_beta
    d = tree.directions
    depth_first = np.repeat(np.arange(tree.size), tree.count)
    pos = np.concatenate([np.arange(tree.start[i], tree.end[i]) for i in range(tree.size)])
    c = np.einsum("kc,kc->k", d[pos], a[depth_first])
    assert np.all(c >= cb[depth_first] - 1e-12), float((c - cb[depth_first]).min())
    # Unit vectors, and the stored half-angle (half_range's) holds them too: angle(d, axis) <= beta.
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
    ax = a[depth_first]
    angle = np.arctan2(np.linalg.norm(np.cross(d[pos], ax), axis=1), c)
    beta = tree.packed[depth_first, 8].astype(np.float64)
    narrow = cb[depth_first] > 0.0
    assert np.all(angle[narrow] <= beta[narrow] + 1e-12), float((angle - beta)[narrow].max())


def test_the_float32_slack_encloses_the_exact_ranges():
    # cap_range_eps and half_range with eps: from the float32-rounded axis (not unit) and the
    # stored cos/sin, the ranges of n.w, w_o.w and n.h over the exact cone hold at every direction.
    rng = np.random.default_rng(5)
    for trial in range(400):
        beta = [2e-4, 1e-3, 0.01, 0.1, 0.5, 1.3][trial % 6]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        if trial % 3 == 0:  # n along the axis: where cap_range's square root is steepest
            n = axis + rng.normal(0.0, 1e-4, 3)
            n /= np.linalg.norm(n)
        wo = 2.0 * (n @ axis) * n - axis + rng.normal(0.0, 0.05, 3) if trial % 2 else rng.normal(size=3)
        wo /= np.linalg.norm(wo)
        co = float(n @ wo)
        if co <= 0.0:
            n = n - 2.0 * co * wo
            co = -co
        d = cap_directions(axis, np.cos(beta), 400, rng)
        # the record: the tree's pack of this one cone
        rec = np.zeros((1, 16), dtype=np.float32)
        gt.pack(rec, np.ones((1, 3)), np.ones((1, 3)), axis[None], axis[None], np.array([float((d @ axis).min())]),
                np.array([-2]))
        a32, cb, sb, b32 = rec[0, 3:6].astype(np.float64), float(rec[0, 6]), float(rec[0, 7]), float(rec[0, 8])
        na, oa = float(n @ a32), float(wo @ a32)
        ci = cap_range_eps(na, cb, sb, CONE_EPS)
        cio = cap_range_eps(oa, cb, sb, CONE_EPS)
        assert ci[0] <= (d @ n).min() and (d @ n).max() <= ci[1], trial
        assert cio[0] <= (d @ wo).min() and (d @ wo).max() <= cio[1], trial
        if cb > 0.0:
            lo, hi = half_range(na, oa, b32, co, ci[0], ci[1], cio[0], cio[1], CONE_EPS)
            q = 2.0 + 2.0 * (d @ wo)
            nh = np.clip((d @ n + co) / np.sqrt(np.maximum(q, 1e-300)), 0.0, 1.0)[q > 1e-12]
            assert lo <= nh.min() and nh.max() <= hi, (trial, lo, hi, nh.min(), nh.max())
    # eps = 0 is cap_range bit for bit
    for c in rng.uniform(-1, 1, 50):
        assert cap_range_eps(c, 0.9, np.sqrt(1 - 0.81), 0.0) == cap_range(c, 0.9, np.sqrt(1 - 0.81))


@pytest.mark.parametrize("spec", (BRDFS[1], BRDFS[5]))  # GGX; Blinn + a conductor GGX (r.w and n.h ranges)
def test_the_bound_holds_on_the_grid_tree(case, spec):
    env, quad, tree = case
    brdf = parse_brdf(spec)
    ref = reference(quad, brdf, POINTS).radiance
    for tol in (0.0, 0.02, 0.2, 1.0):
        est = cut(tree, brdf, POINTS, tol=tol)
        err = np.abs(est.radiance - ref)
        bad = err > est.bound + SLACK * (np.abs(ref) + est.bound) + 1e-300
        assert not bad.any(), f"tol {tol}: bound broken at {np.argwhere(bad)[:5].tolist()}"
        lum = (est.bound @ LUMINANCE_WEIGHTS)
        assert np.all(lum <= tol * np.abs(est.radiance @ LUMINANCE_WEIGHTS) * (1 + SLACK) + 1e-300)
        if tol == 0.0:  # every leaf summed exactly: the reference to rounding
            np.testing.assert_allclose(est.radiance, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
            assert np.all(est.bound == 0.0)


def test_a_map_gets_the_grid_tree_and_shares_it():
    env = signed_map(32, 16, 3, negative=False)
    quad = quadrature(env)
    tree = cut_tree(env)
    assert isinstance(tree, GridTree) and cut_tree(env) is tree  # repeated cuts on a map share its tree
    assert isinstance(cut_tree(quad), GridTree) and cut_tree(quad) is cut_tree(quad)
    assert not isinstance(cut_tree(quad, block=1), GridTree)  # a budget's full tree
    brdf = parse_brdf(BRDFS[1])
    a = cut(env, brdf, POINTS, tol=0.1)
    np.testing.assert_array_equal(a.radiance, cut(tree, brdf, POINTS, tol=0.1).radiance)
    b = cut(env, brdf, POINTS, tol=0.1, budget=40)  # a budget: the full tree, as before
    assert b.budget == 40 and np.all(b.evaluated <= 40)


def test_the_final_cut_of_a_grid_tree_covers_each_cell_once(case):
    env, quad, tree = case
    brdf = parse_brdf(BRDFS[1])
    plain = cut(tree, brdf, POINTS, tol=0.05)
    est, ptr, idx, val = final_cut(tree, brdf, POINTS, tol=0.05, capacity=8)
    assert np.array_equal(est.radiance, plain.radiance)
    sums = np.array([val[ptr[s]:ptr[s + 1]].sum(axis=0) for s in range(POINTS.size)])
    scale = np.array([np.abs(val[ptr[s]:ptr[s + 1]]).sum(axis=0) for s in range(POINTS.size)])  # signed terms cancel
    assert np.all(np.abs(sums - plain.radiance) <= 1e-12 * scale + 1e-300)
    for s in range(0, POINTS.size, 5):
        if est.cut_size[s] == 0:
            continue
        e = idx[ptr[s]:ptr[s + 1]]
        covered = np.concatenate([np.arange(tree.start[i], tree.end[i]) for i in e[e >= 0]] + [-e[e < 0] - 1])
        assert np.array_equal(np.sort(covered), np.arange(tree.cells))
    # A bucket cell's term is its own: R^Delta F_r at its staged direction.
    s = int(np.argmax(est.leaves))
    e = idx[ptr[s]:ptr[s + 1]]
    j = -e[e < 0][0] - 1
    from domega.estimator.reference import evaluate_brdf
    f = evaluate_brdf(brdf, POINTS.view[s], tree.directions[j], POINTS.normals[s])
    np.testing.assert_allclose(val[ptr[s]:ptr[s + 1]][e < 0][0], tree.irradiance[j] * f, rtol=1e-12)


def test_the_grid_cut_is_independent_of_the_thread_count(case):
    env, quad, tree = case
    brdf = parse_brdf(BRDFS[1])
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = cut(tree, brdf, POINTS, tol=0.05)
        t1 = gt.build(quad, tree.grid, tree.tiles, *_cones(quad))
    finally:
        numba.set_num_threads(threads)
    two = cut(tree, brdf, POINTS, tol=0.05)
    t2 = gt.build(quad, tree.grid, tree.tiles, *_cones(quad))
    assert np.array_equal(one.radiance, two.radiance) and np.array_equal(one.bound, two.bound)
    assert np.array_equal(one.evaluated, two.evaluated)
    assert np.array_equal(t1.packed, t2.packed) and np.array_equal(t1.packed, tree.packed)


def _cones(quad):
    from domega.estimator.reference import streamed

    g = streamed(quad, gt.TILE)
    return g[10], g[11]


def test_the_grid_tree_in_the_setup_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DOMEGA_CACHE", str(tmp_path))
    monkeypatch.setattr(gt, "DISK", True)
    w, h = 384, 192  # above the cache's SMALL
    assert w * h >= setup_cache.SMALL
    env = signed_map(w, h, 11, negative=False)
    built = grid_tree(quadrature(env))
    files = sorted((tmp_path / "setup").glob("gridtree-*"))
    assert len(files) == 1
    gt._trees.clear()
    gt._by_key.clear()
    again = grid_tree(quadrature(EnvironmentMap(env.partition, env.radiance)))  # a fresh process's map
    assert again is not built and np.array_equal(again.packed, built.packed)
    assert np.array_equal(again.start, built.start) and np.array_equal(again.tile_order, built.tile_order)
    assert again.packed.ctypes.data % 64 == 0
    # Corrupt: rebuilt (the same tree), the entry rewritten.
    data = bytearray(files[0].read_bytes())
    data[-100] ^= 0xFF
    files[0].write_bytes(bytes(data))
    gt._trees.clear()
    gt._by_key.clear()
    fixed = grid_tree(quadrature(EnvironmentMap(env.partition, env.radiance)))
    assert np.array_equal(fixed.packed, built.packed)
    # Another yaw or another map: another key, a tree of its own.
    turned = grid_tree(quadrature(env.rotated(rotation_yaw(40.0))))
    assert not np.array_equal(turned.packed, built.packed)
    other = signed_map(w, h, 12, negative=False)
    assert not np.array_equal(grid_tree(quadrature(other)).packed, built.packed)
    assert len(sorted((tmp_path / "setup").glob("gridtree-*"))) == 3
    # The default: no disk entry where the map's hash is not known already (it costs more than the build).
    monkeypatch.setattr(gt, "DISK", False)
    grid_tree(quadrature(signed_map(w, h, 13, negative=False)))
    assert len(sorted((tmp_path / "setup").glob("gridtree-*"))) == 3


def test_a_bucket_wider_than_the_tiles_gets_the_block_tree():
    """The grid tree sums only its tiles, so a wider ``bucket`` gets the block tree (which sums its
    nodes of up to ``bucket`` points), and a GridTree given with one is refused, not ignored."""
    env = signed_map(32, 16, 5, negative=False)
    brdf = parse_brdf(BRDFS[1])
    quad = quadrature(env)
    ref = reference(quad, brdf, POINTS).radiance
    wide = cut(quad, brdf, POINTS, tol=0.2, bucket=256)
    assert wide.bucket == 256
    block = cut(quad.as_arrays(), brdf, POINTS, tol=0.2, bucket=256)  # the block tree over the same points
    np.testing.assert_allclose(wide.radiance, block.radiance, rtol=1e-12)
    assert np.all(np.abs(wide.radiance - ref) <= wide.bound + SLACK * (np.abs(ref) + wide.bound) + 1e-300)
    with pytest.raises(Exception, match="bucket 256"):
        cut(grid_tree(quad), brdf, POINTS, tol=0.2, bucket=256)


def test_the_disk_key_follows_the_code_the_tree_holds(monkeypatch):
    """A stored tree holds the tiles and cones of ``reference``, the k-d split of ``kd`` and the
    staging: a change to any of those files is a new key (rebuilt, never trusted)."""
    from domega.environment import kd
    from domega.estimator import reference as ref_module
    from domega.estimator import staging

    quad = quadrature(signed_map(32, 16, 7, negative=False))
    base = gt._key(quad)
    real = setup_cache.code_digest
    for module in (gt, ref_module, kd, staging):
        monkeypatch.setattr(setup_cache, "code_digest",
                            lambda path, m=module: "edited" if path == m.__file__ else real(path))
        assert gt._key(quad) != base, module.__name__
    monkeypatch.setattr(setup_cache, "code_digest", real)
    assert gt._key(quad) == base
