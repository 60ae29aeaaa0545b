"""The joint lighting-and-BRDF cut and its light tree (seed Sec. 4).

Oracles:

* the error bound holds on every shading point of every case, per RGB channel:
  |cut - reference| <= bound, on small maps of three partitions (one with negative cells), for
  Lambert, GGX alpha 0.1 / 0.3, Lambert + GGX with Schlick, Phong, and Blinn-Phong + GGX
  height-correlated with a conductor Fresnel; and where the cut stopped on its tolerance the
  bound is within ``tol`` of the estimate, so the relative error (luminance) is at most tol;
* the enclosure of F_r over a cone, checked directly against F_r at many directions of random
  cones (narrow, wide, grazing, wider than a hemisphere), and that of n.h (``half_range``) against
  brute-force n.h, tight on narrow cones;
* tol = 0 gives the reference sum (every leaf exact), a one-hot map gives that cell's term at
  any tolerance, the evaluated count never grows with tol and never passes the budget;
* the tree: 2K - 1 nodes whose ranges nest, power summed exactly from the children and equal to
  the sum over its cells, cones that hold their cells' directions and their centroid;
* the result does not depend on the thread count;
* buckets (a small node summed exactly over its points) keep the bound and tol = 0 exact, and a
  cut larger than the first scratch arrays (grown on demand) is still the reference sum;
* the default tolerance (``--tol``, CUT_TOL) is within 1% relative L2 error of the reference over
  the image on shared maps (the benchmark checks all 12), through ``domega render`` and the API;
  ``--tol`` for an estimator without one is refused.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from cut_support import MAPS, POINTS, SLACK, assert_bound_within_tol, assert_within_bound, lamp_env, luminance

from domega.brdf import BRDF, parse_brdf
from domega.brdf.model import Lobe
from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap, quadrature
from domega.errors import DomegaError
from domega.brdf.fresnel import conductor_minimum, conductor_table, fresnel_conductor_interval, fresnel_schlick_interval
from domega.estimator.cut import BUCKET, CutEstimate, _cut_kernels, cap_range, cut, cut_tree, half_range
from domega.estimator.registry import CUT_TOL
from domega.estimator.reference import Estimate, evaluate_brdf, reference
from domega.selection.tree import SPLITS, light_tree, quadrature_tree
from domega.shading import ShadingPoints, orthographic_sphere
from domega.sphere import HEALPix, LatLong

#: every lobe and Fresnel variant with an enclosure; GGX alpha 0.1 and 0.3 share one kernel
BRDFS = (
    "lambert:albedo=0.2/0.5/0.9",
    "ggx:alpha=0.1",
    "ggx:alpha=0.3",
    "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04",
    "phong:exponent=20,ks=0.8/0.5/0.3",
    "blinn:exponent=40,ks=0.6+ggx:alpha=0.3,eta=0.2/0.9/1.1,k=3.9/2.4/2.2,smith=correlated",
)
TOLS = (0.02, 0.2, 1.0)
#: the bound's matrix in the default suite (each cut kernel compiles for tens of CPU-s a lobe
#: structure, Blinn + conductor GGX for 66): Lambert + GGX with Schlick (the Lambert, GGX and Schlick
#: enclosures), GGX alone (alpha 0.1 and 0.3 share its kernel, the one most tests use) and Phong; Lambert
#: alone and the hardest case, Blinn-Phong + height-correlated conductor GGX, on the full tree are slow
#: (the default suite bounds that BRDF on the grid tree, coherent by default: test_cut_grid)
BOUND_CASES = [pytest.param(BRDFS[0], marks=pytest.mark.slow), *BRDFS[1:5], pytest.param(BRDFS[5], marks=pytest.mark.slow)]
#: the lobe-independent properties (exactness at tol 0, a one-hot map): GGX by default, Lambert slow
#: (Lambert is in the default suite's bound matrix through Lambert + GGX)
EXACT_CASES = [pytest.param(BRDFS[0], marks=pytest.mark.slow), BRDFS[1]]


@pytest.fixture(scope="module", params=list(MAPS))
def case(request):
    env = MAPS[request.param]()
    return env, quadrature(env), quadrature_tree(quadrature(env))


# ---- the error bound -------------------------------------------------------------------------------

@pytest.mark.parametrize("spec", BOUND_CASES)
def test_the_bound_holds_on_every_shading_point(case, spec):
    env, quad, tree = case
    brdf = parse_brdf(spec)
    ref = reference(quad, brdf, POINTS).radiance
    for tol, budget, bucket in [*((t, None, BUCKET) for t in TOLS), (0.0, 9, None), (0.05, 60, None),
                                (0.05, None, 0), (0.02, None, 500)]:
        est = cut(tree, brdf, POINTS, tol=tol, budget=budget, **({} if bucket is None else {"bucket": bucket}))
        assert est.bucket == (0 if budget is not None else bucket)  # a budget turns buckets off
        assert_within_bound(est, ref, f"tol {tol}, budget {budget}, bucket {bucket}")
        # Where the cut stopped on its tolerance, the bound is within tol of the estimate, so the
        # relative error is at most tol: the bound is small, not just true.
        stopped = est.evaluated + 2 <= est.budget
        assert_bound_within_tol(est, tol, stopped)
        rel = np.abs(luminance(est.radiance - ref))[stopped]
        assert np.all(rel <= tol * np.abs(luminance(est.radiance))[stopped] * (1 + SLACK) + 1e-300)


ENCLOSURE_SPECS = (BRDFS[0], BRDFS[1], BRDFS[3], BRDFS[4], BRDFS[5])


def cap_directions(axis: np.ndarray, cos_beta: float, m: int, rng) -> np.ndarray:
    """m directions in the cap around ``axis``: uniform inside, a quarter on its rim."""
    z = axis / np.linalg.norm(axis)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c = rng.uniform(cos_beta, 1.0, m)
    c[: m // 4] = cos_beta
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    phi = rng.uniform(0.0, 2.0 * np.pi, m)
    return c[:, None] * z + (s * np.cos(phi))[:, None] * x + (s * np.sin(phi))[:, None] * y


def random_cones(trials: int, seed: int):
    """(n, w_o, directions in the cone, node record) for random cones: narrow to wider than a
    hemisphere, a third near the horizon of n, a fifth holding the mirror direction of w_o."""
    rng = np.random.default_rng(seed)
    for trial in range(trials):
        beta = [1e-3, 0.03, 0.2, 0.6, 1.2, 1.6, 2.5][trial % 7]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        if trial % 3 == 0:  # near the horizon of n
            n = n - (n @ axis) * axis + rng.uniform(-0.3, 0.3) * axis
            n /= np.linalg.norm(n)
        wo = rng.normal(size=3)
        wo /= np.linalg.norm(wo)
        if trial % 5 == 0:  # the mirror direction inside the cone: the glossy peak
            wo = 2.0 * (n @ axis) * n - axis
        co = float(n @ wo)
        if co <= 0.0:
            wo = wo - 2.0 * co * n
        d = cap_directions(axis, np.cos(beta), 400, rng)
        cb = max(-1.0, float((d @ axis).min()) - 1e-9)
        x = d[rng.integers(len(d))] if cb > 0.0 else axis
        rec = np.zeros(16)
        rec[0:3], rec[3:6] = x, axis
        rec[6], rec[7], rec[8] = cb, np.sqrt(1.0 - cb * cb), np.arccos(cb)
        rec[9:15] = 1.0  # unit power
        rec[15] = 1.0  # an inner node
        rec.setflags(write=False)
        yield n, wo, d, rec


@pytest.mark.parametrize("spec", ENCLOSURE_SPECS)
def test_the_enclosure_of_a_cone_holds_at_every_direction_in_it(spec):
    # One node of unit power: its bound is the largest |F(d) - F(x)| the enclosure allows over
    # the cone (x the centroid); F at 400 directions of the cone (a quarter on its rim) stays in it.
    brdf = parse_brdf(spec)
    k, p, pb = _cut_kernels(brdf), brdf.params(), brdf.bound_params()
    cones = list(random_cones(300, seed=11))
    dev = np.zeros((len(cones), 3))
    bound = np.zeros_like(dev)
    for t, (nt, wt, dt, rec) in enumerate(cones):
        co = float(nt @ wt)
        r = 2.0 * co * nt - wt
        bound[t] = k._node(p, pb, rec[None], 0, *nt, *wt, *r, co)[3:]  # a record is read by its index
        # Leaves of unit power at x and at every direction: their estimates are F_r there.
        leaves = np.zeros((len(dt) + 1, 16))
        leaves[0, 0:3], leaves[1:, 0:3] = rec[0:3], dt
        leaves[:, 9:12], leaves[:, 15] = 1.0, -1.0
        leaves.setflags(write=False)  # the kernel's records are read-only: one compiled signature
        f = np.array([k._node(p, pb, leaves, j, *nt, *wt, *r, co)[:3] for j in range(len(leaves))])
        dev[t] = np.abs(f[1:] - f[0]).max(axis=0)
    bad = dev > bound * (1 + SLACK) + 1e-300
    assert not bad.any(), (np.argwhere(bad)[:5].tolist(), dev[bad][:5], bound[bad][:5])
    assert np.count_nonzero(dev.max(axis=1) > 0) > 100  # most cones are not trivially dark


def test_the_half_vector_enclosure_holds_and_is_tight():
    # half_range (CONV-CUT): n.h over a cap from the Lipschitz cap about h(a), written in squared
    # quantities, and the (ci, cio) box where that cap is the whole sphere. Brute force: n.h at 600
    # directions of each cone (a quarter on the rim) lies in the enclosure, on cones from 1e-3 rad to
    # just under pi/2 (half_range's domain; wider cones take [0, 1]) with w_o at random, near the
    # cone (n.h's peak inside) and near -a (w_i + w_o small: the box branch).
    rng = np.random.default_rng(23)
    widths, box = [], 0
    for trial in range(600):
        beta = [1e-3, 0.01, 0.05, 0.2, 0.6, 1.2, 1.55][trial % 7]
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        wo = rng.normal(size=3)
        if trial % 4 == 1:  # w_o at the mirror of the axis: the peak of n.h in the cone
            wo = 2.0 * (n @ axis) * n - axis + rng.normal(0.0, 0.05, 3)
        elif trial % 4 == 2:  # w_o near -a: |w_i + w_o| small over the cone
            wo = -axis + rng.normal(0.0, 0.3 * beta + 1e-3, 3)
        wo /= np.linalg.norm(wo)
        co = float(n @ wo)
        if co <= 0.0:
            n = n - 2.0 * co * wo  # keep w_o above the horizon (the kernel's only caller's case)
            co = -co
        d = cap_directions(axis, np.cos(beta), 600, rng)
        cb = max(-1.0, float((d @ axis).min()) - 1e-9)
        sb = np.sqrt(1.0 - cb * cb)
        na, oa = float(n @ axis), float(wo @ axis)
        ci = cap_range(na, cb, sb)
        cio = cap_range(oa, cb, sb)
        lo, hi = half_range(na, oa, float(np.arccos(cb)), co, ci[0], ci[1], cio[0], cio[1])
        q = 2.0 + 2.0 * (d @ wo)
        nh = np.clip((d @ n + co) / np.sqrt(np.maximum(q, 1e-300)), 0.0, 1.0)
        nh = nh[q > 1e-12]  # w_i = -w_o has no half vector
        box += (2.0 + 2.0 * oa <= 1e-24) or beta**2 / max(2.0 + 2.0 * cio[0], 1e-300) >= 4.0
        assert lo <= hi and np.all(nh >= lo - 1e-12) and np.all(nh <= hi + 1e-12), (trial, lo, hi, nh.min(), nh.max())
        if beta <= 0.05 and nh.max() - nh.min() > 1e-6:
            widths.append((hi - lo) / (nh.max() - nh.min()))
    assert box >= 20  # the box branch was exercised
    # Tight on narrow cones: twice the brute-force range at most in the median (1.0-1.3 measured;
    # a cone's rim is sampled, not its whole boundary, so the ratio is >= 1 only about).
    assert np.median(widths) <= 2.0, np.median(widths)


def test_fresnel_enclosures_hold_on_every_interval():
    # The conductor's reflectance dips below its normal-incidence value near grazing (eta 0.2,
    # k 3.9: minimum near cos 0.3), so an interval around the dip is bounded by the grid minimum.
    conductor = parse_brdf("ggx:alpha=0.3,eta=0.2/0.9/1.1,k=3.9/2.4/2.2").lobes[0]
    schlick = parse_brdf("ggx:alpha=0.3,f0=0.04/0.5/1").lobes[0]
    # f0 = 1.3 (Schlick decreasing in h.w_i) is outside the lobe's range, an error since issue 12;
    # set past the check, the kernel's enclosure is still tested on that side.
    object.__setattr__(schlick, "f0", (0.04, 0.5, 1.3))
    pb = np.array(conductor_minimum(conductor))
    rng = np.random.default_rng(5)
    ends = np.sort(rng.uniform(0.0, 1.0, (3000, 2)), axis=1)
    ends[:1000] = np.clip(0.3 + rng.normal(0.0, 0.02, (1000, 1)) + [[-0.004, 0.004]], 0.0, 1.0)  # about the dip
    for lobe, interval in ((conductor, fresnel_conductor_interval), (schlick, fresnel_schlick_interval)):
        p = lobe.params()
        for a, b in ends:
            lo, hi = np.array(interval(p, 4, pb, 0, a, b)).reshape(2, 3)
            c = np.linspace(a, b, 101)
            for ch in range(3):
                if lobe is conductor:
                    f = conductor_table(lobe.eta[ch], lobe.k[ch], c)
                else:
                    f = lobe.f0[ch] + (1.0 - lobe.f0[ch]) * (1.0 - c) ** 5
                assert lo[ch] <= f.min() * (1 + SLACK) and f.max() <= hi[ch] * (1 + SLACK), (lobe.spec, a, b, ch)


# ---- exactness, cost ----------------------------------------------------------------------------

@pytest.mark.parametrize("spec", EXACT_CASES)
def test_tol_zero_is_the_reference(case, spec):
    env, quad, tree = case
    brdf = parse_brdf(spec)
    ref = reference(quad, brdf, POINTS).radiance
    for bucket in (0, BUCKET, 10**9):  # every node split; small ones summed; the root's points summed
        est = cut(tree, brdf, POINTS, tol=0.0, bucket=bucket)
        np.testing.assert_allclose(est.radiance, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())
        assert np.all(est.bound == 0.0)
        assert np.all(est.evaluated <= tree.size) and np.all(est.leaves <= est.evaluated)
        if bucket == 0:
            assert np.all(est.leaves == 0)


def test_a_cut_larger_than_the_first_scratch_arrays_is_the_reference():
    # 8192 cells, tol = 0 and no buckets: up to 8192 nodes wait at once, beyond the 4096 slots the
    # kernel starts with; the point is redone with larger arrays, to the same sum.
    env = lamp_env(LatLong(128, 64), 8)
    quad = quadrature(env)
    brdf = parse_brdf(BRDFS[1])
    pts = orthographic_sphere(4)
    est = cut(quadrature_tree(quad), brdf, pts, tol=0.0, bucket=0)
    ref = reference(quad, brdf, pts).radiance
    np.testing.assert_allclose(est.radiance, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())
    assert est.cut_size.max() > 4096


@pytest.mark.parametrize("spec", EXACT_CASES)
def test_a_one_hot_map_gives_that_cells_term_at_any_tolerance(spec):
    part = HEALPix(4)
    cell = 77
    radiance = np.zeros((part.size, 3))
    radiance[cell] = [3.0, 2.0, 1.0]
    env = EnvironmentMap(part, radiance)
    brdf = parse_brdf(spec)
    expected = env.irradiance[cell] * evaluate_brdf(brdf, POINTS.view, env.directions[cell], POINTS.normals)
    for tol in (0.0, 0.5, 10.0):
        est = cut(env, brdf, POINTS, tol=tol)
        np.testing.assert_allclose(est.radiance, expected, rtol=1e-12, atol=1e-15 * np.abs(expected).max())


def test_evaluated_count_decreases_with_tol(case):
    env, quad, tree = case
    brdf = parse_brdf(BRDFS[3])
    # Without buckets the count falls strictly on average; with them (these maps have a few hundred
    # cells, so a bucket of 64 points can hold a sixth of one) it may stay level, never rise.
    for bucket, strict in ((0, True), (BUCKET, False)):
        counts = [cut(tree, brdf, POINTS, tol=t, bucket=bucket).evaluated for t in (0.0, 0.01, 0.05, 0.2, 1.0)]
        for a, b in zip(counts, counts[1:]):
            assert np.all(b <= a)  # the refinement order does not depend on tol: stopping is earlier
            assert b.mean() < a.mean() or (not strict and b.mean() == a.mean())
        assert counts[-1].mean() < counts[0].mean()


def test_budget_caps_the_evaluations(case):
    env, quad, tree = case
    brdf = parse_brdf(BRDFS[1])
    for budget in (1, 2, 3, 25):
        est = cut(tree, brdf, POINTS, tol=0.0, budget=budget)
        assert est.evaluated.max() <= budget
        assert np.all(est.cut_size <= est.evaluated)
    root = cut(tree, brdf, POINTS, tol=0.0, budget=1)  # the root alone: the whole map as one light
    co = np.einsum("ij,ij->i", POINTS.normals, POINTS.view)
    assert np.all(root.evaluated[co > 0.0] == 1) and np.all(root.evaluated[co <= 0.0] == 0)
    expected = tree.power[0] * evaluate_brdf(brdf, POINTS.view, tree.centroid[0], POINTS.normals)
    np.testing.assert_allclose(root.radiance, expected, rtol=1e-12, atol=1e-300)


def test_result_is_an_estimate_independent_of_the_thread_count(case):
    env, quad, tree = case
    brdf = parse_brdf(BRDFS[3])
    many = ShadingPoints(np.tile(POINTS.normals, (3, 1)), np.tile(POINTS.view, (3, 1)))  # several slabs
    est = cut(tree, brdf, many, tol=0.05)
    assert isinstance(est, CutEstimate) and isinstance(est, Estimate)
    assert est.estimator == "cut" and est.model == "box" and est.brdf == brdf.spec
    assert est.pairs == est.evaluated.sum() and est.cells == quad.size
    assert est.radiance.shape == est.bound.shape == (many.size, 3)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = cut(tree, brdf, many, tol=0.05)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(est.radiance, single.radiance)
    np.testing.assert_array_equal(est.bound, single.bound)
    np.testing.assert_array_equal(est.evaluated, single.evaluated)


def test_environment_quadrature_and_tree_inputs_agree():
    env = lamp_env(LatLong(32, 16), 4)
    brdf = parse_brdf(BRDFS[1])  # GGX: the kernels other tests compile (the property is the inputs', not the lobe's)
    a = cut(env, brdf, POINTS, tol=0.1)
    b = cut(quadrature(env), brdf, POINTS, tol=0.1)
    # A map or a quadrature gets the cut's tree (default bucket, no budget): the same as passing it
    # (a lat-long map under the box reading: the grid tree, issue 13; other readings the block tree).
    c = cut(cut_tree(quadrature(env)), brdf, POINTS, tol=0.1)
    np.testing.assert_array_equal(a.radiance, b.radiance)
    np.testing.assert_array_equal(a.radiance, c.radiance)
    bil = cut(env, brdf, POINTS, tol=0.0, model="bilinear")
    assert bil.model == "bilinear"
    np.testing.assert_allclose(bil.radiance, reference(quadrature(env, "bilinear"), brdf, POINTS).radiance,
                               rtol=1e-12, atol=1e-14)


class _Unbounded(Lobe):
    function = "lambert"

    def params(self):
        return np.array([0.5, 0.5, 0.5])

    @property
    def spec(self):
        return "unbounded"


def test_user_errors():
    env = lamp_env(LatLong(8, 4), 5)
    brdf = parse_brdf("lambert")
    for kw in ({"tol": -0.1}, {"tol": float("nan")}, {"budget": 0}):
        with pytest.raises(DomegaError, match="cut: --"):
            cut(env, brdf, POINTS, **kw)
    with pytest.raises(DomegaError, match="cut: bucket"):
        cut(env, brdf, POINTS, bucket=-1)
    with pytest.raises(DomegaError, match="no enclosure of the lobe 'unbounded'"):
        cut(env, BRDF((_Unbounded(),)), POINTS)
    with pytest.raises(DomegaError, match="expected an environment map"):
        cut(np.zeros((4, 3)), brdf, POINTS)


# ---- the tree -----------------------------------------------------------------------------------

@pytest.mark.parametrize("split", SPLITS)
@pytest.mark.parametrize("name", list(MAPS))
def test_tree_invariants(name, split):
    env = MAPS[name]()
    quad = quadrature(env)
    tree = quadrature_tree(quad, split)
    k = quad.size
    assert tree.size == 2 * k - 1 and tree.cells == k
    np.testing.assert_array_equal(np.sort(tree.order), np.arange(k))
    np.testing.assert_array_equal(tree.directions, quad.directions[tree.order])
    inner = np.flatnonzero(~tree.is_leaf)
    lf, rt = tree.left[inner], tree.right[inner]
    # Ranges nest: the children split the parent's range; leaves are single cells.
    np.testing.assert_array_equal(tree.start[lf], tree.start[inner])
    np.testing.assert_array_equal(tree.end[lf], tree.start[rt])
    np.testing.assert_array_equal(tree.end[rt], tree.end[inner])
    assert np.all(tree.count[tree.is_leaf] == 1)
    # Node power is exactly the sum of its children's, and the sum over its cells.
    np.testing.assert_array_equal(tree.power[inner], tree.power[lf] + tree.power[rt])
    np.testing.assert_array_equal(tree.power_abs[inner], tree.power_abs[lf] + tree.power_abs[rt])
    np.testing.assert_allclose(tree.power[0], quad.power, rtol=1e-12)
    e = tree.irradiance
    w = np.abs(e) @ LUMINANCE_WEIGHTS
    for node in range(tree.size):
        sl = slice(tree.start[node], tree.end[node])
        np.testing.assert_allclose(tree.power[node], e[sl].sum(axis=0), rtol=1e-12, atol=1e-12 * np.abs(e).max())
        assert np.all(tree.power_abs[node] >= np.abs(tree.power[node]))
        # The cone holds every direction of the node, and the centroid when it is convex.
        cos = tree.directions[sl] @ tree.axis[node]
        assert cos.min() >= tree.cos_beta[node]
        if tree.cos_beta[node] > 0.0:
            assert tree.centroid[node] @ tree.axis[node] >= tree.cos_beta[node]
        # Centroid: the direction of the luminance-weighted sum (a NumPy twin).
        m = (w[sl, None] * tree.directions[sl]).sum(axis=0)
        if np.linalg.norm(m) > 1e-9 * w[sl].sum():
            np.testing.assert_allclose(tree.centroid[node], m / np.linalg.norm(m), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(tree.axis, axis=1), 1.0, atol=1e-12)
    if split == "median":
        assert tree.depth().max() == int(np.ceil(np.log2(k)))  # balanced


def test_tree_of_one_cell_and_bad_input():
    tree = light_tree(np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 2.0, 3.0]]))
    assert tree.size == 1 and tree.is_leaf[0]
    for d, e in ((np.zeros((0, 3)), np.zeros((0, 3))), (np.ones((3, 2)), np.ones((3, 2))),
                 (np.array([[0.0, 0.0, 1.0]]), np.array([[np.nan, 0.0, 0.0]]))):
        with pytest.raises(DomegaError):
            light_tree(d, e)
    with pytest.raises(DomegaError, match="unknown tree split"):
        light_tree(np.array([[0.0, 0.0, 1.0]]), np.ones((1, 3)), split="sah")


# ---- the default tolerance and --tol ------------------------------------------------------------

#: the maps of the largest errors at the default tolerance on the 48x48 sphere (bench/bench_cut.py:
#: sunset and dawn with GGX alpha 0.1, sky with Lambert), at a smaller sphere
DEFAULT_TOL_MAPS = ("sunset", "dawn", "sky")


@pytest.mark.parametrize("name", DEFAULT_TOL_MAPS)
def test_the_default_tolerance_is_within_one_percent_of_the_reference(hdri_dir, name):
    from domega import api
    from domega.analysis.metrics import relative_l2

    from domega.environment.io import load_environment

    env = load_environment(hdri_dir / f"{name}.exr", warn=False)  # negative pixels absorbed, as the CLI does
    for spec in ("ggx:alpha=0.1", "ggx:alpha=0.3", "lambert:albedo=0.8"):
        ref = api.render(env, spec, res=24)
        r = api.render(env, spec, res=24, estimator="cut")
        assert r.estimate.tol == CUT_TOL
        err = relative_l2(r.image, ref.image)
        assert err <= 0.01, (name, spec, err)
        held = np.abs(r.estimate.radiance - ref.estimate.radiance)
        assert np.all(held <= r.estimate.bound + SLACK * (np.abs(ref.estimate.radiance) + r.estimate.bound) + 1e-300)


def test_tol_through_the_api_and_the_cli(cli, tmp_path):
    from domega import api
    from domega.environment.io import save_environment

    env = lamp_env(LatLong(32, 16), 9)
    ref = api.render(env, "ggx:alpha=0.2", res=8).estimate.radiance
    for tol in (0.0, 0.05):
        r = api.render(env, "ggx:alpha=0.2", res=8, estimator="cut", tol=tol)
        assert r.estimate.tol == tol
        e = api.estimate("cut", env, "ggx:alpha=0.2", r.points, tol=tol)
        np.testing.assert_array_equal(e.radiance, r.estimate.radiance)
    np.testing.assert_allclose(r.estimate.radiance, cut(env, parse_brdf("ggx:alpha=0.2"), r.points, tol=0.05).radiance)
    np.testing.assert_allclose(api.render(env, "ggx:alpha=0.2", res=8, estimator="cut", tol=0.0).estimate.radiance,
                               ref, rtol=1e-12, atol=1e-300)
    with pytest.raises(DomegaError, match="takes no --tol"):
        api.render(env, "lambert", res=8, tol=0.1)  # the reference has no tolerance
    with pytest.raises(DomegaError, match="takes no --tol"):
        api.estimate("mis-balance", env, "lambert", r.points, tol=0.1)
    path = save_environment(tmp_path / "lamp.exr", env)
    out = tmp_path / "cut.exr"
    got = cli("render", path, "--brdf", "ggx:alpha=0.2", "--res", "8", "--estimator", "cut", "--tol", "0.05",
              "-o", out)
    assert got.code == 0 and out.exists(), got.err
    bad = cli("render", path, "--brdf", "ggx:alpha=0.2", "--res", "8", "--tol", "0.05", "-o", tmp_path / "x.exr")
    assert bad.code == 2 and "--tol" in bad.err and "error:" in bad.err
    neg = cli("render", path, "--brdf", "ggx:alpha=0.2", "--res", "8", "--estimator", "cut", "--tol", "-1",
              "-o", tmp_path / "y.exr")
    assert neg.code == 2 and "--tol" in neg.err


@pytest.mark.slow  # about a minute on the shared machine (compare's set-up), though the map is tiny
def test_tol_through_compare(tmp_path):
    from domega import api
    from domega.environment.io import save_environment

    path = save_environment(tmp_path / "lamp.exr", lamp_env(LatLong(32, 16), 10))  # 512 cells, 1023 nodes
    kw = dict(methods=["median_cut"], estimators=["cut"], counts=(4, 512), res=8, scheduler="sync")
    exact = api.compare([path], ["ggx:alpha=0.2"], tmp_path / "exact", tol=0.0, **kw)
    loose = api.compare([path], ["ggx:alpha=0.2"], tmp_path / "loose", **kw)
    rows = {(r["count"], run): r for run, rs in (("exact", exact), ("loose", loose)) for r in rs
            if r["estimator"] == "cut"}
    # A budget of 512 evaluations falls 15 short of the exact cut (15 nodes, then 8 buckets of 64
    # points), so tol = 0 is close, not exact; the default tol stops far earlier
    assert rows[512, "exact"]["rel_l2"] < 1e-3
    assert rows[512, "loose"]["rel_l2"] > 3 * rows[512, "exact"]["rel_l2"]
    with pytest.raises(DomegaError, match="--tol"):
        api.compare([path], ["ggx:alpha=0.2"], tmp_path / "bad", tol=0.1, **{**kw, "estimators": ["mis-balance"]})
    with pytest.raises(DomegaError, match="--tol"):
        api.compare([path], ["ggx:alpha=0.2"], tmp_path / "neg", tol=-1.0, **kw)


#: GGX by default; Blinn + conductor GGX (its grid-tree kernel compiles for about a minute) is slow here: the
#: default suite bounds it on the grid tree, coherent by default, in test_cut_grid
@pytest.mark.parametrize("spec", [BRDFS[1], pytest.param(BRDFS[5], marks=pytest.mark.slow)])
def test_coherent_cut_keeps_the_bound_and_depends_on_its_slab_only(spec):
    """Coherence (CONV-CUT): each point's cut starts from its predecessor's shared cut in its slab.
    Against the reference the bound holds and the stopping rule too, with and without it; a slab
    run alone gives its points' results bit for bit (the seed starts at each slab); on a sphere the
    shared cut spends fewer visits than cuts from the root."""
    from domega.estimator.cut import SLAB

    tol = 0.2
    env = lamp_env(LatLong(256, 128), 5)
    quad = quadrature(env)
    tree = cut_tree(quad)
    brdf = parse_brdf(spec)
    pts = orthographic_sphere(40)  # neighbours 0.05 rad apart: within SEED_COS
    assert pts.size > 2 * SLAB
    ref = reference(quad, brdf, pts).radiance
    runs = {on: cut(tree, brdf, pts, tol=tol, coherence=on) for on in (True, False)}
    for est in runs.values():
        assert np.all(np.abs(est.radiance - ref) <= est.bound + SLACK * (np.abs(ref) + est.bound) + 1e-300)
        lum_b, lum_e = est.bound @ LUMINANCE_WEIGHTS, est.radiance @ LUMINANCE_WEIGHTS
        assert np.all(lum_b <= tol * np.abs(lum_e) * (1 + 1e-12) + 1e-300)
    assert runs[True].evaluated.sum() < runs[False].evaluated.sum()
    part = slice(SLAB, 2 * SLAB)
    alone = cut(tree, brdf, ShadingPoints(pts.normals[part], pts.view[part]), tol=tol)
    for name in ("radiance", "bound", "evaluated", "cut_size", "leaves"):
        np.testing.assert_array_equal(getattr(alone, name), getattr(runs[True], name)[part], err_msg=name)


def test_a_tree_deeper_than_the_replay_scratch_keeps_the_coherent_cut_exact():
    """A midpoint-split full tree over clustered directions is hundreds of levels deep (any LightTree is
    accepted); the coherent cut's replay stack grows with it (it had a fixed 256 entries and wrote past
    them, found in review) and gives the cut from the root, at tol 0 the exact sum."""
    k = 900
    t = 0.5 ** (np.arange(k) // 3)
    d = np.zeros((k, 3))
    d[:, 0] = 1.0
    for j in range(k):
        d[j, 1 + j % 2] = t[j] * (1 + 0.1 * (j % 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tree = light_tree(d, np.full((k, 3), 1e-3), split="midpoint")
    assert int(tree.depth().max()) > 300
    a = np.linspace(0.0, 0.05, 128)
    n = np.column_stack([np.cos(a), np.zeros_like(a), np.sin(a)])
    pts = ShadingPoints(n, n.copy())
    brdf = parse_brdf("ggx:alpha=0.05")
    on = cut(tree, brdf, pts, tol=0.0, bucket=0)
    off = cut(tree, brdf, pts, tol=0.0, bucket=0, coherence=False)
    np.testing.assert_allclose(on.radiance, off.radiance, rtol=1e-12, atol=0)
    assert on.evaluated.sum() < off.evaluated.sum()


def test_coherence_with_a_budget_is_refused():
    env = lamp_env(LatLong(64, 32), 3)
    with pytest.raises(DomegaError, match="coherence"):
        cut(quadrature(env), parse_brdf("ggx:alpha=0.2"), orthographic_sphere(4), budget=16, coherence=True)
