"""Kernel template of the multiple-importance-sampling estimator (CONV-MIS), one module per BRDF.

Read as text by :func:`domega.estimator.mis._mis_kernels`, never imported: the generator drops
the import of the placeholders and defines, ahead of this text, the BRDF ``brdf`` and its lobe
mixture's sampler ``brdf_sample`` and density ``brdf_pdf``
(:func:`domega.brdf.sampling.mixture_source`).

One shading point per ``prange`` iteration, its N iterations in order on its own counter-based
stream (:func:`domega.estimator.mis.point_stream`), its mean and squared deviations by Welford's
update: results do not depend on the number of threads or on which thread runs a point.
"""

from numba import njit, prange

from domega.brdf.lobes import sincos_turns
from domega.environment.sampling import alias_draw, alias_prefetch, latlong_azimuth, latlong_cell_fast, latlong_point_at
from domega.estimator.mis import point_stream, uniform, uniform_ahead
from domega.estimator.templates._placeholders import brdf, brdf_pdf, brdf_sample
from domega.sphere.frame import duff_basis


# contract (fused multiply-adds), nsz and arcp (x / y as x * (1 / y)): none changes a result by
# more than rounding, and the order of every sum stays fixed, so results stay reproducible.
_FASTMATH = {"contract", "nsz", "arcp", "afn"}


@njit(parallel=True, cache=True, error_model="numpy", fastmath=_FASTMATH)
def mis_latlong(p, c, n, wo, to_world, width, height, cos_edges, slots, cells, key0, key1, samples, power,
                mean, m2):
    """mean[s], m2[s] (P, 3): the MIS values' mean and sum of squared deviations over N = samples.

    Iteration j of point s draws seven uniforms from the point's stream, in this order: the map
    strategy's cell (two, the alias table of p_k, ``slots`` (K, 2) = (prob, alias)) and its point
    in the cell (phi, then cos theta; CONV-MAPSAMPLING), then the BRDF strategy's lobe and
    direction (three). The map is lat-long, width x height cells in its own frame, turned into
    the world by ``to_world``, cos_edges (H + 1,) the cosines of its row edges; ``cells`` (K, 4)
    = (p_k / Delta omega_k, R_k rgb), one row per cell so a draw touches one cache line.
    ``power``: the power heuristic, else balance.
    """
    for s in prange(n.shape[0]):
        nx, ny, nz = n[s, 0], n[s, 1], n[s, 2]
        tx, ty, tz, bx, by, bz = duff_basis(nx, ny, nz)
        ox = wo[s, 0] * tx + wo[s, 1] * ty + wo[s, 2] * tz
        oy = wo[s, 0] * bx + wo[s, 1] * by + wo[s, 2] * bz
        oz = wo[s, 0] * nx + wo[s, 1] * ny + wo[s, 2] * nz
        for ch in range(3):
            mean[s, ch] = 0.0
            m2[s, ch] = 0.0
        if not oz > 0.0:  # F_r vanishes for w_o below the horizon: exactly 0
            continue
        state = point_stream(key0, key1, s)
        ar = 0.0
        ag = 0.0
        ab = 0.0
        qr = 0.0
        qg = 0.0
        qb = 0.0
        u0_next = uniform_ahead(state, 1)  # iteration 0's first uniform
        for j in range(samples):
            vr = 0.0
            vg = 0.0
            vb = 0.0
            # -- the map strategy: a cell by p_k, a point uniform in it, turned into the world
            # The cell's uniform was read one iteration early, and the next iteration's is read now
            # (7 draws on), so the rows its alias draw reads are on their way from memory while
            # this iteration computes (alias_prefetch); the numbers drawn are those of the stream.
            u0 = u0_next
            state, _ = uniform(state)
            u0_next = uniform_ahead(state, 7)
            alias_prefetch(slots, cells, u0_next)
            state, u1 = uniform(state)
            state, u2 = uniform(state)
            state, u3 = uniform(state)
            k = alias_draw(slots, u0, u1)
            cp, sp = sincos_turns(latlong_azimuth(k, width, u2))  # latlong_point, its sin and cos cheaper
            mx, my, mz = latlong_point_at(k, width, cos_edges, cp, sp, u3)
            wx = to_world[0, 0] * mx + to_world[0, 1] * my + to_world[0, 2] * mz
            wy = to_world[1, 0] * mx + to_world[1, 1] * my + to_world[1, 2] * mz
            wz = to_world[2, 0] * mx + to_world[2, 1] * my + to_world[2, 2] * mz
            ix = wx * tx + wy * ty + wz * tz
            iy = wx * bx + wy * by + wz * bz
            iz = wx * nx + wy * ny + wz * nz
            if iz > 0.0:
                pm = cells[k, 0]
                pb = brdf_pdf(p, c, ox, oy, oz, ix, iy, iz)
                fr, fg, fb = brdf(p, iz, oz, ox * ix + oy * iy + oz * iz)
                w = pm / (pm * pm + pb * pb) if power else 1.0 / (pm + pb)
                vr += cells[k, 1] * fr * w
                vg += cells[k, 2] * fg * w
                vb += cells[k, 3] * fb * w
            # -- the BRDF strategy: a lobe, a direction in the local frame, its cell
            state, u0 = uniform(state)
            state, u1 = uniform(state)
            state, u2 = uniform(state)
            ix, iy, iz = brdf_sample(p, c, ox, oy, oz, u0, u1, u2)
            if iz > 0.0:
                wx = ix * tx + iy * bx + iz * nx
                wy = ix * ty + iy * by + iz * ny
                wz = ix * tz + iy * bz + iz * nz
                mx = to_world[0, 0] * wx + to_world[1, 0] * wy + to_world[2, 0] * wz
                my = to_world[0, 1] * wx + to_world[1, 1] * wy + to_world[2, 1] * wz
                mz = to_world[0, 2] * wx + to_world[1, 2] * wy + to_world[2, 2] * wz
                k = latlong_cell_fast(mx, my, mz, width, height)  # latlong_cell's cell
                pm = cells[k, 0]
                pb = brdf_pdf(p, c, ox, oy, oz, ix, iy, iz)
                if pb > 0.0:
                    fr, fg, fb = brdf(p, iz, oz, ox * ix + oy * iy + oz * iz)
                    w = pb / (pm * pm + pb * pb) if power else 1.0 / (pm + pb)
                    vr += cells[k, 1] * fr * w
                    vg += cells[k, 2] * fg * w
                    vb += cells[k, 3] * fb * w
            # Welford's running mean and sum of squared deviations, in order.
            inv = 1.0 / (j + 1)
            d = vr - ar
            ar += d * inv
            qr += d * (vr - ar)
            d = vg - ag
            ag += d * inv
            qg += d * (vg - ag)
            d = vb - ab
            ab += d * inv
            qb += d * (vb - ab)
        mean[s, 0] = ar
        mean[s, 1] = ag
        mean[s, 2] = ab
        m2[s, 0] = qr
        m2[s, 1] = qg
        m2[s, 2] = qb
