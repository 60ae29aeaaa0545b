"""Reaching a target error on a film: pixel-box averages from pixel centres, and the cut's tolerance.

Four tools for rendering a W x W film to a stated relative RMS error against the pixel-averaged
truth (Mitsuba's box filter averages over each pixel square; ``bench/bench_vs_mitsuba.py``):

* :func:`box_average`, the box rule (CONV-BOXRULE in docs/conventions.md): the average of a
  smooth image over each pixel square from the values at the pixel centres alone,

      f(c) + (1/24) sum over the two axes of (f(c + e) - 2 f(c) + f(c - e)),

  e the pixel pitch. The box average is f(c) + (h^2/6) Laplacian f + O(h^4) (h the half-width),
  and the second difference over the pitch 2h is 4h^2 f'' + O(h^4), so the rule is exact for every
  polynomial of total degree 3 (and for x^3 y, x y^3) and its error is O(h^4): the order of the
  2 x 2 Gauss-Legendre rule, at the cost of one shading point per pixel instead of four. An axis
  with a neighbour missing (the silhouette) is left uncorrected.
* :func:`sparse_film`, fewer shading points where the image is smooth: the pixels of even row
  and column are shaded, the others interpolated (4-point Lagrange along a row, then along a
  column), and a pixel is shaded after all where the fourth differences of its samples estimate
  the interpolation's error above a threshold. On studio at GGX 0.1, 128^2, it shades 32-38% of the
  pixels at thresholds 2.5e-3 to 2.5e-4 of the image's RMS, and the box rule over it is within
  2.4e-4 and 1.7e-4 of the truth (1.7e-4 with every pixel shaded).
  With ``levels=2`` (CONV-SPARSE) every 4th pixel of every 4th row is shaded first, and under
  ``rule="rms"`` the flags hold the RMS of the estimates, not each one, to the threshold.
* :func:`cut_film`, that two-level film shaded by the cut: :func:`cut_to_target` on the coarsest
  samples, the later levels at a looser tolerance where its pilot allows, checked by a second pilot.
* :func:`cut_to_target`, the cut at a tolerance chosen for a target error. ``cut``'s ``tol``
  bounds each point's error (an upper bound, 50-200x the error it reaches on the shared maps at 256^2), so
  ``tol = target`` is guaranteed but pays for that slack. Here the cut runs at ``tol = START x
  target`` and its error is estimated from the bound it returns: the exact reference at PILOT points
  drawn with probability proportional to each point's squared bound (importance sampling; a point
  of bound 0 has error 0, so none is missed). The error is heavy-tailed (studio, GGX 0.1, 128^2,
  tol 0.5: 5 of 12596 points carry half the squared error), which a uniform subsample misses and
  this one finds (estimated 1.27% against 1.28% measured). The round is accepted when the estimate
  is at most SAFETY x the target, else the tolerance shrinks and the cut runs again. No truth is
  used, only the reference at the pilot's points; the time of every round and pilot is returned.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from domega.errors import DomegaError
from domega.estimator.cut import cut
from domega.estimator.reference import reference
from domega.shading import ShadingPoints

#: the first round's tolerance over the target: the bound's slack over the error is 50-200x on the
#: shared maps (studio, GGX 0.1, 128^2: tol 0.2 -> 0.38%, 0.05 -> 0.045%; the eight cases at 256^2:
#: tol 0.3 -> 0.15-0.59%, 0.03 -> 0.014-0.042%)
START = 30.0
#: the pilot's estimated error must be at most this fraction of the target (room for the pilot's
#: own spread and the footprint rule's error)
SAFETY = 0.7
#: exact reference sums per pilot
PILOT = 256
#: rounds of the cut before falling back to the reference
ROUNDS = 3


def box_average(values: np.ndarray, res: int, pixels: np.ndarray) -> np.ndarray:
    """The box rule (module docstring) at every pixel of ``pixels``: (P, C) from (P, C).

    ``values[i]`` is the image at the centre of flat pixel ``pixels[i]`` of a ``res`` x ``res``
    film (row-major, increasing, no repeats). Each axis is corrected by its second difference
    where both of the pixel's neighbours on that axis are among ``pixels``.
    """
    values = np.asarray(values, dtype=np.float64)
    pixels = np.asarray(pixels, dtype=np.int64)
    if values.ndim != 2 or len(values) != len(pixels):
        raise DomegaError(f"box_average: values must be (P, C) for P = {len(pixels)} pixels, got {values.shape}")
    if len(pixels) and (pixels.min() < 0 or pixels.max() >= res * res or np.any(np.diff(pixels) <= 0)):
        raise DomegaError("box_average: pixels must be increasing flat indices into the res x res film")
    where = np.full(res * res, -1, dtype=np.int64)
    where[pixels] = np.arange(len(pixels))
    row, col = np.divmod(pixels, res)
    out = values.copy()
    for step, ok_lo, ok_hi in ((1, col > 0, col < res - 1), (res, row > 0, row < res - 1)):
        lo = np.where(ok_lo, where[np.where(ok_lo, pixels - step, 0)], -1)
        hi = np.where(ok_hi, where[np.where(ok_hi, pixels + step, 0)], -1)
        both = (lo >= 0) & (hi >= 0)
        out[both] += (values[lo[both]] - 2.0 * values[both] + values[hi[both]]) / 24.0
    return out


#: the midpoint weights of the 4-point Lagrange rule on nodes -3, -1, 1, 3 (in fine pixels)
MIDPOINT = (-1.0 / 16.0, 9.0 / 16.0, 9.0 / 16.0, -1.0 / 16.0)
#: its error at the midpoint over the fourth difference of the coarse values: Lagrange's remainder
#: f''''/4! (3/2)(1/2)(1/2)(3/2) H^4 = (3/128) H^4 f'''' for the coarse pitch H, and the fourth
#: difference over five coarse nodes is H^4 f'''' + O(H^6)
ERROR_OF_D4 = 3.0 / 128.0
#: under the ``"rms"`` rule, an interpolated value is shaded whatever the budget where its estimate
#: exceeds CAP x the threshold (no lone pixel far off)
CAP = 10.0


@dataclass(frozen=True, eq=False)
class SparseFilm:
    """:func:`sparse_film`'s image: ``values`` (P, C) at every pixel, ``shaded`` (P,) which were
    shaded (the rest interpolated), ``estimate`` (P,) the interpolated pixels' estimated error (0
    where shaded); ``counts``: the pixels shaded per call of ``shade``, coarsest level first (the
    level's samples, then its flagged pixels along rows, then along columns)."""

    values: np.ndarray
    shaded: np.ndarray
    estimate: np.ndarray
    counts: tuple = ()

    @property
    def fraction(self) -> float:
        return float(self.shaded.mean()) if len(self.shaded) else 0.0


def _interpolate(grid, known, err_in, axis, rule="max"):
    """Along ``axis`` of the (R, R, C) ``grid``, the value at every odd index from the even ones
    at -3, -1, +1, +3 (MIDPOINT), and its estimated error: ERROR_OF_D4 x the largest fourth
    difference over the complete five-node windows of even indices around it (-5..+3, -3..+5),
    combined with the largest estimated error of the four values used (``err_in``): added under the
    ``"max"`` rule (the estimate if the two errors add up; not a bound: each is a remainder's leading
    term, CONV-BOXRULE), in quadrature under ``"rms"`` (the two errors come from
    different levels' remainders); inf where the stencil or both windows are incomplete (``known``
    False)."""
    g = np.moveaxis(grid, axis, 0)
    k = np.moveaxis(known, axis, 0)
    e_in = np.moveaxis(err_in, axis, 0)
    n = g.shape[0]
    val = np.zeros_like(g)
    err = np.full(k.shape, np.inf)
    for i in range(1, n, 2):
        taps = [i - 3, i - 1, i + 1, i + 3]
        if taps[0] < 0 or taps[-1] >= n:
            continue
        ok = k[taps].all(axis=0)
        val[i] = sum(w * g[t] for w, t in zip(MIDPOINT, taps))
        d4 = np.full(ok.shape, -1.0)
        for lo in (i - 5, i - 3):
            win = list(range(lo, lo + 9, 2))
            if win[0] < 0 or win[-1] >= n:
                continue
            w_ok = k[win].all(axis=0)
            d = np.abs(g[win[0]] - 4 * g[win[1]] + 6 * g[win[2]] - 4 * g[win[3]] + g[win[4]]).max(axis=-1)
            d4 = np.where(w_ok, np.maximum(d4, d), d4)
        ok &= d4 >= 0
        own, inherited = ERROR_OF_D4 * d4, e_in[taps].max(axis=0)
        err[i] = np.where(ok, own + inherited if rule == "max" else np.hypot(own, inherited), np.inf)
    return np.moveaxis(val, 0, axis), np.moveaxis(err, 0, axis)


def sparse_film(shade, res: int, pixels: np.ndarray, threshold: float, levels: int = 1,
                rule: str = "max", cap: float = CAP) -> SparseFilm:
    """The image at the centres of ``pixels`` (flat, increasing, on a ``res`` x ``res`` film),
    shading only where interpolation would miss by more than ``threshold`` (relative, below).

    ``shade(idx)`` returns the values (len(idx), C) at ``pixels[idx]``. With ``levels = 1`` the
    pixels of even row and even column are shaded; each pixel of even row and odd column is
    interpolated along its row from the four nearest of them (MIDPOINT), each pixel of odd row along
    its column from the even rows (complete by then), and the error of each interpolated value is
    estimated from the fourth differences of the values it came from (ERROR_OF_D4). The interpolation
    is exact for cubics along each axis, so where the image is smooth its error is O(h^4) and the
    estimate is that error's leading term (CONV-BOXRULE). A pixel whose stencil leaves ``pixels`` is
    shaded, and so is each pixel the ``rule`` flags, each pass's before the next pass uses them; the
    limit is ``threshold`` x the RMS of the first shaded samples (over every channel):

    * ``"max"``: every interpolated value whose estimate exceeds the limit (a limit on each pixel's
      estimated error, not a bound on its error);
    * ``"rms"``: every one above ``cap`` x the limit, then the largest estimates of the pass until the
      RMS of those kept, over the pass's pixels, is at most the limit; so the RMS of the estimates over
      the film is at most the limit (the target is a relative RMS error, and a per-pixel limit spends
      it on the few worst pixels: CONV-SPARSE).

    With ``levels = L > 1`` the even-even pixels are themselves a film of half the resolution,
    filled the same way with ``L - 1`` levels: the pixels of every 2^(L-1)-th row and column are
    shaded first (the first call of ``shade``), interpolated level by level, and each level's
    estimates are carried into the next (added under ``"max"``, in quadrature under ``"rms"``). The
    threshold is split evenly over the levels: the k coarsest levels' passes are held to k / L of it
    under ``"max"`` and to sqrt(k / L) under ``"rms"`` (1 / L of its square each), so the chain's
    combined estimate meets it at the finest level. A
    smooth image then costs 4^-L of its pixels plus the flagged ones. A feature narrower than the
    coarsest sample pitch (2^L pixels) can fall between its samples unseen: the film must resolve the
    image at that pitch."""
    pixels = np.asarray(pixels, dtype=np.int64)
    if len(pixels) and (pixels.min() < 0 or pixels.max() >= res * res or np.any(np.diff(pixels) <= 0)):
        raise DomegaError("sparse_film: pixels must be increasing flat indices into the res x res film")
    if int(levels) != levels or levels < 1:
        raise DomegaError(f"sparse_film: levels must be an integer >= 1, got {levels!r}")
    counts = []

    def counted(idx):
        counts.append(len(idx))
        return np.asarray(shade(idx), dtype=np.float64).reshape(len(idx), -1)
    if rule not in ("max", "rms"):
        raise DomegaError(f"sparse_film: rule must be 'max' or 'rms', got {rule!r}")
    values, done, est, _ = _fill(counted, int(res), pixels, int(levels), float(threshold), rule, float(cap))
    return SparseFilm(values, done, est, tuple(counts))


def _flag(err, limit, rule, cap):
    """Which of one pass's interpolated values (estimates ``err``) are shaded instead: under ``"max"``
    those above ``limit``; under ``"rms"`` those above ``cap x limit``, then the largest of the rest
    until the RMS of the estimates kept, over the pass's pixels, is at most ``limit``. A non-finite
    estimate (an incomplete stencil) is shaded under either."""
    bad = ~(err <= (limit if rule == "max" else cap * limit))
    if rule == "rms" and len(err):
        order = np.argsort(np.where(bad, np.inf, err), kind="stable")[::-1]  # largest first
        e2 = np.where(bad, 0.0, err)[order] ** 2
        tail = np.cumsum(e2[::-1])[::-1]  # the squared estimates kept if the first j are shaded: tail[j]
        budget = limit * limit * len(err)
        j = int(np.argmax(np.append(tail, 0.0) <= budget))  # the fewest shaded
        bad[order[:j]] = True
    return bad


def _fill(shade, res, pixels, levels, threshold, rule, cap):
    """:func:`sparse_film` on one level: (values, shaded, estimate, the absolute limit)."""
    m = len(pixels)
    row, col = np.divmod(pixels, res)
    first = np.flatnonzero((row % 2 == 0) & (col % 2 == 0))
    if levels == 1:
        v0 = shade(first)
        d0, e0 = np.ones(len(first), dtype=bool), np.zeros(len(first))
        limit = threshold * (float(np.sqrt(np.mean(np.square(v0)))) if v0.size else 0.0)
    else:  # the even-even pixels as a film of half the resolution, filled with one level fewer
        half = (res + 1) // 2
        # the budget split evenly over the levels: the coarser ones get (L - 1) / L of it (of its square
        # under "rms", where the levels' errors add in quadrature), this level's own pass the rest
        split = (levels - 1) / levels if rule == "max" else math.sqrt((levels - 1) / levels)
        v0, d0, e0, limit = _fill(lambda idx: shade(first[idx]), half, (row[first] // 2) * half + col[first] // 2,
                                  levels - 1, threshold * split, rule, cap)
        limit /= split
    grid = np.zeros((res, res, v0.shape[1] if v0.ndim == 2 else 1))
    known = np.zeros((res, res), dtype=bool)
    est = np.zeros((res, res))
    done = np.zeros(m, dtype=bool)
    grid[row[first], col[first]] = v0
    known[row[first], col[first]] = True
    est[row[first], col[first]] = e0
    done[first] = d0
    for axis, rows in ((1, row % 2 == 0), (0, row % 2 == 1)):
        val, err = _interpolate(grid, known, est, axis, rule)
        todo = np.flatnonzero(rows & ~known[row, col])
        r, q = row[todo], col[todo]
        bad = _flag(err[r, q], limit, rule, cap)
        idx = todo[bad]
        if len(idx):
            grid[row[idx], col[idx]] = shade(idx)
            done[idx] = True
        keep = todo[~bad]
        grid[row[keep], col[keep]] = val[row[keep], col[keep]]
        est[row[keep], col[keep]] = err[row[keep], col[keep]]
        known[r, q] = True
    return grid[row, col], done, est[row, col], limit


@dataclass(frozen=True, eq=False)
class TargetCut:
    """:func:`cut_to_target`'s answer: the cut of every point at the accepted ``tol`` (``estimate``,
    a :class:`~domega.estimator.cut.CutEstimate`), and per round (tol, estimated relative RMS error,
    accepted?) in ``rounds``; ``pilot`` points per round; ``seconds`` of wall time, every round and
    its pilot included."""

    estimate: object
    tol: float
    error: float
    rounds: tuple
    pilot: int
    seconds: float

    @property
    def radiance(self) -> np.ndarray:
        return self.estimate.radiance


def bound_pilot(bound: np.ndarray, n: int = PILOT) -> tuple[np.ndarray, np.ndarray]:
    """The pilot's points (indices, increasing, repeats allowed) and their probabilities q: n points
    by systematic sampling with probability proportional to the squared bound (summed over channels),
    the i-th at the (i + 1/2)/n quantile of its distribution. Points of bound 0 are never drawn
    (their error is 0: the bound holds). Empty where every bound is 0."""
    b2 = np.square(np.asarray(bound, dtype=np.float64)).sum(axis=1)
    total = b2.sum()
    if not total > 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    q = b2 / total
    cdf = np.cumsum(q)
    idx = np.searchsorted(cdf, (np.arange(n) + 0.5) / n * cdf[-1], side="right")
    idx = np.minimum(idx, len(q) - 1)
    return idx, q[idx]


def pilot_error(estimate: np.ndarray, bound: np.ndarray, exact_at, n: int = PILOT) -> tuple[float, int]:
    """The estimated relative RMS error of ``estimate`` (P, 3) and the pilot's size.

    ``exact_at(idx)`` returns the exact values (len(idx), 3) at those points. The sum of squared
    errors is estimated as mean_i(e_i^2 / q_i) over :func:`bound_pilot`'s points (importance
    sampling by the squared bound: unbiased, and exact where the error is a fixed fraction of the
    bound), over the squared norm of ``estimate``."""
    idx, q = bound_pilot(bound, n)
    if len(idx) == 0:
        return 0.0, 0
    uniq, inv = np.unique(idx, return_inverse=True)
    e2 = np.square(estimate[uniq] - exact_at(uniq)).sum(axis=1)[inv]
    scale = float(np.square(estimate).sum())
    return (float(np.sqrt(np.mean(e2 / q) / scale)) if scale > 0 else 0.0), len(uniq)


def cut_to_target(quad, brdf, points: ShadingPoints, target: float, tree=None, start: float = START,
                  safety: float = SAFETY, rounds: int = ROUNDS, n: int = PILOT,
                  precision: str = "float64") -> TargetCut:
    """The cut of every point at a tolerance whose error is estimated to be at most ``safety`` x
    ``target`` (relative RMS over the three channels, against the exact reference).

    Round one runs the cut at ``tol = start x target`` (capped at 1). Its per-point bounds place a
    pilot of ``n`` points (:func:`pilot_error`, the exact reference at those points alone); if the
    estimated error is at most ``safety x target`` the round is accepted, else the tolerance is
    scaled by ``0.9 safety target / error`` (at least a quarter, at most a half: the error falls
    about like the tolerance) and the cut runs again. After ``rounds`` rounds without acceptance
    the exact reference is returned (tol 0). ``quad``: what the reference sums; ``tree``: the cut's
    source (default ``quad``); ``precision``: the reference's, for the pilot and the fallback
    (float32 is within about 3e-6 of float64, far under any target this serves)."""
    if not (np.isfinite(target) and target > 0):
        raise DomegaError(f"cut_to_target: the target must be a finite relative error > 0, got {target!r}")
    t0 = time.perf_counter()
    source = quad if tree is None else tree

    def exact_at(idx):
        return reference(quad, brdf, ShadingPoints(points.normals[idx], points.view[idx]), progress=False,
                         precision=precision).radiance

    tol = min(1.0, start * target)
    done = []
    pilot = 0
    for _ in range(int(rounds)):
        est = cut(source, brdf, points, tol=tol)
        err, pilot = pilot_error(est.radiance, est.bound, exact_at, n)
        ok = err <= safety * target
        done.append((tol, err, ok))
        if ok:
            return TargetCut(est, tol, err, tuple(done), pilot, time.perf_counter() - t0)
        tol *= min(0.5, max(0.25, 0.9 * safety * target / err))
    est = reference(quad, brdf, points, progress=False, precision=precision)
    done.append((0.0, 0.0, True))
    return TargetCut(est, 0.0, 0.0, tuple(done), pilot, time.perf_counter() - t0)


#: the most the cut's tolerance is loosened beyond the sparse film's first level (the error grows about
#: like the tolerance: tol 0.03 -> 0.3 multiplies it by 8.9-11.7 on city, 256^2)
LOOSEN = 4.0


@dataclass(frozen=True, eq=False)
class CutFilm:
    """:func:`cut_film`'s answer: the film (a :class:`SparseFilm`), the tolerance of its first level
    (``tol``, 0: the reference) and of the later ones (``later``), the rounds of its first level's
    :func:`cut_to_target` (``rounds``), the pilot's estimate over every shaded point where the later
    levels were loosened (``check``, NaN where not; if it failed, the film was redone unloosened:
    ``redone``), and the wall ``seconds`` of it all."""

    film: SparseFilm
    tol: float
    later: float
    rounds: tuple
    check: float
    redone: bool
    seconds: float


def cut_film(quad, brdf, points: ShadingPoints, res: int, pixels: np.ndarray, target: float, tree=None,
             threshold: float | None = None, levels: int = 2, rule: str = "rms", safety: float = SAFETY,
             loosen: float = LOOSEN, precision: str = "float32") -> CutFilm:
    """The sparse film of ``points`` (one per pixel of ``pixels``, :func:`sparse_film`) shaded by the
    cut at tolerances chosen for ``target`` without the truth.

    The first call (the coarsest level's samples) runs :func:`cut_to_target`. Where its pilot finds
    the error e far under the target in its first round, the later levels (the flagged pixels) run
    the cut at ``tol x min(loosen, 0.9 safety target / e)`` (when that factor is at least 1.5), and the pilot
    (:func:`pilot_error`, the squared-bound sample of PILOT points) is then run again over every
    shaded point, each with its own bound; if it estimates more than ``safety x target`` the film is
    made again with the first level's tolerance throughout. ``threshold``: the film's (default
    ``safety x target``: the interpolation's estimated RMS, under the ``"rms"`` rule, adds in
    quadrature to the cut's, so the two stay within 0.99 x the target). The pilots' reference is in
    ``precision``."""
    if not (np.isfinite(target) and target > 0):
        raise DomegaError(f"cut_film: the target must be a finite relative error > 0, got {target!r}")
    t0 = time.perf_counter()
    source = quad if tree is None else tree
    pixels = np.asarray(pixels, dtype=np.int64)
    if len(pixels) != points.size:
        raise DomegaError(f"cut_film: one point per pixel: {points.size} points for {len(pixels)} pixels")
    thr = safety * target if threshold is None else float(threshold)

    def at(idx):
        return ShadingPoints(points.normals[idx], points.view[idx])

    def film(factor):
        state = {}
        rad = np.zeros((points.size, 3))
        bound = np.zeros((points.size, 3))

        def shade(idx):
            if not state:  # the coarsest samples: the cut at the target, its tolerance from its pilot
                tc = cut_to_target(quad, brdf, at(idx), target, tree=tree, safety=safety, precision=precision)
                state["tol"], state["rounds"] = tc.tol, tc.rounds
                f = min(loosen, 0.9 * safety * target / tc.error) if tc.tol > 0 and tc.error > 0 else 1.0
                if len(tc.rounds) > 1:  # a round was rejected: the error grows faster than the tolerance there
                    f = 1.0
                state["later"] = min(1.0, tc.tol * f) if factor and f >= 1.5 else tc.tol
                est = tc.estimate
            elif state["later"] == 0:
                est = reference(quad, brdf, at(idx), progress=False, precision=precision)
            else:
                est = cut(source, brdf, at(idx), tol=state["later"])
            rad[idx] = est.radiance
            if hasattr(est, "bound"):
                bound[idx] = est.bound
            return est.radiance
        sf = sparse_film(shade, res, pixels, thr, levels=levels, rule=rule)
        return sf, state, rad, bound

    sf, state, rad, bound = film(True)
    check, redone = math.nan, False
    if state and state["later"] != state["tol"]:
        done = np.flatnonzero(sf.shaded)
        check, _ = pilot_error(rad[done], bound[done], lambda i: reference(
            quad, brdf, at(done[i]), progress=False, precision=precision).radiance)
        if check > safety * target:
            sf, state, rad, bound = film(False)
            redone = True
    return CutFilm(sf, state.get("tol", 0.0), state.get("later", 0.0), state.get("rounds", ()), check, redone,
                   time.perf_counter() - t0)
