"""A lobe written by a user, in their own module, works with every estimator or is refused by name.

The README promises that a BRDF is added by "a Numba function and a ``Lobe`` subclass". This file
protects that promise end to end, for a lobe that declares all three capabilities (evaluation,
an importance sampler, an interval enclosure) and registers its spec name with the parser:

* it parses and prints like a built-in lobe, alone and in a sum;
* its sampler is a density (it integrates to 1 over the sphere, to <= 1 over the upper
  hemisphere) and its samples follow it (the chi-square test of tests/test_mis.py);
* every estimator of ``domega.estimator.approximations.ESTIMATORS`` runs with it and agrees with
  the reference sum of that lobe: exactly where the estimator is exact (eq7-weighted; eq3 on an
  equal-area map; the light-set estimators with one light per cell; the cut at tol = 0), within
  the cut's own bound at its default tolerance, within a few standard errors for MIS, and within a
  loose bound for the approximations (brdf-aggregate, sg-extent) on a smooth map;
* a second lobe with an evaluation only works with the reference and the estimators that need
  nothing more, while the MIS estimators and the cut refuse it, naming the capability it lacks.
"""

from __future__ import annotations

import importlib
import sys
import textwrap

import numpy as np
import pytest
from test_mis import HIST, N_CHI2, P_MIN, PDF_INTEGRAL_TOL, cell_integrals, local_wo, pooled_pvalue
from test_reference import random_points

from domega.brdf import BRDF, parse_brdf
from domega.brdf import model as brdf_model
from domega.brdf import sampling as S
from domega.environment import EnvironmentMap, quadrature
from domega.errors import DomegaError
from domega.estimator.approximations import ESTIMATORS, MONTE_CARLO, NEEDS_LIGHTS, estimate
from domega.estimator.cut import cut
from domega.estimator.reference import reference
from domega.selection import build_lights
from domega.sphere import HEALPix, LatLong

#: exact estimators against the reference: the same terms, summed in another order (float64)
EXACT_RTOL = 1e-11
#: float32 evaluation of the lobe against float64 (tests/test_kernels.py's FLOAT32_RTOL)
FLOAT32_RTOL = 1e-4
#: MIS: every value within this many of its standard errors of the truth (seeded, 256 samples;
#: measured at most 2.3 over the 120 values), and the mean of |error| / stderr near that of a
#: normal, sqrt(2 / pi) = 0.8 (measured 0.73-0.85): the standard error is neither under- nor overstated
MIS_SIGMAS = 4.0
MIS_MEAN_Z = (0.5, 1.1)
#: the approximations on the smooth map, relative L2 error over points: measured brdf-aggregate
#: (64 regions) 0.64%, -exact 1.4%, sg-extent (16 lights) 0.61%; about 3x that (16 point lights,
#: eq16-dirac, are off by 9.9%, so the bound does tell the approximations from point lights)
APPROX_REL_L2 = {"brdf-aggregate": 0.02, "brdf-aggregate-exact": 0.04, "sg-extent": 0.02}
#: sub-cells per cell edge of the MIS truth: the box reading integrated (tests/test_mis.py)
TRUTH_SUB = 16

USER_MODULE = textwrap.dedent('''
    """A user's lobes. Back-scatter ks / pi * max(w_o . w_i, 0) * ci (cosine folded in), with all
    capabilities; squared-cosine ks 3 / (2 pi) ci^2, with an evaluation only."""
    from __future__ import annotations

    import math
    from dataclasses import dataclass

    import numpy as np
    from numba import njit

    from domega.brdf.lobes import positive, scaled_rgb, unit
    from domega.brdf.model import Enclosure, Lobe, as_rgb, register_lobe
    from domega.sphere.frame import around


    @njit(inline="always", cache=True, error_model="numpy")
    def backscatter(p, o, ci, co, cio):
        s = positive(cio) * ci / math.pi
        s = s if (ci > 0.0 and co > 0.0) else 0.0
        return p[o] * s, p[o + 1] * s, p[o + 2] * s


    @njit(inline="always", cache=True, error_model="numpy")
    def backscatter_interval(p, o, ci_lo, ci_hi, cio_lo, cio_hi):
        # cio+ ci+ / pi: a product of non-negative factors, each non-decreasing in one variable
        a = unit(cio_lo) * unit(ci_lo) / math.pi
        b = unit(cio_hi) * unit(ci_hi) / math.pi
        return scaled_rgb(a, b, p, o)


    @register_lobe
    @dataclass(frozen=True)
    class Backscatter(Lobe):
        ks: tuple = (1.0, 1.0, 1.0)
        function = "backscatter"
        module = __name__
        spec_name = "backscatter"
        spec_keys = ("ks",)
        spec_grammar = "backscatter:ks=S"

        def __post_init__(self):
            object.__setattr__(self, "ks", as_rgb(self.ks, "backscatter ks"))

        def params(self):
            return np.array(self.ks)

        @property
        def spec(self):
            return "backscatter:ks=" + "/".join(f"{v:g}" for v in self.ks)

        @classmethod
        def from_spec(cls, kw, spec):
            return cls(ks=kw.get("ks", 1.0))

        # Cosine-weighted about w_o: pdf_sa = max(0, w_o . w_i) / pi over the sphere.
        def sample(self, w_o, u1, u2):
            return around(np.broadcast_to(w_o, np.shape(u1) + (3,)), np.sqrt(u1), 2.0 * np.pi * u2)

        def pdf_sa(self, w_o, w_i):
            return np.maximum(0.0, np.einsum("...k,...k->...", w_o, w_i)) / np.pi

        def weight(self):
            return float(np.mean(self.ks))

        def interval(self, offset, bound_offset):
            return Enclosure((f"from {__name__} import backscatter_interval",),
                             f"backscatter_interval(p, {offset}, ci_lo, ci_hi, cio_lo, cio_hi)")


    @njit(inline="always", cache=True, error_model="numpy")
    def squared_cosine(p, o, ci, co, cio):
        s = 3.0 / (2.0 * math.pi) * ci * ci if (ci > 0.0 and co > 0.0) else 0.0
        return p[o] * s, p[o + 1] * s, p[o + 2] * s


    class SquaredCosine(Lobe):
        function = "squared_cosine"
        module = __name__

        def __init__(self, ks):
            self.ks = as_rgb(ks, "squared ks")

        def params(self):
            return np.array(self.ks)

        @property
        def spec(self):
            return "squared:ks=" + "/".join(f"{v:g}" for v in self.ks)
''')

KS = (0.2, 0.5, 0.9)


@pytest.fixture(scope="module")
def user(tmp_path_factory):
    """The user's module, imported from its own file; its registration is undone afterwards."""
    root = tmp_path_factory.mktemp("user_lobe")
    (root / "domega_test_full_lobe.py").write_text(USER_MODULE)
    sys.path.insert(0, str(root))
    try:
        module = importlib.import_module("domega_test_full_lobe")  # the file written above

        yield module
    finally:
        sys.path.remove(str(root))
        brdf_model.LOBES.pop("backscatter", None)
        sys.modules.pop("domega_test_full_lobe", None)


def smooth_map(part) -> EnvironmentMap:
    """A smooth sky: a gradient and a broad warm lobe, so that the approximations converge."""
    d = part.directions
    glow = np.exp(4.0 * (d @ np.array([0.6, 0.0, 0.8]) - 1.0))
    radiance = 0.3 + 0.2 * d[:, 2:3] + glow[:, None] * np.array([2.0, 1.5, 1.0])
    return EnvironmentMap(part, radiance)


def twin(points, quad, ks):
    """The back-scatter sum written out in NumPy over the full P x K matrix."""
    ci = points.normals @ quad.directions.T
    co = np.einsum("pc,pc->p", points.normals, points.view)[:, None]
    cio = points.view @ quad.directions.T
    f = np.where((ci > 0) & (co > 0), np.maximum(cio, 0.0) * ci / np.pi, 0.0)
    return (f @ quad.irradiance) * np.asarray(ks)


def rel_l2(got, want) -> float:
    return float(np.linalg.norm(got - want) / np.linalg.norm(want))


# ---- the lobe as a unit ---------------------------------------------------------------------------

def test_spec_round_trip_and_capabilities(user):
    lobe = user.Backscatter(KS)
    assert parse_brdf(lobe.spec).lobes == (lobe,)
    both = parse_brdf("backscatter:ks=0.2/0.5/0.9+lambert:albedo=0.3")
    assert both.spec == "backscatter:ks=0.2/0.5/0.9+lambert:albedo=0.3"
    assert all(lobe.provides(c) for c in brdf_model.CAPABILITIES)
    assert "backscatter:ks=S" in str(pytest.raises(DomegaError, parse_brdf, "bogus").value)
    with pytest.raises(DomegaError, match="backscatter takes ks"):
        parse_brdf("backscatter:alpha=1")
    only = user.SquaredCosine(KS)
    assert only.provides("evaluation") and not only.provides("sampling") and not only.provides("enclosure")
    with pytest.raises(DomegaError, match=r"the lobe name 'lambert' is taken by domega\.brdf\.lambert\.Lambert"):
        brdf_model.register_lobe(type("Lambert2", (user.Backscatter,), {"spec_name": "lambert"}))


def test_ggx_d_and_smith_g1_are_defined_once_in_the_package():
    # One home per formula: the NumPy samplers evaluate the Numba D and G1 (ggx_d_array,
    # smith_g1_array), so no twin of them may come back into the package (twins live in tests).
    import ast
    from pathlib import Path

    import domega

    names = [node.name for path in Path(domega.__file__).parent.rglob("*.py")
             for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.FunctionDef)]
    assert names.count("ggx_d") == 1 and names.count("smith_g1_ggx") == 1
    assert not {"smith_g1", "_pdf_ggx", "_sample_ggx"} & set(names)


@pytest.mark.parametrize("theta", [0.0, 50.0, 80.0])
def test_sampler_is_a_density_its_samples_follow(user, theta):
    brdf = BRDF((user.Backscatter(KS),)) + parse_brdf("lambert:albedo=0.3")
    w_o = local_wo(theta)
    u = np.random.default_rng(21).random((3, N_CHI2))
    w_i = S.sample_brdf(brdf, w_o, u[0], u[1], u[2])
    assert np.allclose(np.linalg.norm(w_i, axis=-1), 1.0, atol=1e-12)
    mass = cell_integrals(lambda d: S.pdf_sa_brdf(brdf, w_o, d))
    assert mass.sum() == pytest.approx(1.0, abs=PDF_INTEGRAL_TOL)
    # Upper hemisphere = lat-long columns with u in (0.25, 0.75) (tests/test_mis.py).
    col = np.arange(HIST.size) % HIST.width
    assert mass[(col >= HIST.width // 4) & (col < 3 * HIST.width // 4)].sum() <= 1.0 + PDF_INTEGRAL_TOL
    p = pooled_pvalue(np.bincount(HIST.locate(w_i), minlength=HIST.size), N_CHI2 * mass)
    assert p > P_MIN, f"theta_o = {theta}: chi-square p = {p:.2e}"


# ---- every estimator ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def case(user):
    env = smooth_map(LatLong(32, 16))
    brdf = BRDF((user.Backscatter(KS),))
    points = random_points(seed=31, count=40)
    ref = reference(quadrature(env, "box"), brdf, points).radiance
    return env, brdf, points, ref


def test_reference_matches_its_twin_in_both_precisions(case):
    env, brdf, points, ref = case
    quad = quadrature(env, "box")
    want = twin(points, quad, KS)
    assert np.count_nonzero(want[:, 0]) > 20
    np.testing.assert_allclose(ref, want, rtol=EXACT_RTOL, atol=0)
    f32 = reference(quad, brdf, points, precision="float32").radiance
    np.testing.assert_allclose(f32, want, rtol=FLOAT32_RTOL, atol=FLOAT32_RTOL * np.abs(want).max())


def test_every_estimator_is_covered():
    # The tests below name every estimator; a new one must be added here with its oracle.
    covered = ({"eq3-unweighted", "eq7-weighted", "cut", "split-sum"} | set(NEEDS_LIGHTS) | set(MONTE_CARLO)
               | set(APPROX_REL_L2))
    assert covered == set(ESTIMATORS)


def test_split_sum_refuses_a_user_lobe(case):
    # The split sum exists for GGX and Lambert only (CONV-SPLITSUM): a user lobe is refused by name.
    from domega.errors import DomegaError

    env, brdf, points, _ = case
    with pytest.raises(DomegaError, match="split-sum covers GGX and Lambert lobes only"):
        estimate("split-sum", env, brdf, points)


def test_eq7_and_eq3_are_exact(case, user):
    env, brdf, points, ref = case
    np.testing.assert_allclose(estimate("eq7-weighted", env, brdf, points).radiance, ref, rtol=EXACT_RTOL, atol=0)
    # Eq. 3 is exact on an equal-area partition (seed Sec. 2, condition 1).
    heal = smooth_map(HEALPix(4))
    want = reference(quadrature(heal, "box"), brdf, points).radiance
    np.testing.assert_allclose(estimate("eq3-unweighted", heal, brdf, points).radiance, want, rtol=EXACT_RTOL,
                               atol=EXACT_RTOL * np.abs(want).max())


@pytest.mark.parametrize("name", [n for n in NEEDS_LIGHTS if n != "sg-extent"])
def test_light_set_estimators_are_exact_with_one_light_per_cell(case, name):
    # With L = K every region is one cell: each of these reproduces the reference.
    env, brdf, points, ref = case
    lights = build_lights(env, "median_cut", env.partition.size)
    got = estimate(name, env, brdf, points, lights=lights).radiance
    np.testing.assert_allclose(got, ref, rtol=EXACT_RTOL, atol=EXACT_RTOL * np.abs(ref).max())


def test_approximations_are_close_on_a_smooth_map(case):
    env, brdf, points, ref = case
    errors = {
        "brdf-aggregate": rel_l2(estimate("brdf-aggregate", env, brdf, points, count=64).radiance, ref),
        "brdf-aggregate-exact": rel_l2(estimate("brdf-aggregate-exact", env, brdf, points, count=64).radiance, ref),
        "sg-extent": rel_l2(estimate("sg-extent", env, brdf, points,
                                     lights=build_lights(env, "median_cut", 16)).radiance, ref),
    }
    assert all(errors[k] < APPROX_REL_L2[k] for k in errors), errors


def test_cut_is_exact_at_tol_zero_and_within_its_bound(case):
    env, brdf, points, ref = case
    exact = cut(env, brdf, points, tol=0.0)
    np.testing.assert_allclose(exact.radiance, ref, rtol=EXACT_RTOL, atol=EXACT_RTOL * np.abs(ref).max())
    est = estimate("cut", env, brdf, points)
    assert np.all(np.abs(est.radiance - ref) <= est.bound * (1.0 + 1e-9) + 1e-12)
    assert est.evaluated.mean() < 2 * env.partition.size - 1  # the enclosure prunes: not every node


@pytest.mark.parametrize("name", MONTE_CARLO)
def test_mis_is_unbiased(case, name):
    env, brdf, points, _ = case
    truth = reference(quadrature(env, "box", subdivisions=TRUTH_SUB), brdf, points).radiance
    est = estimate(name, env, brdf, points, count=256, seed=3)
    assert np.all(np.isfinite(est.stderr)) and np.all(est.stderr[truth[:, 0] > 0] > 0)
    z = np.abs(est.radiance - truth) / est.stderr
    live = truth[:, 0] > 0
    assert np.all(z[live] <= MIS_SIGMAS) and np.all(est.radiance[~live] == 0.0), (name, z.max())
    assert MIS_MEAN_Z[0] < z[live].mean() < MIS_MEAN_Z[1], (name, z[live].mean())


# ---- a lobe with an evaluation only ---------------------------------------------------------------

def test_evaluation_only_lobe_is_refused_by_name(case, user):
    env, _, points, _ = case
    only = user.SquaredCosine(KS)
    quad = quadrature(env, "box")
    ci = points.normals @ quad.directions.T
    co = np.einsum("pc,pc->p", points.normals, points.view)[:, None]
    f = np.where((ci > 0) & (co > 0), 1.5 / np.pi * ci * ci, 0.0)
    for brdf in (BRDF((only,)), BRDF((only,)) + parse_brdf("lambert:albedo=0.3")):
        if len(brdf.lobes) == 1:  # the reference and the estimators that need no more work
            want = (f @ quad.irradiance) * np.asarray(KS)
            np.testing.assert_allclose(reference(quad, brdf, points).radiance, want, rtol=EXACT_RTOL, atol=0)
            agg = estimate("brdf-aggregate", env, brdf, points, count=64).radiance
            assert rel_l2(agg, want) < APPROX_REL_L2["brdf-aggregate"]
        for name in MONTE_CARLO:
            with pytest.raises(DomegaError, match=rf"estimator {name} needs the sampling of every lobe: no sampling "
                                                  r"of the lobe 'squared:ks=0\.2/0\.5/0\.9' \(SquaredCosine\)"):
                estimate(name, env, brdf, points, count=4)
        with pytest.raises(DomegaError, match=r"estimator cut needs the enclosure of every lobe: no enclosure of "
                                              r"the lobe 'squared:ks=0\.2/0\.5/0\.9' \(SquaredCosine\); "
                                              r"SquaredCosine must define interval"):
            estimate("cut", env, brdf, points)
    with pytest.raises(DomegaError, match="no sampling of the lobe 'squared"):
        S.sample_brdf(BRDF((only,)), local_wo(30.0), 0.5, 0.5, 0.5)


# ---- a lobe built on a helper of domega ------------------------------------------------------------

HELPED_MODULE = textwrap.dedent('''
    """A user's lobe on domega's GGX NDF: ks D(alpha = 0.5, n.h := ci) ci / 4."""
    from numba import njit

    from domega.brdf.ggx import ggx_d


    @njit(inline="always", cache=True, error_model="numpy")
    def ndf_glow(p, o, ci, co, cio):
        s = 0.25 * ggx_d(0.5, ci) * ci if (ci > 0.0 and co > 0.0) else 0.0
        return p[o] * s, p[o + 1] * s, p[o + 2] * s
''')


def test_a_domega_helper_is_part_of_the_kernel_in_both_precisions(tmp_path, monkeypatch, user):
    # A user lobe calling domega.brdf.ggx.ggx_d: that module must be hashed into the kernel's
    # identity and rewritten to float32, or the float32 kernel would compute in float64.
    from domega.estimator.build import lobe_sources

    (tmp_path / "domega_test_helped_lobe.py").write_text(HELPED_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    lobe = user.SquaredCosine(KS)
    lobe.module, lobe.function = "domega_test_helped_lobe", "ndf_glow"
    brdf = BRDF((lobe,))
    assert {"domega.brdf.lobes", "domega.brdf.ggx", "domega_test_helped_lobe"} <= set(lobe_sources(brdf))
    env = smooth_map(LatLong(16, 8))
    quad = quadrature(env, "box")
    points = random_points(seed=32, count=30)
    ci = points.normals @ quad.directions.T
    co = np.einsum("pc,pc->p", points.normals, points.view)[:, None]
    t = ci * ci * (0.25 - 1.0) + 1.0
    f = np.where((ci > 0) & (co > 0), 0.25 * 0.25 / (np.pi * t * t) * ci, 0.0)
    want = (f @ quad.irradiance) * np.asarray(KS)
    for precision, rtol in (("float64", EXACT_RTOL), ("float32", FLOAT32_RTOL)):
        got = reference(quad, brdf, points, precision=precision).radiance
        np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.abs(want).max())
