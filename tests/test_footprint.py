"""The box rule (pixel-box averages from pixel centres) and the cut at a target error
(``domega.analysis.footprint``).

Oracles:

* the box rule against closed-form box averages: exact (to rounding) for a random polynomial of
  total degree 3 plus x^3 y and x y^3; fourth order on exp(ax + by), whose box average is
  f(c) sinh(ah)/(ah) sinh(bh)/(bh) (halving h divides the error by about 16, the centres' own
  error by about 4); an axis with a missing neighbour uncorrected, against a per-pixel loop twin;
* the pilot's importance-sampled error against the exact relative RMS where each point's error
  is a fixed fraction of its bound (then the estimator is exact), and its points against a
  brute-force systematic sample; a point of bound 0 is never drawn;
* the sparse film: exact (to rounding) for a tensor cubic, shading only the even-even pixels and
  those whose stencil leaves the set (checked pixel by pixel); on a smooth image with a bump of a few pixels
  every interpolated value is within 2x the threshold of the function, the bump is shaded, and no
  pixel is shaded twice;
* ``cut_to_target`` returns ``cut`` at the accepted tolerance (same values), follows its stated
  schedule, falls back to the exact reference, and meets the target against the reference over
  every point on a small map with bright cells;
* the two-level sparse film: exact (to rounding) for a tensor cubic, shading only every 4th pixel
  of every 4th row and the pixels whose stencil leaves the set at either level (a brute-force twin);
  on a smooth image it shades under a tenth of the pixels and its RMS error against the closed form
  is at most its threshold (as is its own estimate's, by construction), on an image with a bump
  of a few pixels the bump is shaded and the RMS error stays within the threshold; the RMS rule
  against a brute-force twin (the fewest shaded, largest estimates first);
* ``cut_film``: its values are the twin film's (``sparse_film`` with ``cut`` at the tolerances it
  reports), the loosened tolerance follows its rule, and it meets its target against the reference
  film over every pixel.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.analysis.footprint import (CAP, LOOSEN, PILOT, SAFETY, START, _flag, bound_pilot, box_average, cut_film,
                                       cut_to_target, pilot_error, sparse_film)
from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, quadrature
from domega.errors import DomegaError
from domega.estimator.cut import cut
from domega.estimator.reference import reference
from domega.selection.tree import quadrature_tree
from domega.shading import orthographic_sphere
from domega.sphere import LatLong

#: rounding of second differences of O(1) values
EXACT = 1e-12


def film(res: int):
    """Pixel centres (x, y) of a res x res film on [-1, 1]^2 (row-major, y down) and the half-width."""
    j, i = np.divmod(np.arange(res * res), res)
    return -1.0 + (2 * i + 1) / res, 1.0 - (2 * j + 1) / res, 1.0 / res


def box_of_monomial(a: int, b: int, x, y, h):
    """Closed form: the average of x^a y^b over [x - h, x + h] x [y - h, y + h]."""
    def mean(p, c):
        return ((c + h) ** (p + 1) - (c - h) ** (p + 1)) / ((p + 1) * 2 * h)
    return mean(a, x) * mean(b, y)


def test_box_rule_is_exact_for_cubics():
    rng = np.random.default_rng(3)
    res = 16
    x, y, h = film(res)
    terms = [(a, b) for a in range(4) for b in range(4) if a + b <= 3] + [(3, 1), (1, 3)]
    coef = rng.normal(size=(len(terms), 2))
    f = sum(c[None, :] * (x ** a * y ** b)[:, None] for (a, b), c in zip(terms, coef))
    want = sum(c[None, :] * box_of_monomial(a, b, x, y, h)[:, None] for (a, b), c in zip(terms, coef))
    got = box_average(f, res, np.arange(res * res))
    j, i = np.divmod(np.arange(res * res), res)
    inner = (i > 0) & (i < res - 1) & (j > 0) & (j < res - 1)
    np.testing.assert_allclose(got[inner], want[inner], rtol=0, atol=EXACT)
    # x^2 y^2 is the first term it misses (the 2 x 2 product rule holds it; the order is the same)
    g = (x * x * y * y)[:, None]
    assert np.abs(box_average(g, res, np.arange(res * res))[inner, 0] - box_of_monomial(2, 2, x, y, h)[inner]).max() > 1e-6


def test_box_rule_is_fourth_order():
    a, b = 1.7, -2.3
    errs, raw = [], []
    for res in (32, 64):
        x, y, h = film(res)
        f = np.exp(a * x + b * y)[:, None]
        want = f[:, 0] * np.sinh(a * h) / (a * h) * np.sinh(b * h) / (b * h)
        j, i = np.divmod(np.arange(res * res), res)
        inner = (i > 0) & (i < res - 1) & (j > 0) & (j < res - 1)
        got = box_average(f, res, np.arange(res * res))[:, 0]
        errs.append(np.abs(got - want)[inner].max() / want[inner].max())
        raw.append(np.abs(f[:, 0] - want)[inner].max() / want[inner].max())
    assert 13.0 < errs[0] / errs[1] < 19.0  # h^4: 16
    assert 3.5 < raw[0] / raw[1] < 4.5  # the centres alone: h^2
    assert errs[1] < raw[1] / 1000


def test_box_rule_leaves_an_axis_without_both_neighbours():
    res = 12
    x, y, _ = film(res)
    pixels = np.flatnonzero(x * x + y * y < 0.8)  # a disc: rims with neighbours missing
    rng = np.random.default_rng(5)
    v = rng.normal(size=(len(pixels), 3))
    got = box_average(v, res, pixels)
    at = {p: k for k, p in enumerate(pixels)}
    want = v.copy()
    for k, p in enumerate(pixels):
        r, c = divmod(p, res)
        for lo, hi in (((r, c - 1), (r, c + 1)), ((r - 1, c), (r + 1, c))):
            if all(0 <= q[0] < res and 0 <= q[1] < res and q[0] * res + q[1] in at for q in (lo, hi)):
                want[k] += (v[at[lo[0] * res + lo[1]]] - 2 * v[k] + v[at[hi[0] * res + hi[1]]]) / 24
    np.testing.assert_allclose(got, want, rtol=0, atol=EXACT)
    assert np.any(got != v) and np.any(np.all(got == v, axis=1))  # some corrected, some rim pixels not


def test_box_rule_refuses_bad_input():
    with pytest.raises(DomegaError, match="values must be"):
        box_average(np.zeros((3, 3)), 4, np.arange(4))
    with pytest.raises(DomegaError, match="increasing"):
        box_average(np.zeros((2, 3)), 4, np.array([3, 1]))
    with pytest.raises(DomegaError, match="increasing"):
        box_average(np.zeros((1, 3)), 4, np.array([16]))


def test_pilot_points_are_the_systematic_sample_by_squared_bound():
    rng = np.random.default_rng(2)
    bound = rng.random((500, 3)) * (rng.random((500, 1)) < 0.6)  # 40% of points have bound 0
    bound[17] = 50.0  # one dominant point
    idx, q = bound_pilot(bound, 64)
    b2 = (bound ** 2).sum(1)
    cdf = np.cumsum(b2 / b2.sum())
    twin = [min(int(np.argmax(cdf > (k + 0.5) / 64)), 499) for k in range(64)]  # brute force: first cdf above u
    np.testing.assert_array_equal(idx, twin)
    np.testing.assert_allclose(q, b2[idx] / b2.sum())
    assert np.all(b2[idx] > 0)
    assert np.sum(idx == 17) == pytest.approx(64 * b2[17] / b2.sum(), abs=1)
    assert len(bound_pilot(np.zeros((5, 3)))[0]) == 0


def test_pilot_error_is_exact_where_the_error_is_a_fixed_fraction_of_the_bound():
    rng = np.random.default_rng(4)
    exact = rng.random((2000, 3)) + 0.5
    bound = rng.random((2000, 1)) ** 4 * exact  # heavy-tailed, proportional across channels
    sign = np.where(rng.random((2000, 3)) < 0.5, -1.0, 1.0)
    est = exact + 0.03 * sign * bound
    calls = []

    def exact_at(i):
        calls.append(len(i))
        return exact[i]
    got, n = pilot_error(est, np.broadcast_to(bound, est.shape), exact_at, 128)
    want = np.linalg.norm(est - exact) / np.linalg.norm(est)
    assert got == pytest.approx(want, rel=1e-12)
    assert n == calls[0] <= 128  # the reference only at the pilot's distinct points


@pytest.fixture(scope="module")
def small():
    rng = np.random.default_rng(1)
    part = LatLong(48, 24)
    radiance = np.exp(rng.normal(0.0, 1.0, (part.size, 3)))
    radiance[rng.choice(part.size, 3, replace=False)] *= 300.0
    quad = quadrature(EnvironmentMap(part, radiance))
    return quad, quadrature_tree(quad), orthographic_sphere(24), parse_brdf("ggx:alpha=0.2")


def test_cut_to_target_is_the_cut_at_the_accepted_tolerance(small):
    quad, tree, pts, brdf = small
    tc = cut_to_target(quad, brdf, pts, 0.02, tree=tree)
    assert tc.rounds[-1][2] and tc.tol == tc.rounds[-1][0] > 0
    assert tc.rounds[0][0] == pytest.approx(min(1.0, START * 0.02))
    for (t0, e0, ok0), (t1, _, _) in zip(tc.rounds, tc.rounds[1:]):  # the stated schedule
        assert not ok0 and t1 == pytest.approx(t0 * min(0.5, max(0.25, 0.9 * SAFETY * 0.02 / e0)))
    direct = cut(tree, brdf, pts, tol=tc.tol)
    np.testing.assert_array_equal(tc.radiance, direct.radiance)
    exact = reference(quad, brdf, pts, progress=False).radiance
    # the pilot's estimate is the estimator pilot_error gives on the accepted cut
    again, _ = pilot_error(direct.radiance, direct.bound,
                           lambda i: reference(quad, brdf, type(pts)(pts.normals[i], pts.view[i]),
                                               progress=False).radiance, PILOT)
    assert tc.error == pytest.approx(again, rel=1e-12)
    for target in (0.05, 0.01, 0.002):  # the measured error meets the target over every point
        tc = cut_to_target(quad, brdf, pts, target, tree=tree)
        assert np.linalg.norm(tc.radiance - exact) / np.linalg.norm(exact) <= target


def test_cut_to_target_falls_back_to_the_reference(small):
    quad, tree, pts, brdf = small
    tc = cut_to_target(quad, brdf, pts, 1e-3, tree=tree, start=500.0, rounds=1)  # tol 0.5: far off
    assert tc.tol == 0.0 and not tc.rounds[0][2]
    np.testing.assert_allclose(tc.radiance, reference(quad, brdf, pts, progress=False).radiance, rtol=1e-12)
    with pytest.raises(DomegaError, match="target"):
        cut_to_target(quad, brdf, pts, 0.0)


def counting_shader(f):
    calls = []

    def shade(idx):
        calls.append(np.asarray(idx))
        return f[idx]
    return shade, calls


def tensor_cubic(res: int, seed: int):
    """A random tensor cubic (degree 3 in x and in y), 2 channels, at the pixel centres of a ``res``
    film (the interpolation is exact for it), with the film's coordinates."""
    rng = np.random.default_rng(seed)
    x, y, _ = film(res)
    c = rng.normal(size=(4, 4, 2))
    return sum(c[a, b][None, :] * (x ** a * y ** b)[:, None] for a in range(4) for b in range(4)), x, y


def incomplete(res, inside, r, q):
    """Brute force: does the one-level stencil of pixel (r, q) (odd column of an even row: along the
    row; odd row: along the column) leave the set ``inside``, or have no complete d4 window?"""
    along = (lambda d: (r, q + d)) if r % 2 == 0 else (lambda d: (r + d, q))
    taps = [along(d) for d in (-3, -1, 1, 3)]
    wins = [[along(d) for d in range(lo, lo + 9, 2)] for lo in (-5, -3)]

    def ok(cells):
        return all(0 <= a < res and 0 <= b < res and (a, b) in inside for a, b in cells)
    return not (ok(taps) and (ok(wins[0]) or ok(wins[1])))


def test_sparse_film_is_exact_for_a_tensor_cubic_and_shades_only_where_it_must():
    res = 24
    f, x, y = tensor_cubic(res, seed=8)
    pixels = np.flatnonzero(x * x + y * y < 0.9)
    shade, calls = counting_shader(f[pixels])
    sf = sparse_film(shade, res, pixels, 1e-9)
    np.testing.assert_allclose(sf.values, f[pixels], rtol=0, atol=1e-10)
    row, col = np.divmod(pixels, res)
    inside = set(zip(row.tolist(), col.tolist()))
    for k in range(len(pixels)):  # brute force: shaded iff even-even or a tap or window leaves the set
        r, q = int(row[k]), int(col[k])
        want = (r % 2 == 0 and q % 2 == 0) or incomplete(res, inside, r, q)
        assert sf.shaded[k] == want, (r, q)
    got = np.concatenate(calls)
    assert len(got) == len(np.unique(got)) == sf.shaded.sum()  # each shaded once
    assert 0.25 < sf.fraction < 0.9


def test_sparse_film_shades_a_narrow_bump_and_stays_within_its_threshold():
    res = 64
    x, y, _ = film(res)
    smooth = 1.0 + 0.3 * np.sin(2 * x + 1) * np.cos(1.5 * y)
    bump = 4.0 * np.exp(-((x - 0.2) ** 2 + (y + 0.1) ** 2) / (2 * 0.08 ** 2))  # sigma 2.6 pixels
    f = np.stack([smooth + bump, smooth, 2 * smooth], axis=1)
    pixels = np.arange(res * res)
    shade, calls = counting_shader(f)
    thr = 1e-4
    sf = sparse_film(shade, res, pixels, thr)
    even = (np.divmod(pixels, res)[0] % 2 == 0) & (pixels % 2 == 0)
    scale = np.sqrt(np.mean(np.square(f[even])))
    interp = ~sf.shaded
    assert np.abs(sf.values - f)[interp].max() <= 2 * thr * scale
    near = np.hypot(x - 0.2, y + 0.1) < 0.1
    assert sf.shaded[near].all()
    assert sf.fraction < 0.5
    got = np.concatenate(calls)
    assert len(got) == len(np.unique(got))
    with pytest.raises(DomegaError, match="increasing"):
        sparse_film(shade, res, pixels[::-1], thr)


def test_two_level_film_is_exact_for_a_tensor_cubic_and_shades_only_where_it_must():
    res = 48
    f, x, y = tensor_cubic(res, seed=11)
    pixels = np.flatnonzero(x * x + y * y < 0.95)
    shade, calls = counting_shader(f[pixels])
    sf = sparse_film(shade, res, pixels, 1e-9, levels=2)
    np.testing.assert_allclose(sf.values, f[pixels], rtol=0, atol=1e-9)
    row, col = np.divmod(pixels, res)
    fine = set(zip(row.tolist(), col.tolist()))
    coarse = {(r // 2, q // 2) for r, q in fine if r % 2 == 0 and q % 2 == 0}
    half = (res + 1) // 2
    for k in range(len(pixels)):
        r, q = int(row[k]), int(col[k])
        if r % 2 == 0 and q % 2 == 0:  # a pixel of the half-resolution film: its own level's rule
            a, b = r // 2, q // 2
            want = (a % 2 == 0 and b % 2 == 0) or incomplete(half, coarse, a, b)
        else:
            want = incomplete(res, fine, r, q)
        assert sf.shaded[k] == want, (r, q)
    got = np.concatenate(calls)
    assert len(got) == len(np.unique(got)) == sf.shaded.sum() == sum(sf.counts)
    assert len(calls[0]) == np.sum((row % 4 == 0) & (col % 4 == 0))  # the coarsest samples come first
    assert sf.fraction < 0.6


def test_two_level_film_on_a_smooth_image_and_on_a_bump():
    res = 128
    x, y, _ = film(res)
    smooth = 1.0 + 0.3 * np.sin(2 * x + 1) * np.cos(1.5 * y) + 0.2 * np.exp(x * y)
    pixels = np.arange(res * res)
    thr = 1e-4
    for bump_height, most in ((0.0, 0.12), (4.0, 0.2)):
        # sigma 5.1 pixels, 1.3 coarse pitches; the largest error over the largest estimate is 1.4 here, 1.3 at
        # 3.8 pixels and 2.0 at 2.6 (the film must resolve the image at the coarsest pitch), the RMS 0.44 x thr
        bump = bump_height * np.exp(-((x - 0.2) ** 2 + (y + 0.1) ** 2) / (2 * 0.08 ** 2))
        f = np.stack([smooth + bump, smooth, 2 * smooth], axis=1)
        shade, _ = counting_shader(f)
        sf = sparse_film(shade, res, pixels, thr, levels=2, rule="rms")
        first = (np.divmod(pixels, res)[0] % 4 == 0) & (pixels % 4 == 0)
        scale = np.sqrt(np.mean(np.square(f[first])))
        assert np.sqrt(np.mean(np.square(sf.estimate))) <= thr * scale * (1 + 1e-12)  # the rule's own guarantee
        assert np.sqrt(np.mean(np.square(sf.values - f))) <= thr * scale  # against the closed form
        assert np.abs(sf.values - f).max() <= 2 * CAP * thr * scale  # no lone pixel far off (CAP on the estimate)
        assert 1 / 16 <= sf.fraction < most
        if not bump_height:  # smooth: beyond the coarsest samples only pixels whose stencils reach the border
            r, q = np.divmod(pixels, res)
            border = np.minimum(np.minimum(r, q), np.minimum(res - 1 - r, res - 1 - q)) < 20
            assert np.all(border[sf.shaded & ~first])
            one = sparse_film(counting_shader(f)[0], res, pixels, thr, levels=1, rule="rms")
            assert sf.fraction < one.fraction / 2  # the second level's point
        if bump_height:
            near = np.hypot(x - 0.2, y + 0.1) < 0.05
            assert sf.shaded[near].mean() > 0.5
    with pytest.raises(DomegaError, match="levels"):
        sparse_film(shade, res, pixels, thr, levels=0)
    with pytest.raises(DomegaError, match="rule"):
        sparse_film(shade, res, pixels, thr, rule="mean")


def test_rms_rule_shades_the_fewest_largest_estimates():
    rng = np.random.default_rng(6)
    err = rng.random(300) ** 6
    err[[3, 40]] = np.inf
    limit = 0.05
    bad = _flag(err.copy(), limit, "rms", 10.0)
    assert bad[[3, 40]].all()
    kept = err[~bad]
    assert np.sqrt(np.sum(kept ** 2) / len(err)) <= limit
    order = np.argsort(-np.where(np.isfinite(err), err, np.inf))
    for j in range(len(err) + 1):  # brute force: the fewest largest-first whose rest meets the budget
        rest = np.ones(len(err), dtype=bool)
        rest[order[:j]] = False
        if np.all(np.isfinite(err[rest])) and np.sqrt(np.sum(err[rest] ** 2) / len(err)) <= limit:
            break
    assert bad.sum() == j and set(np.flatnonzero(bad)) == set(order[:j].tolist())
    capped = _flag(np.array([0.6, 0.01, 0.02]), 0.05, "rms", 10.0)  # 0.6 > 10 x 0.05 although the RMS allows it
    assert capped.tolist() == [True, False, False]


@pytest.fixture(scope="module")
def film_case(small):
    quad, tree, _, brdf = small
    pts = orthographic_sphere(64)
    return quad, tree, pts, brdf, reference(quad, brdf, pts, progress=False).radiance


def test_cut_film_is_the_twin_film_and_meets_its_target(film_case):
    quad, tree, pts, brdf, exact = film_case
    res = 64
    for target, loosen in ((0.01, 1.0), (0.01, LOOSEN), (0.002, LOOSEN)):  # at 0.002 loosened and checked,
        # at 0.01 loosened, found too far off by the check and redone
        cf = cut_film(quad, brdf, pts, res, pts.pixels, target, tree=tree, loosen=loosen)
        assert cf.tol == cf.rounds[-1][0] > 0
        err0 = cf.rounds[-1][1]
        factor = min(loosen, 0.9 * SAFETY * target / err0)
        want = min(1.0, cf.tol * factor) if factor >= 1.5 and len(cf.rounds) == 1 and not cf.redone else cf.tol
        assert cf.later == pytest.approx(want)
        state = {}

        def shade(idx):
            sub = type(pts)(pts.normals[idx], pts.view[idx])
            tol = cf.later if state else cf.tol
            state["called"] = True
            return cut(tree, brdf, sub, tol=tol).radiance
        twin = sparse_film(shade, res, pts.pixels, SAFETY * target, levels=2, rule="rms")
        np.testing.assert_allclose(cf.film.values, twin.values, rtol=1e-12, atol=1e-12)
        assert np.linalg.norm(cf.film.values - exact) / np.linalg.norm(exact) <= target
        assert cf.film.fraction < 0.6
        assert np.isnan(cf.check) == (cf.later == cf.tol and not cf.redone)
        assert cf.redone == (target == 0.01 and loosen > 1)  # what this map does (a check that can fail both ways)
        if np.isfinite(cf.check):
            assert (cf.check > SAFETY * target) == cf.redone
