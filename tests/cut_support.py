"""Set-ups shared by the cut's test files (test_cut, test_cut_block, test_cut_grid): the small maps
of three partitions with very bright (and negative) cells, the shading points, the slack of the
bound and its two checks. (Not a test file: pytest collects nothing here.)"""

from __future__ import annotations

import numpy as np

from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap
from domega.shading import ShadingPoints, orthographic_sphere, perspective_sphere
from domega.sphere import Cubemap, HEALPix, LatLong

#: the reference kernel reassociates its float64 sum (fastmath) and the enclosures are float64:
#: a relative slack of 1e-9 covers the rounding of sums of <= 512 terms by five orders of magnitude
SLACK = 1e-9


def lamp_env(part, seed: int, signed: bool = False) -> EnvironmentMap:
    """A coloured log-normal map with three very bright cells; ``signed`` adds negative cells."""
    rng = np.random.default_rng(seed)
    radiance = np.exp(rng.normal(0.0, 1.0, (part.size, 3)))
    radiance[rng.choice(part.size, 3, replace=False)] *= 500.0
    if signed:  # the ringing a lossy codec leaves next to bright sources (negative='keep')
        radiance[rng.choice(part.size, part.size // 10, replace=False)] *= -0.5
    return EnvironmentMap(part, radiance)


def shading_points(seed: int = 7) -> ShadingPoints:
    """An orthographic and a perspective sphere (w_o = +Z, w_o varying) and random pairs (some
    with w_o below the horizon)."""
    a, b = orthographic_sphere(8), perspective_sphere(8)
    rng = np.random.default_rng(seed)
    n, v = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    return ShadingPoints(np.concatenate([a.normals, b.normals, n]), np.concatenate([a.view, b.view, v]))


POINTS = shading_points()
MAPS = {
    "latlong": lambda: lamp_env(LatLong(32, 16), 1),
    "cubemap-signed": lambda: lamp_env(Cubemap(6), 2, signed=True),
    "healpix": lambda: lamp_env(HEALPix(4), 3),
}


def luminance(x: np.ndarray) -> np.ndarray:
    return x @ LUMINANCE_WEIGHTS


def assert_within_bound(est, ref: np.ndarray, label: str) -> None:
    """|cut - reference| <= bound at every shading point and channel, up to SLACK."""
    err = np.abs(est.radiance - ref)
    bad = err > est.bound + SLACK * (np.abs(ref) + est.bound) + 1e-300
    assert not bad.any(), (f"{label}: bound broken at {np.argwhere(bad)[:5].tolist()}, "
                           f"err {err[bad][:5]}, bound {est.bound[bad][:5]}")
    assert np.all(est.evaluated <= est.budget)


def assert_bound_within_tol(est, tol: float, stopped: np.ndarray) -> None:
    """Where the cut stopped on its tolerance, its bound is within ``tol`` of the estimate
    (luminance): the bound is small, not just true."""
    lum_b = luminance(est.bound)[stopped]
    assert np.all(lum_b <= tol * np.abs(luminance(est.radiance))[stopped] * (1 + SLACK) + 1e-300)
