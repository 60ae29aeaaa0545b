"""Selection matrices S (K x L) and their pseudo-inverses (seed Sec. 3, Eqs. 13-20).

The reduced sum of seed Eq. 13 is  R^Delta S S^+ F_r^T = (R^Delta S)(F_r S^{+T})^T.

* Dirac (seed Eq. 14): column l has a single 1 at the cell k(l) holding the point sample; its
  pseudo-inverse is the transpose (Sec. 3.1) and S S^T is I_K with the unselected diagonal
  entries zeroed: that energy is ignored. Importance-sampled Dirac sets scale column l by a
  weight w_l (the Monte Carlo weight), S = S_delta diag(w).
* Box (seed Eq. 17): row k has a single 1 in the column of the region that contains cell k.
  Three pseudo-inverses, all with S^+ S = I_L, differ in how they filter the BRDF over a
  region: ``count`` (the Moore-Penrose pseudo-inverse (S^T S)^-1 S^T, the seed's S_box^+: the
  plain average over the region's cells), ``solid_angle`` (weights Delta omega_k / Omega_l) and
  ``lighting`` (weights R^Delta_k / sum over the region, luminance).
* The common flawed form (seed Eq. 18) uses S_delta^T, a representative cell per region, in
  place of S_box^+; S_box S_delta^T is the identity with rows moved off the diagonal (Eq. 20).

Diagnostics compare P = S S^+ with I_K, weighted by the lighting: the fraction of R^Delta power
on zeroed diagonal entries, the diagonal deficit sum_k R^Delta_k (1 - P_kk), the off-diagonal
mass sum_{k != k'} R^Delta_k P_kk', and the energy kept R^Delta P 1 / R^Delta 1.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

if TYPE_CHECKING:  # annotations only: SciPy is imported when a matrix is first built
    import scipy.sparse as sp


def _sparse():
    """scipy.sparse, imported on use (the CLI's help reads this package and should not pay for it)."""
    import scipy.sparse

    return scipy.sparse


PSEUDO_INVERSES = ("count", "solid_angle", "lighting")


class Selection(abc.ABC):
    """A selection of L lights from K cells: ``DiracSelection`` or ``BoxSelection``.

    ``kind`` ('dirac' or 'box', a class attribute) is what lights.json and reports record.
    The attributes a kind does not have (``labels`` of a Dirac selection, ``cells`` of a box
    one) read None.
    """

    kind: ClassVar[str]
    size: int  # K
    count: int  # L
    cells = None
    weights = None
    labels = None
    representative = None

    # ---- the matrices ---------------------------------------------------------------------

    @property
    @abc.abstractmethod
    def matrix(self) -> sp.csr_matrix:
        """S as a sparse K x L matrix."""

    @abc.abstractmethod
    def delta(self) -> sp.csr_matrix:
        """S_delta (K x L): a 1 at each light's sampled or representative cell."""

    def _delta_at(self, cells: np.ndarray) -> sp.csr_matrix:
        return _sparse().csr_matrix((np.ones(self.count), (cells, np.arange(self.count))), shape=(self.size, self.count))

    @abc.abstractmethod
    def pinv(self, kind: str = "count", solid_angles=None, irradiance_lum=None) -> sp.csr_matrix:
        """S^+ as a sparse L x K matrix."""

    def projector(self, pinv: str | None = "count", solid_angles=None, irradiance_lum=None) -> sp.csr_matrix:
        """P = S S^+ (K x K, sparse); ``pinv=None`` for a box selection gives S_box S_delta^T (Eq. 18).

        P has sum_l n_l^2 entries for a box selection: use it on small maps; the diagnostics
        below never form it.
        """
        return (self.matrix @ self.pinv(pinv or "count", solid_angles, irradiance_lum)).tocsr()

    # ---- what is lost ---------------------------------------------------------------------

    @abc.abstractmethod
    def projector_diagonal_and_rows(self, pinv: str | None = "count", solid_angles=None,
                                    irradiance_lum=None) -> tuple[np.ndarray, np.ndarray]:
        """(diag(P), row sums of P) for P = S S^+ without forming P (O(K) memory)."""

    def _pinv_label(self, pinv: str | None):
        """How ``diagnostics`` names the pseudo-inverse."""
        return pinv

    def diagnostics(self, irradiance_lum: np.ndarray, solid_angles: np.ndarray, pinv: str | None = "count") -> dict:
        """Lighting-weighted deviation of S S^+ from I_K (see module docstring)."""
        e = np.asarray(irradiance_lum, dtype=np.float64)
        total = e.sum()
        diag, row_sum = self.projector_diagonal_and_rows(pinv, solid_angles, e)
        zero = diag == 0.0
        return {
            "kind": self.kind,
            "pinv": self._pinv_label(pinv),
            "diagonal_zeros": int(zero.sum()),
            "diagonal_zero_fraction": float(zero.mean()),
            "power_on_zero_diagonal": float(e[zero].sum() / total) if total else 0.0,
            "diagonal_deficit": float((e * (1.0 - diag)).sum() / total) if total else 0.0,
            "off_diagonal_mass": float((e * (row_sum - diag)).sum() / total) if total else 0.0,
            "energy_kept": float((e * row_sum).sum() / total) if total else 1.0,
        }

    def diagonal(self, pinv: str | None = "count", solid_angles=None, irradiance_lum=None) -> np.ndarray:
        """diag(S S^+) per cell, for a picture on the sphere."""
        return self.projector_diagonal_and_rows(pinv, solid_angles, irradiance_lum)[0]


@dataclass(frozen=True, eq=False)
class DiracSelection(Selection):
    """Dirac lights (seed Eq. 14): ``cells[l]`` is the sampled cell of light l, ``weights[l]`` its
    column weight (None: all 1)."""

    kind: ClassVar[str] = "dirac"
    size: int  # K
    count: int  # L
    cells: np.ndarray
    weights: np.ndarray | None = None

    def _column_weights(self) -> np.ndarray:
        return np.ones(self.count) if self.weights is None else self.weights

    @property
    def matrix(self) -> sp.csr_matrix:
        w = self._column_weights()
        return _sparse().csr_matrix((w, (self.cells, np.arange(self.count))), shape=(self.size, self.count))  # seed Eq. 14

    def delta(self) -> sp.csr_matrix:
        return self._delta_at(self.cells)

    def pinv(self, kind: str = "count", solid_angles=None, irradiance_lum=None) -> sp.csr_matrix:
        """S^+ = S_delta^T, the transpose (seed Sec. 3.1), whatever ``kind``."""
        return _sparse().csr_matrix((np.ones(self.count), (np.arange(self.count), self.cells)), shape=(self.count, self.size))

    def projector_diagonal_and_rows(self, pinv: str | None = "count", solid_angles=None,
                                    irradiance_lum=None) -> tuple[np.ndarray, np.ndarray]:
        """Closed form: P = S diag(w) S_delta^T, so diag_k = row_k = sum of w over the lights at cell k."""
        d = np.bincount(self.cells, weights=self._column_weights(), minlength=self.size)
        return d, d

    def _pinv_label(self, pinv: str | None):
        return "transpose"


@dataclass(frozen=True, eq=False)
class BoxSelection(Selection):
    """Box lights (seed Eq. 17): ``labels[k]`` is the region of cell k, and ``representative[l]``
    the cell whose direction the flawed Eq. 18 evaluates."""

    kind: ClassVar[str] = "box"
    size: int  # K
    count: int  # L
    labels: np.ndarray
    representative: np.ndarray | None = None

    @property
    def matrix(self) -> sp.csr_matrix:
        return _sparse().csr_matrix((np.ones(self.size), (np.arange(self.size), self.labels)), shape=(self.size, self.count))  # seed Eq. 17

    def delta(self) -> sp.csr_matrix:
        return self._delta_at(self.representative)

    def member_weights(self, pinv: str, solid_angles: np.ndarray, irradiance_lum: np.ndarray) -> np.ndarray:
        """Per-cell weight of S^+ (row l of S^+ holds the weights of region l's cells)."""
        if pinv == "count":
            w = np.ones(self.size)
        elif pinv == "solid_angle":
            w = np.asarray(solid_angles, dtype=np.float64)
        elif pinv == "lighting":
            w = np.maximum(np.asarray(irradiance_lum, dtype=np.float64), 0.0)
        else:
            raise ValueError(f"unknown pseudo-inverse {pinv!r}; use one of {PSEUDO_INVERSES}")
        tot = np.bincount(self.labels, weights=w, minlength=self.count)
        n = np.bincount(self.labels, minlength=self.count)
        # A region with no lighting falls back to the plain average (any choice gives 0 there).
        out = np.where(tot[self.labels] > 0, w / np.where(tot > 0, tot, 1.0)[self.labels], 1.0 / n[self.labels])
        return out

    def pinv(self, kind: str = "count", solid_angles=None, irradiance_lum=None) -> sp.csr_matrix:
        w = self.member_weights(kind, solid_angles, irradiance_lum)
        return _sparse().csr_matrix((w, (self.labels, np.arange(self.size))), shape=(self.count, self.size))

    def projector(self, pinv: str | None = "count", solid_angles=None, irradiance_lum=None) -> sp.csr_matrix:
        if pinv is None:
            return (self.matrix @ self.delta().T).tocsr()  # seed Eq. 18 / 20
        return super().projector(pinv, solid_angles, irradiance_lum)

    def projector_diagonal_and_rows(self, pinv: str | None = "count", solid_angles=None,
                                    irradiance_lum=None) -> tuple[np.ndarray, np.ndarray]:
        """Closed forms: with filter weights w, P_kk' = w_k' for k, k' in one region, so diag_k = w_k
        and every row sums to 1. With S_delta^T (Eq. 18, ``pinv=None``): P_kk' = 1 iff k' is the
        representative of k's region, so diag_k = [k is a representative] and rows sum to 1.
        """
        if pinv is None:
            d = np.zeros(self.size)
            d[self.representative] = 1.0
            return d, np.ones(self.size)
        return self.member_weights(pinv, solid_angles, irradiance_lum), np.ones(self.size)
