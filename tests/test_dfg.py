"""The DFG LUT (CONV-DFG) against an independent brute-force integral over w_l and known limits."""

import numpy as np
import pytest

from domega.brdf.ggx import ggx_d_array, smith_g1_array
from domega.engine import dfg


def _brute(mu, alpha, m=1200):
    # Midpoint rule over (cos theta_l, phi_l) on the upper hemisphere: sum f_1 cos dw_l, F = 1 and Fc.
    c = (np.arange(m) + 0.5) / m
    ph = (np.arange(2 * m) + 0.5) * np.pi / (2 * m)  # [0, pi], symmetric
    C, PH = np.meshgrid(c, ph, indexing="ij")
    S = np.sqrt(1 - C * C)
    lx, ly, lz = S * np.cos(PH), S * np.sin(PH), C
    v = np.array([np.sqrt(1 - mu * mu), 0.0, mu])
    hx, hy, hz = lx + v[0], ly, lz + v[2]
    hn = np.sqrt(hx * hx + hy * hy + hz * hz)
    nh = hz / hn
    vh = (hx * v[0] + hz * v[2]) / hn
    d = ggx_d_array(alpha, nh.ravel()).reshape(nh.shape)
    g = smith_g1_array(alpha, np.full(1, mu))[0] * smith_g1_array(alpha, C.ravel()).reshape(C.shape)
    f1cos = d * g / (4 * mu)  # D G / (4 mu n.l) times n.l
    fc = (1 - vh) ** 5
    dw = (1.0 / m) * (np.pi / (2 * m)) * 2  # d(cos) d(phi), both halves in phi
    return (f1cos * (1 - fc)).sum() * dw, (f1cos * fc).sum() * dw


@pytest.mark.parametrize("mu,alpha", [(0.9, 0.5), (0.5, 0.3), (0.2, 0.8), (0.7, 1.0)])
def test_dfg_matches_a_brute_force_integral(mu, alpha):
    a, b = dfg.dfg_terms(mu, alpha, "separable")
    ra, rb = _brute(mu, alpha)
    # the midpoint rule on 1200 x 2400 directions converges to ~1e-4 at these roughnesses
    assert abs(a[0, 0] - ra) < 5e-4 and abs(b[0, 0] - rb) < 5e-4


def test_dfg_converges_in_its_nodes():
    mu = np.array([0.05, 0.3, 0.8, 1.0])
    al = np.array([0.01, 0.2, 0.6, 1.0])
    a, b = dfg.dfg_terms(mu, al)
    a2, b2 = dfg.dfg_terms(mu, al, nodes_u=512, nodes_phi=256)
    assert np.abs(a - a2).max() < 3e-3 and np.abs(b - b2).max() < 1e-4  # default 64 x 32 nodes


def test_dfg_limits():
    # alpha -> 0: a mirror, h = n, v.h = mu: A -> 1 - (1 - mu)^5, B -> (1 - mu)^5 (G -> 1 away from grazing)
    mu = np.array([0.3, 0.6, 0.95])
    a, b = dfg.dfg_terms(mu, 1e-3)
    np.testing.assert_allclose(a[0], 1 - (1 - mu) ** 5, atol=2e-3)
    np.testing.assert_allclose(b[0], (1 - mu) ** 5, atol=2e-3)
    lut = dfg.dfg_lut(16)
    assert lut.shape == (16, 16, 4)
    assert (lut[..., 2] <= 1 + 1e-6).all() and (lut[..., 0] >= 0).all() and (lut[..., 1] >= 0).all()
    np.testing.assert_allclose(lut[..., 2], lut[..., 0] + lut[..., 1], rtol=1e-6)
    assert (np.diff(lut[:, -1, 2]) < 0).all()  # rougher loses more energy to single scattering at normal view
    assert (lut[..., 3] <= 1).all() and (np.diff(lut[:, 0, 3]) < 0).all()
