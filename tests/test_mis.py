"""Multiple importance sampling over lighting and BRDF: unbiased samplers and a seeded, reproducible estimate.

Samplers are checked by chi-square tests of their densities: samples are histogrammed over cells
of the sphere and compared with the counts expected from integrating pdf_sa over each cell. For
the map sampler the histogram cells are the sub-cells of a refinement of the map's own partition,
so the expected counts are exact (p_k Delta omega_sub / Delta omega_k); for the BRDF samplers they
come from a fine sub-cell quadrature of pdf_sa. Bins expected to hold fewer than MIN_EXPECTED
samples are pooled into one. Each density also integrates to 1 over the sphere, and each
sampler's F_r / pdf_sa matches its closed form.

The estimator's truth is the integral of the box reading against F_r, computed as the reference
sum over a fine sub-cell quadrature (``quadrature(env, 'box', subdivisions=S)``); the cell-centre
``reference()`` differs from it by its own quadrature error. Against that truth the mean converges
at 1/sqrt(N), the mean over seeds is within 3 standard errors, and the reported standard error
matches the spread across seeds; with MIS compensation too. The test maps hold negative cells
(the map strategy samples them by |R|, their sign kept in the weights); a strongly signed map
(cells negative in one channel and positive in another, luminance near zero) checks that the
estimator stays unbiased and converges there. On lat-long maps with built-in lobes the Numba
kernel runs (counter-based streams per point: its numbers do not depend on the thread count);
elsewhere the NumPy path, whose samplers are the same Numba lobe functions.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest
from scipy import stats

from domega.brdf import parse_brdf
from domega.brdf import sampling as S
from domega.brdf.ggx import smith_g1_array
from domega.environment import EnvironmentMap, quadrature
from domega.environment.sampling import MapSampler, cell_probabilities
from domega.errors import DomegaError
from domega.estimator.mis import MISEstimate, _serial, mis_estimate, numba_path
from domega.estimator.reference import evaluate_brdf, reference
from domega.shading import ShadingPoints, orthographic_sphere, perspective_sphere
from domega.sphere import Cubemap, HEALPix, LatLong, rotation_yaw
from domega.sphere.frame import from_local, tangent_frame, to_local

#: chi-square: a seeded test passes or fails forever; 1e-3 leaves room for 30-odd such tests
P_MIN = 1e-3
#: pool bins expected to hold fewer samples than this (the chi-square approximation needs ~5)
MIN_EXPECTED = 5.0
#: samples per chi-square test
N_CHI2 = 200_000
#: histogram of the BRDF samplers: cells of this lat-long partition, refined this much for pdf_sa
HIST = LatLong(32, 16)
HIST_SUB = 16
#: integral of pdf_sa by that quadrature: the midpoint rule on 512 x 256 cells of a smooth density
PDF_INTEGRAL_TOL = 2e-3
#: F_r / pdf_sa against its closed form: float64 rounding of a few dozen operations
RATIO_RTOL = 1e-9
#: sub-cells per cell edge of the truth, and how far it may move when doubled (relative, per
#: value): the midpoint rule's error falls 4x per doubling, so the finer sum is ~5e-4 from the
#: integral, far below the few-percent standard errors the tests resolve
TRUTH_SUB = 16
TRUTH_TOL = 2e-3
#: seeds for the unbiasedness and standard-error tests
SEEDS = 24
#: the reported standard error against the spread across seeds (brief: ~20%)
STDERR_RTOL = 0.2

GLOSSY = "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"
N_LOCAL = np.array([0.0, 0.0, 1.0])


def local_wo(theta_deg: float, phi: float = 0.7) -> np.ndarray:
    t = np.deg2rad(theta_deg)
    return np.array([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), np.cos(t)])


def pooled_pvalue(counts: np.ndarray, expected: np.ndarray) -> float:
    """Chi-square p-value of counts against expected counts, bins below MIN_EXPECTED pooled."""
    counts = np.asarray(counts, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64) * (counts.sum() / expected.sum())
    small = expected < MIN_EXPECTED
    obs = np.append(counts[~small], counts[small].sum())
    exp = np.append(expected[~small], expected[small].sum())
    if exp[-1] < MIN_EXPECTED:  # the pooled bin itself too small: merge it into the largest
        big = np.argmax(exp[:-1])
        obs[big] += obs[-1]
        exp[big] += exp[-1]
        obs, exp = obs[:-1], exp[:-1]
    return float(stats.chisquare(obs, exp).pvalue)


def cell_integrals(pdf_fn, part=HIST, sub=HIST_SUB) -> np.ndarray:
    """Integral of pdf_fn (directions -> density per sr) over each cell of ``part``, by sub-cells."""
    fine = part.refined(sub)
    cells = np.arange(fine.size)
    vals = pdf_fn(fine.directions_of(cells)) * fine.solid_angles_of(cells)
    return np.bincount(part.coarse_index(cells, sub), weights=vals, minlength=part.size)


# ---- BRDF samplers ----------------------------------------------------------------------------

LOBE_CASES = [
    ("lambert:albedo=0.3/0.5/0.7", 30.0),
    ("phong:exponent=20", 0.0),
    ("phong:exponent=20", 60.0),
    ("blinn:exponent=20", 30.0),
    ("blinn:exponent=50", 70.0),
    ("ggx:alpha=0.1", 0.0),
    ("ggx:alpha=0.1", 45.0),
    ("ggx:alpha=0.1", 80.0),
    ("ggx:alpha=0.5", 0.0),
    ("ggx:alpha=0.5", 45.0),
    ("ggx:alpha=0.5", 80.0),
    (GLOSSY, 50.0),
]


def _draw(brdf, w_o, seed, n=N_CHI2):
    u = np.random.default_rng(seed).random((3, n))
    return S.sample_brdf(brdf, w_o, u[0], u[1], u[2])


@pytest.mark.parametrize("spec,theta", LOBE_CASES, ids=[f"{s}@{t:g}" for s, t in LOBE_CASES])
def test_brdf_sampler_chi_square(spec, theta):
    brdf = parse_brdf(spec)
    w_o = local_wo(theta)
    w_i = _draw(brdf, w_o, seed=11)
    assert np.allclose(np.linalg.norm(w_i, axis=-1), 1.0, atol=1e-12)
    counts = np.bincount(HIST.locate(w_i), minlength=HIST.size)
    mass = cell_integrals(lambda d: S.pdf_sa_brdf(brdf, w_o, d))
    # pdf_sa is a density over the whole sphere (samples below the horizon included)
    assert mass.sum() == pytest.approx(1.0, abs=PDF_INTEGRAL_TOL)
    p = pooled_pvalue(counts, N_CHI2 * mass)
    assert p > P_MIN, f"{spec} at theta_o = {theta}: chi-square p = {p:.2e}"


@pytest.mark.parametrize("alpha", [0.1, 0.5])
def test_ggx_mass_above_horizon(alpha):
    """The VNDF density integrates to the fraction of samples above the horizon (<= 1) there."""
    brdf = parse_brdf(f"ggx:alpha={alpha}")
    upper = []
    for theta in (0.0, 45.0, 80.0):
        w_o = local_wo(theta)
        w_i = _draw(brdf, w_o, seed=5)
        frac = float(np.mean(w_i[:, 2] > 0.0))
        # Upper hemisphere = lat-long columns with u in (0.25, 0.75): d.z = -sin(theta) cos(phi) > 0.
        mass = cell_integrals(lambda d: S.pdf_sa_brdf(brdf, w_o, d))
        col = np.arange(HIST.size) % HIST.width
        hemi = mass[(col >= HIST.width // 4) & (col < 3 * HIST.width // 4)].sum()
        assert hemi <= 1.0 + PDF_INTEGRAL_TOL
        assert hemi == pytest.approx(frac, abs=4.0 * np.sqrt(0.25 / N_CHI2) + PDF_INTEGRAL_TOL)
        upper.append(hemi)
    # At normal incidence w_i stays up iff theta_h < 45 deg; under D cos theta_h,
    # P(tan^2 theta_h < t) = t / (alpha^2 + t), so the mass above the horizon is 1 / (1 + alpha^2).
    assert upper[0] == pytest.approx(1.0 / (1.0 + alpha * alpha), abs=PDF_INTEGRAL_TOL)


def test_sampler_weights_closed_forms():
    """F_r / pdf_sa for each strategy equals its closed form (so pdf_sa and F_r agree)."""
    rng = np.random.default_rng(3)
    w_o = local_wo(40.0)
    u = rng.random((2, 4000))
    # Lambert: F_r / pdf = albedo exactly.
    lam = parse_brdf("lambert:albedo=0.2/0.5/0.9")
    w_i = S.sample(lam.lobes[0], w_o, u[0], u[1])
    ratio = evaluate_brdf(lam, w_o, w_i, N_LOCAL) / S.pdf_sa(lam.lobes[0], w_o, w_i)[:, None]
    np.testing.assert_allclose(ratio, np.broadcast_to([0.2, 0.5, 0.9], ratio.shape), rtol=RATIO_RTOL)
    # GGX (F = 1, separable Smith): D G1(i) G1(o) / (4 co) over G1(o) D / (4 co) = G1(w_i).
    ggx = parse_brdf("ggx:alpha=0.3")
    w_i = S.sample(ggx.lobes[0], w_o, u[0], u[1])
    up = w_i[:, 2] > 0.0
    ratio = evaluate_brdf(ggx, w_o, w_i[up], N_LOCAL)[:, 0] / S.pdf_sa(ggx.lobes[0], w_o, w_i[up])
    np.testing.assert_allclose(ratio, smith_g1_array(0.3, w_i[up, 2]), rtol=RATIO_RTOL)
    # Phong: ks (n+2)/(2pi) cos^n ci over (n+1)/(2pi) cos^n = ks (n+2)/(n+1) ci.
    ph = parse_brdf("phong:exponent=12")
    w_i = S.sample(ph.lobes[0], w_o, u[0], u[1])
    up = w_i[:, 2] > 0.0
    ratio = evaluate_brdf(ph, w_o, w_i[up], N_LOCAL)[:, 0] / S.pdf_sa(ph.lobes[0], w_o, w_i[up])
    np.testing.assert_allclose(ratio, 14.0 / 13.0 * w_i[up, 2], rtol=RATIO_RTOL)


def test_local_frame_is_orthonormal():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(1000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[:3] = [[0, 0, 1], [0, 0, -1], [0, 1e-300, -1]]
    t, b = tangent_frame(n)
    for a, c in ((t, b), (t, n), (b, n)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, c), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-12)
    v = rng.normal(size=(1000, 3))
    np.testing.assert_allclose(from_local(to_local(v, t, b, n), t, b, n), v, atol=1e-12)


def test_mixture_weights():
    assert S.mixture_weights(parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")) == pytest.approx(
        np.array([0.5, 0.04 + 0.96 / 21]) / (0.5 + 0.04 + 0.96 / 21))
    assert S.mixture_weights(parse_brdf("lambert:albedo=0+phong:exponent=5,ks=0")) == pytest.approx([0.5, 0.5])


# ---- map sampler ------------------------------------------------------------------------------

def test_map(part, seed: int = 0, negatives: bool = True) -> EnvironmentMap:
    """Log-normal coloured radiance with two very bright cells, one black and (optionally) two
    negative cells."""
    rng = np.random.default_rng(seed)
    radiance = np.exp(rng.normal(0.0, 1.0, (part.size, 3)))
    cells = rng.choice(part.size, 5, replace=False)
    radiance[cells[:2]] *= 300.0
    radiance[cells[2]] = 0.0
    if negatives:
        radiance[cells[3:]] = -0.5
    return EnvironmentMap(part, radiance)


test_map.__test__ = False  # a helper, not a test

MAP_PARTS = [LatLong(16, 8), Cubemap(3), HEALPix(2)]


@pytest.mark.parametrize("compensation", [False, True], ids=["plain", "compensated"])
@pytest.mark.parametrize("part", MAP_PARTS, ids=lambda p: p.spec)
def test_map_sampler_chi_square(part, compensation):
    env = test_map(part).rotated(rotation_yaw(33.0))
    sampler = MapSampler.build(env, compensation)
    w = sampler.sample(np.random.default_rng(7), N_CHI2)
    assert w.shape == (N_CHI2, 3)
    # Histogram over sub-cells of the map's partition, in the map's frame: exact expected counts.
    factor = part.valid_factor(4)
    fine = part.refined(factor)
    cells = np.arange(fine.size)
    parent = part.coarse_index(cells, factor)
    counts = np.bincount(fine.locate(w @ env.to_world), minlength=fine.size)
    expected = N_CHI2 * sampler.cell_pdf[parent] * fine.solid_angles_of(cells) / part.solid_angles[parent]
    p = pooled_pvalue(counts, expected)
    assert p > P_MIN, f"{part.spec}: chi-square p = {p:.2e}"
    # pdf_sa is p_k / Delta omega_k of the cell a direction lies in, and integrates to 1.
    k = env.locate(w)
    np.testing.assert_allclose(sampler.pdf_sa(w), sampler.cell_pdf[k] / part.solid_angles[k], rtol=1e-15)
    assert float(sampler.cell_pdf.sum()) == pytest.approx(1.0, abs=1e-12)
    # Sampled from |R| (issue 13, item 6: signed maps): only cells black in every channel get no
    # samples; the negative cells get their share by the luminance of |R|.
    black = np.all(env.radiance == 0.0, axis=1)
    assert np.all(sampler.cell_pdf[black] == 0.0)
    lum_abs = np.abs(env.radiance) @ [0.2126, 0.7152, 0.0722]
    if not compensation:
        assert np.all(sampler.cell_pdf[~black] > 0.0)
        np.testing.assert_allclose(sampler.cell_pdf, lum_abs * part.solid_angles / (lum_abs @ part.solid_angles),
                                   rtol=1e-12)


def test_compensated_probabilities():
    part = LatLong(8, 4)
    env = test_map(part, negatives=False)
    lum, solid = env.luminance, part.solid_angles
    mean = (lum @ solid) / (4.0 * np.pi)
    want = np.maximum(0.0, lum - mean) * solid
    np.testing.assert_allclose(cell_probabilities(env, True), want / want.sum(), rtol=1e-12)
    np.testing.assert_allclose(cell_probabilities(env), lum * solid / (lum @ solid), rtol=1e-12)
    # A constant map has nothing above its mean: uniform in solid angle.
    flat = EnvironmentMap(part, np.ones((part.size, 3)))
    np.testing.assert_allclose(cell_probabilities(flat, True), solid / (4.0 * np.pi), rtol=1e-12)


@pytest.mark.parametrize("part", [Cubemap(4), HEALPix(4)], ids=lambda p: p.spec)
def test_bounding_caps_contain_their_cells(part):
    rng = np.random.default_rng(1)
    d = rng.normal(size=(200_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    k = part.locate(d)
    axis, cos_max = part.bounding_caps(k)
    assert np.all(np.einsum("ij,ij->i", d, axis) >= cos_max)


# ---- the estimator ----------------------------------------------------------------------------

def shading_points() -> ShadingPoints:
    """An orthographic sphere (w_o = +Z) and a perspective one (w_o varies): 88 points, 2 blocks."""
    a, b = orthographic_sphere(7), perspective_sphere(7)
    return ShadingPoints(np.concatenate([a.normals, b.normals]), np.concatenate([a.view, b.view]))


POINTS = shading_points()


def truth(env, brdf, points=POINTS) -> np.ndarray:
    """The integral of the box reading against F_r, by the reference sum over sub-cells."""
    fine = reference(quadrature(env, "box", TRUTH_SUB), brdf, points).radiance
    finer = reference(quadrature(env, "box", 2 * TRUTH_SUB), brdf, points).radiance
    assert np.all(np.abs(finer - fine) <= TRUTH_TOL * np.abs(finer))
    return finer


@pytest.fixture(scope="module")
def case():
    env = test_map(LatLong(16, 8), seed=2)
    brdf = parse_brdf(GLOSSY)
    return env, brdf, truth(env, brdf)


def seed_runs(env, brdf, samples, **kw):
    runs = [mis_estimate(env, brdf, POINTS, samples, seed=s, **kw) for s in range(SEEDS)]
    return np.stack([r.radiance for r in runs]), np.stack([r.stderr for r in runs])


@pytest.mark.parametrize("heuristic,compensation", [("balance", False), ("power", False), ("balance", True),
                                                    ("power", True)])
def test_unbiased_and_stderr(case, heuristic, compensation):
    env, brdf, ref = case
    means, errs = seed_runs(env, brdf, 64, heuristic=heuristic, compensation=compensation)
    spread = means.std(axis=0, ddof=1)
    se_of_mean = spread / np.sqrt(SEEDS)
    # Per pixel and channel: |z| > 3 is rare (t with 23 dof: 0.6%); allow a few.
    z = (means.mean(axis=0) - ref) / se_of_mean
    assert np.mean(np.abs(z) > 3.0) < 0.03, f"{np.mean(np.abs(z) > 3.0):.3f} of values beyond 3 se"
    # The image mean, over every seed: within 3 standard errors.
    img = means.mean(axis=(1, 2))
    zi = (img.mean() - ref.mean()) / (img.std(ddof=1) / np.sqrt(SEEDS))
    assert abs(zi) < 3.0, f"image mean {img.mean():.6g} vs {ref.mean():.6g}: z = {zi:.2f}"
    # The reported standard error matches the spread of the estimate across seeds.
    ratio = np.sqrt(np.mean(spread ** 2) / np.mean(errs ** 2))
    assert ratio == pytest.approx(1.0, abs=STDERR_RTOL), f"spread / reported stderr = {ratio:.3f}"


def test_converges_as_one_over_sqrt_n(case):
    env, brdf, ref = case
    ns = (16, 64, 256, 1024, 4096)
    runs = [mis_estimate(env, brdf, POINTS, n, seed=9) for n in ns]
    err = [np.sqrt(np.mean((r.radiance - ref) ** 2)) for r in runs]
    se = [np.sqrt(np.mean(r.stderr ** 2)) for r in runs]
    slope = np.polyfit(np.log(ns), np.log(err), 1)[0]
    assert -0.7 < slope < -0.3, f"error ~ N^{slope:.2f}; errors {err}"
    # The reported stderr falls as 1/sqrt(N): 4096 vs 256 samples is a factor of 4.
    assert se[1] / se[4] == pytest.approx(8.0, rel=STDERR_RTOL)
    assert se[2] / se[4] == pytest.approx(4.0, rel=STDERR_RTOL)
    # and the error it makes is of the size it reports
    assert all(e < 2.0 * s for e, s in zip(err, se)), f"errors {err}, reported {se}"


@pytest.mark.parametrize("part", [Cubemap(3), HEALPix(2)], ids=lambda p: p.spec)
def test_unbiased_on_rejection_partitions(part):
    """Cells sampled by rejection from their caps: the estimate is unbiased there too."""
    env = test_map(part, seed=4).rotated(rotation_yaw(-20.0))
    brdf = parse_brdf("ggx:alpha=0.3")
    ref = truth(env, brdf)
    means, errs = seed_runs(env, brdf, 32)
    img = means.mean(axis=(1, 2))
    zi = (img.mean() - ref.mean()) / (img.std(ddof=1) / np.sqrt(SEEDS))
    assert abs(zi) < 3.0
    z = (means.mean(axis=0) - ref) / (means.std(axis=0, ddof=1) / np.sqrt(SEEDS))
    assert np.mean(np.abs(z[np.isfinite(z)]) > 3.0) < 0.03


@pytest.mark.parametrize("compensation", [False, True])
def test_constant_map_closed_form(compensation):
    """A constant map L = 1 and a Lambertian albedo rho: I = rho exactly for every point."""
    part = LatLong(8, 4)
    env = EnvironmentMap(part, np.ones((part.size, 3)))
    brdf = parse_brdf("lambert:albedo=0.2/0.5/0.9")
    pts = orthographic_sphere(6)
    est = mis_estimate(env, brdf, pts, 2048, seed=1, compensation=compensation)
    z = (est.radiance - np.array([0.2, 0.5, 0.9])) / est.stderr
    assert np.sqrt(np.mean(z * z)) < 1.5
    assert np.all(np.abs(z) < 5.0)


def test_deterministic_and_independent_of_batching(case):
    env, brdf, _ = case
    full = mis_estimate(env, brdf, POINTS, 300, seed=5)
    again = mis_estimate(env, brdf, POINTS, 300, seed=5)
    np.testing.assert_array_equal(full.radiance, again.radiance)
    np.testing.assert_array_equal(full.stderr, again.stderr)
    # The first 40 points alone (a short, padded block) get the same numbers as in the full run.
    head = ShadingPoints(POINTS.normals[:40], POINTS.view[:40])
    part = mis_estimate(env, brdf, head, 300, seed=5)
    np.testing.assert_array_equal(part.radiance, full.radiance[:40])
    other = mis_estimate(env, brdf, POINTS, 300, seed=6)
    assert not np.array_equal(other.radiance, full.radiance)
    # seed=None draws fresh entropy and records it: passing it back reproduces the estimate.
    fresh = mis_estimate(env, brdf, head, 16, seed=None)
    np.testing.assert_array_equal(mis_estimate(env, brdf, head, 16, seed=fresh.seed).radiance, fresh.radiance)


def test_leaves_numba_threads_alone_and_ignores_their_count(case):
    """The caller's Numba thread count is never changed, and the numbers do not depend on it
    (the Numba kernel runs one point per thread on its own stream; the NumPy path serially)."""
    env, brdf, _ = case
    assert numba_path(env, brdf) is not None  # this case runs the parallel Numba kernel
    threads = numba.get_num_threads()
    full = mis_estimate(env, brdf, POINTS, 64, seed=3)
    assert numba.get_num_threads() == threads
    try:
        numba.set_num_threads(1)
        one = mis_estimate(env, brdf, POINTS, 64, seed=3)
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(one.radiance, full.radiance)
    np.testing.assert_array_equal(one.stderr, full.stderr)
    # The serial worker sees one thread, and what it raises reaches the caller.
    seen = []
    _serial(lambda: seen.append(numba.get_num_threads()))
    assert seen == [1] and numba.get_num_threads() == threads
    with pytest.raises(DomegaError, match="inside"):
        _serial(lambda: (_ for _ in ()).throw(DomegaError("raised inside")))
    assert numba.get_num_threads() == threads  # restored after a failure too


def test_estimate_record_and_edge_cases(case):
    env, brdf, _ = case
    est = mis_estimate(env, brdf, POINTS, 8, seed=0, heuristic="power", compensation=True)
    assert isinstance(est, MISEstimate)
    assert est.estimator == "mis-power-compensated" and est.model == "box" and est.brdf == brdf.spec
    assert est.radiance.shape == est.stderr.shape == (POINTS.size, 3)
    assert est.pairs == POINTS.size * 8 * 2 and est.samples == 8
    assert mis_estimate(env, brdf, POINTS, 2).estimator == "mis-balance"
    assert np.all(np.isnan(mis_estimate(env, brdf, POINTS, 1).stderr))
    # A view direction below the horizon of n: F_r vanishes, so the estimate is exactly 0.
    below = ShadingPoints(np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, -0.5, 1.0]]))
    e = mis_estimate(env, brdf, below, 16)
    assert np.all(e.radiance == 0.0) and np.all(e.stderr == 0.0)
    with pytest.raises(DomegaError, match="heuristic"):
        mis_estimate(env, brdf, POINTS, 8, heuristic="maximum")
    for bad in (0, -3, 2.5, True):
        with pytest.raises(DomegaError, match="samples"):
            mis_estimate(env, brdf, POINTS, bad)
    with pytest.raises(DomegaError, match="seed"):
        mis_estimate(env, brdf, POINTS, 8, seed=-1)


# ---- signed maps (issue 13, item 6) -----------------------------------------------------------

#: a map whose cells are negative in one channel and positive in another: luminance near zero, so
#: sampling by the clamped luminance would leave them to the BRDF strategy alone
SIGNED_SAMPLES = (16, 64, 256, 1024)
#: how many standard errors (of the mean over SEEDS runs) the image mean may be from the truth
SIGNED_K = 3.0


def signed_map(part, seed: int = 8) -> EnvironmentMap:
    rng = np.random.default_rng(seed)
    radiance = rng.normal(0.0, 1.0, (part.size, 3))  # half the values negative
    cells = rng.choice(part.size, 4, replace=False)
    radiance[cells[0]] = (200.0, -60.0, 5.0)  # a bright signed cell: luminance ~ 0
    radiance[cells[1]] = (-150.0, 40.0, -30.0)
    radiance[cells[2]] = -100.0
    radiance[cells[3]] = 0.0
    return EnvironmentMap(part, radiance)


@pytest.fixture(scope="module")
def signed_case():
    env = signed_map(LatLong(16, 8)).rotated(rotation_yaw(12.0))
    brdf = parse_brdf("ggx:alpha=0.2")
    # truth() checks its refinement per value; signed values cross zero, so here against the RMS
    # (the sharp signed cells need twice TRUTH_SUB: the shift is 3.3e-3 from 16 to 32, 8e-4 from 32 to 64)
    fine = reference(quadrature(env, "box", 2 * TRUTH_SUB), brdf, POINTS).radiance
    finer = reference(quadrature(env, "box", 4 * TRUTH_SUB), brdf, POINTS).radiance
    assert np.abs(finer - fine).max() <= TRUTH_TOL * np.sqrt(np.mean(finer ** 2))
    return env, brdf, finer


@pytest.mark.parametrize("heuristic,compensation", [("balance", False), ("power", False), ("power", True)])
def test_signed_map_unbiased(signed_case, heuristic, compensation):
    """On a signed map the mean over seeds is within SIGNED_K standard errors of the exact
    integral, pixel by pixel (a few beyond, as chance allows) and over the image."""
    env, brdf, ref = signed_case
    means, errs = seed_runs(env, brdf, 64, heuristic=heuristic, compensation=compensation)
    se_of_mean = means.std(axis=0, ddof=1) / np.sqrt(SEEDS)
    z = (means.mean(axis=0) - ref) / se_of_mean
    assert np.mean(np.abs(z) > SIGNED_K) < 0.03, f"{np.mean(np.abs(z) > SIGNED_K):.3f} of values beyond 3 se"
    img = means.mean(axis=(1, 2))
    zi = (img.mean() - ref.mean()) / (img.std(ddof=1) / np.sqrt(SEEDS))
    assert abs(zi) < SIGNED_K, f"image mean {img.mean():.6g} vs {ref.mean():.6g}: z = {zi:.2f}"
    ratio = np.sqrt(np.mean(means.std(axis=0, ddof=1) ** 2) / np.mean(errs ** 2))
    assert ratio == pytest.approx(1.0, abs=STDERR_RTOL), f"spread / reported stderr = {ratio:.3f}"


def test_signed_map_converges(signed_case):
    """The error on the signed map falls like 1/sqrt(N) and is of the size the estimate reports."""
    env, brdf, ref = signed_case
    runs = [mis_estimate(env, brdf, POINTS, n, seed=4, heuristic="power") for n in SIGNED_SAMPLES]
    err = np.array([np.sqrt(np.mean((r.radiance - ref) ** 2)) for r in runs])
    se = np.array([np.sqrt(np.mean(r.stderr ** 2)) for r in runs])
    slope = np.polyfit(np.log(SIGNED_SAMPLES), np.log(err), 1)[0]
    assert -0.7 < slope < -0.3, f"error ~ N^{slope:.2f}; errors {err}"
    assert np.all(err < 2.0 * se), f"errors {err}, reported {se}"
    rel = err[-1] / np.sqrt(np.mean(ref ** 2))
    assert rel < 0.1, f"relative RMS error {rel:.3f} at N = {SIGNED_SAMPLES[-1]}"  # measured 0.055


def test_numba_and_numpy_paths_agree(case, monkeypatch):
    """The two paths draw different numbers but estimate the same integral: their means over
    seeds agree within their joint standard error, on the image."""
    import domega.estimator.mis as M

    env, brdf, ref = case
    fast = np.stack([mis_estimate(env, brdf, POINTS, 32, seed=s).radiance for s in range(8)])
    monkeypatch.setattr(M, "numba_path", lambda env, brdf: None)
    slow = np.stack([mis_estimate(env, brdf, POINTS, 32, seed=s).radiance for s in range(8)])
    a, b = fast.mean(axis=(1, 2)), slow.mean(axis=(1, 2))
    z = (a.mean() - b.mean()) / np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    assert abs(z) < 3.5
    assert not np.array_equal(fast[0], slow[0])


def test_kernels_are_keyed_by_the_emitted_source(monkeypatch):
    """One lobe type emits different code for different options (GGX with and without Fresnel):
    the Numba kernel of one must never serve the other, whatever ran first in the process."""
    import domega.estimator.mis as mis

    env = test_map(LatLong(16, 8), seed=2)
    monkeypatch.setattr(mis, "_KERNELS", {})
    plain = mis_estimate(env, parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2"), POINTS, 16, seed=3)
    after_plain = mis_estimate(env, parse_brdf(GLOSSY), POINTS, 16, seed=3)
    monkeypatch.setattr(mis, "_KERNELS", {})
    alone = mis_estimate(env, parse_brdf(GLOSSY), POINTS, 16, seed=3)
    np.testing.assert_array_equal(after_plain.radiance, alone.radiance)
    assert not np.allclose(plain.radiance, alone.radiance, rtol=1e-3)  # the two BRDFs differ


def test_a_map_is_freed_with_its_sampler_tables():
    """The per-map sampler tables live on the map: dropping the map frees it (a cache beside the
    map kept every map of a compare alive, since a MapSampler holds its map)."""
    import gc
    import weakref

    env = test_map(LatLong(16, 8), seed=4)
    mis_estimate(env, parse_brdf("ggx:alpha=0.3"), POINTS, 4, seed=0)
    gone = weakref.ref(env)
    del env
    gc.collect()
    assert gone() is None


# ---- the kernel's fast paths give the exact path's numbers -------------------------------------

def test_fast_cell_lookup_is_latlong_cell():
    """latlong_cell_fast (polynomial atan2, exact fallback near edges), compiled under the MIS
    template's fast-math flags as the kernel inlines it, returns latlong_cell's cell (compiled
    plainly) for random directions, the poles and the seam, at the smallest and the largest map
    sizes. A direction exactly on a row or column edge may land in either cell of the edge under
    those flags, as latlong_cell's own fast-math build does (measured: up to 10% of such
    directions): a measure-zero set of BRDF samples, and both cells are valid owners of the edge."""
    import ast

    from numba import njit

    from domega.environment.sampling import latlong_cell, latlong_cell_fast
    from domega.estimator.build import TEMPLATES

    line = next(t for t in (TEMPLATES / "mis.py").read_text().splitlines() if t.startswith("_FASTMATH = "))
    fastmath = ast.literal_eval(line.split("=", 1)[1].strip())
    assert "afn" in fastmath  # approximate functions: what could move a cell

    def cells_of(lookup, flags):
        @njit(fastmath=flags)
        def run(d, w, h):
            out = np.empty(d.shape[0], dtype=np.int64)
            for n in range(d.shape[0]):
                out[n] = lookup(d[n, 0], d[n, 1], d[n, 2], w, h)
            return out
        return run

    exact, fast, exact_fm = cells_of(latlong_cell, False), cells_of(latlong_cell_fast, fastmath), \
        cells_of(latlong_cell, fastmath)
    rng = np.random.default_rng(21)
    for w, h in ((24, 12), (512, 256), (16384, 8192)):
        k = rng.integers(0, w * h, 20000)
        j, i = k // w, k % w
        theta = np.pi * (j + rng.random(k.size)) / h
        on_col = np.stack([np.sin(theta) * np.sin(2 * np.pi * i / w), np.cos(theta),
                           -np.sin(theta) * np.cos(2 * np.pi * i / w)], 1)
        phi = 2 * np.pi * (i + rng.random(k.size)) / w
        on_row = np.stack([np.sin(np.pi * j / h) * np.sin(phi), np.cos(np.pi * j / h),
                           -np.sin(np.pi * j / h) * np.cos(phi)], 1)
        special = np.array([[0, 1, 0], [0, -1, 0], [0, 0, -1], [0, 0, 1], [1e-300, 0, -1], [-1e-300, 0, -1],
                            [-0.0, 0, -1], [1, 0, 0], [-1, 0, 0]], float)
        for d in (rng.normal(size=(50000, 3)), special):
            d = np.ascontiguousarray(d)
            assert np.array_equal(fast(d, w, h), exact(d, w, h)), (w, h)
        for d in (on_col, on_row):
            d = np.ascontiguousarray(d)
            a, b = exact(d, w, h), fast(d, w, h)
            dj = np.abs(a // w - b // w)
            di = np.abs(a % w - b % w)
            assert np.all((dj <= 1) & ((di <= 1) | (di == w - 1))), (w, h)  # the edge's two cells
            assert np.count_nonzero(a != b) <= 0.15 * len(d)
            assert np.count_nonzero(a != b) <= np.count_nonzero(a != exact_fm(d, w, h)) + 0.05 * len(d)


def test_stream_read_ahead_is_the_stream():
    """uniform_ahead(state, n) is the n-th uniform drawn from state (the kernel's early read)."""
    from numba import njit

    from domega.estimator.mis import point_stream, uniform, uniform_ahead

    @njit
    def both(n):
        s = point_stream(np.uint64(3), np.uint64(5), 7)
        ahead = np.array([uniform_ahead(s, m) for m in range(1, n + 1)])
        drawn = np.empty(n)
        for m in range(n):
            s, drawn[m] = uniform(s)
        return ahead, drawn

    ahead, drawn = both(20)
    np.testing.assert_array_equal(ahead, drawn)


#: The MIS estimate for a fixed seed (the cases of :func:`test_golden_values`): point 0's radiance,
#: the mean radiance and the mean standard error over the 32 points. Computed on 2026-12-15 (x86-64
#: with AVX-512, glibc's libm); the same bits then with NUMBA_NUM_THREADS=1, with DOMEGA_VECTOR_BITS=256,
#: from a cold kernel cache and from main before the s8-clean branch. A change beyond GOLDEN_RTOL is a
#: change of the estimator's numbers: if it is meant (a new sampler, a new stream), say so in the commit
#: and regenerate them with
#:   python -c "import sys; sys.path.insert(0, 'tests'); import test_mis; test_mis.print_golden_values()"
GOLDEN_MIS = {
    ("latlong:16x8", "balance", False): ([0.9324085844731829, 1.227256574329109, 0.8151140123658185],
                                         [1.215980090872391, 3.0073898360589246, 1.3635251548436345],
                                         [0.18792818226515348, 0.3564114031326953, 0.26665426250106694]),
    ("latlong:16x8", "power", True): ([0.8806028730588252, 1.2170918387327079, 0.6962293763885867],
                                      [1.2587826709277619, 3.0704945096249165, 1.341559928757066],
                                      [0.2060728282198358, 0.22501668648654174, 0.2427353297660096]),
    ("cubemap:2", "balance", False): ([0.8182050231045824, 9.190729666963302, 5.580965458435484],
                                      [4.194248412402815, 61.7746550435032, 29.829166819783232],
                                      [1.030729991541016, 9.568990843298778, 4.199469369322619]),
}
#: How far the pinned values may move on another CPU or maths library: NumPy and libm pick other
#: vector code paths there (the cube map's NumPy path gives other last bits without AVX-512), which
#: moves each float64 operation by an ulp or so; 1e-9 relative leaves six orders of magnitude for that
#: and still catches any change of the sampler, the stream or the weights (those move the values by
#: 1e-3 or more at 32 samples a point).
GOLDEN_RTOL = 1e-9


def _golden_estimate(spec: str, heuristic: str, compensation: bool, threads: int | None = None):
    """The golden cases' estimate: test_map(seed 2) on ``spec``, GLOSSY, a 6x6 orthographic sphere
    (32 points), 32 samples a point, seed 7; returns (the estimate, Numba path?)."""
    part = {"latlong:16x8": LatLong(16, 8), "cubemap:2": Cubemap(2)}[spec]
    env, brdf = test_map(part, seed=2), parse_brdf(GLOSSY)
    before = numba.get_num_threads()
    try:
        if threads is not None:
            numba.set_num_threads(threads)
        est = mis_estimate(env, brdf, orthographic_sphere(6), 32, seed=7, heuristic=heuristic,
                           compensation=compensation)
    finally:
        numba.set_num_threads(before)
    return est, numba_path(env, brdf) is not None


def _golden(est) -> tuple:
    return (est.radiance[0].tolist(), est.radiance.mean(axis=0).tolist(), est.stderr.mean(axis=0).tolist())


def print_golden_values() -> None:
    """Print GOLDEN_MIS anew from the current code (the regeneration the comment above names)."""
    for key in GOLDEN_MIS:
        print(f"    {key!r}: {_golden(_golden_estimate(*key)[0])!r},")


@pytest.mark.parametrize("key", list(GOLDEN_MIS), ids=lambda k: "-".join(map(str, k)))
def test_golden_values(key):
    """The estimate for a fixed seed is pinned to GOLDEN_RTOL (Numba kernel on the lat-long map, NumPy
    path on the cube map), and the parallel kernel gives the same bits whatever its thread count (1
    and 2, in this process)."""
    est, numba_kernel = _golden_estimate(*key)
    assert numba_kernel == key[0].startswith("latlong")
    for got, want in zip(_golden(est), GOLDEN_MIS[key]):
        np.testing.assert_allclose(got, want, rtol=GOLDEN_RTOL, err_msg="MIS values moved (regenerate: GOLDEN_MIS)")
    if numba_kernel:
        one = _golden_estimate(*key, threads=1)[0]
        two = _golden_estimate(*key, threads=min(2, numba.config.NUMBA_NUM_THREADS))[0]
        for e in (one, two):
            assert np.array_equal(e.radiance, est.radiance) and np.array_equal(e.stderr, est.stderr)
