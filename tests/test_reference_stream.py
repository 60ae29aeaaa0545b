"""The streamed reference: a lat-long map under the box reading summed in place (CONV-STREAM).

``quadrature(env, "box")`` of a lat-long map is a :class:`~domega.environment.readings.MapQuadrature`:
the reference reads the map's pixels tile by tile (rectangles of the grid, closed-form cones),
staging directions from per-row and per-column tables and R^Delta = R Delta omega. Against the
k-d tiled path over the same quadrature held as arrays (``as_arrays()``) only the order of the
sum changes (STREAM_RTOL); against the float64 brute-force twin it holds the reference's 1e-12.
It forms no per-cell array.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from reference_support import assert_close, bitwise_over_threads_and_chunks, signed_map
from test_reference import BLOCKED_RTOL, SUM_RTOL, TWIN_SPECS, random_points, random_rotation, twin_latlong_box, twin_sum

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, Quadrature, quadrature, read
from domega.environment.readings import BilinearQuadrature, MapQuadrature
from domega.estimator.build import kernels
from domega.estimator.reference import TILE, grid_cones, grid_tiles, reference, stream_block, streamed
from domega.sphere import Cubemap, LatLong

#: streamed against the k-d path over the same values: the order of a float64 sum of K terms, and
#: the directions turned by to_world in the kernel rather than by NumPy's matmul (an ulp apart)
STREAM_RTOL = 1e-13


# ---- what is streamed ---------------------------------------------------------------------------

def test_only_a_latlong_box_reading_is_streamed():
    env = signed_map(16, 8, 1)
    q = quadrature(env, "box")
    assert isinstance(q, MapQuadrature) and read(env).quadrature.env is env
    assert type(quadrature(env, "box", subdivisions=2)) is Quadrature
    assert type(quadrature(env, "bilinear")) is BilinearQuadrature  # streamed too (its own test file)
    cube = EnvironmentMap(Cubemap(2), np.ones((24, 3)))
    assert type(quadrature(cube, "box")) is Quadrature
    # the arrays, when asked for, are the map's own, with the bits the box quadrature had
    assert q.size == env.partition.size and q.as_arrays().size == q.size
    np.testing.assert_array_equal(q.directions, env.directions)
    np.testing.assert_array_equal(q.irradiance, env.irradiance)
    np.testing.assert_array_equal(q.power, env.irradiance.sum(axis=0))


@pytest.mark.parametrize("w, h", [(16, 8), (64, 32), (100, 37), (512, 256), (7, 300)])
def test_grid_tiles_cover_every_cell_once_with_cones_holding_their_centres(w, h):
    tiles = grid_tiles(w, h, TILE)
    cover = np.zeros((h, w), dtype=np.int64)
    for j0, nr, i0, nc in tiles:
        cover[j0:j0 + nr, i0:i0 + nc] += 1
    assert (cover == 1).all()
    assert (tiles[:, 1] * tiles[:, 3] <= TILE).all() and (tiles[:, 1] >= 1).all() and (tiles[:, 3] >= 1).all()
    rot = random_rotation(5)
    axis, sin = grid_cones(w, h, tiles, rot)
    d = (LatLong(w, h).directions @ rot.T).reshape(h, w, 3)
    np.testing.assert_allclose(np.linalg.norm(axis, axis=1), 1.0, rtol=1e-15)
    for t, (j0, nr, i0, nc) in enumerate(tiles):
        cos = d[j0:j0 + nr, i0:i0 + nc].reshape(-1, 3) @ axis[t]
        if sin[t] <= 1.0:  # a cone of half-angle below pi/2 holds every centre, within its margin
            assert cos.min() >= np.sqrt(1.0 - sin[t] ** 2) - 1e-15


def test_grid_tiles_are_compact_toward_the_poles():
    # square 8 x 8 tiles at the equator, single rows of 64 cells at the poles, cones no wider than the k-d's
    tiles = grid_tiles(512, 256, TILE)
    assert set(tiles[:, 1]) == {1, 2, 4, 8}
    assert tiles[0, 1] == 1 and tiles[0, 3] == 64 and tiles[len(tiles) // 2, 1] == 8
    _, sin = grid_cones(512, 256, tiles, np.eye(3))
    assert np.degrees(np.arcsin(np.minimum(sin, 1.0))).mean() < 3.0  # the k-d tiles': 3.07 degrees


# ---- the sums ----------------------------------------------------------------------------------

@pytest.mark.parametrize("w, h, yaw", [(64, 32, 0.0), (64, 32, 37.0), (100, 37, 200.0), (33, 16, 0.0)],
                         ids=["64x32", "64x32-yaw", "100x37-yaw", "33x16"])
@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_streamed_equals_the_kd_path(w, h, yaw, precision):
    """Yaw (and a further to_world rotation), negative pixels kept, widths that are not a whole number
    of tile runs, both precisions: the k-d path over the same values, to the order of the sum."""
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    env = signed_map(w, h, seed=w + h, yaw=yaw, to_world=random_rotation(7) if yaw == 200.0 else None)
    q = quadrature(env, "box")
    points = random_points(seed=8, count=203, above=False)
    got = reference(q, brdf, points, precision=precision)
    assert "directions" not in q.__dict__ and "irradiance" not in env.__dict__  # nothing per cell formed
    want = reference(q.as_arrays(), brdf, points, precision=precision).radiance
    assert (env.radiance < 0).mean() > 0.1 and np.count_nonzero(want[:, 0]) > 100  # negative pixels kept, points lit
    assert (got.precision, got.model, got.pairs) == (precision, "box", points.size * w * h)
    assert_close(got.radiance, want, STREAM_RTOL if precision == "float64" else BLOCKED_RTOL["float32"])


@pytest.mark.parametrize("spec", TWIN_SPECS)
def test_streamed_matches_brute_force_twin(spec):
    rng = np.random.default_rng(29)
    image = rng.random((8, 16, 3)) - 0.1
    env = EnvironmentMap.from_image(LatLong(16, 8), image)
    points = random_points(seed=30, count=50, above=False)
    q = quadrature(env, "box")
    assert isinstance(q, MapQuadrature)
    got = reference(q, parse_brdf(spec), points).radiance
    want = twin_sum(spec, *twin_latlong_box(image), points)
    np.testing.assert_allclose(got, want, rtol=SUM_RTOL, atol=SUM_RTOL * np.abs(want).max())


def test_streamed_turned_map_matches_brute_force_twin():
    image = np.random.default_rng(31).random((16, 32, 3))
    rot = random_rotation(32)
    env = EnvironmentMap.from_image(LatLong(32, 16), image, to_world=rot)
    points = random_points(seed=33, count=50, above=False)
    spec = TWIN_SPECS[3]
    got = reference(quadrature(env, "box"), parse_brdf(spec), points).radiance
    d, e = twin_latlong_box(image)
    want = twin_sum(spec, d @ rot.T, e, points)
    np.testing.assert_allclose(got, want, rtol=SUM_RTOL, atol=0)


def test_streamed_is_bitwise_independent_of_threads_blocks_and_chunks(numba_threads):
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    env = signed_map(64, 32, seed=37, yaw=10.0)
    q = quadrature(env, "box")
    points = random_points(seed=38, count=301, above=False)
    two = bitwise_over_threads_and_chunks(q, brdf, points)
    k, dt = kernels(brdf), np.dtype(np.float64)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view)
    for block in (16, 17, 256):
        out = np.zeros((points.size, 3))
        k.stream_sum(brdf.params(), points.normals, points.view, cos_o, *streamed(q, TILE), TILE, dt.type(0), block, out)
        np.testing.assert_array_equal(out, two)
    assert stream_block(10) == 16 and stream_block(10**6) == k.STREAM_BLOCK


def test_streamed_reference_holds_no_per_cell_array():
    """Maps of 1024 x 512 and 2048 x 1024 (float32 pixels, as loaded, turned): the peak of what the
    quadrature and the reference over it allocate grows by under 1.5 bytes per cell from one to the
    other (the tiles and cones, O(K / 64): 0.75 bytes per cell); one float32 per cell would be 4, a
    float64 8, the k-d path's arrays 100 and more. (What does not grow with the map, such as the
    kernel module's generated text, is measured out by the difference.)"""
    brdf = parse_brdf("ggx:alpha=0.2")
    points = random_points(seed=3, count=40, above=False)
    reference(quadrature(signed_map(32, 16, 2, yaw=5.0)), brdf, points)  # compiled, outside the trace
    peaks, cells = [], []
    for w in (1024, 2048):
        env = signed_map(w, w // 2, seed=4, yaw=30.0)
        tracemalloc.start()
        try:
            q = quadrature(env, "box")
            est = reference(q, brdf, points)
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
        cells.append(env.partition.size)
        assert np.isfinite(est.radiance).all() and np.abs(est.radiance).max() > 0
        for owner, names in ((env, ("irradiance", "directions", "power")),
                             (env.partition, ("directions", "solid_angles")), (q, ("directions", "irradiance"))):
            assert not set(names) & set(owner.__dict__), (owner, set(names) & set(owner.__dict__))
    per_cell = (peaks[1] - peaks[0]) / (cells[1] - cells[0])
    assert per_cell < 1.5, f"{per_cell:.2f} bytes per cell"
