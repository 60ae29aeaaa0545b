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

import numpy as np

from ..errors import DomegaError, DomegaWarning

NEGATIVE_POLICIES = ("absorb", "clamp", "keep", "error")
NONFINITE_POLICIES = ("error", "zero")


def apply_nonfinite(pixels: np.ndarray, policy: str, source: str) -> tuple[np.ndarray, dict]:
    """Check an image (H, W, C) for NaN/Inf; return it (zeroed where asked) and a report."""
    if policy not in NONFINITE_POLICIES:
        raise DomegaError(f"unknown --nonfinite policy {policy!r}; use one of {', '.join(NONFINITE_POLICIES)}")
    bad = ~np.isfinite(pixels).all(axis=-1)
    count = int(bad.sum())
    report = {"nonfinite_pixels": count, "nonfinite_policy": policy}
    if count == 0:
        return pixels, report
    y, x = (int(v[0]) for v in np.nonzero(bad))
    if policy == "error":
        raise DomegaError(
            f"{source}: {count} pixel(s) are NaN or Inf, the first at x={x}, y={y}; "
            "fix the file or pass --nonfinite zero to set them to 0"
        )
    out = pixels.copy()
    out[bad] = 0.0
    return out, report


def percent_of_power(fraction: float | None, verb: str = "") -> str:
    """A ``negative_power_fraction`` in words: "1.2% of the map's power [verb]", or, when the
    signed total is not positive (None), that there is no such percentage."""
    if fraction is None:
        return f"no percentage of the map's power{' ' + verb if verb else ''}: its signed total is not positive"
    return f"{100 * fraction:.3g}% of the map's power{' ' + verb if verb else ''}"


def apply_negative(radiance: np.ndarray, solid_angles: np.ndarray, policy: str, source: str,
                   warn: bool = True, directions: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Apply a negative-value policy to per-cell radiance (K, 3); return it and a report.

    The report gives ``negative_pixels`` (cells with any channel < 0) and
    ``negative_power_fraction``: the luminance-weighted sum |R^Delta| of the negative values
    over the signed total, i.e. how much clamping raises the map's power; None when the signed
    total is not positive (e.g. an all-negative map), where no such fraction exists.
    """
    if policy not in NEGATIVE_POLICIES:
        raise DomegaError(f"unknown --negative policy {policy!r}; use one of {', '.join(NEGATIVE_POLICIES)}")
    neg = radiance < 0.0
    cells = int(neg.any(axis=-1).sum())
    irr = radiance * solid_angles[:, None]  # seed Eq. 12
    signed = irr.sum(axis=0)
    removed = -np.where(neg, irr, 0.0).sum(axis=0)
    from .envmap import LUMINANCE_WEIGHTS

    total_lum = float(signed @ LUMINANCE_WEIGHTS)
    frac = float(removed @ LUMINANCE_WEIGHTS) / total_lum if total_lum > 0 else None
    report = {"negative_pixels": cells, "negative_policy": policy, "negative_power_fraction": frac if cells else 0.0}
    if cells == 0 or policy == "keep":
        return radiance, report
    if policy == "error":
        raise DomegaError(
            f"{source}: {cells} pixel(s) have negative values (min {radiance.min():.4g}); "
            "pass --negative absorb, clamp or keep to accept them"
        )
    if policy == "absorb":
        from .absorb import absorb_negative

        if directions is None:
            raise ValueError("the absorb policy needs the cell directions")
        absorbed, stats = absorb_negative(irr, directions, source)
        report.update(stats)
        if warn:
            warnings.warn(
                f"{source}: absorbed {cells} negative pixel(s) into their neighbours ({percent_of_power(frac, 'moved')}"
                f", at most {stats['absorb_max_angle_deg']:.3g} deg; total power unchanged)",
                DomegaWarning, stacklevel=3,
            )
        # Cells the absorption did not touch keep their radiance bit for bit.
        return np.where(absorbed == irr, radiance, absorbed / solid_angles[:, None]), report
    if warn:
        warnings.warn(
            f"{source}: clamped {cells} negative pixel(s) to 0 ({percent_of_power(frac, 'added')})",
            DomegaWarning, stacklevel=3,
        )
    return np.maximum(radiance, 0.0), report
