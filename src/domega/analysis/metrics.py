"""Error measures of an approximation against the reference, per image."""

from __future__ import annotations

import numpy as np

from ..environment import LUMINANCE_WEIGHTS


def relative_l2(approx: np.ndarray, ref: np.ndarray) -> float:
    """||approx - ref||_2 / ||ref||_2 over every pixel and channel."""
    n = np.linalg.norm(ref)
    return float(np.linalg.norm(approx - ref) / n) if n > 0 else float(np.linalg.norm(approx))


def max_relative(approx: np.ndarray, ref: np.ndarray, floor: float = 0.01) -> float:
    """Largest per-pixel luminance error relative to max(luminance, floor * mean luminance)."""
    la, lr = approx @ LUMINANCE_WEIGHTS, ref @ LUMINANCE_WEIGHTS
    den = np.maximum(np.abs(lr), floor * max(float(np.abs(lr).mean()), 1e-300))
    return float(np.max(np.abs(la - lr) / den)) if la.size else 0.0


def energy_ratio(approx: np.ndarray, ref: np.ndarray) -> float:
    """sum(approx) / sum(ref) over pixels, luminance."""
    s = float((ref @ LUMINANCE_WEIGHTS).sum())
    return float((approx @ LUMINANCE_WEIGHTS).sum()) / s if s else float("nan")


def error_image(approx: np.ndarray, ref: np.ndarray, floor: float = 0.01) -> np.ndarray:
    """Signed per-pixel luminance error relative to the reference (for false-colour maps)."""
    la, lr = approx @ LUMINANCE_WEIGHTS, ref @ LUMINANCE_WEIGHTS
    den = np.maximum(np.abs(lr), floor * max(float(np.abs(lr).mean()), 1e-300))
    return (la - lr) / den
