"""Kernel template of the exact BRDF-region sum (:mod:`domega.estimator.local_frame`), one module per BRDF.

Read as text by :func:`domega.estimator.local_frame._local_kernels`, never imported: the
generator drops the import of the placeholder ``brdf`` and puts the generated BRDF ahead of this text.
"""

import math

import numpy as np
from numba import njit

from domega.estimator.templates._placeholders import brdf


@njit(cache=True, nogil=True, error_model="numpy")
def exact_region_sum(p, frames, cos_o, cos_g, sin_g, bins, labels, width, height, count, d, e, sa, out):
    """out[s] = sum_l Rbar_l Fbar_l over the BRDF regions of point s (CONV-BRDFSEL).

    frames (S, 3, 3): rows t, b, n of each point's grid frame; (cos_g, sin_g) (S,): the turn
    gamma about b that aligns its bin's regions with its lobe; bins (S,): its view bin; labels
    (bins, width * height): the region of each grid cell; d (K, 3), e (K, 3), sa (K,): the map's
    cell directions, R^Delta and solid angles. Each point sums its cells in order (deterministic).
    """
    rbar = np.zeros((count, 3))
    fw = np.zeros((count, 3))
    om = np.zeros(count)
    inv2pi = 0.5 / math.pi
    for s in range(frames.shape[0]):
        rbar[:] = 0.0
        fw[:] = 0.0
        om[:] = 0.0
        tx, ty, tz = frames[s, 0, 0], frames[s, 0, 1], frames[s, 0, 2]
        bx, by, bz = frames[s, 1, 0], frames[s, 1, 1], frames[s, 1, 2]
        nx, ny, nz = frames[s, 2, 0], frames[s, 2, 1], frames[s, 2, 2]
        co = cos_o[s]
        so = math.sqrt(max(0.0, 1.0 - co * co))
        cg = cos_g[s]
        sg = sin_g[s]
        lab = labels[bins[s]]
        for k in range(d.shape[0]):
            gn = nx * d[k, 0] + ny * d[k, 1] + nz * d[k, 2]
            if gn <= 0.0:  # below the horizon: every lobe is zero (and so is its region's filter)
                continue
            gt = tx * d[k, 0] + ty * d[k, 1] + tz * d[k, 2]
            gb = bx * d[k, 0] + by * d[k, 1] + bz * d[k, 2]
            # CONV-LATLONG in the bin's grid frame (t, b, n turned by gamma about b): pole on b,
            # u = atan2(x, -z) / 2 pi.
            u = math.atan2(cg * gt + sg * gn, sg * gt - cg * gn) * inv2pi
            if u < 0.0:
                u += 1.0
            v = math.acos(min(1.0, max(-1.0, gb))) / math.pi
            i = min(int(u * width), width - 1)
            j = min(int(v * height), height - 1)
            r = lab[j * width + i]
            fr, fg, fb = brdf(p, gn, co, so * gt + co * gn)
            rbar[r, 0] += e[k, 0]
            rbar[r, 1] += e[k, 1]
            rbar[r, 2] += e[k, 2]
            fw[r, 0] += fr * sa[k]
            fw[r, 1] += fg * sa[k]
            fw[r, 2] += fb * sa[k]
            om[r] += sa[k]
        ar = 0.0
        ag = 0.0
        ab = 0.0
        for r in range(count):
            if om[r] > 0.0:
                # seed Eq. 13 with S from the BRDF: Rbar_l times the solid-angle filter of F_r.
                ar += rbar[r, 0] * fw[r, 0] / om[r]
                ag += rbar[r, 1] * fw[r, 1] / om[r]
                ab += rbar[r, 2] * fw[r, 2] / om[r]
        out[s, 0] = ar
        out[s, 1] = ag
        out[s, 2] = ab
