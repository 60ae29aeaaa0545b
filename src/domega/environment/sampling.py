"""Sampling directions from an environment map: a cell by its probability, then uniform inside it.

The map strategy of :mod:`domega.estimator.mis` (docs/conventions.md, CONV-MAPSAMPLING): a cell
k with probability p_k, then a direction uniform in solid angle inside the cell
(``Partition.sample_in_cells``), so the density per steradian is pdf_sa(w) = p_k / Delta omega_k
(the Delta omega Jacobian, seed Eq. 6). p_k is proportional to the luminance of
R^Delta_k = R_k Delta omega_k (seed Eq. 12), negative cells clamped to 0; with MIS compensation
(Karlik et al. 2019) the solid-angle mean of the luminance radiance is subtracted first.

References: Ben-Artzi 2005 (the seed), Eqs. 6, 12; O. Karlik, M. Sik, P. Vevoda, T. Skrivan and
J. Krivanek 2019, "MIS Compensation: Optimizing Sampling Techniques in Multiple Importance
Sampling", ACM TOG 38(6), doi:10.1145/3355089.3356565.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .envmap import EnvironmentMap


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def cell_probabilities(env: EnvironmentMap, compensation: bool = False) -> np.ndarray:
    """p_k (K,) of the map strategy, summing to 1 (CONV-MAPSAMPLING)."""
    solid = env.partition.solid_angles
    lum = np.maximum(0.0, env.luminance)  # negative cells: no samples, the BRDF strategy covers them
    if compensation:
        mean = float(lum @ solid) / (4.0 * np.pi)  # solid-angle mean of the luminance radiance
        w = np.maximum(0.0, lum - mean) * solid  # Karlik et al. 2019: flatten by the mean
    else:
        w = lum * solid  # luminance of R^Delta (seed Eq. 12)
    total = w.sum()
    if not total > 0.0:
        w, total = solid, solid.sum()  # nothing above zero: uniform in solid angle
    return w / total


@dataclass(frozen=True, eq=False)
class MapSampler:
    """Piecewise-constant sampling of a map: a cell by p_k, then uniform within it."""

    env: EnvironmentMap
    cell_pdf: np.ndarray  # p_k (K,)
    cdf: np.ndarray  # cumulative p_k (K,), last entry 1
    compensated: bool

    @classmethod
    def build(cls, env: EnvironmentMap, compensation: bool = False) -> "MapSampler":
        p = cell_probabilities(env, compensation)
        cdf = np.cumsum(p)
        cdf /= cdf[-1]
        return cls(env, _frozen(p), _frozen(cdf), bool(compensation))

    def __post_init__(self):
        object.__setattr__(self, "_pdf_per_sr", _frozen(self.cell_pdf / self.env.partition.solid_angles))

    def sample_cells(self, u: np.ndarray) -> np.ndarray:
        """Cells drawn by inverting the CDF at uniforms u."""
        k = np.searchsorted(self.cdf, u, side="right")
        return np.minimum(k, self.cdf.size - 1)

    def sample(self, rng: np.random.Generator, shape) -> np.ndarray:
        """World directions (*shape, 3) with density ``pdf_sa``.

        Draws ``shape`` uniforms for the cells, then what ``Partition.sample_in_cells`` draws.
        """
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        cells = self.sample_cells(rng.random(shape))
        d = self.env.partition.sample_in_cells(cells, rng)
        return d @ self.env.to_world.T

    def pdf_sa_cells(self, cells: np.ndarray) -> np.ndarray:
        """Density per steradian p_k / Delta omega_k inside cells k."""
        return self._pdf_per_sr[cells]

    def pdf_sa(self, world_directions: np.ndarray) -> np.ndarray:
        """Density per steradian of ``sample`` at world directions."""
        return self.pdf_sa_cells(self.env.locate(world_directions))


__all__ = ["MapSampler", "cell_probabilities"]
