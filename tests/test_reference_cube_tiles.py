"""The reference's tiles of a cube map: rectangles of its faces (``face_tile_order``), no k-d split.

A cube map's box reading carries its layout (``Quadrature.layout``, ("cubemap", n)), and where
its faces are a whole number of 8 x 8 rectangles the reference orders its cells face by face in runs
of 8 x 8 texels (a ragged face gets bands of rows walked column by column, environment.tiling;
tests/test_grid_tiling.py), with the exact cones of their
directions (``_tile_cones_ordered``, as for the k-d tiles). Against the k-d tiled path over the same
values (the quadrature without its layout) only the order of the sum changes (STREAM_RTOL; float32
as the blocked kernels); the brute-force twins of tests/test_reference.py run on cube maps through
this path too.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_reference import BLOCKED_RTOL, random_points, random_rotation
from reference_support import assert_close
from test_reference_stream import STREAM_RTOL

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, Quadrature, quadrature
from domega.estimator.reference import TILE, _build_tiling, _tiling_rule, face_tile_order, reference
from domega.sphere import Cubemap, rotation_yaw


@pytest.mark.parametrize("n", [1, 2, 8, 13, 32])
def test_face_tile_order_is_a_permutation_of_face_rectangles(n):
    order = face_tile_order(n, TILE)
    np.testing.assert_array_equal(np.sort(order), np.arange(6 * n * n))
    face, rem = np.divmod(order, n * n)
    row, col = np.divmod(rem, n)
    assert (np.diff(face) >= 0).all()  # face by face
    if n % 8 == 0:  # every run of 64 is one 8 x 8 rectangle of one face
        for t in range(len(order) // TILE):
            sl = slice(t * TILE, (t + 1) * TILE)
            assert len(set(face[sl])) == 1
            assert np.ptp(row[sl]) == 7 and np.ptp(col[sl]) == 7


@pytest.mark.parametrize("n", [8, 16, 64])
def test_cube_tiles_hold_their_directions_and_are_no_wider_than_the_kd_tiles(n):
    env = EnvironmentMap(Cubemap(n), np.ones((6 * n * n, 3)), to_world=random_rotation(3))
    q = quadrature(env, "box")
    assert q.layout == ("cubemap", n) and _tiling_rule(q) == "cube-face-rectangles"
    a = _build_tiling(q, TILE)
    np.testing.assert_array_equal(a["order"], face_tile_order(n, TILE))
    d = q.directions[a["order"]].reshape(-1, TILE, 3)  # whole tiles: n is a multiple of 8
    cos = np.einsum("tkc,tc->tk", d, a["axis"])
    inside = a["sin"] <= 1.0
    assert inside.all() and (cos.min(axis=1) >= np.sqrt(1.0 - a["sin"] ** 2) - 1e-15).all()
    kd = _build_tiling(Quadrature(q.directions, q.irradiance, "box", q.source), TILE)
    # mean cone half-angles (degrees), face rectangles against the k-d split: 28.8 / 32.1 at n = 16,
    # 6.97 / 7.88 at 64, 0.86 / 0.98 at 512 (equal at n = 8, one tile a face)
    assert np.arcsin(a["sin"]).mean() <= np.arcsin(np.minimum(kd["sin"], 1.0)).mean() + 1e-12


def test_ragged_faces_get_the_face_bands():
    # issue 13, item 1: a ragged face (13 x 13) is tiled by bands of its rows (environment.tiling), no
    # longer by the k-d split (this test pinned "kd-widest-or-storage" before)
    q = quadrature(EnvironmentMap(Cubemap(13), np.ones((6 * 169, 3))), "box")
    assert q.layout == ("cubemap", 13) and _tiling_rule(q) == "cube-face-bands"


@pytest.mark.parametrize("n, yaw, sub", [(8, 0.0, 1), (16, 37.0, 1), (4, 200.0, 2), (13, 10.0, 1)], ids=["8", "16-yaw", "4-yaw-sub2", "13-kd"])
@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_cube_face_tiles_give_the_kd_sums(n, yaw, sub, precision):
    rng = np.random.default_rng(n)
    env = EnvironmentMap(Cubemap(n), (rng.random((6 * n * n, 3)) - 0.15).astype(np.float32))
    if yaw:
        env = env.rotated(rotation_yaw(yaw))
    q = quadrature(env, "box", subdivisions=sub)
    assert q.layout == ("cubemap", n * sub) and _tiling_rule(q) == ("cube-face-bands" if n == 13 else
                                                                     "cube-face-rectangles")  # 13: ragged faces
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    points = random_points(seed=9, count=203, above=False)
    got = reference(q, brdf, points, precision=precision).radiance
    want = reference(Quadrature(q.directions, q.irradiance, "box", q.source), brdf, points, precision=precision).radiance
    assert np.count_nonzero(want[:, 0]) > 100
    assert_close(got, want, STREAM_RTOL if precision == "float64" else BLOCKED_RTOL["float32"])
