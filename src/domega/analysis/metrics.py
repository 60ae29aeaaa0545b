"""Error measures of an approximation against the reference, per image.

Sums use ``math.fsum`` (exactly rounded), so a measure does not depend on how NumPy blocks a
reduction for an array's memory alignment: the same images give the same numbers in any process.
"""

from __future__ import annotations

import math

import numpy as np

from ..environment import LUMINANCE_WEIGHTS


def relative_l2(approx: np.ndarray, ref: np.ndarray) -> float:
    """||approx - ref||_2 / ||ref||_2 over every pixel and channel."""
    n = math.sqrt(math.fsum(np.ravel(ref) ** 2))
    d = math.sqrt(math.fsum(np.ravel(approx - ref) ** 2))
    return d / n if n > 0 else math.sqrt(math.fsum(np.ravel(approx) ** 2))


def max_relative(approx: np.ndarray, ref: np.ndarray, floor: float = 0.01) -> float:
    """Largest per-pixel luminance error relative to max(luminance, floor * mean luminance)."""
    la, lr = approx @ LUMINANCE_WEIGHTS, ref @ LUMINANCE_WEIGHTS
    mean = math.fsum(np.abs(lr)) / max(lr.size, 1)
    den = np.maximum(np.abs(lr), floor * max(mean, 1e-300))
    return float(np.max(np.abs(la - lr) / den)) if la.size else 0.0


def energy_ratio(approx: np.ndarray, ref: np.ndarray) -> float:
    """sum(approx) / sum(ref) over pixels, luminance."""
    s = math.fsum(ref @ LUMINANCE_WEIGHTS)
    return math.fsum(approx @ LUMINANCE_WEIGHTS) / s if s else float("nan")


def error_image(approx: np.ndarray, ref: np.ndarray, floor: float = 0.01) -> np.ndarray:
    """Signed per-pixel luminance error relative to the reference (for false-colour maps)."""
    la, lr = approx @ LUMINANCE_WEIGHTS, ref @ LUMINANCE_WEIGHTS
    den = np.maximum(np.abs(lr), floor * max(float(np.abs(lr).mean()), 1e-300))
    return (la - lr) / den
