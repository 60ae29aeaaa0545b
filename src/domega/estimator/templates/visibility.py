"""Kernel template of the reference sum with visibility, one module per BRDF.

Read as text by :func:`domega.estimator.build.generate` (``generate(brdf, "visibility")``), never
imported; the generated ``brdf`` function is put ahead of it, as for ``templates/reference.py``.

    out[s] = sum_k e[k] F_r(wo[s], d[k], n[s]) vis[s, group[k]]

the seed's sum with F_r a function of x that includes the visibility (footnote 1): ``vis`` is a
block of visibility fractions, one row per shading point, one column per visibility group (a
map cell, or a light), ``group[k]`` the group of quadrature point k. Tiles wholly below a point's
horizon are skipped exactly (every lobe is zero there), and each tile's terms are summed in the
evaluation type, the tile sums in float64, one thread per point: deterministic.
"""

from numba import njit, prange

from domega.estimator.templates._placeholders import brdf


@njit(cache=True, fastmath={"reassoc", "contract", "nsz", "arcp", "nnan", "ninf"}, error_model="numpy")
def _visible_point_sum(p, nx, ny, nz, ox, oy, oz, co, dx, dy, dz, er, eg, eb, group, vis, tile_axis, tile_sin,
                       tile_size, zero):
    ar = 0.0
    ag = 0.0
    ab = 0.0
    if co <= 0.0:
        return ar, ag, ab
    for t in range(tile_axis.shape[0]):
        if nx * tile_axis[t, 0] + ny * tile_axis[t, 1] + nz * tile_axis[t, 2] < -tile_sin[t]:
            continue
        b = t * tile_size
        tr = zero
        tg = zero
        tb = zero
        for j in range(b, b + tile_size):
            v = vis[group[j]]
            if v == 0.0:
                continue
            ci = nx * dx[j] + ny * dy[j] + nz * dz[j]
            cio = ox * dx[j] + oy * dy[j] + oz * dz[j]
            fr, fg, fb = brdf(p, ci, co, cio)
            tr += er[j] * fr * v
            tg += eg[j] * fg * v
            tb += eb[j] * fb * v
        ar += tr
        ag += tg
        ab += tb
    return ar, ag, ab


@njit(parallel=True, cache=True, error_model="numpy")
def visible_sum(p, n, wo, cos_o, dx, dy, dz, er, eg, eb, group, vis, tile_axis, tile_sin, tile_size, zero, out):
    """out[s] = sum_k e[k] F_r(wo[s], d[k], n[s]) vis[s, group[k]] (module docstring)."""
    for s in prange(n.shape[0]):
        r, g, b = _visible_point_sum(p, n[s, 0], n[s, 1], n[s, 2], wo[s, 0], wo[s, 1], wo[s, 2], cos_o[s],
                                     dx, dy, dz, er, eg, eb, group, vis[s], tile_axis, tile_sin, tile_size, zero)
        out[s, 0] = r
        out[s, 1] = g
        out[s, 2] = b
