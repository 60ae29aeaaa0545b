"""Named policies for pixels that are not valid radiance: negative values and NaN/Inf.

Real maps carry both: DWAB and other lossy codecs ring around bright sources and leave negative
pixels (down to -3394 in ``sky.exr``). A policy is chosen by name and every result reports what it
changed.

* negative: ``absorb`` (default; each negative value's energy is taken out of its nearest
  positive neighbours, see :mod:`.absorb`: nothing negative remains and sum R^Delta is unchanged
  per channel), ``clamp`` (negatives set to 0, one warning with the count and the power added),
  ``keep`` (signed values are kept: faithful for sums, unusable as a density), ``error``.
* non-finite: ``error`` (default; the message gives the count and the first pixel) or ``zero``.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
from numba import njit

from ..errors import DomegaError, DomegaWarning

NEGATIVE_POLICIES = ("absorb", "clamp", "keep", "error")
NONFINITE_POLICIES = ("error", "zero")


def apply_nonfinite(pixels: np.ndarray, policy: str, source: str) -> tuple[np.ndarray, dict]:
    """Check an image (H, W, C) for NaN/Inf; return it (zeroed where asked) and a report."""
    if policy not in NONFINITE_POLICIES:
        raise DomegaError(f"unknown --nonfinite policy {policy!r}; use one of {', '.join(NONFINITE_POLICIES)}")
    flat = pixels.reshape(-1, pixels.shape[-1]) if pixels.ndim >= 2 and pixels.flags.c_contiguous else None
    if flat is not None and flat.dtype in (np.float32, np.float64) and flat.size:
        count = int(_nonfinite_pixels(flat))  # one compiled pass, no (H, W, C) mask
    else:
        count = int((~np.isfinite(pixels).all(axis=-1)).sum())
    report = {"nonfinite_pixels": count, "nonfinite_policy": policy}
    if count == 0:
        return pixels, report
    bad = ~np.isfinite(pixels).all(axis=-1)  # only for a map that has them
    y, x = (int(v[0]) for v in np.nonzero(bad))
    if policy == "error":
        raise DomegaError(
            f"{source}: {count} pixel(s) are NaN or Inf, the first at x={x}, y={y}; "
            "fix the file or pass --nonfinite zero to set them to 0"
        )
    out = pixels.copy()
    out[bad] = 0.0
    return out, report


@njit(cache=True, nogil=True)
def _nonfinite_pixels(flat):
    """How many pixels (rows of ``flat``) have a NaN or Inf channel: x * 0 is NaN exactly when x is
    NaN or Inf (else +-0), and so is a sum of such products with one NaN term; one compare a pixel."""
    count = 0
    nc = flat.shape[1]
    for j in range(flat.shape[0]):
        z = flat[j, 0] * 0.0
        for c in range(1, nc):
            z += flat[j, c] * 0.0
        count += z != z
    return count


def percent_of_power(fraction: float | None, verb: str = "") -> str:
    """A ``negative_power_fraction`` in words: "1.2% of the map's power [verb]", or, when the
    signed total is not positive (None), that there is no such percentage."""
    if fraction is None:
        return f"no percentage of the map's power{' ' + verb if verb else ''}: its signed total is not positive"
    return f"{100 * fraction:.3g}% of the map's power{' ' + verb if verb else ''}"


def apply_negative(radiance: np.ndarray, solid_angles: np.ndarray, policy: str, source: str,
                   warn: bool = True, directions=None, grid: tuple[int, int] | None = None,
                   inplace: bool = False, partition=None, statistics=None) -> tuple[np.ndarray, dict]:
    """Apply a negative-value policy to per-cell radiance (K, 3); return it and a report.

    The report gives ``negative_pixels`` (cells with any channel < 0) and
    ``negative_power_fraction``: the luminance-weighted sum |R^Delta| of the negative values
    over the signed total, i.e. how much clamping raises the map's power; None when the signed
    total is not positive (e.g. an all-negative map), where no such fraction exists.

    ``directions`` (K, 3), or a function of cell indices returning theirs, and ``grid`` (W, H) when
    the cells are a lat-long grid, are what ``absorb`` needs (:func:`.absorb.absorb_radiance`).
    ``partition`` gives both (its ``directions_of`` and ``uv_grid``), computed only where needed.
    ``statistics``: :func:`negative_statistics` of ``radiance`` when the caller has them already.
    ``solid_angles`` may be None when ``partition`` is given (its own, formed only if ``absorb`` runs).
    ``inplace``: ``absorb`` and ``clamp`` may write into ``radiance`` (float64 or float32, owned by the
    caller; in float32 the values ``absorb`` changes are rounded to float32).
    """
    if policy not in NEGATIVE_POLICIES:
        raise DomegaError(f"unknown --negative policy {policy!r}; use one of {', '.join(NEGATIVE_POLICIES)}")
    stats = statistics if statistics is not None else negative_statistics(radiance, solid_angles, partition)
    cells, signed, removed, low = stats.cells, stats.signed, stats.removed, stats.low
    from .envmap import LUMINANCE_WEIGHTS

    total_lum = float(signed @ LUMINANCE_WEIGHTS)
    frac = float(removed @ LUMINANCE_WEIGHTS) / total_lum if total_lum > 0 else None
    report = {"negative_pixels": cells, "negative_policy": policy, "negative_power_fraction": frac if cells else 0.0}
    if cells == 0 or policy == "keep":
        return radiance, report
    if policy == "error":
        raise DomegaError(
            f"{source}: {cells} pixel(s) have negative values (min {low:.4g}); "
            "pass --negative absorb, clamp or keep to accept them"
        )
    if policy == "absorb":
        from .absorb import absorb_radiance

        if directions is None and partition is not None:
            directions, grid = partition_geometry(partition)
        if directions is None:
            raise ValueError("the absorb policy needs the cell directions")
        owned = inplace and radiance.dtype in (np.float64, np.float32) and radiance.flags.writeable
        if solid_angles is None:  # the partition's, formed only here (absorb reads them per cell)
            solid_angles = partition.solid_angles
        absorbed, stats = absorb_radiance(radiance, solid_angles, directions, source,
                                          out=radiance if owned else None, grid=grid,
                                          totals=signed if len(radiance) and radiance.ndim == 2 else None,
                                          negatives=stats.negatives)
        report.update(stats)
        if warn:
            warnings.warn(
                f"{source}: absorbed {cells} negative pixel(s) into their neighbours ({percent_of_power(frac, 'moved')}"
                f", at most {stats['absorb_max_angle_deg']:.3g} deg; total power unchanged)",
                DomegaWarning, stacklevel=3,
            )
        return absorbed, report
    if warn:
        warnings.warn(
            f"{source}: clamped {cells} negative pixel(s) to 0 ({percent_of_power(frac, 'added')})",
            DomegaWarning, stacklevel=3,
        )
    if inplace and radiance.dtype in (np.float64, np.float32) and radiance.flags.writeable:
        return np.maximum(radiance, radiance.dtype.type(0.0), out=radiance), report
    return np.maximum(radiance, 0.0), report


def known_power(stats, policy: str):
    """The map's power after ``policy`` when the statistics pass has summed it already (the bits of
    ``EnvironmentMap.power`` on the result): the map as it is when the policy left it so (no negative
    cell, or ``keep``), its clamped sum under ``clamp``; else None (``absorb`` changed cells)."""
    if stats is None or stats.power is None:
        return None
    if stats.cells == 0 or policy == "keep":
        return stats.power
    if policy == "clamp":  # max(R, 0) summed: each negative value adds 0 x dw, as after clamping
        return stats.power_clamped
    return None


class NegativeStatistics(NamedTuple):
    """What one pass over a map's radiance says of its negative values (:func:`negative_statistics`)."""

    cells: int  # cells with a negative channel
    signed: np.ndarray  # the signed sum of R^Delta per channel (3,)
    removed: np.ndarray  # the sum of -R^Delta over the negative values, per channel (3,)
    low: float  # the smallest value
    negatives: tuple | None = None  # per channel, the cells with R^Delta < 0 in index order (None: not listed)
    # The same pass's power sums, cell by cell in index order (the bits of ``envmap._power`` and
    # ``envmap._power_clamped``: sum R^Delta as the map is, and of max(R, 0)), and the count of
    # negative values (``np.count_nonzero(radiance < 0)``); None where the pass did not take them.
    power: np.ndarray | None = None
    power_clamped: np.ndarray | None = None
    negative_values: int | None = None
    nonfinite_pixels: int | None = None  # cells with a NaN or Inf channel (when any, the rest is not valid)


#: the negative cells a statistics pass lists per channel before it leaves the listing to ``absorb``
LISTED_NEGATIVES = 1 << 20
#: cells per block of the statistics pass's blocked sums (the signed and removed totals: per-block
#: sums, then the blocks in order)
STAT_BLOCK = 4096


def row_solid_angles(partition, k: int):
    """(solid angle of each row (H,) float64, width W) when ``partition`` is a lat-long grid whose
    per-cell ``solid_angles`` are its rows' values repeated (``LatLong.solid_angles``), so a pass
    can read a cell's solid angle from its row (the same bits) instead of a (K,) float64 array;
    else None."""
    rows = getattr(partition, "row_solid_angles", None)
    width = getattr(partition, "width", None)
    if rows is None or not isinstance(width, (int, np.integer)) or width <= 0 or k % width:
        return None
    r = np.ascontiguousarray(rows(), dtype=np.float64)
    return (r, int(width)) if r.shape == (k // width,) else None


def negative_statistics(radiance: np.ndarray, solid_angles: np.ndarray | None,
                        partition=None) -> NegativeStatistics:
    """The negative values' statistics of per-cell radiance (K, 3), in one pass and no temporary;
    that pass also lists each channel's negative cells, for ``absorb``, when there are at most
    :data:`LISTED_NEGATIVES` of them, and sums the map's power as it is and clamped (``power``,
    ``power_clamped``). ``partition``: a lat-long partition's solid angles are read from its rows
    (:func:`row_solid_angles`; ``solid_angles`` may then be None), the same values."""
    r = np.asarray(radiance)
    rows = row_solid_angles(partition, len(r)) if partition is not None else None
    if solid_angles is None and rows is None:
        solid_angles = partition.solid_angles
    if r.ndim != 2 or r.shape[1] != 3 or r.dtype not in (np.float32, np.float64) or len(r) == 0:
        sa = np.ascontiguousarray(solid_angles if solid_angles is not None else partition.solid_angles,
                                  dtype=np.float64)
        neg = r < 0.0
        irr = r * sa[:, None]
        low = float(r.min()) if r.size else 0.0
        return NegativeStatistics(int(neg.any(axis=-1).sum()), irr.sum(axis=0), -np.where(neg, irr, 0.0).sum(axis=0),
                                  low)
    r = np.ascontiguousarray(r)
    if rows is not None:
        sa, row_sa, width = np.zeros(0), rows[0], rows[1]
    else:
        sa, row_sa, width = np.ascontiguousarray(solid_angles, dtype=np.float64), np.zeros(0), 0
    cells, signed, removed, low, per_block, power, clamped, values, nonfinite = _negative_statistics(r, sa, row_sa,
                                                                                                      width)
    if nonfinite:  # sums of NaN: only the count is valid (the non-finite policy runs first, then this again)
        return NegativeStatistics(int(cells), signed, removed, float(low), None, power, clamped, int(values),
                                  int(nonfinite))
    n = per_block.sum(axis=0)
    cap = min(len(r), LISTED_NEGATIVES)
    negatives = None
    if n.max() <= cap:
        negatives = _list_negatives(r, sa, row_sa, width, per_block, n) if n.max() > 0 else \
            tuple(np.zeros(0, dtype=np.int64) for _ in range(3))
    return NegativeStatistics(int(cells), signed, removed, float(low), negatives, power, clamped, int(values), 0)


@njit(cache=True, nogil=True)
def _negative_statistics(r, sa, row_sa, width):
    # Per-block sums first (blocks of STAT_BLOCK cells), then the blocks in order: deterministic, and
    # the rounding of a pairwise-like sum rather than one running total over K cells. Beside them the
    # running power sums of ``envmap._power`` and ``_power_clamped`` (cell by cell in index order, the
    # same products), the count of negative values, and each block's count of negative R^Delta per
    # channel (the listing's second pass visits only the blocks that have some, ``_list_negatives``).
    # Scalar accumulators: with per-channel arrays, and a listing buffer grown inside the loop, this
    # pass took 45-70 ns a cell (8192x4096); a cell's solid angle comes from its row where ``width``.
    k = r.shape[0]
    nb = (k + STAT_BLOCK - 1) // STAT_BLOCK
    per_block = np.zeros((nb, 3), dtype=np.int64)
    g0 = g1 = g2 = 0.0  # signed
    h0 = h1 = h2 = 0.0  # removed
    p0 = p1 = p2 = 0.0  # power
    q0 = q1 = q2 = 0.0  # power of max(R, 0)
    cells = 0
    values = 0
    nonfinite = 0
    low = np.inf
    w = width if width > 0 else 1
    row = 0
    col = 0
    for b in range(nb):
        s0 = s1 = s2 = 0.0
        m0 = m1 = m2 = 0.0
        n0 = n1 = n2 = 0
        for j in range(b * STAT_BLOCK, min(k, (b + 1) * STAT_BLOCK)):
            a = row_sa[row] if width > 0 else sa[j]
            v0, v1, v2 = np.float64(r[j, 0]), np.float64(r[j, 1]), np.float64(r[j, 2])
            e0, e1, e2 = v0 * a, v1 * a, v2 * a  # seed Eq. 12
            s0 += e0
            s1 += e1
            s2 += e2
            p0 += e0
            p1 += e1
            p2 += e2
            q0 += (0.0 if v0 < 0.0 else v0) * a
            q1 += (0.0 if v1 < 0.0 else v1) * a
            q2 += (0.0 if v2 < 0.0 else v2) * a
            if v0 < 0.0 or v1 < 0.0 or v2 < 0.0:
                cells += 1
                if v0 < 0.0:
                    m0 -= e0
                    values += 1
                if v1 < 0.0:
                    m1 -= e1
                    values += 1
                if v2 < 0.0:
                    m2 -= e2
                    values += 1
            n0 += e0 < 0.0  # absorb's negative cells
            n1 += e1 < 0.0
            n2 += e2 < 0.0
            low = min(low, v0)
            low = min(low, v1)
            low = min(low, v2)
            z = v0 * 0.0 + v1 * 0.0 + v2 * 0.0  # NaN exactly when a channel is NaN or Inf (_nonfinite_pixels)
            nonfinite += z != z
            col += 1
            if col == w:
                col = 0
                row += 1
        g0 += s0
        g1 += s1
        g2 += s2
        h0 += m0
        h1 += m1
        h2 += m2
        per_block[b, 0] = n0
        per_block[b, 1] = n1
        per_block[b, 2] = n2
    signed = np.array([g0, g1, g2])
    removed = np.array([h0, h1, h2])
    return (cells, signed, removed, low, per_block, np.array([p0, p1, p2]), np.array([q0, q1, q2]), values,
            nonfinite)


@njit(cache=True, nogil=True)
def _list_negatives_kernel(r, sa, row_sa, width, per_block, out0, out1, out2):
    k = r.shape[0]
    n0 = n1 = n2 = 0
    for b in range(per_block.shape[0]):
        if per_block[b, 0] == 0 and per_block[b, 1] == 0 and per_block[b, 2] == 0:
            continue
        for j in range(b * STAT_BLOCK, min(k, (b + 1) * STAT_BLOCK)):
            a = sa[j] if width <= 0 else row_sa[j // width]
            if np.float64(r[j, 0]) * a < 0.0:
                out0[n0] = j
                n0 += 1
            if np.float64(r[j, 1]) * a < 0.0:
                out1[n1] = j
                n1 += 1
            if np.float64(r[j, 2]) * a < 0.0:
                out2[n2] = j
                n2 += 1


def _list_negatives(r, sa, row_sa, width, per_block, n):
    """Per channel, the cells with R^Delta < 0 in index order (``n`` of them), from the blocks of
    :func:`_negative_statistics` that have some."""
    out = tuple(np.empty(int(n[c]), dtype=np.int64) for c in range(3))
    _list_negatives_kernel(r, sa, row_sa, width, per_block, *out)
    return out


def cell_power(radiance: np.ndarray, solid_angles: np.ndarray | None, partition=None) -> np.ndarray:
    """sum R^Delta (3,) of per-cell radiance (K, 3), cell by cell in index order: the bits of
    ``envmap._power`` (``EnvironmentMap.power``), with a lat-long ``partition``'s solid angles read
    from its rows (:func:`row_solid_angles`; ``solid_angles`` may then be None)."""
    r = np.ascontiguousarray(radiance)
    rows = row_solid_angles(partition, len(r)) if partition is not None else None
    if rows is not None:
        return _cell_power(r, np.zeros(0), rows[0], rows[1])
    sa = solid_angles if solid_angles is not None else partition.solid_angles
    return _cell_power(r, np.ascontiguousarray(sa, dtype=np.float64), np.zeros(0), 0)


@njit(cache=True, nogil=True)
def _cell_power(r, sa, row_sa, width):
    p0 = p1 = p2 = 0.0
    w = width if width > 0 else 1
    row = 0
    col = 0
    for j in range(r.shape[0]):
        a = row_sa[row] if width > 0 else sa[j]
        p0 += r[j, 0] * a  # envmap._power's product: the float32 value widened, times dw
        p1 += r[j, 1] * a
        p2 += r[j, 2] * a
        col += 1
        if col == w:
            col = 0
            row += 1
    return np.array([p0, p1, p2])


def negative_values(radiance: np.ndarray) -> int:
    """``np.count_nonzero(radiance < 0)`` in one pass, without its boolean array."""
    r = np.asarray(radiance)
    if r.dtype not in (np.float32, np.float64) or not r.size:
        return int(np.count_nonzero(r < 0))
    return int(_negative_values(np.ascontiguousarray(r).reshape(-1)))


@njit(cache=True, nogil=True)
def _negative_values(flat):
    n = 0
    for i in range(flat.shape[0]):
        n += flat[i] < 0.0
    return n


def partition_geometry(partition) -> tuple:
    """(directions function of cell indices, (W, H) or None) of a partition, as ``absorb`` takes them."""
    shape = partition.grid_shape(np.eye(3))  # (W, H) without uv_grid's (K,) bin array
    if shape is None:
        grid = partition.uv_grid(np.eye(3))
        shape = None if grid is None else grid[:2]
    return partition.directions_of, (None if shape is None else (int(shape[0]), int(shape[1])))
