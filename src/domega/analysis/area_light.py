"""The seed's Fig. 1: an area light split into equal areas is not split into equal solid angles.

A square light of side ``a`` and uniform radiance L faces a Lambertian point at distance h
(light plane parallel to the surface, centred above it). It is cut into n x n equal squares
(the N = n^2 "equally spaced point lights" of seed Sec. 3.1). The exact irradiance is compared
with two sums over the patches, each evaluating the cosine at the patch centre:

* solid-angle weights (seed Eq. 7): sum_i L cos(theta_i) Delta omega_i, with the exact solid
  angle of each patch, Delta omega = [atan2(x y, h sqrt(x^2 + y^2 + h^2))] over its corners;
* the 1/N constant: sum_i L cos(theta_i) Omega / N, every patch given the same share of the
  light's solid angle Omega (the "reciprocal of the number of samples").

Exact irradiance of a rectangle [0, X h] x [0, Y h] with a corner above the point
(the classic unit-square form factor, e.g. Howell's catalogue, C-11):

    E = (L / 2) [ X / sqrt(1 + X^2) atan(Y / sqrt(1 + X^2)) + Y / sqrt(1 + Y^2) atan(X / sqrt(1 + Y^2)) ],

and a centred square is four such rectangles.
"""

from __future__ import annotations

import numpy as np


def _corner_irradiance(x, y, h):
    X, Y = x / h, y / h
    return 0.5 * (X / np.sqrt(1 + X * X) * np.arctan(Y / np.sqrt(1 + X * X))
                  + Y / np.sqrt(1 + Y * Y) * np.arctan(X / np.sqrt(1 + Y * Y)))


def exact_irradiance(a: float, h: float, radiance: float = 1.0) -> float:
    """Irradiance from a centred square light of side a at height h (closed form)."""
    return float(4.0 * radiance * _corner_irradiance(a / 2, a / 2, h))


def _solid_angle(x0, x1, y0, y1, h):
    f = lambda x, y: np.arctan2(x * y, h * np.sqrt(x * x + y * y + h * h))  # noqa: E731
    return f(x1, y1) - f(x0, y1) - f(x1, y0) + f(x0, y0)


def patch_sums(a: float, h: float, n: int, radiance: float = 1.0) -> dict:
    """Exact, solid-angle-weighted and 1/N estimates for an n x n split of the light."""
    edges = np.linspace(-a / 2, a / 2, n + 1)
    x0, y0 = np.meshgrid(edges[:-1], edges[:-1])
    x1, y1 = np.meshgrid(edges[1:], edges[1:])
    xc, yc = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    cos = h / np.sqrt(xc * xc + yc * yc + h * h)  # cos(theta_i) at the patch centre
    dw = _solid_angle(x0, x1, y0, y1, h)  # exact Delta omega_i
    omega = float(dw.sum())
    exact = exact_irradiance(a, h, radiance)
    weighted = float((radiance * cos * dw).sum())  # seed Eq. 7
    constant = float((radiance * cos * omega / (n * n)).sum())  # 1/N: equal shares of Omega
    return {"a_over_h": a / h, "n": n, "solid_angle": omega, "exact": exact, "weighted": weighted,
            "one_over_n": constant, "weighted_error": weighted / exact - 1.0, "one_over_n_error": constant / exact - 1.0,
            "solid_angle_spread": float(dw.max() / dw.min())}


def sweep(ratios=(0.05, 0.1, 0.25, 0.5, 1, 2, 4, 8), counts=(2, 4, 8, 16)) -> list[dict]:
    """patch_sums over light sizes a/h (closer or larger) and splits n x n."""
    return [patch_sums(r, 1.0, n) for r in ratios for n in counts]
