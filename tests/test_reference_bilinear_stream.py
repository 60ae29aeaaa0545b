"""The streamed bilinear reading: Mitsuba's model of a lat-long map summed in place (CONV-STREAM).

``quadrature(env, "bilinear", s)`` of a lat-long map is a
:class:`~domega.environment.readings.BilinearQuadrature`: the reference reads the map's pixels a
tile of sub-cells at a time (rectangles of the sub-cell grid LatLong(s W, s (H - 1)), closed-form
cones), staging each sub-cell's direction from per-sub-row and per-sub-column tables and its R^Delta
from four pixels with the reading's weights (``environment.bilinear.bilinear_value``). Against the k-d tiled
path over the materialised reading (``as_arrays()``) only the order of the sum changes
(STREAM_RTOL; float32 as the blocked kernels, BLOCKED_RTOL); against the brute-force twin of
sub-cells integrated independently (Gauss-Legendre over Mitsuba's model) it holds TWIN_RTOL. It
forms no per-sub-cell array.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from reference_support import assert_close, bitwise_over_threads_and_chunks, signed_map
from test_reference import BLOCKED_RTOL, TWIN_SPECS, random_points, random_rotation, twin_sum
from test_reference_stream import STREAM_RTOL

from domega import limits
from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, quadrature, read
from domega.environment.readings import BilinearQuadrature
from domega.errors import DomegaError
from domega.estimator.build import kernels
from domega.estimator.reference import TILE, reference, stream_block, streamed_bilinear
from domega.sphere import LatLong

#: the twin's sub-cell values (Gauss-Legendre, 8 nodes in theta per sub-row, exact in u) against the
#: reading's closed form (CONV-BILINEAR), and the sums over them: rounding of both, and the
#: cancellation in S1 - theta_j S0 near the poles
TWIN_RTOL = 1e-12


def twin_bilinear(image: np.ndarray, s: int):
    """Centre directions and R^Delta of the bilinear reading's sub-cells, from CONV-BILINEAR directly:
    sub-cell (a, b) of LatLong(s W, s (H - 1)), its direction at the centre angles, its R^Delta the
    integral of Mitsuba's model over it (linear in u, so the u-average is the centre's value; in theta,
    Gauss-Legendre of L(theta) sin(theta))."""
    h, w = image.shape[:2]
    rows, cols = s * (h - 1), s * w
    theta = (np.arange(rows) + 0.5) * np.pi / rows
    phi = (np.arange(cols) + 0.5) * 2 * np.pi / cols
    t, p = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(t) * np.sin(p), np.cos(t), -np.sin(t) * np.cos(p)], axis=-1).reshape(-1, 3)
    # u-interpolation at the sub-column centres (periodic)
    uu = (np.arange(cols) + 0.5) / cols * w - 0.5
    i0 = np.floor(uu).astype(int)
    fu = uu - i0
    lbar = (1 - fu)[None, :, None] * image[:, i0 % w] + fu[None, :, None] * image[:, (i0 + 1) % w]  # (H, sW, 3)
    x, wt = leggauss(8)
    edges = np.arange(rows + 1) * np.pi / rows
    e = np.zeros((rows, cols, 3))
    for q in range(len(x)):
        th = 0.5 * (edges[1:] - edges[:-1]) * x[q] + 0.5 * (edges[1:] + edges[:-1])
        node = np.minimum((th * (h - 1) / np.pi).astype(int), h - 2)
        ft = th * (h - 1) / np.pi - node
        lt = (1 - ft)[:, None, None] * lbar[node] + ft[:, None, None] * lbar[node + 1]
        e += (0.5 * (edges[1:] - edges[:-1]) * wt[q] * np.sin(th))[:, None, None] * lt
    return d, (e * (2 * np.pi / cols)).reshape(-1, 3)


# ---- what is streamed ---------------------------------------------------------------------------

def test_bilinear_reading_is_held_as_the_map_and_its_arrays_are_the_twins():
    env = signed_map(20, 9, seed=3)
    q = quadrature(env, "bilinear", 4)
    assert isinstance(q, BilinearQuadrature) and (q.model, q.source, q.size) == ("bilinear", "latlong:20x9", 16 * 20 * 8)
    assert read(env, "bilinear", 4).quadrature.env is env
    power = q.power  # without the arrays
    assert "irradiance" not in q.__dict__ and "directions" not in q.__dict__
    d, e = twin_bilinear(env.image.astype(np.float64), 4)
    np.testing.assert_allclose(q.directions, d, rtol=0, atol=1e-15)
    assert_close(q.irradiance, e, TWIN_RTOL)
    np.testing.assert_allclose(power, q.irradiance.sum(axis=0), rtol=1e-14)
    # a box map of the reading (CONV-READING) is built from the same values
    fine = read(env, "bilinear", 4).map
    np.testing.assert_allclose(fine.irradiance, q.irradiance, rtol=1e-15, atol=0)


def test_bilinear_arrays_are_refused_when_they_do_not_fit_but_the_stream_is_not(monkeypatch):
    env = signed_map(64, 32, seed=5)
    monkeypatch.setattr(limits, "available_memory", lambda: 10_000)
    q = quadrature(env, "bilinear")  # no refusal: nothing per sub-cell is allocated
    est = reference(q, parse_brdf("ggx:alpha=0.3"), random_points(seed=6, count=20))
    assert np.isfinite(est.radiance).all() and est.model == "bilinear"
    with pytest.raises(DomegaError, match=r"bilinear reading \(2x2 sub-cells\).*available"):
        q.irradiance


# ---- the sums ----------------------------------------------------------------------------------

@pytest.mark.parametrize("w, h, yaw, s", [(64, 32, 0.0, 2), (64, 32, 37.0, 2), (100, 37, 200.0, 4), (33, 17, 0.0, 6)],
                         ids=["64x32", "64x32-yaw", "100x37-yaw-s4", "33x17-s6"])
@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_streamed_bilinear_equals_the_kd_path(w, h, yaw, s, precision):
    """Yaw (and a further to_world rotation), negative pixels kept, sub-cell widths that are not a
    whole number of tile runs, s = 2, 4, 6 (the reading needs s even), both precisions: the k-d path
    over the materialised reading, to the order of the sum."""
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    env = signed_map(w, h, seed=w + h, yaw=yaw, to_world=random_rotation(7) if yaw == 200.0 else None)
    q = quadrature(env, "bilinear", s)
    points = random_points(seed=8, count=203, above=False)
    got = reference(q, brdf, points, precision=precision)
    assert not {"directions", "irradiance"} & set(q.__dict__) and "irradiance" not in env.__dict__
    want = reference(q.as_arrays(), brdf, points, precision=precision).radiance
    assert (env.radiance < 0).mean() > 0.1 and np.count_nonzero(want[:, 0]) > 100  # negative pixels kept, points lit
    assert (got.precision, got.model, got.pairs) == (precision, "bilinear", points.size * s * s * w * (h - 1))
    assert_close(got.radiance, want, STREAM_RTOL if precision == "float64" else BLOCKED_RTOL["float32"])


@pytest.mark.parametrize("spec", TWIN_SPECS)
def test_streamed_bilinear_matches_brute_force_twin(spec):
    rng = np.random.default_rng(29)
    image = rng.random((9, 16, 3)) - 0.1
    rot = random_rotation(30)
    env = EnvironmentMap.from_image(LatLong(16, 9), image, to_world=rot)
    points = random_points(seed=30, count=50, above=False)
    got = reference(quadrature(env, "bilinear", 2), parse_brdf(spec), points).radiance
    d, e = twin_bilinear(image, 2)
    want = twin_sum(spec, d @ rot.T, e, points)
    assert_close(got, want, TWIN_RTOL)


def test_streamed_bilinear_is_bitwise_independent_of_threads_blocks_and_chunks(numba_threads):
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    env = signed_map(48, 25, seed=37, yaw=10.0)
    q = quadrature(env, "bilinear", 2)
    points = random_points(seed=38, count=301, above=False)
    two = bitwise_over_threads_and_chunks(q, brdf, points)
    k, dt = kernels(brdf), np.dtype(np.float64)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view)
    for block in (16, 17, 256):
        out = np.zeros((points.size, 3))
        k.stream_sum_bilinear(brdf.params(), points.normals, points.view, cos_o, *streamed_bilinear(q, TILE), TILE,
                              dt.type(0), block, out)
        np.testing.assert_array_equal(out, two)
    assert stream_block(10) == 16


def test_streamed_bilinear_holds_no_per_sub_cell_array():
    """Maps of 512 x 256 and 1024 x 512 (float32 pixels, as loaded, turned), 2 x 2 sub-cells: the
    peak of what the reading and the reference over it allocate grows by under 1.5 bytes per sub-cell
    from one to the other (the tiles and cones, O(M / 64): 0.75 bytes per sub-cell); one float32 per
    sub-cell would be 4, the materialised reading 48, the k-d path's copies 100 and more."""
    brdf = parse_brdf("ggx:alpha=0.2")
    points = random_points(seed=3, count=40, above=False)
    reference(quadrature(signed_map(32, 16, 2, yaw=5.0), "bilinear"), brdf, points)  # compiled, outside the trace
    peaks, cells = [], []
    for w in (512, 1024):
        env = signed_map(w, w // 2, seed=4, yaw=30.0)
        tracemalloc.start()
        try:
            q = quadrature(env, "bilinear")
            est = reference(q, brdf, points)
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
        cells.append(q.size)
        assert np.isfinite(est.radiance).all() and np.abs(est.radiance).max() > 0
        for owner, names in ((env, ("irradiance", "directions", "power")),
                             (env.partition, ("directions", "solid_angles")), (q, ("directions", "irradiance"))):
            assert not set(names) & set(owner.__dict__), (owner, set(names) & set(owner.__dict__))
    per_cell = (peaks[1] - peaks[0]) / (cells[1] - cells[0])
    assert per_cell < 1.5, f"{per_cell:.2f} bytes per sub-cell"
