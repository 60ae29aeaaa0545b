"""How the reference kernel is built and fed (issue 3, performance): tile order, float32, user lobes.

* ``tile_order`` is a permutation into spatially compact tiles, on every partition and reading,
  and the sum does not depend on it (beyond summation order);
* ``precision="float32"`` evaluates F_r from the same lobe sources rewritten to float32: it must
  really run in single precision (differ from float64 by more than float64 rounding) and stay
  within single-precision error of float64;
* a lobe written by a user in their own module works in both precisions, against its NumPy twin.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import numpy as np
import pytest
from test_reference import TWIN_SPECS, random_points, random_rotation, twin_sum

from domega.brdf import BRDF, lobes, parse_brdf
from domega.brdf.model import Lobe
from domega.environment import EnvironmentMap, quadrature
from domega.errors import DomegaError
from domega.estimator.build import single_precision
from domega.estimator.reference import TILE, reference, tile_cones, tile_order, tiled
from domega.sphere import Cubemap, HEALPix, LatLong

#: float32 F_r against float64, relative to the largest value: a few dozen float32 roundings per
#: term (2^-24 = 6e-8 each) and a float32 sum over each tile of 64 terms give 1.9e-6 on the built-in
#: sky's sphere; the worst case is a grazing view (n.w_o = 3e-4) with w_i almost opposite w_o, where
#: |w_i + w_o|^2 = 2 + 2 w_o.w_i cancels: rounding w_o.w_i to float32 alone costs 3.7e-5 there
FLOAT32_RTOL = 1e-4
#: ... and more than float64 rounding, or the kernel silently ran in float64
FLOAT32_MIN_DIFF = 1e-9
#: the sum in k-d tile order against the twin (different order of the same terms)
SUM_RTOL = 1e-12


@pytest.mark.parametrize("part, model", [(LatLong(64, 32), "box"), (LatLong(32, 16), "bilinear"),
                                         (Cubemap(5), "box"), (Cubemap(32), "box"), (HEALPix(16), "box")],
                         ids=lambda x: getattr(x, "spec", x))
def test_tile_order_is_a_permutation_into_compact_tiles(part, model):
    env = EnvironmentMap(part, np.ones((part.size, 3)))
    quad = quadrature(env, model)
    order = tile_order(quad.directions)
    assert np.array_equal(np.sort(order), np.arange(quad.size))
    # Every tile but the last is full, so only the last is padded.
    _, sin_kd = tile_cones(quad.directions[order])
    assert len(sin_kd) == -(-quad.size // TILE)
    # The kernel's tiles are never wider (mean cone half-angle) than either order's.
    half = lambda sin: float(np.degrees(np.arcsin(np.minimum(sin, 1.0))).mean())  # noqa: E731
    d, _, _, sin_used = tiled(quad)
    used = np.stack(d)[:, :quad.size].T
    assert {tuple(v) for v in np.round(used, 12)} == {tuple(v) for v in np.round(quad.directions, 12)}
    assert half(sin_used) <= min(half(sin_kd), half(tile_cones(quad.directions)[1])) + 1e-12


def test_kd_tiles_are_much_narrower_on_latlong_and_cubemap():
    # measured mean half-angles: lat-long 64x32 45.0 -> 30.1 degrees, cubemap 32: 40.7 -> 16.1
    for part, want in ((LatLong(64, 32), 35.0), (Cubemap(32), 20.0)):
        _, sin = tile_cones(part.directions[tile_order(part.directions)])
        assert np.degrees(np.arcsin(np.minimum(sin, 1.0))).mean() < want


def test_tile_order_culls_more_of_a_latlong_map():
    # Rows of a lat-long map cut into runs of 64 span 45 degrees of azimuth; k-d tiles are near square.
    d = LatLong(512, 256).directions
    n = random_points(seed=3, count=500).normals

    def culled(dirs):
        axis, sin = tile_cones(dirs)
        return float(np.mean(n @ axis.T < -sin[None, :]))

    raw, kd = culled(d), culled(d[tile_order(d)])
    assert raw < 0.40 and kd > 0.45  # measured 0.378 and 0.472 on a sphere's normals


def test_tile_order_of_fewer_directions_than_a_tile():
    d = LatLong(4, 2).directions
    assert np.array_equal(np.sort(tile_order(d)), np.arange(8))


@pytest.mark.parametrize("spec", TWIN_SPECS)
def test_float32_is_single_precision_and_within_its_error(spec):
    env = EnvironmentMap(LatLong(64, 32), np.random.default_rng(5).random((2048, 3)), to_world=random_rotation(6))
    quad = quadrature(env, "box")
    points = random_points(seed=7, count=200, above=False)
    brdf = parse_brdf(spec)
    f64 = reference(quad, brdf, points)
    f32 = reference(quad, brdf, points, precision="float32")
    assert (f64.precision, f32.precision) == ("float64", "float32")
    diff = np.abs(f32.radiance - f64.radiance).max() / np.abs(f64.radiance).max()
    assert FLOAT32_MIN_DIFF < diff < FLOAT32_RTOL, diff
    assert np.all(f32.radiance[np.all(f64.radiance == 0, axis=1)] == 0)  # horizons stay exact


def test_float32_rewrite_leaves_no_float64_literal():
    source = single_precision(Path(lobes.__file__).read_text())
    tree = ast.parse(source)
    cast_args = {id(node.args[0]) for node in ast.walk(tree) if isinstance(node, ast.Call)
                 and isinstance(node.func, ast.Attribute) and node.func.attr == "float32"}
    floats = [node for node in ast.walk(tree) if isinstance(node, ast.Constant) and isinstance(node.value, float)]
    assert floats and all(id(node) in cast_args for node in floats)
    assert "_np_f32.float32(math.pi)" in source
    # a guard below float32's smallest normal is kept nonzero rather than flushed to 0
    assert "float32(1e-300)" not in single_precision("x = 1e-300\n")


def test_unknown_precision_is_a_clear_error():
    quad = quadrature(EnvironmentMap(LatLong(8, 4), np.ones((32, 3))), "box")
    with pytest.raises(DomegaError, match="precision must be one of float64, float32, got 'float16'"):
        reference(quad, parse_brdf("lambert:albedo=0.5"), random_points(seed=1, count=3), precision="float16")


# ---- a lobe written by a user, in their own module --------------------------------------------

USER_MODULE = textwrap.dedent('''
    """A user's lobe: back-scatter  ks / pi * max(w_o . w_i, 0) * ci  (cosine folded in)."""
    import math

    from numba import njit

    from domega.brdf.lobes import positive


    @njit(inline="always", cache=True, error_model="numpy")
    def backscatter(p, o, ci, co, cio):
        s = positive(cio) * ci / math.pi
        s = s if (ci > 0.0 and co > 0.0) else 0.0
        return p[o] * s, p[o + 1] * s, p[o + 2] * s
''')


class Backscatter(Lobe):
    function = "backscatter"
    module = "domega_test_user_lobe"

    def __init__(self, ks):
        self.ks = np.broadcast_to(np.asarray(ks, dtype=np.float64), (3,)).copy()

    def params(self):
        return self.ks

    @property
    def spec(self):
        return "backscatter:ks=" + "/".join(f"{v:g}" for v in self.ks)


@pytest.mark.parametrize("precision, rtol", [("float64", SUM_RTOL), ("float32", FLOAT32_RTOL)])
def test_user_lobe_in_its_own_module_matches_its_twin(tmp_path, monkeypatch, precision, rtol):
    (tmp_path / "domega_test_user_lobe.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    brdf = BRDF((Backscatter([0.2, 0.5, 0.9]),)) + parse_brdf("lambert:albedo=0.3")
    env = EnvironmentMap(Cubemap(4), np.random.default_rng(8).random((96, 3)))
    quad = quadrature(env, "box")
    points = random_points(seed=9, count=60, above=False)
    got = reference(quad, brdf, points, precision=precision).radiance
    # NumPy twin: the user's formula plus Lambert, written out over the full P x K matrix
    ci = points.normals @ quad.directions.T
    co = np.einsum("pc,pc->p", points.normals, points.view)[:, None]
    cio = points.view @ quad.directions.T
    vis = (ci > 0) & (co > 0)
    f_back = np.where(vis, np.maximum(cio, 0) * ci / np.pi, 0.0)
    f_lamb = np.where(vis, ci / np.pi, 0.0)
    want = (f_back @ quad.irradiance) * np.array([0.2, 0.5, 0.9]) + 0.3 * (f_lamb @ quad.irradiance)
    assert np.count_nonzero(want[:, 0]) > 20
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.abs(want).max())
    # and the built-in twin agrees with the kernel for the Lambert part alone, in tile order
    lamb = reference(quad, parse_brdf("lambert:albedo=0.3"), points).radiance
    np.testing.assert_allclose(lamb, twin_sum("lambert:albedo=0.3", quad.directions, quad.irradiance, points),
                               rtol=SUM_RTOL, atol=0)
