"""Two readings of the pixels of a map, each turned into a quadrature (directions, R^Delta).

* ``box``: radiance is constant over each cell, the seed's omega_k (Ben-Artzi 2005, Eq. 7).
  One point per cell at its centre, weighted by its exact solid angle, or, with
  ``subdivisions = s``, s^2 points per cell at the centres of its exact sub-cells.
* ``bilinear``: Mitsuba 3's ``envmap`` model (``src/emitters/envmap.cpp``): pixel (i, j) is a node
  at u_i = (i + 1/2)/W and theta_j = j pi / (H - 1); radiance is bilinear in (u, theta) between
  nodes and periodic in u. Each node patch is split into s x s sub-cells (s even, so sub-cell
  edges fall on node lines) and every sub-cell receives the exact integral of the bilinear
  radiance over it (docs/conventions.md, label CONV-BILINEAR):

      int L sin(theta) dtheta dphi = dphi [w0 L(theta_j) + w1 L(theta_j+1)],
      w1 = (S1 - theta_j S0) / dtheta_node,  w0 = S0 - w1,
      S0 = cos a - cos b,  S1 = [sin t - t cos t]_a^b,

  using that the u-average of a function linear in u is its value at the sub-cell's centre.
  So sum R^Delta equals the power of Mitsuba's model to rounding.

A deterministic sum only matches Mitsuba when it reads the map as Mitsuba does; every result
names its reading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DomegaError
from ..sphere import LatLong, direction_from_angles
from .envmap import EnvironmentMap

MODELS = ("box", "bilinear")


@dataclass(frozen=True, eq=False)
class Quadrature:
    """Points on the sphere with the irradiance R^Delta they carry (world frame)."""

    directions: np.ndarray  # (M, 3) unit, world frame
    irradiance: np.ndarray  # (M, 3) W m^-2, R^Delta per point
    model: str
    source: str

    @property
    def size(self) -> int:
        return len(self.directions)

    @property
    def power(self) -> np.ndarray:
        return self.irradiance.sum(axis=0)


def quadrature(env: EnvironmentMap, model: str = "box", subdivisions: int | None = None) -> Quadrature:
    """The quadrature of ``env`` under reading ``model`` ('box' or 'bilinear')."""
    from ..limits import check_subdivisions

    subdivisions = check_subdivisions(subdivisions, env.partition.size)
    if model == "box":
        s = 1 if subdivisions is None else int(subdivisions)
        return _box(env, s)
    if model == "bilinear":
        s = 2 if subdivisions is None else int(subdivisions)
        return _bilinear(env, s)
    raise DomegaError(f"unknown reading --model {model!r}; use one of {', '.join(MODELS)}")


def _box(env: EnvironmentMap, s: int) -> Quadrature:
    if s < 1:
        raise DomegaError(f"subdivisions must be >= 1, got {s}")
    p = env.partition
    if s == 1:
        d, e = env.directions, env.irradiance
    else:
        s = p.valid_factor(s)
        fine = p.refined(s)
        cells = np.arange(fine.size)
        parent = p.coarse_index(cells, s)
        d = fine.directions_of(cells) @ env.to_world.T
        e = env.radiance[parent] * fine.solid_angles_of(cells)[:, None]  # seed Eq. 12 on sub-cells
    return Quadrature(np.ascontiguousarray(d), np.ascontiguousarray(e), "box", p.spec)


def _bilinear(env: EnvironmentMap, s: int) -> Quadrature:
    p = env.partition
    if not isinstance(p, LatLong):
        raise DomegaError(f"the bilinear reading is Mitsuba's lat-long model; {p.spec} has none, use --model box")
    if s < 2 or s % 2:
        raise DomegaError(f"bilinear subdivisions must be even and >= 2, got {s}")
    w, h = p.width, p.height
    if h < 2:
        raise DomegaError("the bilinear reading needs a map at least 2 pixels high")
    img = env.image  # (H, W, 3)

    # Rows: node interval j = b // s, sub-row edges [ta, tb].
    dt_node = np.pi / (h - 1)
    b = np.arange(s * (h - 1))
    j = b // s
    ta = j * dt_node + (b % s) * (dt_node / s)
    tb = ta + dt_node / s
    s0 = 2.0 * np.sin(0.5 * (ta + tb)) * np.sin(0.5 * (tb - ta))  # cos ta - cos tb
    s1 = (np.sin(tb) - np.sin(ta)) - (tb * np.cos(tb) - ta * np.cos(ta))
    w1 = (s1 - j * dt_node * s0) / dt_node
    w0 = s0 - w1

    # Columns: sub-cell centres and their linear interpolation between nodes (periodic).
    a = np.arange(s * w)
    u_mid = (a + 0.5) / (s * w)
    t = u_mid * w - 0.5
    i0 = np.floor(t).astype(np.int64)
    fu = t - i0
    i0 %= w
    i1 = (i0 + 1) % w
    row_interp = img[:, i0, :] * (1.0 - fu)[None, :, None] + img[:, i1, :] * fu[None, :, None]  # (H, sW, 3)

    dphi = 2.0 * np.pi / (s * w)
    e = dphi * (w0[:, None, None] * row_interp[j] + w1[:, None, None] * row_interp[j + 1])  # CONV-BILINEAR
    theta_mid = 0.5 * (ta + tb)
    d = direction_from_angles(theta_mid[:, None], (2.0 * np.pi * u_mid)[None, :])
    d = d.reshape(-1, 3) @ env.to_world.T
    return Quadrature(np.ascontiguousarray(d), np.ascontiguousarray(e.reshape(-1, 3)), "bilinear", p.spec)
