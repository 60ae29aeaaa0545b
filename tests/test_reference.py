"""The reference sum I = R^Delta F_r^T (Ben-Artzi 2005, Eqs. 7-12) as an oracle.

Closed forms first: a constant map (the white furnace) gives rho for Lambert and the directional
albedo for GGX, to the midpoint-rule error O(h^2) of the box reading; a spherical cap gives
E = pi sin^2(alpha) cos(beta), with the convergence order of a discontinuous map; a one-hot map
gives exactly that cell's term. Then a brute-force NumPy twin (its own lat-long geometry and the
textbook BRDFs of ``test_brdf``) over the full P x K matrix; then properties: rotation
covariance, bitwise determinism across thread counts, runs and chunk sizes.

h below is the angular size of a lat-long cell, pi / H (= 2 pi / W for W = 2H).
"""

from __future__ import annotations

import numpy as np
import pytest
from reference_support import bitwise_over_threads_and_chunks
from test_brdf import dot, hemisphere_grid, random_unit, twin_brdf, unit

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, quadrature
from domega.estimator.reference import reference
from domega.shading import ShadingPoints
from domega.sphere import Cubemap, HEALPix, LatLong

#: the sum against its twin: <= 2048 positive terms summed in another order, each a few roundings
#: (the kernel is built with reassoc/contract, so only the order and FMA contraction differ)
SUM_RTOL = 1e-12
#: one term read back through the tiled kernel, and dot products of exactly rotated vectors (1 ulp each)
TERM_RTOL = 1e-12
#: Lambert furnace: the midpoint rule on a cell of size h x h errs by (h^2/24)(|f_tt| + |f_pp|) per unit
#: solid angle; for f = cos+ both second derivatives are <= 1, so over 4 pi / pi: <= h^2 / 3 of rho
LAMBERT_FURNACE_C = 1.0 / 3.0
#: midpoint rule is second order: fitted slope of log error vs log resolution (measured 2.25 Lambert, 2.25-2.6 GGX)
MIDPOINT_MIN_ORDER = 1.8


def lambert_furnace_tol(h: float) -> float:
    return LAMBERT_FURNACE_C * h * h


def ggx_furnace_tol(h: float, alpha: float) -> float:
    """Midpoint rule on the GGX lobe, whose curvature scales as 1/alpha^2: h^2 / (12 alpha^2)."""
    return h * h / (12.0 * alpha * alpha)


def constant_env(width: int, level=1.0) -> EnvironmentMap:
    part = LatLong(width, width // 2)
    return EnvironmentMap(part, np.tile(np.broadcast_to(level, (3,)), (part.size, 1)))


def random_points(seed: int, count: int, above: bool = True) -> ShadingPoints:
    """Random normals; views above each horizon (or anywhere, some then below it)."""
    rng = np.random.default_rng(seed)
    n = random_unit(rng, (count,))
    w_o = random_unit(rng, (count,))
    if above:
        w_o = np.where((dot(n, w_o) < 0)[:, None], -w_o, w_o)
    return ShadingPoints(n, w_o)


def points_at_view_angles(seed: int, cos_o: np.ndarray) -> ShadingPoints:
    """Random normals with w_o at the given cosines from them, at random azimuths."""
    rng = np.random.default_rng(seed)
    n = random_unit(rng, (len(cos_o),))
    t = rng.normal(size=n.shape)
    t = unit(t - dot(t, n)[:, None] * n)
    return ShadingPoints(n, cos_o[:, None] * n + np.sqrt(1.0 - cos_o**2)[:, None] * t)


def random_rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def fitted_order(resolutions, errors) -> float:
    """Slope p of log(error) = -p log(resolution) + c, least squares."""
    return float(-np.polyfit(np.log(resolutions), np.log(errors), 1)[0])


# ---- white furnace ---------------------------------------------------------------------------

FURNACE_WIDTHS = np.array([16, 32, 64, 128, 256])


def test_white_furnace_lambert_is_rho_to_second_order():
    rho = np.array([0.2, 0.5, 0.9])
    brdf = parse_brdf("lambert:albedo=0.2/0.5/0.9")
    points = random_points(seed=21, count=200)
    errors = []
    for w in FURNACE_WIDTHS:
        est = reference(quadrature(constant_env(w), "box"), brdf, points)
        err = np.abs(est.radiance / rho - 1.0).max()
        assert err <= lambert_furnace_tol(np.pi / (w // 2)), (w, err)
        errors.append(err)
    assert fitted_order(FURNACE_WIDTHS, errors) >= MIDPOINT_MIN_ORDER, errors


def test_box_subdivisions_of_a_constant_map_are_the_finer_map():
    # s x s exact sub-cells of a W x H map are the cells of the 2W x 2H map: same quadrature, same sum
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    points = random_points(seed=22, count=100)
    for s in (2, 4):
        sub = reference(quadrature(constant_env(32), "box", subdivisions=s), brdf, points).radiance
        fine = reference(quadrature(constant_env(32 * s), "box"), brdf, points).radiance
        np.testing.assert_allclose(sub, fine, rtol=SUM_RTOL, atol=0)


def test_white_furnace_bilinear_reading_agrees_with_box():
    # Constant L: both readings carry exactly 4 pi L and give rho to their midpoint error
    w = 64
    h = np.pi / (w // 2)
    env = constant_env(w, level=[0.5, 1.0, 2.0])
    brdf = parse_brdf("lambert:albedo=0.8")
    points = random_points(seed=23, count=200)
    box, bil = quadrature(env, "box"), quadrature(env, "bilinear")
    np.testing.assert_allclose(bil.power, 4 * np.pi * np.array([0.5, 1.0, 2.0]), rtol=SUM_RTOL)
    i_box = reference(box, brdf, points).radiance
    i_bil = reference(bil, brdf, points).radiance
    want = 0.8 * np.array([0.5, 1.0, 2.0])
    assert np.abs(i_box / want - 1).max() <= lambert_furnace_tol(h)
    assert np.abs(i_bil / want - 1).max() <= lambert_furnace_tol(h)  # its cells are finer than h
    assert np.abs(i_bil / i_box - 1).max() <= 2 * lambert_furnace_tol(h)


def twin_albedo(spec: str, cos_o: float) -> float:
    """Directional albedo of the NumPy twin by fine quadrature in the local frame (n = +Z)."""
    d, w = hemisphere_grid()
    w_o = np.array([np.sqrt(1.0 - cos_o**2), 0.0, cos_o])
    n = np.array([0.0, 0.0, 1.0])
    f = twin_brdf(parse_brdf(spec), np.broadcast_to(w_o, d.shape), d, np.broadcast_to(n, d.shape))
    return float(w @ f[:, 0])


GGX_COS_O = np.array([1.0, 0.7, 0.3, 0.1])


@pytest.mark.parametrize("spec", ["ggx:alpha=0.3", "ggx:alpha=0.3,smith=correlated"])
def test_white_furnace_ggx_is_directional_albedo(spec):
    alpha = 0.3
    cos_o = np.repeat(GGX_COS_O, 10)
    points = points_at_view_angles(seed=24, cos_o=cos_o)
    want = np.repeat([twin_albedo(spec, c) for c in GGX_COS_O], 10)
    assert np.all(want < 1.0)
    widths, errors = np.array([64, 128, 256]), []
    for w in widths:
        got = reference(quadrature(constant_env(w), "box"), parse_brdf(spec), points).radiance
        assert np.all(got <= 1.0)  # F = 1: never more out than in
        np.testing.assert_array_equal(got[:, 0], got[:, 2])
        err = np.abs(got[:, 0] - want).max()
        assert err <= ggx_furnace_tol(np.pi / (w // 2), alpha), (w, err)
        errors.append(err)
    assert fitted_order(widths, errors) >= MIDPOINT_MIN_ORDER, errors


# ---- spherical cap ---------------------------------------------------------------------------

#: The cap is drawn by cell centres: E_h - E = int (1_h - 1_cap) cos, and only the ~2 pi sin(alpha) / h
#: cells straddling the edge contribute, each by at most its area (<= h^2). Worst case these add up:
#: O(h), order 1. If the edge cuts the cells at uncorrelated offsets they add like a random walk:
#: RMS ~ sqrt(2 pi sin(alpha) / h) h^2 / sqrt(12), order 3/2. We assert the worst-case order and the
#: random-walk scale sqrt(2 pi sin(alpha) / h) h^2 (measured RMS: 0.12-0.30 of it, order 1.2-1.55 over seeds).
CAP_MIN_ORDER = 1.0
CAP_RMS_SCALE = 1.0
CAP_WIDTHS = np.array([64, 128, 256, 512])
CAP_ALPHA = 0.3


def cap_env(width: int, axis: np.ndarray, alpha: float) -> EnvironmentMap:
    part = LatLong(width, width // 2)
    inside = (part.directions @ axis >= np.cos(alpha)).astype(float)
    return EnvironmentMap(part, np.repeat(inside[:, None], 3, axis=1))


def cap_errors(seed: int, widths=CAP_WIDTHS, caps: int = 8, normals: int = 4, subdivisions: int = 1):
    """(resolution, cap x normal) errors of the Lambert irradiance E = pi I / rho under random caps."""
    rng = np.random.default_rng(seed)
    brdf = parse_brdf("lambert:albedo=1")
    beta = np.linspace(0.0, np.pi / 2 - CAP_ALPHA, normals)  # beta + alpha <= pi / 2: cap wholly above
    errors = np.zeros((len(widths), caps, normals))
    for c in range(caps):
        axis = random_unit(rng, ())
        t = rng.normal(size=(normals, 3))
        t = unit(t - (t @ axis)[:, None] * axis)
        n = np.cos(beta)[:, None] * axis + np.sin(beta)[:, None] * t
        exact = np.pi * np.sin(CAP_ALPHA) ** 2 * np.cos(beta)  # Lambert irradiance of a cap, beta + alpha <= pi/2
        for r, w in enumerate(widths):
            quad = quadrature(cap_env(w, axis, CAP_ALPHA), "box", subdivisions=subdivisions)
            est = reference(quad, brdf, ShadingPoints(n, n))
            errors[r, c] = np.pi * est.radiance[:, 0] - exact
    return errors


def test_spherical_cap_irradiance_converges():
    errors = cap_errors(seed=25)
    rms = np.sqrt((errors**2).reshape(len(CAP_WIDTHS), -1).mean(axis=1))
    h = np.pi / (CAP_WIDTHS // 2)
    random_walk = np.sqrt(2 * np.pi * np.sin(CAP_ALPHA) / h) * h * h  # sqrt(edge cells) x cell area
    assert np.all(rms <= CAP_RMS_SCALE * random_walk), rms / random_walk
    order = fitted_order(CAP_WIDTHS, rms)
    print(f"cap RMS errors {rms}, order {order:.2f}")
    assert order >= CAP_MIN_ORDER, (order, rms)


def test_spherical_cap_error_is_the_maps_not_the_quadratures():
    # Sub-cells refine the integration of cos within each cell (O(h^2)) but not the cap's
    # drawing (O(h^(3/2))): the error barely moves
    one = cap_errors(seed=26, widths=CAP_WIDTHS[:2], caps=4, subdivisions=1)
    two = cap_errors(seed=26, widths=CAP_WIDTHS[:2], caps=4, subdivisions=2)
    rms1, rms2 = (np.sqrt((e**2).reshape(2, -1).mean(axis=1)) for e in (one, two))
    np.testing.assert_allclose(rms2, rms1, rtol=0.2)


# ---- one-hot map -------------------------------------------------------------------------------

@pytest.mark.parametrize("part", [LatLong(16, 8), Cubemap(4), HEALPix(2)], ids=lambda p: p.spec)
@pytest.mark.parametrize("spec", ["lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04", "phong:exponent=20",
                                  "ggx:alpha=0.2,eta=0.2/0.9/1.1,k=3.9/2.4/2.2"])
def test_one_hot_map_gives_exactly_that_cells_term(part, spec):
    from domega.estimator.reference import evaluate_brdf

    brdf = parse_brdf(spec)
    points = random_points(seed=27, count=50, above=False)
    rotation = random_rotation(seed=28)  # a map in its own frame: directions must be the world ones
    for k in (0, part.size // 3, part.size - 1):
        radiance = np.zeros((part.size, 3))
        radiance[k] = [2.0, 3.0, 5.0]
        env = EnvironmentMap(part, radiance, to_world=rotation)
        got = reference(quadrature(env, "box"), brdf, points).radiance
        # seed Eq. 12 with one nonzero R^Delta_k: I = R^Delta_k F_r(w_o, omega_k, n)
        want = env.irradiance[k] * evaluate_brdf(brdf, points.view, env.directions[k], points.normals)
        np.testing.assert_allclose(got, want, rtol=TERM_RTOL, atol=0)
        assert np.count_nonzero(want[:, 0]) >= 3  # some points do see the cell


# ---- brute-force twin ----------------------------------------------------------------------

TWIN_SPECS = ["lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04", "phong:exponent=100", "phong:exponent=8,ks=0.2/0.5/0.9",
              "ggx:alpha=0.2,eta=0.2/0.9/1.1,k=3.9/2.4/2.2", "ggx:alpha=0.4,smith=correlated", "blinn:exponent=30"]


def twin_latlong_box(image: np.ndarray):
    """Centre directions and R^Delta of a lat-long image's cells, from CONV-LATLONG directly."""
    h, w = image.shape[:2]
    theta = (np.arange(h) + 0.5) * np.pi / h
    phi = (np.arange(w) + 0.5) * 2 * np.pi / w
    t, p = np.meshgrid(theta, phi, indexing="ij")  # cell k = j W + i
    d = np.stack([np.sin(t) * np.sin(p), np.cos(t), -np.sin(t) * np.cos(p)], axis=-1).reshape(-1, 3)
    edges = np.arange(h + 1) * np.pi / h
    d_omega = (2 * np.pi / w) * (np.cos(edges[:-1]) - np.cos(edges[1:]))  # seed Eq. 6, exact per row
    return d, (image * d_omega[:, None, None]).reshape(-1, 3)


def twin_sum(spec, directions, irradiance, points) -> np.ndarray:
    """The P x K matrix F_r, formed in full, times R^Delta (seed Eq. 9)."""
    p, k = points.size, len(directions)
    w_o = np.broadcast_to(points.view[:, None, :], (p, k, 3))
    n = np.broadcast_to(points.normals[:, None, :], (p, k, 3))
    w_i = np.broadcast_to(directions[None, :, :], (p, k, 3))
    f = twin_brdf(parse_brdf(spec), w_o, w_i, n)  # (P, K, 3)
    return np.einsum("pkc,kc->pc", f, irradiance)


@pytest.mark.parametrize("spec", TWIN_SPECS)
def test_reference_matches_brute_force_twin_latlong(spec):
    rng = np.random.default_rng(29)
    image = rng.random((8, 16, 3))
    env = EnvironmentMap.from_image(LatLong(16, 8), image)
    points = random_points(seed=30, count=50, above=False)
    got = reference(quadrature(env, "box"), parse_brdf(spec), points).radiance
    want = twin_sum(spec, *twin_latlong_box(image), points)
    assert np.count_nonzero(want[:, 0]) >= 15
    np.testing.assert_allclose(got, want, rtol=SUM_RTOL, atol=0)


@pytest.mark.parametrize("model, part", [("box", Cubemap(6)), ("box", HEALPix(4)), ("bilinear", LatLong(64, 32)),
                                          ("box-s2", LatLong(16, 8))], ids=lambda x: getattr(x, "spec", x))
@pytest.mark.parametrize("spec", TWIN_SPECS[:1] + TWIN_SPECS[3:4])
def test_reference_matches_brute_force_twin_on_quadratures(model, part, spec):
    # Tiles of 64 points with bounding cones: compact cells (cube faces, HEALPix) are culled below the
    # horizon, and the last tile is padded. The sum over any quadrature must be the plain one.
    env = EnvironmentMap(part, np.random.default_rng(31).random((part.size, 3)), to_world=random_rotation(32))
    quad = quadrature(env, "box", subdivisions=2) if model == "box-s2" else quadrature(env, model)
    points = random_points(seed=33, count=50, above=False)
    got = reference(quad, parse_brdf(spec), points).radiance
    want = twin_sum(spec, quad.directions, quad.irradiance, points)
    np.testing.assert_allclose(got, want, rtol=SUM_RTOL, atol=0)


# ---- properties ----------------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["box", "bilinear"])
def test_rotating_map_and_points_together_changes_nothing(model):
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    env = EnvironmentMap(LatLong(32, 16), np.random.default_rng(34).random((512, 3)))
    points = random_points(seed=35, count=100)
    rot = random_rotation(seed=36)
    base = reference(quadrature(env, model), brdf, points).radiance
    turned_points = ShadingPoints(points.normals @ rot.T, points.view @ rot.T)
    both = reference(quadrature(env.rotated(rot), model), brdf, turned_points).radiance
    np.testing.assert_allclose(both, base, rtol=TERM_RTOL, atol=0)
    # and the rotation is not trivial for this map: turning the points alone changes the image
    alone = reference(quadrature(env, model), brdf, turned_points).radiance
    assert np.abs(alone / base - 1).max() > 0.1


def test_result_is_bitwise_independent_of_threads_runs_and_chunks(numba_threads):
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    env = EnvironmentMap(LatLong(64, 32), np.random.default_rng(37).random((2048, 3)))
    quad = quadrature(env, "box")
    points = random_points(seed=38, count=301, above=False)
    two = bitwise_over_threads_and_chunks(quad, brdf, points, chunks=(1, 37, 300, 10_000))
    np.testing.assert_array_equal(reference(quad, brdf, points, progress=True).radiance, two)


def test_estimate_records_what_produced_it():
    brdf = parse_brdf("ggx:alpha=0.3")
    quad = quadrature(constant_env(16), "bilinear")
    points = random_points(seed=39, count=10)
    est = reference(quad, brdf, points)
    assert (est.estimator, est.model, est.brdf, est.pairs) == ("reference", "bilinear", brdf.spec, 10 * quad.size)
    assert est.radiance.shape == (10, 3) and est.seconds >= 0


#: blocked against point-by-point sums: a few roundings of a tile's sum in its precision
BLOCKED_RTOL = {"float64": 1e-13, "float32": 1e-6}


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_blocks_of_points_give_the_point_by_point_sums(precision):
    """reference_sum (blocks of BLOCK points per pass over the tiles) against reference_sum_unblocked.

    301 points (not a whole number of blocks), views on both sides of the horizon, a map with
    tiles culled for some points of a block and not for others: each point's sum is the same
    sequence of tiles and terms. The inner loop is compiled with reassociation allowed
    (``_FASTMATH``), and LLVM may vectorize it differently in the two contexts, so the two agree to
    the rounding of a tile's sum (BLOCKED_RTOL), not always bit for bit (seen in full-suite runs).
    """
    from domega.estimator.build import kernels
    from domega.estimator.reference import TILE, tiled

    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    env = EnvironmentMap(LatLong(64, 32), np.random.default_rng(40).random((2048, 3)))
    quad = quadrature(env, "box").as_arrays()  # the k-d tiled path (a lat-long map itself is streamed)
    points = random_points(seed=41, count=301, above=False)
    k, dt = kernels(brdf, precision), np.dtype(precision)
    assert 301 % k.BLOCK != 0
    d, e, axis, sin = tiled(quad, TILE, dt)
    n, wo = points.normals.astype(dt), points.view.astype(dt)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view).astype(dt)
    args = (brdf.params().astype(dt), n, wo, cos_o, *d, *e, axis, sin, TILE, dt.type(0))
    blocked, single = np.zeros((points.size, 3)), np.zeros((points.size, 3))
    k.reference_sum(*args, blocked)
    k.reference_sum_unblocked(*args, single)
    assert (single != 0).any(axis=1).mean() > 0.3 and (single == 0).all(axis=1).any()  # both kinds of point
    rtol = BLOCKED_RTOL[precision]
    np.testing.assert_allclose(blocked, single, rtol=rtol, atol=rtol * np.abs(single).max())
    np.testing.assert_array_equal(blocked, reference(quad, brdf, points, precision=precision).radiance)


@pytest.mark.parametrize("spec", TWIN_SPECS[:1] + TWIN_SPECS[3:4])
def test_float32_quadrature_gives_the_sums_of_its_values(spec):
    """A quadrature held in float32 (directions and R^Delta): the float64 kernel stores its tile copies
    in float32 (half the bytes) and widens each value exactly as it reads it, so its sums are those of
    the same values held in float64, bit for bit. (Rounding a float64 quadrature to float32 instead
    moves the GGX 0.2 sums here by 3.9e-6 relative, far outside the kernel's 1e-12: the float64
    kernel never does that, see reference.storage_dtype.)"""
    from domega.environment import Quadrature
    from domega.estimator.reference import TILE, tiled

    env = EnvironmentMap(HEALPix(4), np.random.default_rng(34).random((192, 3)), to_world=random_rotation(35))
    q64 = quadrature(env, "box")
    q32 = Quadrature(q64.directions.astype(np.float32), q64.irradiance.astype(np.float32), q64.model, q64.source)
    widened = Quadrature(q32.directions.astype(np.float64), q32.irradiance.astype(np.float64), q64.model, q64.source)
    d, e, _, _ = tiled(q32, TILE, np.float64)
    assert {x.dtype for x in d + e} == {np.dtype(np.float32)}
    assert {x.dtype for x in tiled(q64, TILE, np.float64)[0]} == {np.dtype(np.float64)}
    points = random_points(seed=36, count=50, above=False)
    got = reference(q32, parse_brdf(spec), points).radiance
    assert np.count_nonzero(got[:, 0]) >= 15
    want = reference(widened, parse_brdf(spec), points).radiance
    rtol = BLOCKED_RTOL["float64"]
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.abs(want).max())


def test_the_templates_tile_constant_is_the_tile_size():
    """templates/reference.py's TILE_CELLS (the pair loop's compile-time trip count) is the tile size the
    estimator passes; a tile of another size still runs (the loop with a run-time count)."""
    from domega.estimator.build import kernels
    from domega.estimator.reference import TILE, tiled

    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    k = kernels(brdf)
    assert k.TILE_CELLS == TILE
    env = EnvironmentMap(LatLong(32, 16), np.random.default_rng(42).random((512, 3)))
    quad = quadrature(env, "box").as_arrays()
    points = random_points(seed=43, count=40, above=True)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view)
    sums = {}
    for size in (TILE, 32):
        d, e, axis, sin = tiled(quad, size, np.float64)
        out = np.zeros((points.size, 3))
        k.reference_sum(brdf.params(), points.normals, points.view, cos_o, *d, *e, axis, sin, size, 0.0, out)
        sums[size] = out
    np.testing.assert_allclose(sums[32], sums[TILE], rtol=BLOCKED_RTOL["float64"],
                               atol=BLOCKED_RTOL["float64"] * np.abs(sums[TILE]).max())
