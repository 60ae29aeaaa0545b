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
from numba import njit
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


# ---- the build's passes against their twins -----------------------------------------------------

@njit(inline="always")
def _outer_cos(axis, node, bx, by, bz, cb, sb):
    # cos(angle(axis[node], b) + beta_b), -1 where that reaches pi
    ct = min(1.0, max(-1.0, axis[node, 0] * bx + axis[node, 1] * by + axis[node, 2] * bz))
    if ct <= -cb:
        return -1.0
    return ct * cb - np.sqrt(1.0 - ct * ct) * sb


@njit
def _node_stats(order, start, end, left, stats, tile_axis, tile_cos):
    """The twin of ``grid_tree._records``, one pass per step as the grid tree was first built: per node
    (leaves up) power, |power|, energy centroid, cone axis and cos(beta)."""
    n = start.shape[0]
    acc = np.zeros((n, 13))
    centroid = np.zeros((n, 3))
    axis = np.zeros((n, 3))
    cos_beta = np.ones(n)
    for node in range(n - 1, -1, -1):  # children after their parent
        a = left[node]
        if a < 0:
            t = order[start[node]]
            for c in range(13):
                acc[node, c] = stats[t, c]
            for c in range(3):
                axis[node, c] = tile_axis[t, c]
            cos_beta[node] = tile_cos[t]  # the tile's closed-form cone (grid_cones), its margin included
        else:
            for c in range(13):
                acc[node, c] = acc[a, c] + acc[a + 1, c]
            ln = np.sqrt(acc[node, 9] ** 2 + acc[node, 10] ** 2 + acc[node, 11] ** 2)
            if ln > 1e-12:
                for c in range(3):
                    axis[node, c] = acc[node, 9 + c] / ln
            else:
                axis[node, 0] = 1.0
        lm = np.sqrt(acc[node, 6] ** 2 + acc[node, 7] ** 2 + acc[node, 8] ** 2)
        if lm > 1e-12 * acc[node, 12] and lm > 0.0:
            for c in range(3):
                centroid[node, c] = acc[node, 6 + c] / lm
        else:
            for c in range(3):
                centroid[node, c] = axis[node, c]
    # An inner node's cone: about its axis, the half-angle that holds every tile cone below it (its
    # tiles are the leaf ranks start:end), max over them of angle(axis, axis_L) + beta_L, where it has
    # at most gt.EXACT_TILES tiles (the "groups"); above, the same max over the cones of the groups below
    # it (each holds its tiles; they partition the ranks in order, so a node's groups are a run):
    # O(T log gt.EXACT_TILES + (T / gt.EXACT_TILES) depth) in all.
    tile_sin = np.sqrt(np.maximum(0.0, 1.0 - tile_cos * tile_cos))
    for node in range(n - 1, -1, -1):  # children first
        if left[node] >= 0 and end[node] - start[node] <= gt.EXACT_TILES:
            cmin = 1.0
            for r in range(start[node], end[node]):
                t = order[r]
                cmin = min(cmin, _outer_cos(axis, node, tile_axis[t, 0], tile_axis[t, 1], tile_axis[t, 2],
                                            tile_cos[t], tile_sin[t]))
            cos_beta[node] = max(-1.0, cmin - gt.CONE_MARGIN)
    parent = np.full(n, -1, dtype=np.int64)
    for node in range(n):
        if left[node] >= 0:
            parent[left[node]] = node
            parent[left[node] + 1] = node
    group_of = np.empty(order.shape[0], dtype=np.int64)  # the group of each leaf rank
    groups = np.empty(order.shape[0], dtype=np.int64)
    ng = 0
    for node in range(n):  # a group: a node of at most gt.EXACT_TILES tiles whose parent has more
        if end[node] - start[node] <= gt.EXACT_TILES and (node == 0 or end[parent[node]] - start[parent[node]]
                                                       > gt.EXACT_TILES):
            groups[ng] = node
            ng += 1
    groups = groups[:ng][np.argsort(start[groups[:ng]])]
    for g in range(ng):
        group_of[start[groups[g]]:end[groups[g]]] = g
    sin_beta = np.sqrt(np.maximum(0.0, 1.0 - cos_beta * cos_beta))
    for node in range(n):
        if end[node] - start[node] <= gt.EXACT_TILES:
            continue
        cmin = 1.0
        for g in range(group_of[start[node]], group_of[end[node] - 1] + 1):
            m = groups[g]
            cmin = min(cmin, _outer_cos(axis, node, axis[m, 0], axis[m, 1], axis[m, 2], cos_beta[m], sin_beta[m]))
        cos_beta[node] = max(-1.0, cmin - gt.CONE_MARGIN)
    return acc[:, 0:3], acc[:, 3:6], centroid, axis, cos_beta



def _parts(quad):
    from domega.estimator.reference import streamed

    g = streamed(quad, gt.TILE)
    grid = (gt.readonly(g[0]),) + g[1:9]
    return grid, g[9], g[10], g[11]


@pytest.mark.parametrize("split", ["grid", "kd"])
def test_the_records_pass_is_the_per_step_passes(case, split, monkeypatch):
    """One pass, children first (``_records``), against a pass per step (statistics, then ``pack``):
    the same records bit for bit, on either split."""
    env, quad, tree = case
    grid, tiles, tile_axis, tile_sin = _parts(quad)
    monkeypatch.setattr(gt, "SPLIT", split)
    built = gt.build(quad, grid, tiles, tile_axis, tile_sin)
    stats = gt._tile_pass(*grid, tiles, LUMINANCE_WEIGHTS.copy(), gt.CHUNK, gt._sign_bits(grid[0]))
    if split == "grid":
        order, start, end, left = gt._grid_split(grid[1], grid[0].shape[0] // grid[1], tiles)
    else:
        from domega.environment.kd import kd_nodes

        order, start, end, left, _, _ = kd_nodes(np.ascontiguousarray(tile_axis), 1, False)
    assert np.array_equal(order, built.tile_order)
    tile_cos = np.where(tile_sin <= 1.0, np.sqrt(np.maximum(0.0, 1.0 - tile_sin * tile_sin)), -1.0)
    power, power_abs, centroid, axis, cos_beta = _node_stats(order, start, end, left, stats, tile_axis, tile_cos)
    rec = gt._aligned(len(start))
    gt.pack(rec, power, power_abs, centroid, axis, cos_beta, np.where(left >= 0, left, -(order[start] + 2)))
    assert np.array_equal(rec.view(np.uint32), built.packed.view(np.uint32))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("negative", [True, False])
def test_the_tile_pass_without_abs_is_the_same_bits(dtype, negative):
    """The tile pass skips the |.| sums of a row with no sign bit set: the same bits as the general
    loop on every row (no sign bits given), on signed and non-negative maps, float32 and float64,
    signed zeros included."""
    env = signed_map(160, 80, 5, yaw=20.0, negative=negative)
    r = env.radiance.astype(dtype)
    r[::97] = 0.0
    r[1::89] = -0.0
    r.setflags(write=False)
    quad = quadrature(EnvironmentMap(env.partition, r, to_world=env.to_world))
    grid, tiles, _, _ = _parts(quad)
    bits = gt._sign_bits(grid[0])
    assert bits.shape == r.shape
    fast = gt._tile_pass(*grid, tiles, LUMINANCE_WEIGHTS.copy(), gt.CHUNK, bits)
    slow = gt._tile_pass(*grid, tiles, LUMINANCE_WEIGHTS.copy(), gt.CHUNK, np.zeros((0, 3), dtype=np.int32))
    assert np.array_equal(fast.view(np.uint64), slow.view(np.uint64))


@pytest.mark.parametrize("size", [(32, 16), (37, 18), (61, 29), (24, 12), (7, 3), (1, 1), (300, 150), (257, 129),
                                  (1000, 20), (20, 400)])
def test_the_grid_split_cuts_rectangles_of_whole_tiles(size):
    """Every node of the split of the tile grid is a rectangle of cells holding exactly its tiles
    (each tile inside its node's bounding box of cells, and no other tile inside it), children
    partition their parent, and the tree is about as deep as a balanced one."""
    w, h = size
    tiles = grid_tiles(w, h).astype(np.int64)
    order, start, end, left = gt._grid_split(w, h, tiles.astype(np.int32))
    t = len(tiles)
    assert len(start) == 2 * t - 1 and np.array_equal(np.sort(order), np.arange(t))
    inner = np.flatnonzero(left >= 0)
    assert np.all(end[left < 0] - start[left < 0] == 1)
    assert np.array_equal(start[left[inner]], start[inner]) and np.array_equal(end[left[inner] + 1], end[inner])
    assert np.array_equal(end[left[inner]], start[left[inner] + 1]) and np.all(left[inner] > inner)
    r0, r1, c0, c1 = tiles[:, 0], tiles[:, 0] + tiles[:, 1], tiles[:, 2], tiles[:, 2] + tiles[:, 3]
    depth = np.zeros(len(start), dtype=np.int64)
    for node in range(len(start)):
        mine = order[start[node]:end[node]]
        box = r0[mine].min(), r1[mine].max(), c0[mine].min(), c1[mine].max()
        inside = (r0 >= box[0]) & (r1 <= box[1]) & (c0 >= box[2]) & (c1 <= box[3])
        assert inside.sum() == len(mine) and inside[mine].all()
        assert ((r1 - r0)[mine] * (c1 - c0)[mine]).sum() == (box[1] - box[0]) * (box[3] - box[2])
        if left[node] >= 0:
            depth[left[node]] = depth[left[node] + 1] = depth[node] + 1
    assert depth.max() <= np.ceil(np.log2(t)) + 2


def test_the_build_is_independent_of_the_thread_count(numba_threads):
    """The tile pass and the records pass run in parallel: the same records for 1 and 2 threads on a
    map of many chunks."""
    quad = quadrature(signed_map(720, 360, 9, yaw=45.0))
    grid, tiles, tile_axis, tile_sin = _parts(quad)
    assert len(tiles) > 4 * gt.CHUNK
    numba.set_num_threads(1)
    one = gt.build(quad, grid, tiles, tile_axis, tile_sin)
    numba.set_num_threads(2)
    two = gt.build(quad, grid, tiles, tile_axis, tile_sin)
    assert np.array_equal(one.packed.view(np.uint32), two.packed.view(np.uint32))
    assert np.array_equal(one.start, two.start) and np.array_equal(one.tile_order, two.tile_order)


def test_the_coherent_cut_is_the_same_across_stamp_resets(case):
    """The coherent cut's byte marks (cut.STAMP_DTYPE) are cleared and their stamps begun again every
    STAMP_MOST // 2 attempts of a thread: one call over many points (several resets on one thread) gives
    the bits of calls of one slab each (fresh marks, no reset; the same slabs, so the same seeds)."""
    from types import SimpleNamespace

    from domega.estimator.cut import SLAB, STAMP_MOST
    from domega.shading import orthographic_sphere

    env, quad, tree = case
    brdf = parse_brdf(BRDFS[1])
    pts = orthographic_sphere(24)
    assert pts.size > 2 * (STAMP_MOST // 2)  # at least two resets on one thread
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        whole = cut(tree, brdf, pts, tol=0.05)
    finally:
        numba.set_num_threads(threads)
    for i in range(0, pts.size, SLAB):
        sl = slice(i, min(pts.size, i + SLAB))
        part = cut(tree, brdf, SimpleNamespace(normals=pts.normals[sl], view=pts.view[sl], size=sl.stop - i), tol=0.05)
        assert np.array_equal(part.radiance, whole.radiance[sl]) and np.array_equal(part.bound, whole.bound[sl])
        assert np.array_equal(part.evaluated, whole.evaluated[sl])


def test_a_replay_stack_too_small_is_grown(case, monkeypatch):
    """The coherent cut's replay stack starts at cut.REPLAY_STACK entries and is doubled (the point
    redone) where the tree is deeper: from 2 entries, the same bits as from the default. The points are
    a sphere, whose neighbours seed each other (POINTS' do not: no replay, nothing grown), and the test
    checks that they did: the coherent cut evaluates fewer nodes than cuts from the root."""
    from domega.estimator import cut as cut_module
    from domega.shading import orthographic_sphere

    env, quad, tree = case
    brdf = parse_brdf(BRDFS[1])
    pts = orthographic_sphere(24)
    one = cut(tree, brdf, pts, tol=0.05)
    assert one.evaluated.sum() < cut(tree, brdf, pts, tol=0.05, coherence=False).evaluated.sum()  # seeded
    monkeypatch.setattr(cut_module, "REPLAY_STACK", 2)
    two = cut(tree, brdf, pts, tol=0.05)
    assert np.array_equal(one.radiance, two.radiance) and np.array_equal(one.evaluated, two.evaluated)
