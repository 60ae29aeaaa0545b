"""How the reference kernel is built and fed for speed: tile order, float32, user lobes.

* ``tile_order`` is a permutation into spatially compact tiles, on every partition and reading,
  and the sum does not depend on it (beyond summation order);
* ``precision="float32"`` evaluates F_r from the same lobe sources rewritten to float32: it must
  really run in single precision (differ from float64 by more than float64 rounding) and stay
  within single-precision error of float64;
* a lobe written by a user in their own module works in both precisions, against its NumPy twin;
* on a CPU with AVX-512, importing domega before Numba makes Numba's loops use 512-bit registers
  (LLVM's tuning would keep them at 256), unless the user says otherwise.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numba import types
from test_reference import TWIN_SPECS, random_points, random_rotation, twin_sum

from domega.brdf import BRDF, lobes, parse_brdf
from domega.brdf.model import Lobe
from domega.environment import EnvironmentMap, quadrature
from domega.errors import DomegaError
from domega.estimator.build import lobe_digest, kernels, lobe_sources, single_precision
from domega.estimator.reference import TILE, reference, tile_cones, tile_order, tiled
from domega.sphere import Cubemap, HEALPix, LatLong

#: float32 F_r against float64, relative to the largest value: a few dozen float32 roundings per
#: term (2^-24 = 6e-8 each) and a float32 sum over each tile of 64 terms give 2.6e-6 on the built-in
#: sky's 256x256 sphere (bench/bench_reference.py); the worst case is a grazing view (n.w_o = 3e-4) with w_i almost opposite w_o, where
#: |w_i + w_o|^2 = 2 + 2 w_o.w_i cancels: rounding w_o.w_i to float32 alone costs 3.7e-5 there
FLOAT32_RTOL = 1e-4
#: ... and more than float64 rounding (the inputs are rounded to float32; that F_r itself is computed
#: in float32 is checked on the compiled types, by kernels() and below)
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
    assert raw < 0.40 and kd > 0.45  # measured 0.380 and 0.473 for these normals


def test_tile_order_keeps_whole_tiles_together():
    # 20 tight clusters of exactly one tile each, shuffled: every tile of the order is one cluster,
    # which holds only if the k-d cuts fall on whole tiles (a cut mid-tile would mix two clusters).
    rng = np.random.default_rng(11)
    centres = rng.normal(size=(20, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    d = np.repeat(centres, TILE, axis=0) + 1e-4 * rng.normal(size=(20 * TILE, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cluster = np.repeat(np.arange(20), TILE)
    perm = rng.permutation(len(d))
    order = tile_order(d[perm])
    tiles = cluster[perm][order].reshape(20, TILE)
    assert np.all(tiles == tiles[:, :1])
    assert sorted(tiles[:, 0]) == list(range(20))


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
    # every lobe of the float32 module was compiled for float32 and returns float32
    module = kernels(brdf, "float32")
    for i in range(len(brdf.lobes)):
        (sig,) = [o.signature for o in getattr(module, f"_lobe{i}").overloads.values()
                  if o.signature.args[1] == types.float32]
        assert sig.return_type == types.UniTuple(types.float32, 3)


def test_float32_rewrite_leaves_no_float64_literal():
    source = single_precision(Path(lobes.__file__).read_text())
    tree = ast.parse(source)
    cast_args = {id(node.args[0]) for node in ast.walk(tree) if isinstance(node, ast.Call)
                 and isinstance(node.func, ast.Attribute) and node.func.attr == "float32"}
    floats = [node for node in ast.walk(tree) if isinstance(node, ast.Constant) and isinstance(node.value, float)]
    assert floats and all(id(node) in cast_args for node in floats)
    assert "_np_f32.float32(math.pi)" in source
    assert "_np_f32.float32(np.pi)" in single_precision("import numpy as np\nx = np.pi\n")
    # guards beyond float32's range stay nonzero and finite rather than flushing to 0 or inf
    assert np.float32(eval(single_precision("x = 1e-300\n").split("= ")[-1].replace("_np_f32", "np"))) > 0
    assert np.isfinite(np.float32(eval(single_precision("x = -1e300\n").split("= ")[-1].replace("_np_f32", "np"))))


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


def _lobe_class(module: str, function: str):
    class UserLobe(Backscatter):
        pass

    UserLobe.module, UserLobe.function = module, function
    return UserLobe


def test_user_lobe_that_computes_in_float64_is_refused_in_float32(tmp_path, monkeypatch):
    # `1 - x` mixes an int literal into float32 arithmetic: Numba promotes it to float64. The
    # float32 kernel would run (slowly, in float64); kernels() refuses it and says why.
    (tmp_path / "domega_test_int_lobe.py").write_text(textwrap.dedent('''
        from numba import njit

        @njit(inline="always", cache=True, error_model="numpy")
        def halfsies(p, o, ci, co, cio):
            s = (1 - 0.5 * ci) * ci if (ci > 0.0 and co > 0.0) else 0.0
            return p[o] * s, p[o + 1] * s, p[o + 2] * s
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    brdf = BRDF((_lobe_class("domega_test_int_lobe", "halfsies")([0.5, 0.5, 0.5]),))
    quad = quadrature(EnvironmentMap(LatLong(8, 4), np.ones((32, 3))), "box")
    points = random_points(seed=2, count=5)
    assert np.all(reference(quad, brdf, points).radiance > 0)  # float64 is fine
    with pytest.raises(DomegaError, match=r"halfsies\) returns UniTuple\(float64 x 3\) for float32 inputs.*1\.0 - x"):
        reference(quad, brdf, points, precision="float32")


def test_user_lobe_in_a_package_with_relative_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "domega_test_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "helpers.py").write_text(textwrap.dedent('''
        from numba import njit

        @njit(inline="always", cache=True, error_model="numpy")
        def square(x):
            return 0.5 * (x * x + x * x)  # a float literal: float32 only if this module is rewritten too
    '''))
    (pkg / "lobe.py").write_text(textwrap.dedent('''
        from numba import njit

        from .helpers import square

        @njit(inline="always", cache=True, error_model="numpy")
        def squared_cosine(p, o, ci, co, cio):
            s = 3.0 / 6.283185307179586 * square(ci) if (ci > 0.0 and co > 0.0) else 0.0
            return p[o] * s, p[o + 1] * s, p[o + 2] * s
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    brdf = BRDF((_lobe_class("domega_test_pkg.lobe", "squared_cosine")([0.4, 0.6, 0.8]),))
    env = EnvironmentMap(LatLong(32, 16), np.random.default_rng(12).random((512, 3)))
    quad = quadrature(env, "box")
    points = random_points(seed=13, count=40, above=False)
    ci = points.normals @ quad.directions.T
    co = np.einsum("pc,pc->p", points.normals, points.view)[:, None]
    f = np.where((ci > 0) & (co > 0), 3.0 / (2.0 * np.pi) * ci * ci, 0.0)
    want = (f @ quad.irradiance) * np.array([0.4, 0.6, 0.8])
    for precision, rtol in (("float64", SUM_RTOL), ("float32", FLOAT32_RTOL)):
        got = reference(quad, brdf, points, precision=precision).radiance
        np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.abs(want).max())
    # The helper is part of the kernel's identity: editing it must change the cache key, or
    # Numba (which does not follow inlined callees into other files) would reuse stale code.
    assert set(lobe_sources(brdf)) == {"domega.brdf.lobes", "domega_test_pkg.lobe", "domega_test_pkg.helpers"}
    before = lobe_digest(brdf)
    (pkg / "helpers.py").write_text((pkg / "helpers.py").read_text().replace("0.5 *", "0.25 * 2.0 *"))
    assert lobe_digest(brdf) != before


# ---- the vector width (domega/__init__.py, _WideVectors) --------------------------------------

_PROBE = """
import {first}, {second}, re
import numpy as np
import numba
@numba.njit(fastmath=True)
def total(a):
    s = 0.0
    for x in a:
        s += x
    return s
total(np.ones(64))
asm = list(total.inspect_asm().values())[0]
print(numba.config.CPU_FEATURES or '', len(re.findall(r'%zmm', asm)))
"""


def _probe(first: str = "domega", second: str = "numba", **env) -> tuple[str, int]:
    base = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME",
                                                               "DOMEGA_VECTOR_BITS")}
    out = subprocess.run([sys.executable, "-c", _PROBE.format(first=first, second=second)], env={**base, **env},
                         capture_output=True, text=True, check=True).stdout.split()
    return (out[0], int(out[1])) if len(out) == 2 else ("", int(out[0]))


def _has_avx512() -> bool:
    try:
        flags = re.search(r"^flags\s*:(.*)$", Path("/proc/cpuinfo").read_text(), re.M).group(1).split()
    except (OSError, AttributeError):
        pytest.skip("no /proc/cpuinfo")
    return "avx512f" in flags


def test_the_cli_and_the_opt_in_give_512_bit_vectors_where_the_cpu_has_them():
    assert _probe() == ("", 0)  # a plain import leaves every Numba library in the process alone
    wide = _has_avx512()
    # the CLI's main calls wide_vectors() before any command imports Numba; so may a program
    for features, zmm in (_probe(first="domega", second="domega.cli; domega.wide_vectors(); import numba"),
                          _probe(DOMEGA_VECTOR_BITS="512")):
        if wide:
            assert features.endswith(",-prefer-256-bit") and "+avx512f" in features
            assert zmm > 0
        else:
            assert features == "" and zmm == 0


def test_the_vector_width_is_left_alone_when_asked_or_too_late():
    if not _has_avx512():
        pytest.skip("the CPU has no AVX-512: nothing to leave alone")
    opt_in = "domega; domega.wide_vectors(); import numba"
    assert _probe(second=opt_in, DOMEGA_VECTOR_BITS="256") == ("", 0)  # the user's opt-out
    assert _probe(first="numba", second=opt_in) == ("", 0)  # Numba imported first: its own default
    features, _ = _probe(second=opt_in, NUMBA_CPU_FEATURES="+avx2,+fma")  # the user's own features win
    assert features == "+avx2,+fma"
