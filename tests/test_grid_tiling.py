"""Grid tilings (``environment.tiling``): the reference's tile order and the block tree's leaves for
the maps whose cells lie on a grid (cube faces, ragged ones included; HEALPix NESTED; a lat-long map's
sub-cells), in place of the k-d split.

Each is a permutation covering every cell once, whose runs of 64 hold their directions inside
their cones and are no wider (mean half-angle) than the k-d split's, by layout; the block tree built
on them has the tiles as leaves and holds every point in its nodes' cones; the sums through it equal
the brute-force twins (tests/test_reference.py, test_reference_matches_brute_force_twin_on_quadratures,
runs these layouts through this path) and the cut at tol 0 equals the reference.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, Quadrature, quadrature
from domega.environment.readings import BilinearQuadrature
from domega.environment.tiling import KD_AFFORDABLE, LOOSE, grid_rule, grid_tiling
from domega.estimator.cut import cut
from domega.estimator.reference import TILE, _build_tiling, _tile_cones_ordered, reference, tile_order
from domega.selection.tree import BLOCK, _build_tree, block_tree
from domega.shading import ShadingPoints
from domega.sphere import Cubemap, HEALPix, LatLong

#: how much wider (mean cone half-angle) a grid tiling may be than the k-d split of the same points:
#: measured 0.90-0.99x on these layouts, 1.12x on a 13 x 13 cube (16 tiles, two of them crossing faces)
KD_SLACK = 1.15


def _rot(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q


def _layouts():
    rng = np.random.default_rng(5)
    out = {}
    for n in (13, 20, 24):
        env = EnvironmentMap(Cubemap(n), rng.random((6 * n * n, 3)), to_world=_rot(n))
        out[f"cube{n}"] = quadrature(env, "box")
    for ns in (8, 16):
        out[f"healpix{ns}"] = quadrature(EnvironmentMap(HEALPix(ns), rng.random((12 * ns * ns, 3)), to_world=_rot(ns)))
    ll = EnvironmentMap(LatLong(48, 24), rng.random((48 * 24, 3)), to_world=_rot(3))
    out["latlong-box-s2"] = quadrature(ll, "box", 2)
    out["latlong-bilinear-s2"] = quadrature(ll, "bilinear")
    out["latlong-bilinear-s2-arrays"] = out["latlong-bilinear-s2"].as_arrays()
    return out


LAYOUTS = _layouts()
RULES = {"cube13": "cube-face-bands", "cube20": "cube-face-bands", "cube24": "cube-face-rectangles",
         "healpix8": "healpix-nested", "healpix16": "healpix-nested", "latlong-box-s2": "latlong-bands",
         "latlong-bilinear-s2": "latlong-bands", "latlong-bilinear-s2-arrays": "latlong-bands"}


def _spread(sin):
    return float(np.arcsin(np.minimum(sin, 1.0)).mean())


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_grid_tiling_is_a_permutation_of_compact_tiles_that_hold_their_cells(name):
    q = LAYOUTS[name]
    assert grid_rule(q, TILE) == RULES[name]
    g = grid_tiling(q, TILE)
    assert g is not None
    used = _build_tiling(q, TILE)
    if q.size > KD_AFFORDABLE * TILE:
        assert np.array_equal(used["order"], g["order"])  # the grid's tiling, not the k-d fallback
    else:  # a small map: the most compact of the grid's order, the k-d split and the storage order
        assert _spread(used["sin"]) <= _spread(g["sin"])
    a = g
    order = a["order"]
    np.testing.assert_array_equal(np.sort(order), np.arange(q.size))  # every cell once
    nt = -(-q.size // TILE)
    assert a["axis"].shape == (nt, 3) and a["sin"].shape == (nt,)  # runs of TILE cells, the last short
    d = np.asarray(q.directions, dtype=np.float64)
    axis, sin = _tile_cones_ordered(d, order, TILE)  # the cones are those of the runs
    np.testing.assert_array_equal(axis, a["axis"])
    np.testing.assert_array_equal(sin, a["sin"])
    for t in range(nt):  # each cell inside its tile's cone
        cells = d[order[t * TILE:(t + 1) * TILE]]
        if a["sin"][t] <= 1.0:
            assert (cells @ a["axis"][t] >= np.sqrt(1.0 - a["sin"][t] ** 2) - 1e-15).all()
    kd = tile_order(d, TILE)
    _, kd_sin = _tile_cones_ordered(d, kd, TILE)
    assert _spread(a["sin"]) <= KD_SLACK * _spread(kd_sin)
    assert _spread(a["sin"]) <= LOOSE * 2.0 * np.sqrt(TILE / q.size)


def test_ragged_cube_runs_cross_faces_only_at_a_corner():
    n = 13  # 169 cells a face: runs of 64 cross from face to face
    q = LAYOUTS["cube13"]
    order = grid_tiling(q, TILE)["order"]
    face = order // (n * n)
    assert (np.diff(face) != 0).sum() == 5  # each face's cells are one stretch of the order
    d = np.asarray(q.directions)
    for j in np.flatnonzero(np.diff(face)):  # the last cell of a face next to the first of the next
        assert np.degrees(np.arccos(np.clip(d[order[j]] @ d[order[j + 1]], -1, 1))) < 2 * 90.0 / n * 1.5


def test_a_mistagged_quadrature_falls_back_to_the_kd_split():
    # the source says HEALPix, the points are scattered: the grid tiling is not trusted
    rng = np.random.default_rng(7)
    d = rng.normal(size=(12 * 16 * 16, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    q = Quadrature(d, rng.random(d.shape), "box", "healpix:16")
    assert grid_rule(q, TILE) == "healpix-nested" and grid_tiling(q, TILE) is None
    a = _build_tiling(q, TILE)
    np.testing.assert_array_equal(np.sort(a["order"]), np.arange(q.size))
    # the lat-long map itself (s = 1) and a quadrature with no grid keep the k-d split
    ll = quadrature(EnvironmentMap(LatLong(32, 16), rng.random((512, 3))))
    assert grid_rule(ll, TILE) == grid_rule(ll.as_arrays(), TILE) == "kd-widest-or-storage"
    assert grid_rule(Quadrature(d, d, "box", "cubemap:16"), TILE) == "kd-widest-or-storage"  # no layout


@pytest.mark.parametrize("name", ["cube13", "cube24", "healpix16", "latlong-bilinear-s2"])
def test_block_tree_on_the_grid_tiling_has_the_tiles_as_leaves(name):
    q = LAYOUTS[name]
    tree = _build_tree(q, "median", BLOCK)
    g = grid_tiling(q, BLOCK)
    nt = -(-q.size // BLOCK)
    assert tree.size == 2 * nt - 1 and tree.indexed
    np.testing.assert_array_equal(np.sort(tree.order), np.arange(q.size))
    leaves = np.flatnonzero(tree.left < 0)
    assert len(leaves) == nt and (tree.count[leaves] <= BLOCK).all()
    tiles = {frozenset(g["order"][t * BLOCK:(t + 1) * BLOCK].tolist()) for t in range(nt)}
    assert {frozenset(tree.order[tree.start[i]:tree.end[i]].tolist()) for i in leaves} == tiles
    inner = tree.left >= 0
    np.testing.assert_array_equal(tree.start[tree.left[inner]], tree.start[inner])  # children split the range
    np.testing.assert_array_equal(tree.end[tree.right[inner]], tree.end[inner])
    np.testing.assert_array_equal(tree.end[tree.left[inner]], tree.start[tree.right[inner]])
    d = np.asarray(q.directions, dtype=np.float64)
    for i in range(tree.size):  # every point inside every cone above it
        pts = d[tree.order[tree.start[i]:tree.end[i]]]
        assert (pts @ tree.axis[i] >= tree.cos_beta[i]).all()
    np.testing.assert_allclose(tree.power[0], np.asarray(q.irradiance, dtype=np.float64).sum(axis=0), rtol=1e-12)
    # the k-d block tree over the same points: the same node count, leaves no more compact
    kd = block_tree(q.directions, q.irradiance, BLOCK)
    assert kd.size == tree.size
    assert tree.beta[leaves].mean() <= KD_SLACK * kd.beta[kd.left < 0].mean()


@pytest.mark.parametrize("name", ["cube20", "healpix16", "latlong-box-s2"])
def test_cut_at_tol_zero_on_the_grid_block_tree_is_the_reference(name):
    q = LAYOUTS[name]
    rng = np.random.default_rng(11)
    n = rng.normal(size=(40, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    v = n + 0.5 * rng.normal(size=(40, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    points = ShadingPoints(n, v)
    brdf = parse_brdf("ggx:alpha=0.3")
    ref = reference(q, brdf, points).radiance
    est = cut(_build_tree(q, "median", BLOCK), brdf, points, tol=0.0)
    np.testing.assert_allclose(est.radiance, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())


def test_the_tiling_rule_is_in_the_set_up_cache_keys(monkeypatch):
    # old entries (another rule, another tiling module) are never read for the new tilings
    from domega.environment import cache as setup_cache
    from domega.environment import tiling
    from domega.estimator import reference as ref_module
    from domega.selection import tree as tree_module

    seen = []

    def cached(kind, quad, build, names, **params):
        seen.append((kind, params))
        return build()

    monkeypatch.setattr(setup_cache, "cached", cached)
    monkeypatch.setattr(setup_cache, "uses_disk", lambda quad: True)
    q = quadrature(EnvironmentMap(HEALPix(8), np.ones((768, 3))))
    ref_module._tiling(q, TILE)
    tree_module.quadrature_tree(q, "median", BLOCK)
    digest = setup_cache.code_digest(tiling.__file__)
    assert ("tiling", {"tile": TILE, "rule": "healpix-nested", "code": setup_cache.code_digest(ref_module.__file__),
                       "grid": digest}) in seen
    tree_params = [p for k, p in seen if k == "tree"]
    assert tree_params and tree_params[0]["rule"] == "healpix-nested" and tree_params[0]["grid"] == digest
    assert BilinearQuadrature is type(LAYOUTS["latlong-bilinear-s2"])
