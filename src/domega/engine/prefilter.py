"""The split-sum bake: an exact GGX-prefiltered mip chain, with a stated error bound per texel.

For a texel of mip k >= 1 with centre direction r, n = v = r and GGX alpha = roughness^2, the
prefiltered radiance is the quotient of two reflection sums over the map's quadrature points
(docs/conventions.md, CONV-PREFILTER):

    L(r) = sum_k R^Delta_k w(r.w_k) / sum_k Delta w_k w(r.w_k),   w(c) = D(sqrt((1 + c) / 2)) max(c, 0),

(D(h) at n.h = sqrt((1 + c) / 2), since h = (r + w) / |r + w|), the integral that cmgen's and the
Khronos sampler's Monte Carlo estimates converge to. ``w`` is increasing and convex in c on
[-1, 1] (CONV-PREFILTER), so over a group of points whose directions lie in a cap with
r.w in [lo, hi] and whose weighted mean of r.w is cbar, Jensen's inequality and the chord give

    X w(cbar) <= sum_k x_k w(c_k) <= X (w(lo) + (w(hi) - w(lo)) (cbar - lo) / (hi - lo)),

X = sum x_k, for any weights x_k >= 0 (R^Delta per channel, or Delta w), tightened by Taylor
expansions and, for each node's own quotient, by its radiance range and two Cauchy-Schwarz terms
(CONV-PREFILTER). The sums are taken over an adaptive cut of a cube quadtree of the points (level m:
the 6 x 4^m texels of the KTX cube of size 2^m, each holding the points whose directions lie in it,
down to leaves of at most 128 points below 16384x8192, summed exactly), refined about where the enclosure is widest
(a bucket queue) until L's enclosure is within ``tol`` of the estimate in every
channel: each texel is within ``tol`` (relative) of the brute-force quotient, a bound that the
tests check against the brute-force sum. The same cut with w(c) = max(c, 0) gives the exact
Lambert irradiance E(n) = sum_k R^Delta_k max(n.w_k, 0) (the irradiance cube), bounded the same way.

Mip 0 (roughness 0) is the box resample of the map into the face texels: R^Delta summed over the
overlap of map cells and texels, divided by the texel's exact solid angle (CONV-KTXCUBE); for a
lat-long map the overlap is a closed-form integral in (phi, cos theta) (:func:`resample`), which
conserves the map's power to rounding.

Kernels: Numba, one texel per iteration of a parallel loop (chunks of ``CHUNK`` texels, each with
its own heap); a texel's cut is sequential, so results do not depend on the thread count.

References: B. Karis 2013, "Real Shading in Unreal Engine 4" (SIGGRAPH course: the split sum);
J. Krivanek and M. Colbert 2008 (filtered importance sampling); B. Walter et al. 2005,
"Lightcuts" (the cut refined by its largest bound); Ben-Artzi 2005 (the seed), Eqs. 7-12.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from ..environment import LUMINANCE_WEIGHTS, EnvironmentMap, read
from ..errors import DomegaError
from ..sphere import LatLong
from ..estimator.cut import cap_range
from .parallel import chunk_map
from .heap import bucket_pop, bucket_push, bucket_reset, bucket_workspace
from ..sphere.cubemap import ktx_axes, ktx_solid_angles, ktx_texel_centres, ktx_texel_of

#: the Smith masking of the exported DFG LUT (CONV-DFG): height-correlated, as Filament and
#: three.js shade; domega's own GGX lobe defaults to the separable form (``ggx:smith=...``)
LUT_SMITH = "correlated"

#: texels per task of the parallel loop (each task owns one heap)
CHUNK = 64
#: heap slots per texel cut (nodes in the cut at once); a full heap stops refinement, bound kept
HEAP = 32768
#: a drifted reference lam is moved (a re-sum of the whole cut) only once the cut has grown by this
#: factor since the last re-sum: the re-sums cost at most 1 / (1 - 1 / REGROW) cut sizes in all
REGROW = 2.0
#: kernel kinds of the cut: the GGX split-sum weight D(h) max(c, 0), and the Lambert max(c, 0)
GGX, LAMBERT = 0, 1
#: the roughness mappings (mip k of M -> perceptual roughness), CONV-ROUGHNESS
ROUGHNESS_MAPS = ("linear", "filament", "unity")


# ---- roughness per mip ------------------------------------------------------------------------


def mip_roughness(mips: int, mapping: str = "linear") -> np.ndarray:
    """Perceptual roughness of mips 0..mips-1 under ``mapping`` (CONV-ROUGHNESS); GGX alpha = r^2.

    With x = k / (mips - 1): ``linear`` r = x (glTF EXT_lights_image_based); ``filament``
    r = 1 - sqrt(1 - x), the inverse of Filament's lod = r (2 - r); ``unity``
    r = (1.7 - sqrt(2.89 - 2.8 x)) / 1.4, the inverse of Unity's lod = r (1.7 - 0.7 r).
    """
    if mapping not in ROUGHNESS_MAPS:
        raise DomegaError(f"unknown --roughness-map {mapping!r}; use one of {', '.join(ROUGHNESS_MAPS)}")
    x = np.arange(mips) / max(mips - 1, 1)
    if mapping == "linear":
        r = x
    elif mapping == "filament":
        r = 1.0 - np.sqrt(np.maximum(1.0 - x, 0.0))
    else:
        r = (1.7 - np.sqrt(np.maximum(2.89 - 2.8 * x, 0.0))) / 1.4
    return np.clip(r, 0.0, 1.0)


def roughness_to_lod(roughness, mips: int, mapping: str = "linear"):
    """The fractional mip level holding ``roughness`` (the inverse of :func:`mip_roughness`)."""
    r = np.clip(np.asarray(roughness, dtype=np.float64), 0.0, 1.0)
    if mapping == "linear":
        x = r
    elif mapping == "filament":
        x = r * (2.0 - r)
    elif mapping == "unity":
        x = r * (1.7 - 0.7 * r)
    else:
        raise DomegaError(f"unknown --roughness-map {mapping!r}; use one of {', '.join(ROUGHNESS_MAPS)}")
    return x * (mips - 1)


# ---- the weight and its enclosure ---------------------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def _w(kind, a2, c):
    """w(c): GGX D(n.h) max(c, 0) with (n.h)^2 = (1 + c) / 2 (kind GGX), or max(c, 0) (LAMBERT).

    Both increasing and convex in c on [-1, 1] (CONV-PREFILTER)."""
    if c <= 0.0:
        return 0.0
    if kind == LAMBERT:
        return c
    g = 0.5 * (1.0 + c) * (a2 - 1.0) + 1.0
    return a2 / (math.pi * g * g) * c


@njit(inline="always", cache=True, error_model="numpy")
def _wd(kind, a2, c):
    """(w, w', w'', w''') at c > 0 (:func:`_w`) with one division: with K = a2 / pi,
    b = (1 - a2) / 2, g = 1 - b (1 + c), u = 1 / g: w = K c u^2, w' = K (u^2 + 2 b c u^3),
    w'' = K (4 b u^3 + 6 b^2 c u^4), w''' = K (18 b^2 u^4 + 24 b^3 c u^5). Each is positive and
    increasing in c (CONV-PREFILTER), so w'(hi) is w's Lipschitz constant on a cap's [lo, hi] and
    w''(hi), w'''(hi) bound the remainders. Zeros for c <= 0; Lambert (c, 1, 0, 0)."""
    if c <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if kind == LAMBERT:
        return c, 1.0, 0.0, 0.0
    b = 0.5 * (1.0 - a2)
    u = 1.0 / (1.0 - b * (1.0 + c))
    k = a2 / math.pi
    u2 = u * u
    u3 = u2 * u
    u4 = u2 * u2
    return (k * c * u2, k * (u2 + 2.0 * b * c * u3), k * (4.0 * b * u3 + 6.0 * b * b * c * u4),
            k * (18.0 * b * b * u4 + 24.0 * b * b * b * c * u4 * u))


@njit(inline="always", cache=True, error_model="numpy")
def _enclose(kind, a2, lo, hi, wlo, whi, w2hi, w3hi, inv_span, x, cbar, var):
    """(lower, upper) of sum_k x_k w(c_k) over a group of weight x, mean cbar, variance var of c,
    all c_k in [lo, hi] (``inv_span`` = 1 / (hi - lo), 0 for a point-like cap): Jensen below;
    above, the chord and (lo >= 0, w thrice differentiable there) Taylor's second-order remainder
    w(cbar) + w''(hi) var / 2 (w'' increasing); and, for lo >= 0, the third-order expansion
    w(cbar) + w''(cbar) var / 2 + R, where a point's remainder w'''(xi) (c - cbar)^3 / 6 lies in
    [w'''(cbar) (c - cbar)^3 / 6, 0] below cbar and in [0, w'''(hi) (c - cbar)^3 / 6] above it
    (w''' >= 0 and increasing), so -w'''(cbar) (cbar - lo) var / 6 <= R <= w'''(hi) (hi - cbar) var / 6
    (CONV-PREFILTER). The intersection holds the sum."""
    cbar = min(max(cbar, lo), hi)
    w0, _, w2c, w3c = _wd(kind, a2, cbar)
    low = w0
    up = low
    if inv_span > 0.0:
        up = wlo + (whi - wlo) * (cbar - lo) * inv_span
    if lo >= 0.0:
        up = min(up, low + 0.5 * w2hi * var)
        if kind != LAMBERT:
            vlo = max(var - 2e-15, 0.0)  # var carries a +1e-15 rounding margin (_moments)
            low = max(low, w0 + 0.5 * w2c * vlo - w3c * (cbar - lo) * var / 6.0)
            up = min(up, w0 + 0.5 * w2c * var + w3hi * (hi - cbar) * var / 6.0)
    return x * low, x * max(low, up)


#: node record: R^Delta (0:3), Delta w (3), centre (4:7), cap cos, sin (7, 8), then per weight
#: (Delta w, R, G, B) its first moment sum x w (3) and second moments sum x w w^T (xx yy zz xy xz yz),
#: then per channel the smallest and largest radiance rho_k = R^Delta_k / Delta w_k of its points
#: (45:48, 48:51) and sum Delta w_k rho_k^2 (51:54)
REC = 9 + 4 * 9 + 9
RMIN = 45
RMAX = 48
RSQ = 51


@njit(inline="always", cache=True, error_model="numpy")
def _moments(node, g, base, x, rx, ry, rz):
    """(mean, variance) of c = r.w over a node's points weighted by the weight at ``base``."""
    ix = 1.0 / x
    m = (rx * node[g, base] + ry * node[g, base + 1] + rz * node[g, base + 2]) * ix
    q = (rx * rx * node[g, base + 3] + ry * ry * node[g, base + 4] + rz * rz * node[g, base + 5]
         + 2.0 * (rx * ry * node[g, base + 6] + rx * rz * node[g, base + 7] + ry * rz * node[g, base + 8])) * ix
    return m, max(q - m * m, 0.0) + 1e-15  # margin for the rounding of the raw moments


@njit(cache=True, error_model="numpy")
def _eval_node(kind, a2, rx, ry, rz, g, node, out):
    """Enclosures of node g for direction r, into out[0:14]: N_lo (3), N_hi (3), D_lo, D_hi, and the
    enclosure of the node's own quotient L_g = N_g / D_g: L_lo (3), L_hi (3) (CONV-PREFILTER).
    Returns False when the node lies wholly below r's horizon."""
    lo, hi = cap_range(rx * node[g, 4] + ry * node[g, 5] + rz * node[g, 6], node[g, 7], node[g, 8])
    if hi <= 0.0:
        return False  # w = 0 over the whole cap: the node contributes exactly nothing
    wlo = _w(kind, a2, lo)
    whi, w1hi, w2hi, w3hi = _wd(kind, a2, hi)
    inv_span = 1.0 / (hi - lo) if hi - lo > 1e-300 else 0.0
    s = node[g, 3]
    cbar, var = _moments(node, g, 9, s, rx, ry, rz)
    out[6], out[7] = _enclose(kind, a2, lo, hi, wlo, whi, w2hi, w3hi, inv_span, s, cbar, var)
    inv_s = 1.0 / s
    inv_dlo = 1.0 / out[6] if out[6] > 0.0 else 0.0
    inv_dhi = 1.0 / out[7] if out[7] > 0.0 else 0.0
    second = kind != LAMBERT and lo >= 0.0 and out[6] > 0.0
    sv = math.sqrt(var)
    sv0 = 0.0
    w1c = 0.0
    var0 = 0.0
    d0 = 0.0
    if second:
        c0 = min(max(cbar, lo), hi)  # the expansion point; var0 = the mean of (c - c0)^2
        _, w1c, _, _ = _wd(kind, a2, c0)
        var0 = var + (cbar - c0) * (cbar - c0)
        d0 = max(hi - c0, c0 - lo)
        sv0 = math.sqrt(var0)
    for ch in range(3):
        e = node[g, ch]
        ce = cbar
        if e > 0.0:
            ce, ve = _moments(node, g, 18 + 9 * ch, e, rx, ry, rz)
            out[ch], out[3 + ch] = _enclose(kind, a2, lo, hi, wlo, whi, w2hi, w3hi, inv_span, e, ce, ve)
        else:
            out[ch] = 0.0
            out[3 + ch] = 0.0
        # L_g is a mean of the points' radiances under the weights Delta w_k w(c_k) >= 0, so it lies
        # in [rmin, rmax]; and in [N_lo / D_hi, N_hi / D_lo]; the intersection holds it.
        llo = node[g, RMIN + ch]
        lhi = node[g, RMAX + ch]
        if out[6] > 0.0:
            # And within delta of rhobar = E / A: L_g - rhobar = sum a (rho - rhobar)(w - w(cbar)) / D_g,
            # Cauchy-Schwarz with |w - w(cbar)| <= w'(hi) |c - cbar| (CONV-PREFILTER).
            rb = e * inv_s
            vr = node[g, RSQ + ch] * inv_s - rb * rb
            vr = max(vr, 0.0) + 1e-12 * rb * rb  # margin for the rounding of the raw sums
            svr = math.sqrt(vr)
            dl = svr * sv * w1hi * s * inv_dlo
            llo = max(llo, rb - dl)
            lhi = min(lhi, rb + dl)
            if second and e > 0.0:
                # Second order (CONV-PREFILTER): w(c) - w(c0) = w'(c0) (c - c0) + R2, 0 <= R2 <= w''(hi)
                # (c - c0)^2 / 2, and sum a (rho - rhobar)(c - c0) = E (cbar_e - cbar) exactly, so
                # L_g - rhobar = T / D_g with |T - w'(c0) E (cbar_e - cbar)| <= A sqrt(vr var0) w''(hi) d0 / 2.
                tl = w1c * e * (ce - cbar)
                tb = s * svr * sv0 * w2hi * d0 * 0.5 + 1e-13 * e * w1c  # + rounding margin
                t0 = tl - tb
                t1 = tl + tb
                llo = max(llo, rb + (t0 * inv_dlo if t0 < 0.0 else t0 * inv_dhi))
                lhi = min(lhi, rb + (t1 * inv_dhi if t1 < 0.0 else t1 * inv_dlo))
        if out[7] > 0.0:
            llo = max(llo, out[ch] * inv_dhi)
        if out[6] > 0.0:
            lhi = min(lhi, out[3 + ch] * inv_dlo)
        out[8 + ch] = llo
        out[11 + ch] = max(llo, lhi)
    return True


@njit(inline="always", cache=True, error_model="numpy")
def _s_range(dlo, dhi, llo, lhi, lam):
    """Range of D (L - lam) over D in [dlo, dhi], L in [llo, lhi] (a node's share of N - lam D)."""
    a = llo - lam
    b = lhi - lam
    return min(dlo * a, dhi * a), max(dlo * b, dhi * b)


@njit(cache=True, error_model="numpy")
def _texel_cut(kind, quotient, a2, tol, budget, rx, ry, rz, levels, offsets, node, leaf_start, pt_dir, pt_e,
               pt_sa, wl, qi, slot, store, free, res):
    """The cut for one direction r; res <- (estimate rgb, bound rgb, evaluations).

    Quotient (GGX): for any lam, L - lam = (N - lam D) / D and N - lam D is the sum over the cut's
    nodes of D_g (L_g - lam) plus the exact points' (e_k - lam a_k) w_k, each node's share enclosed by
    :func:`_s_range` (CONV-PREFILTER). The shares are summed at a reference lam per channel, moved to
    the running estimate (one pass over the cut) when it drifts by more than tol; the bound holds at
    any lam. Lambert: E = N, enclosed by the sum of the nodes' enclosures.
    """
    ex = np.zeros(3)  # exact part (single points)
    dex = 0.0
    nlo = np.zeros(3)
    nhi = np.zeros(3)
    slo = np.zeros(3)  # sum of the nodes' shares of N - lam D (quotient)
    shi = np.zeros(3)
    lam = np.zeros(3)
    gmin = np.full(3, -math.inf)  # hull of the cut's L_g and the exact points' radiances (fresh sums)
    gmax = np.full(3, math.inf)
    xmin = np.full(3, math.inf)  # range of the exact points' radiances
    xmax = np.full(3, -math.inf)
    onlo = np.zeros(3)  # nodes left unrefined when the heap is full (enclosed without L_g)
    onhi = np.zeros(3)
    odlo = 0.0
    odhi = 0.0
    dlo = 0.0
    dhi = 0.0
    tmp = np.zeros(14)
    nheap = 0
    qtop = bucket_reset(qi)
    nfree = 0
    top = 0  # slots handed out so far
    evals = 0
    lcur = 0.0
    last = 0  # the cut's size at the last re-sum
    # Roots: the 6 faces of level 0.
    for q in range(6):
        g = offsets[0] + q
        if node[g, 3] <= 0.0:
            continue
        evals += 1
        if not _eval_node(kind, a2, rx, ry, rz, g, node, tmp):
            continue
        sl = top
        top += 1
        store[sl, 0:14] = tmp
        store[sl, 14] = 0.0
        store[sl, 15] = q
        for c in range(3):
            nlo[c] += tmp[c]
            nhi[c] += tmp[3 + c]
        dlo += tmp[6]
        dhi += tmp[7]
    # The first reference lam: the roots' quotient.
    for c in range(3):
        lam[c] = nlo[c] / dlo if dlo > 0.0 else (nhi[c] / dhi if dhi > 0.0 else 0.0)
        lcur += wl[c] * lam[c]
    for sl in range(top):
        k = 0.0
        for c in range(3):
            if quotient:
                a, b = _s_range(store[sl, 6], store[sl, 7], store[sl, 8 + c], store[sl, 11 + c], lam[c])
                slo[c] += a
                shi[c] += b
                k += wl[c] * (b - a)
            else:
                k += wl[c] * (store[sl, 3 + c] - store[sl, c])
        if not quotient:
            k += store[sl, 7] - store[sl, 6]
        nheap, qtop = bucket_push(qi, slot, nheap, qtop, k, sl)
    cap = slot.shape[0]
    fresh = False
    while True:
        # Stop when L's enclosure is within tol of the estimate in every channel (CONV-PREFILTER).
        ok = True
        lsum = 0.0
        recentre = False
        d0 = dex + dlo + odlo  # the enclosure of D (quotient)
        d1 = dex + dhi + odhi
        i0 = 1.0 / d0 if d0 > 0.0 else 0.0
        i1 = 1.0 / d1 if d1 > 0.0 else 0.0
        for c in range(3):
            if quotient:
                s0 = ex[c] - lam[c] * dex + slo[c] + onlo[c] - lam[c] * odhi
                s1 = ex[c] - lam[c] * dex + shi[c] + onhi[c] - lam[c] * odlo
                if d0 > 0.0:
                    low = lam[c] + s0 * (i0 if s0 < 0.0 else i1)
                    up = lam[c] + s1 * (i1 if s1 < 0.0 else i0)
                    # L is a mean of the cut's L_g and the exact points' radiances (weights D_g >= 0):
                    # within their hull (known on fresh sums only; else +-inf)
                    low = max(low, gmin[c])
                    up = min(up, gmax[c])
                    est = 0.5 * (low + up)
                    bnd = 0.5 * (up - low)
                    if abs(est - lam[c]) > tol * abs(est) and bnd < abs(est) and math.isfinite(est):
                        recentre = True  # only on a meaningful enclosure: not on rounding residues
                else:
                    est = lam[c]
                    bnd = math.inf
            else:
                est = ex[c] + nlo[c] + onlo[c]
                bnd = (nhi[c] + onhi[c]) - (nlo[c] + onlo[c])
            res[c] = est
            res[3 + c] = max(bnd, 0.0)
            lsum += wl[c] * est
            if bnd > tol * est:
                ok = False
        lcur = lsum
        done = ok or nheap == 0 or evals >= budget
        if recentre and nheap < REGROW * last:
            recentre = False  # re-sums (O(cut) each) only as the cut grows geometrically
        if not fresh and (done or recentre):
            last = nheap
            # Re-sum the cut from its nodes: the running sums carry the rounding residues of adding
            # and removing shares far larger than the result, so a stop is confirmed on fresh sums
            # (and lam moved to the estimate; the bound holds at any lam).
            for c in range(3):
                if quotient and math.isfinite(res[c]) and res[3 + c] < abs(res[c]):
                    lam[c] = res[c]
                slo[c] = 0.0
                shi[c] = 0.0
                nlo[c] = 0.0
                nhi[c] = 0.0
                gmin[c] = xmin[c] if odhi <= 0.0 else -math.inf
                gmax[c] = xmax[c] if odhi <= 0.0 else math.inf
            dlo = 0.0
            dhi = 0.0
            for h in range(nheap):
                sl = slot[h]
                dlo += store[sl, 6]
                dhi += store[sl, 7]
                for c in range(3):
                    nlo[c] += store[sl, c]
                    nhi[c] += store[sl, 3 + c]
                    if store[sl, 7] > 0.0:
                        gmin[c] = min(gmin[c], store[sl, 8 + c])
                        gmax[c] = max(gmax[c], store[sl, 11 + c])
                    if quotient:
                        a, b = _s_range(store[sl, 6], store[sl, 7], store[sl, 8 + c], store[sl, 11 + c], lam[c])
                        slo[c] += a
                        shi[c] += b
            fresh = True
            continue
        if done:
            break
        fresh = False
        for c in range(3):
            gmin[c] = -math.inf
            gmax[c] = math.inf
        sl, nheap, qtop = bucket_pop(qi, slot, nheap, qtop)
        for c in range(3):
            nlo[c] -= store[sl, c]
            nhi[c] -= store[sl, 3 + c]
            if quotient:
                a, b = _s_range(store[sl, 6], store[sl, 7], store[sl, 8 + c], store[sl, 11 + c], lam[c])
                slo[c] -= a
                shi[c] -= b
        dlo -= store[sl, 6]
        dhi -= store[sl, 7]
        m = int(store[sl, 14])
        q = int(store[sl, 15])
        free[nfree] = sl
        nfree += 1
        if m == levels - 1:
            # A leaf: its points, each exactly.
            g = q
            e0 = 0.0
            e1 = 0.0
            e2 = 0.0
            da = 0.0
            for p in range(leaf_start[g], leaf_start[g + 1]):
                wv = _w(kind, a2, rx * pt_dir[p, 0] + ry * pt_dir[p, 1] + rz * pt_dir[p, 2])
                e0 += pt_e[p, 0] * wv
                e1 += pt_e[p, 1] * wv
                e2 += pt_e[p, 2] * wv
                da += pt_sa[p] * wv
            evals += leaf_start[g + 1] - leaf_start[g]
            ex[0] += e0
            ex[1] += e1
            ex[2] += e2
            dex += da
            # The exact points' radiances lie in the leaf's range (a hull of those with w > 0).
            gl = offsets[levels - 1] + g
            for c in range(3):
                xmin[c] = min(xmin[c], node[gl, RMIN + c])
                xmax[c] = max(xmax[c], node[gl, RMAX + c])
            continue
        n1 = 1 << (m + 1)
        n0 = 1 << m
        face = q // (n0 * n0)
        rem = q - face * n0 * n0
        i = rem // n0
        j = rem - i * n0
        for di in range(2):
            for dj in range(2):
                cq = face * n1 * n1 + (2 * i + di) * n1 + 2 * j + dj
                g = offsets[m + 1] + cq
                if node[g, 3] <= 0.0:
                    continue
                evals += 1
                if not _eval_node(kind, a2, rx, ry, rz, g, node, tmp):
                    continue
                if nfree > 0:
                    nfree -= 1
                    s2 = free[nfree]
                elif top < cap:
                    s2 = top
                    top += 1
                else:
                    s2 = -1
                if s2 < 0:
                    # Heap full: the node stays in the sums unrefined, its width in the bound. Its
                    # share is kept apart (onlo.., odlo..) for both kinds: the re-sum from the heap's
                    # nodes would drop it from nlo/nhi.
                    for c in range(3):
                        onlo[c] += tmp[c]
                        onhi[c] += tmp[3 + c]
                    odlo += tmp[6]
                    odhi += tmp[7]
                    continue
                for c in range(3):
                    nlo[c] += tmp[c]
                    nhi[c] += tmp[3 + c]
                dlo += tmp[6]
                dhi += tmp[7]
                store[s2, 0:14] = tmp
                store[s2, 14] = m + 1
                store[s2, 15] = cq
                k = 0.0
                for c in range(3):
                    if quotient:
                        a, b = _s_range(tmp[6], tmp[7], tmp[8 + c], tmp[11 + c], lam[c])
                        slo[c] += a
                        shi[c] += b
                        k += wl[c] * (b - a)
                    else:
                        k += wl[c] * (tmp[3 + c] - tmp[c])
                nheap, qtop = bucket_push(qi, slot, nheap, qtop, k, s2)
    res[6] = evals


@njit(parallel=True, cache=True, error_model="numpy")
def _cut_all(kind, quotient, a2, tol, budget, dirs, levels, offsets, node, leaf_start, pt_dir, pt_e, pt_sa, wl,
             out):
    t = dirs.shape[0]
    nchunks = (t + CHUNK - 1) // CHUNK
    for ck in prange(nchunks):
        qi, slot = bucket_workspace(HEAP)
        store = np.empty((HEAP, 16))
        free = np.empty(HEAP, dtype=np.int64)
        res = np.zeros(7)
        for idx in range(ck * CHUNK, min(t, (ck + 1) * CHUNK)):
            _texel_cut(kind, quotient, a2, tol, budget, dirs[idx, 0], dirs[idx, 1], dirs[idx, 2], levels, offsets,
                       node, leaf_start, pt_dir, pt_e, pt_sa, wl, qi, slot, store, free, res)
            for c in range(7):
                out[idx, c] = res[c]


# ---- the source: a cube quadtree over the map's points ------------------------------------------


def texel_caps(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (6 n^2, 3) and bounding caps (cos, sin of the half-angle) of the KTX texels of size n.

    A texel is the gnomonic image of a square, a convex spherical quadrilateral: its farthest
    point from the centre direction is a corner, so the half-angle is the largest corner angle
    (plus 1e-9 rad for rounding).
    """
    fa, sa_, ta = ktx_axes()
    centre = ktx_texel_centres(n).reshape(-1, 3)
    e = np.arange(n + 1) * (2.0 / n) - 1.0

    def part(a, b):  # texels a..b-1 (chunks on threads, elementwise: the same bits)
        t = np.arange(a, b)
        face, i, j = t // (n * n), (t // n) % n, t % n
        cmin = np.ones(b - a)
        for di in (0, 1):
            for dj in (0, 1):
                p = fa[face] + e[j + dj][:, None] * sa_[face] + e[i + di][:, None] * ta[face]
                p /= np.linalg.norm(p, axis=1, keepdims=True)
                cmin = np.minimum(cmin, np.einsum("ij,ij->i", p, centre[a:b]))
        beta = np.arccos(np.clip(cmin, -1.0, 1.0)) + 1e-9
        return np.cos(beta), np.sin(beta)

    parts = chunk_map(part, 6 * n * n, 1 << 16)
    return centre, np.concatenate([c for c, _ in parts]), np.concatenate([s for _, s in parts])


@njit(parallel=True, cache=True, error_model="numpy")
def _leaf_sums(pt_dir, pt_e, pt_sa, leaf_start, fine, rmin, rmax):
    """Per leaf (points leaf_start[g]:leaf_start[g + 1], in order): fine[g] = sums of R^Delta (3),
    Delta w, then for each weight x in (Delta w, R, G, B) the first (3) and raw second (xx yy zz xy
    xz yz) moments of the directions, then per channel sum R^Delta_k rho_k (rho = R^Delta / Delta w);
    rmin/rmax the radiance range per channel (empty: +inf, -inf). One leaf per iteration."""
    for g in prange(fine.shape[0]):
        acc = np.zeros(43)
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for p in range(leaf_start[g], leaf_start[g + 1]):
            dx, dy, dz = pt_dir[p, 0], pt_dir[p, 1], pt_dir[p, 2]
            sa = pt_sa[p]
            for c in range(3):
                acc[c] += pt_e[p, c]
            acc[3] += sa
            for k in range(4):
                x = sa if k == 0 else pt_e[p, k - 1]
                b = 4 + 9 * k
                acc[b] += x * dx
                acc[b + 1] += x * dy
                acc[b + 2] += x * dz
                acc[b + 3] += x * dx * dx
                acc[b + 4] += x * dy * dy
                acc[b + 5] += x * dz * dz
                acc[b + 6] += x * dx * dy
                acc[b + 7] += x * dx * dz
                acc[b + 8] += x * dy * dz
            for c in range(3):
                rho = pt_e[p, c] / sa
                acc[40 + c] += pt_e[p, c] * rho
                lo[c] = min(lo[c], rho)
                hi[c] = max(hi[c], rho)
        for k in range(43):
            fine[g, k] = acc[k]
        for c in range(3):
            rmin[g, c] = lo[c]
            rmax[g, c] = hi[c]


class SourceTree:
    """The quadrature points (directions, R^Delta, Delta w) in a cube quadtree (module docstring).

    Level m holds, per texel of the KTX cube of size 2^m, the sums of R^Delta (3), Delta w, the
    Delta w-weighted direction sum and per channel the R^Delta-weighted direction sum (the
    centroids of Jensen's bound); the finest level ``levels - 1`` lists its points (CSR).
    ``irradiance`` may hold negative values only if the map's policies left them (then the
    enclosure does not hold and :func:`prefilter_cut` refuses).
    """

    def __init__(self, directions: np.ndarray, irradiance: np.ndarray, solid_angles: np.ndarray,
                 levels: int | None = None):
        d = np.ascontiguousarray(directions, dtype=np.float64)
        e = np.ascontiguousarray(irradiance, dtype=np.float64)
        w = np.ascontiguousarray(solid_angles, dtype=np.float64)
        if levels is None:
            # Finest level: at most 128 points per leaf (64 to 128 on a lat-long map), at least 8^2
            # texels per face, at most 256^2 (memory: 54 float64 per node); that cap wins from
            # 16384x8192 up (341 points per leaf there). A leaf's points are
            # summed exactly, at about 5 ns a point against about 150 ns a node visit, so coarse
            # leaves are cheaper: at 2048x1024 the 64^2 leaves (85 points each) take mip 1 in about
            # half the time of 256^2 leaves (5 points), at the same bound (docs/BENCHMARKS.md, prefilter).
            levels = int(np.clip(np.ceil(0.5 * np.log2(max(len(d), 1) / 768.0)), 3, 8)) + 1
        self.levels = int(levels)
        nf = 1 << (self.levels - 1)
        tex = np.concatenate(chunk_map(lambda a, b: ktx_texel_of(d[a:b], nf), len(d))) if len(d) else \
            np.zeros(0, dtype=np.int64)
        order = np.argsort(tex, kind="stable")
        self.pt_dir = np.ascontiguousarray(d[order])
        self.pt_e = np.ascontiguousarray(e[order])
        self.pt_sa = np.ascontiguousarray(w[order])
        tex = tex[order]
        count = np.bincount(tex, minlength=6 * nf * nf)
        self.leaf_start = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
        self.negative = bool((e < 0).any())

        # Per leaf: the 43 sums (R^Delta, Delta w, the four weights' moments, sum Delta w rho^2) and
        # the radiance range, in one parallel pass over the leaves (:func:`_leaf_sums`).
        nleaf = 6 * nf * nf
        fine = np.empty((nleaf, 43))
        rmin = np.empty((nleaf, 3))
        rmax = np.empty((nleaf, 3))
        _leaf_sums(self.pt_dir, self.pt_e, self.pt_sa, self.leaf_start, fine, rmin, rmax)
        per = [fine]
        lo_per, hi_per = [rmin], [rmax]
        n = nf
        while n > 1:
            h = n // 2
            per.append(per[-1].reshape(6, h, 2, h, 2, -1).sum(axis=(2, 4)).reshape(6 * h * h, -1))
            lo_per.append(lo_per[-1].reshape(6, h, 2, h, 2, 3).min(axis=(2, 4)).reshape(6 * h * h, 3))
            hi_per.append(hi_per[-1].reshape(6, h, 2, h, 2, 3).max(axis=(2, 4)).reshape(6 * h * h, 3))
            n = h
        per.reverse()  # level 0 first
        lo_per.reverse()
        hi_per.reverse()
        self.offsets = np.concatenate([[0], np.cumsum([6 * 4 ** m for m in range(self.levels)])]).astype(np.int64)
        node = np.empty((int(self.offsets[-1]), REC))
        for m, sums in enumerate(per):
            o0, o1 = self.offsets[m], self.offsets[m + 1]
            centre, cos_b, sin_b = texel_caps(1 << m)
            node[o0:o1, 0:4] = sums[:, 0:4]
            node[o0:o1, 4:7] = centre
            node[o0:o1, 7] = cos_b
            node[o0:o1, 8] = sin_b
            node[o0:o1, 9:RMIN] = sums[:, 4:40]
            node[o0:o1, RSQ:REC] = sums[:, 40:43]
            node[o0:o1, RMIN:RMAX] = lo_per[m]
            node[o0:o1, RMAX:RSQ] = hi_per[m]
        self.node = node
        # Leaves are indexed by their texel within the finest level (the kernel's q at that level).
        self.leaf_start = np.ascontiguousarray(self.leaf_start)

    @classmethod
    def of(cls, env: EnvironmentMap, model: str = "box", subdivisions: int | None = None,
           irradiance: np.ndarray | None = None, levels: int | None = None) -> "SourceTree":
        """The tree of ``env`` read under ``model`` (the reading's points), optionally with other
        R^Delta on the same points (the residual after the sun is cut out)."""
        rd = read(env, model, subdivisions)
        e = rd.map.irradiance if irradiance is None else irradiance
        return cls(rd.map.directions, e, rd.map.partition.solid_angles, levels)


def prefilter_cut(tree: SourceTree, directions: np.ndarray, alpha: float | None, tol: float = 0.005,
                  budget: int = 4_000_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(value (T, 3), bound (T, 3), evaluations (T,)) of the cut at ``directions`` (T, 3).

    ``alpha`` a GGX alpha: the split-sum quotient L(r) (CONV-PREFILTER); ``alpha`` None: the
    Lambert irradiance E(n) = sum_k R^Delta_k max(n.w_k, 0). ``bound`` bounds |value - exact|
    per channel; it is <= tol value unless ``budget`` evaluations or the heap ran out.
    """
    if tree.negative:
        raise DomegaError("prefilter: the map has negative R^Delta; load it with the default negative-pixel "
                          "policy (absorb) so that the prefilter's error bound holds")
    if not (tol >= 0.0 and math.isfinite(tol)):
        raise DomegaError(f"prefilter: --tol must be a finite number >= 0, got {tol!r}")
    d = np.ascontiguousarray(np.asarray(directions, dtype=np.float64).reshape(-1, 3))
    kind = LAMBERT if alpha is None else GGX
    a2 = 1.0 if alpha is None else float(alpha) ** 2
    if alpha is not None and not 0.0 < alpha <= 1.0:
        raise DomegaError(f"prefilter: GGX alpha must be in (0, 1], got {alpha}")
    out = np.zeros((len(d), 7))
    _cut_all(kind, alpha is not None, a2, float(tol), int(budget), d, tree.levels, tree.offsets, tree.node,
             tree.leaf_start, tree.pt_dir, tree.pt_e, tree.pt_sa, LUMINANCE_WEIGHTS.copy(), out)
    return out[:, :3], out[:, 3:6], out[:, 6].astype(np.int64)


def brute_force(directions: np.ndarray, points: np.ndarray, irradiance: np.ndarray, solid_angles: np.ndarray,
                alpha: float | None, chunk: int = 256) -> np.ndarray:
    """The brute-force quotient L(r) (alpha) or Lambert sum E(n) (alpha None) at ``directions``:
    every point, NumPy, O(T K) (the tests' and the bench's twin of :func:`prefilter_cut`)."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(d), 3))
    for a in range(0, len(d), chunk):
        c = d[a:a + chunk] @ points.T
        cp = np.maximum(c, 0.0)
        if alpha is None:
            out[a:a + chunk] = cp @ irradiance
            continue
        a2 = alpha * alpha
        g = 0.5 * (1.0 + c) * (a2 - 1.0) + 1.0
        w = a2 / (np.pi * g * g) * cp  # CONV-PREFILTER: D(h) max(n.w, 0)
        out[a:a + chunk] = (w @ irradiance) / (w @ solid_angles)[:, None]
    return out


# ---- mip 0: the box resample ---------------------------------------------------------------------


@njit(inline="always", cache=True, error_model="numpy")
def _edge_z(nx, ny, nz, ph):
    """z = cos(theta) where the great circle n.d = 0 crosses the meridian at azimuth ``ph``
    (CONV-PREFILTER: rho A(phi) + n_y z = 0, A = n_x sin(phi) - n_z cos(phi), rho = sqrt(1 - z^2))."""
    a = nx * math.sin(ph) - nz * math.cos(ph)
    return -a * math.copysign(1.0, ny) / math.sqrt(ny * ny + a * a)


@njit(inline="always", cache=True, error_model="numpy")
def _edge_Z(nx, ny, nz, ph):
    """An antiderivative in phi of :func:`_edge_z`: sgn(n_y) asin(v), v = n_x cos(phi) + n_z sin(phi)
    (= R cos(phi - phi0), R = |(n_x, n_z)|, |n| = 1; CONV-PREFILTER), as atan2(v, sqrt(n_y^2 + A^2))
    since 1 - v^2 = n_y^2 + A^2: well conditioned where v is near +-1 (edges near a meridian)."""
    c = math.cos(ph)
    s = math.sin(ph)
    v = nx * c + nz * s
    a = nx * s - nz * c
    return math.copysign(1.0, ny) * math.atan2(v, math.sqrt(ny * ny + a * a))


@njit(inline="always", cache=True, error_model="numpy")
def _edge_dZ(nx, ny, nz, lo, hi):
    """Z(hi) - Z(lo) of :func:`_edge_Z` without cancellation: with v = R cos(u), c = sqrt(1 - v^2),
    u = phi - phi0, asin(v_h) - asin(v_l) = atan2(v_h c_l - v_l c_h, c_h c_l + v_h v_l) and
    v_h c_l - v_l c_h = -R^2 sin(u_h + u_l) sin(hi - lo) / (v_h c_l + v_l c_h) (CONV-PREFILTER)."""
    ch_, sh_ = math.cos(hi), math.sin(hi)
    cl_, sl_ = math.cos(lo), math.sin(lo)
    vh = nx * ch_ + nz * sh_
    vl = nx * cl_ + nz * sl_
    ah = nx * sh_ - nz * ch_
    al = nx * sl_ - nz * cl_
    c_h = math.sqrt(ny * ny + ah * ah)
    c_l = math.sqrt(ny * ny + al * al)
    den = vh * c_l + vl * c_h
    if abs(den) > 0.5 * (abs(vh) * c_l + abs(vl) * c_h):
        # sin(u_h + u_l) R^2 = R^2 sin(hi + lo - 2 phi0) = 2 (n_x n_z cos(hi + lo) + ...) written with n:
        # R^2 sin(x - 2 phi0) = (n_x^2 - n_z^2) sin(x) - 2 n_x n_z cos(x), x = hi + lo
        x = hi + lo
        r2s = (nx * nx - nz * nz) * math.sin(x) - 2.0 * nx * nz * math.cos(x)
        num = -r2s * math.sin(hi - lo) / den
    else:
        num = vh * c_l - vl * c_h
    return math.copysign(1.0, ny) * math.atan2(num, c_h * c_l + vh * vl)


@njit(parallel=True, cache=True, error_model="numpy")
def _texel_overlaps(w, h, rn, tcen, tcos, rad, out, got):
    """Exact overlap of every KTX texel with the cells of a W x H lat-long map (CONV-PREFILTER, mip 0).

    ``rn`` (T, 4, 3): each texel's four edge-plane normals in the map's frame, pointing inwards;
    ``tcen`` (T, 3), ``tcos`` (T,): its bounding cap (map frame). In (phi, z = cos theta) the area
    element is dphi dz; over the meridian at phi the texel is z_lo(phi) <= z <= z_hi(phi), z_lo the
    largest crossing of its edges with n_y > 0, z_hi the smallest of those with n_y < 0 (edges with
    n_y = 0 are meridians: A(phi) >= 0). Between breakpoints (column edges, crossings of edges with
    the row's z0, z1, of edges with each other, meridians) the integrand
    max(0, min(z0, z_hi) - max(z1, z_lo)) is one closed form, integrated with :func:`_edge_Z`.
    out[t] += radiance x overlap (seed Eq. 12), got[t] += overlap (its exact solid angle, to rounding).
    """
    nt = rn.shape[0]
    two_pi = 2.0 * math.pi
    for t in prange(nt):
        nrm = rn[t]
        # texel-level breakpoints: pairwise edge crossings and meridian edges
        tb = np.empty(16)
        ntb = 0
        kind = np.zeros(4, dtype=np.int64)  # 1 lower (n_y > 0), -1 upper, 0 meridian
        for e in range(4):
            ny = nrm[e, 1]
            if abs(ny) > 1e-12:
                kind[e] = 1 if ny > 0.0 else -1
            else:
                # meridian: A = n_x sin(phi) - n_z cos(phi) = 0 at phi0 and phi0 + pi
                p0 = math.atan2(nrm[e, 2], nrm[e, 0])
                tb[ntb] = p0 % two_pi
                tb[ntb + 1] = (p0 + math.pi) % two_pi
                ntb += 2
        for e in range(4):
            for f in range(e + 1, 4):
                dx = nrm[e, 1] * nrm[f, 2] - nrm[e, 2] * nrm[f, 1]
                dz = nrm[e, 0] * nrm[f, 1] - nrm[e, 1] * nrm[f, 0]
                if dx * dx + dz * dz <= 1e-300:
                    continue
                p0 = math.atan2(dx, -dz)  # d = (rho sin(phi), z, -rho cos(phi))
                tb[ntb] = p0 % two_pi
                tb[ntb + 1] = (p0 + math.pi) % two_pi
                ntb += 2
        # rows and columns that the bounding cap touches
        cy = min(1.0, max(-1.0, tcen[t, 1]))
        thc = math.acos(cy)
        beta = math.acos(min(1.0, max(-1.0, tcos[t]))) + 1e-9
        th_lo = max(0.0, thc - beta)
        th_hi = min(math.pi, thc + beta)
        r0 = min(h - 1, int(th_lo * h / math.pi))
        r1 = min(h - 1, int(th_hi * h / math.pi))
        if thc - beta <= 0.0 or thc + beta >= math.pi:
            c0 = 0
            c1 = w - 1
        else:
            phc = math.atan2(tcen[t, 0], -tcen[t, 2])
            dph = math.asin(min(1.0, math.sin(beta) / math.sin(thc)))
            c0 = int(math.floor((phc - dph) * w / two_pi))
            c1 = int(math.floor((phc + dph) * w / two_pi))
            if c1 - c0 >= w:
                c0 = 0
                c1 = w - 1
        bp = np.empty(40)
        acc = np.zeros(3)
        area_t = 0.0
        for row in range(r0, r1 + 1):
            z0 = math.cos(math.pi * row / h)
            z1 = math.cos(math.pi * (row + 1) / h)
            # row-level breakpoints: each edge's crossings with z = z0 and z = z1
            rb = np.empty(16)
            nrb = 0
            for e in range(4):
                if kind[e] == 0:
                    continue
                nx, ny, nz = nrm[e, 0], nrm[e, 1], nrm[e, 2]
                rr = math.sqrt(nx * nx + nz * nz)
                p0 = math.atan2(nz, nx)
                for zeta in (z0, z1):
                    if abs(zeta) >= 1.0:
                        continue
                    sv = -ny * zeta / (math.sqrt(1.0 - zeta * zeta) * rr)  # sin(phi - phi0)
                    if abs(sv) > 1.0:
                        continue
                    u = math.asin(sv)
                    rb[nrb] = (p0 + u) % two_pi
                    rb[nrb + 1] = (p0 + math.pi - u) % two_pi
                    nrb += 2
            for cc in range(c0, c1 + 1):
                col = cc % w
                pa = two_pi * col / w
                pb = two_pi * (col + 1) / w
                m = 0
                bp[m] = pa
                m += 1
                for q in range(ntb):
                    if pa < tb[q] < pb:
                        bp[m] = tb[q]
                        m += 1
                for q in range(nrb):
                    if pa < rb[q] < pb:
                        bp[m] = rb[q]
                        m += 1
                bp[m] = pb
                m += 1
                # insertion sort of the interior breakpoints
                for q in range(2, m - 1):
                    v = bp[q]
                    k = q - 1
                    while k >= 1 and bp[k] > v:
                        bp[k + 1] = bp[k]
                        k -= 1
                    bp[k + 1] = v
                area = 0.0
                for q in range(m - 1):
                    lo = bp[q]
                    hi = bp[q + 1]
                    if hi <= lo:
                        continue
                    mid = 0.5 * (lo + hi)
                    zl = -2.0
                    zu = 2.0
                    el = -1
                    eu = -1
                    inside = True
                    for e in range(4):
                        if kind[e] == 0:
                            if nrm[e, 0] * math.sin(mid) - nrm[e, 2] * math.cos(mid) < 0.0:
                                inside = False
                            continue
                        ze = _edge_z(nrm[e, 0], nrm[e, 1], nrm[e, 2], mid)
                        if kind[e] > 0:
                            if ze > zl:
                                zl = ze
                                el = e
                        elif ze < zu:
                            zu = ze
                            eu = e
                    if not inside:
                        continue
                    top = z0
                    if eu >= 0 and zu < z0:
                        top = zu
                    else:
                        eu = -1
                    bot = z1
                    if el >= 0 and zl > z1:
                        bot = zl
                    else:
                        el = -1
                    if top <= bot:
                        continue
                    if eu >= 0:
                        ia = _edge_dZ(nrm[eu, 0], nrm[eu, 1], nrm[eu, 2], lo, hi)
                    else:
                        ia = z0 * (hi - lo)
                    if el >= 0:
                        ib = _edge_dZ(nrm[el, 0], nrm[el, 1], nrm[el, 2], lo, hi)
                    else:
                        ib = z1 * (hi - lo)
                    area += ia - ib
                if area != 0.0:
                    cell = row * w + col
                    for ch in range(3):
                        acc[ch] += rad[cell, ch] * area  # seed Eq. 12 on the overlap
                    area_t += area
        for ch in range(3):
            out[t, ch] = acc[ch]
        got[t] = area_t


def _texel_normals(n: int, rot: np.ndarray) -> np.ndarray:
    """(6 n^2, 4, 3) inward unit normals, in a map's frame, of each KTX texel's four edge planes
    (s = e_j, s = e_j+1, t = e_i, t = e_i+1 of its face: great circles)."""
    fa, sa_, ta = ktx_axes()
    e = np.arange(n + 1) * (2.0 / n) - 1.0
    centre = ktx_texel_centres(n).reshape(-1, 3)

    def part(a, b):  # texels a..b-1 (chunks on threads, elementwise: the same bits)
        t = np.arange(a, b)
        face, i, j = t // (n * n), (t // n) % n, t % n
        out = np.empty((b - a, 4, 3))
        out[:, 0] = np.cross(fa[face] + e[j][:, None] * sa_[face], ta[face])
        out[:, 1] = np.cross(fa[face] + e[j + 1][:, None] * sa_[face], ta[face])
        out[:, 2] = np.cross(fa[face] + e[i][:, None] * ta[face], sa_[face])
        out[:, 3] = np.cross(fa[face] + e[i + 1][:, None] * ta[face], sa_[face])
        out /= np.linalg.norm(out, axis=2, keepdims=True)
        out *= np.sign(np.einsum("tek,tk->te", out, centre[a:b]))[..., None]  # inwards: n . centre > 0
        return out @ rot  # n_map = R^T n_world

    return np.ascontiguousarray(np.concatenate(chunk_map(part, 6 * n * n, 1 << 16)))


def resample(env: EnvironmentMap, n: int, model: str = "box", subdivisions: int | None = None,
             split: int | None = None, irradiance: np.ndarray | None = None) -> np.ndarray:
    """(6, n, n, 3) mean radiance of the map over each KTX texel (the box filter; CONV-KTXCUBE).

    A texel's radiance is the R^Delta of its overlap with the map's cells over its exact solid
    angle. Lat-long maps (every reading is one): the overlap is exact in both angles, a closed-form
    piecewise integral in (phi, cos theta) (:func:`_texel_overlaps`, CONV-PREFILTER), so a constant
    map gives a constant face and the power is the map's, both to rounding (tests/test_prefilter.py);
    it takes no ``split`` (refused). Other partitions: ``split`` x ``split`` exact sub-cells per cell,
    each given to the texel its centre lies in (default 16 sub-cells per texel width, at most 16).
    """
    rd = read(env, model, subdivisions)
    m = rd.map
    p = m.partition
    e_all = m.irradiance if irradiance is None else np.asarray(irradiance, dtype=np.float64)
    if split is not None and isinstance(p, LatLong):
        raise DomegaError("resample: split applies to the sub-cell resample of other partitions; a lat-long "
                          "map's overlap is exact, leave split out")
    if split is None and not isinstance(p, LatLong):
        cell = math.sqrt(4.0 * math.pi / p.size)
        texel = math.sqrt(float(ktx_solid_angles(n)[0].min()))
        split = int(np.clip(math.ceil(16.0 * cell / texel), 1, 16))
    out = np.zeros((6 * n * n, 3))
    got = np.zeros(6 * n * n)
    rad = np.ascontiguousarray(e_all / p.solid_angles[:, None])  # radiance per cell
    if isinstance(p, LatLong):
        rot = np.ascontiguousarray(m.to_world)
        centre, cos_b, _ = texel_caps(n)
        _texel_overlaps(p.width, p.height, _texel_normals(n, rot), np.ascontiguousarray(centre @ rot),
                        np.ascontiguousarray(cos_b), rad, out, got)
    else:
        split = p.valid_factor(int(split)) if split > 1 else 1
        fine = p.refined(split) if split > 1 else p
        step = 1 << 21
        for a in range(0, fine.size, step):
            cells = np.arange(a, min(fine.size, a + step))
            parent = p.coarse_index(cells, split) if split > 1 else cells
            dirs = fine.directions_of(cells) @ m.to_world.T
            sa = fine.solid_angles_of(cells)
            tex = ktx_texel_of(dirs, n)
            got += np.bincount(tex, weights=sa, minlength=6 * n * n)
            for c in range(3):
                out[:, c] += np.bincount(tex, weights=rad[parent, c] * sa, minlength=6 * n * n)  # seed Eq. 12
    if (got <= 0).any():
        raise DomegaError(f"prefilter: the map ({p.spec}) is too coarse for a {n}^2 face: give a smaller --size "
                          "or a finer map")
    return (out / ktx_solid_angles(n).reshape(-1)[:, None]).reshape(6, n, n, 3)


# ---- the bake ------------------------------------------------------------------------------------


def default_mips(size: int) -> int:
    """Mips from ``size`` down to 4^2 (1 when size < 4)."""
    return max(1, int(math.log2(max(size, 1))) - 1)


def specular_chain(env: EnvironmentMap, size: int, roughness: np.ndarray, *, model: str = "box",
                   subdivisions: int | None = None, tol: float = 0.005, irradiance: np.ndarray | None = None,
                   tree: SourceTree | None = None, progress=None) -> tuple[list, list, dict]:
    """The mips (6, N_k, N_k, 3) float32 of the chain, their bounds and statistics (mip 0 the resample
    when its roughness is 0; every other mip by :func:`prefilter_cut`)."""
    if tree is None:
        tree = SourceTree.of(env, model, subdivisions, irradiance)
    mips, bounds, stats = [], [], {"evaluations": [], "seconds": [], "cpu_seconds": [], "max_bound": []}
    for k, r in enumerate(roughness):
        n = max(1, size >> k)
        t0 = time.perf_counter()
        c0 = time.process_time()
        if r <= 0.0:
            img = resample(env, n, model, subdivisions, irradiance=irradiance)
            bnd = np.zeros_like(img)
            ev = 0
        else:
            dirs = ktx_texel_centres(n).reshape(-1, 3)
            val, b, e = prefilter_cut(tree, dirs, float(r) ** 2, tol)
            img = val.reshape(6, n, n, 3)
            bnd = b.reshape(6, n, n, 3)
            ev = int(e.sum())
        mips.append(img.astype(np.float32))
        bounds.append(bnd)
        # Largest bound / value over texels with a value (JSON-safe: a black texel's bound is absolute).
        rel = np.where(img > 0, bnd / np.maximum(img, 1e-300), 0.0)
        stats["evaluations"].append(ev)
        stats["seconds"].append(time.perf_counter() - t0)
        stats["cpu_seconds"].append(time.process_time() - c0)
        stats["max_bound"].append(float(rel.max()) if rel.size else 0.0)
        if progress is not None:
            progress(k + 1, len(roughness))
    return mips, bounds, stats


def irradiance_cube(tree: SourceTree, n: int, tol: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """(6, n, n, 3) Lambert irradiance E(n) = sum_k R^Delta_k max(n.w_k, 0) at the texel centres,
    and its bound (<= tol E): the exact Lambert sum to ``tol``."""
    val, b, _ = prefilter_cut(tree, ktx_texel_centres(n).reshape(-1, 3), None, tol)
    return val.reshape(6, n, n, 3), b.reshape(6, n, n, 3)


def bake(env: EnvironmentMap, *, size: int = 256, mips: int | None = None, roughness_map: str = "linear",
         brdf: str = "ggx", model: str = "box", subdivisions: int | None = None, sun: str = "none",
         sh_order: int = 2, sh_window: float | None = None, lut: int = 128, tol: float = 0.005,
         irradiance_size: int = 32, progress=None):
    """Bake ``env`` for an engine (``domega prefilter``): the :class:`~domega.engine.types.Bake`.

    ``env`` is loaded with its layout, yaw and pixel policies by the caller. ``size`` is mip 0's face
    size, ``mips`` the number of levels (default down to 4^2; at most down to 1^2). ``brdf`` must
    be ``ggx`` (alpha = roughness^2). ``sun`` ``auto`` cuts the dominant compact source out into
    a :class:`~domega.engine.types.Sun` and prefilters the residual; ``none`` prefilters the
    whole map. ``sh_order`` 0..4, ``sh_window`` Sloan's windowing strength (None: none), ``lut`` the
    DFG LUT's size, ``tol`` the relative error bound of every texel of mips >= 1.
    ``progress(done, total)`` is called after each stage.
    """
    from . import dfg, sh as shmod
    from . import sun as sunmod
    from .types import Bake

    t_start = time.perf_counter()
    c_start = time.process_time()
    if brdf != "ggx":
        raise DomegaError(f"prefilter: --brdf {brdf!r} is not supported; the split sum is defined for ggx")
    size = int(size)
    if size < 1 or size & (size - 1):
        raise DomegaError(f"prefilter: --size must be a power of two >= 1, got {size}")
    full = int(math.log2(size)) + 1
    if mips is None:
        mips = default_mips(size)
    mips = int(mips)
    if not 1 <= mips <= full:
        raise DomegaError(f"prefilter: --mips must be in 1..{full} for --size {size} (down to 1^2), got {mips}")
    if sun not in ("auto", "none"):
        raise DomegaError(f"prefilter: --sun must be auto or none, got {sun!r}")
    if not 0 <= int(sh_order) <= 4:
        raise DomegaError(f"prefilter: --sh-order must be 0..4, got {sh_order}")
    timings = {}
    cpu = {}  # CPU seconds (user + sys, all threads) per stage

    t0, c0 = time.perf_counter(), time.process_time()
    rd = read(env, model, subdivisions)
    e_full = rd.map.irradiance
    cut_sun = None
    e_res = e_full
    if sun == "auto":
        cut_sun, e_res = sunmod.cut_sun(rd.map)
    tree = SourceTree.of(env, model, subdivisions, irradiance=e_res)
    timings["tree"] = time.perf_counter() - t0
    cpu["tree"] = time.process_time() - c0
    stages = mips + 3
    done = [0]

    def step(*_):
        done[0] += 1
        if progress is not None:
            progress(done[0], stages)

    t0, c0 = time.perf_counter(), time.process_time()
    rough = mip_roughness(mips, roughness_map)
    spec, bounds, stats = specular_chain(env, size, rough, model=model, subdivisions=subdivisions, tol=tol,
                                         irradiance=None if cut_sun is None else e_res, tree=tree, progress=step)
    timings["specular"] = time.perf_counter() - t0
    cpu["specular"] = time.process_time() - c0

    t0, c0 = time.perf_counter(), time.process_time()
    irr, irr_bound = irradiance_cube(tree, irradiance_size)
    timings["irradiance"] = time.perf_counter() - t0
    cpu["irradiance"] = time.process_time() - c0
    step()

    t0, c0 = time.perf_counter(), time.process_time()
    coeffs = shmod.project_irradiance(rd.map.directions, e_res, int(sh_order), window=sh_window)
    timings["sh"] = time.perf_counter() - t0
    cpu["sh"] = time.process_time() - c0
    step()

    t0, c0 = time.perf_counter(), time.process_time()
    table = dfg.dfg_lut(int(lut), LUT_SMITH) if lut else np.zeros((0, 0, 4), dtype=np.float32)
    timings["lut"] = time.perf_counter() - t0
    cpu["lut"] = time.process_time() - c0
    step()

    meta = {
        "map": env.name, "reading": rd.model, "subdivisions": rd.subdivisions, "brdf": "ggx",
        "alpha": "roughness^2", "roughness_map": roughness_map, "tol": tol,
        "max_relative_bound": stats["max_bound"], "evaluations": stats["evaluations"],
        "mip_seconds": stats["seconds"], "mip_cpu_seconds": stats["cpu_seconds"], "cpu_timings": cpu,
        "sh_order": int(sh_order), "sh_window": sh_window,
        "sh_basis": shmod.BASIS_DOC, "irradiance_size": irradiance_size, "lut_smith": LUT_SMITH,
        "irradiance_max_relative_bound": float(np.max(irr_bound / np.maximum(irr, 1e-300))) if irr.size else 0.0,
        "units": {"specular": "W m^-2 sr^-1 (radiance)", "irradiance": "W m^-2", "sh": "W m^-2 (irradiance)",
                  "sun": "W m^-2 and lux"},
        "timings": timings, "seconds": time.perf_counter() - t_start,
        "cpu_seconds": time.process_time() - c_start, "power": e_full.sum(axis=0).tolist(),
    }
    return Bake(specular=spec, roughness=rough, roughness_map=roughness_map, irradiance=irr.astype(np.float32),
                sh=coeffs, sh_conventions=shmod.conventions(coeffs), lut=table, sun=cut_sun, meta=meta)
