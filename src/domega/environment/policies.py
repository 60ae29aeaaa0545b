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


@njit(cache=True)
def _nonfinite_pixels(flat):
    """How many pixels (rows of ``flat``) have a NaN or Inf channel."""
    count = 0
    for j in range(flat.shape[0]):
        bad = False
        for c in range(flat.shape[1]):
            bad |= not np.isfinite(flat[j, c])
        count += bad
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
    ``inplace``: ``absorb`` and ``clamp`` may write into ``radiance`` (float64 or float32, owned by the
    caller; in float32 the values ``absorb`` changes are rounded to float32).
    """
    if policy not in NEGATIVE_POLICIES:
        raise DomegaError(f"unknown --negative policy {policy!r}; use one of {', '.join(NEGATIVE_POLICIES)}")
    stats = statistics if statistics is not None else negative_statistics(radiance, solid_angles)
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


class NegativeStatistics(NamedTuple):
    """What one pass over a map's radiance says of its negative values (:func:`negative_statistics`)."""

    cells: int  # cells with a negative channel
    signed: np.ndarray  # the signed sum of R^Delta per channel (3,)
    removed: np.ndarray  # the sum of -R^Delta over the negative values, per channel (3,)
    low: float  # the smallest value
    negatives: tuple | None = None  # per channel, the cells with R^Delta < 0 in index order (None: not listed)


#: the negative cells a statistics pass lists per channel before it leaves the listing to ``absorb``
LISTED_NEGATIVES = 1 << 20
#: the listing's first capacity per channel; it doubles when full, up to the pass's cap, so a map
#: with few negative cells reserves a few KB, not three buffers of LISTED_NEGATIVES entries
FIRST_LISTED = 1 << 10


def negative_statistics(radiance: np.ndarray, solid_angles: np.ndarray) -> NegativeStatistics:
    """The negative values' statistics of per-cell radiance (K, 3), in one pass and no temporary;
    that pass also lists each channel's negative cells, for ``absorb``, when there are at most
    :data:`LISTED_NEGATIVES` of them."""
    r = np.asarray(radiance)
    sa = np.ascontiguousarray(solid_angles, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3 or r.dtype not in (np.float32, np.float64) or len(r) == 0:
        neg = r < 0.0
        irr = r * sa[:, None]
        low = float(r.min()) if r.size else 0.0
        return NegativeStatistics(int(neg.any(axis=-1).sum()), irr.sum(axis=0), -np.where(neg, irr, 0.0).sum(axis=0),
                                  low)
    cap = min(len(r), LISTED_NEGATIVES)
    cells, signed, removed, low, listed, n = _negative_statistics(r, sa, cap)
    negatives = None if n.max() > cap else tuple(listed[c, :n[c]].copy() for c in range(3))
    return NegativeStatistics(int(cells), signed, removed, float(low), negatives)


@njit(cache=True)
def _negative_statistics(r, sa, cap):
    # Per-row sums first (blocks of 4096 cells), then the blocks in order: deterministic, and the
    # rounding of a pairwise-like sum rather than one running total over K cells. The first ``cap``
    # negative cells of each channel are listed (``n`` counts them all), in a buffer that starts at
    # FIRST_LISTED per channel and doubles when a channel fills it (:func:`_grown`), up to ``cap``.
    k = r.shape[0]
    signed = np.zeros(3)
    removed = np.zeros(3)
    cells = 0
    low = np.inf
    block = 4096
    listed = np.empty((3, min(cap, FIRST_LISTED)), dtype=np.int64)
    n = np.zeros(3, dtype=np.int64)
    for b0 in range(0, k, block):
        s = np.zeros(3)
        m = np.zeros(3)
        for j in range(b0, min(k, b0 + block)):
            any_neg = False
            for c in range(3):
                v = np.float64(r[j, c])
                e = v * sa[j]  # seed Eq. 12
                s[c] += e
                if v < 0.0:
                    m[c] -= e
                    any_neg = True
                if e < 0.0:  # absorb's negative cells
                    if n[c] < cap:
                        if n[c] == listed.shape[1]:
                            listed = _grown(listed, min(cap, 2 * listed.shape[1]), n)
                        listed[c, n[c]] = j
                    n[c] += 1
                low = min(low, v)
            if any_neg:
                cells += 1
        for c in range(3):
            signed[c] += s[c]
            removed[c] += m[c]
    return cells, signed, removed, low, listed, n


@njit(cache=True)
def _grown(listed, size, n):
    """``listed`` (3, C) copied into a (3, ``size``) buffer: each channel's first n[c] entries."""
    out = np.empty((3, size), dtype=np.int64)
    for c in range(3):
        for i in range(min(n[c], listed.shape[1])):
            out[c, i] = listed[c, i]
    return out


def partition_geometry(partition) -> tuple:
    """(directions function of cell indices, (W, H) or None) of a partition, as ``absorb`` takes them."""
    shape = partition.grid_shape(np.eye(3))  # (W, H) without uv_grid's (K,) bin array
    if shape is None:
        grid = partition.uv_grid(np.eye(3))
        shape = None if grid is None else grid[:2]
    return partition.directions_of, (None if shape is None else (int(shape[0]), int(shape[1])))
