"""The value of one sub-cell of the bilinear reading (docs/conventions.md, CONV-BILINEAR).

A module of its own, importing nothing of domega's: the reference kernels' template imports
:func:`bilinear_value`, and every module a template reaches is hashed into the kernels' identity
(:func:`domega.estimator.build.helper_digest`), so an edit elsewhere in the environment package
does not recompile them. The sub-rows and sub-columns it is called with are
:func:`domega.environment.readings.bilinear_rows` and ``bilinear_columns``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def bilinear_value(radiance, width, j, c, w0, w1, i0, i1, gu, fu, dphi):
    """R^Delta in channel ``c`` of the sub-cell of node row interval ``j`` (weights w0, w1) and
    sub-column (nodes i0, i1, weights gu = 1 - fu, fu): dphi [w0 Lbar_j + w1 Lbar_j+1], Lbar the
    u-interpolated row values at the sub-cell's centre (CONV-BILINEAR), from the map's pixels
    ``radiance`` (K, 3), cell k = j W + i, in float64. The one home of this formula: the materialised
    reading (``readings._bilinear_irradiance``) and the streamed reference's staging both call it.
    Compiled without fast-math: IEEE operations in the order written (NumPy's order before)."""
    k0 = j * width
    k1 = k0 + width
    lj = np.float64(radiance[k0 + i0, c]) * gu + np.float64(radiance[k0 + i1, c]) * fu
    lk = np.float64(radiance[k1 + i0, c]) * gu + np.float64(radiance[k1 + i1, c]) * fu
    return dphi * (w0 * lj + w1 * lk)
