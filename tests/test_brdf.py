"""BRDF lobes and spec strings, against a NumPy twin written from textbooks.

The twin below works on vectors, not on the three dot products domega's lobes use: it forms the
half vector h and the mirror direction r explicitly, writes D in its tan form, Smith G1 as
2 / (1 + sqrt(1 + alpha^2 tan^2)), the height-correlated G2 = 1 / (1 + Lambda_i + Lambda_o), and
the conductor Fresnel from the complex index with NumPy complex numbers, so it shares no closed
form with ``domega.brdf.lobes``. Then property oracles: zero below either horizon, reciprocity,
directional albedo <= 1 (and = 1 where it is known exactly).

References: Walter et al. 2007 (GGX, Smith G1); Heitz 2014, JCGT 3(2) (Lambda, height-correlated
G2); Schlick 1994; Born & Wolf, Principles of Optics, Sec. 14.2 (Fresnel for an absorbing medium);
Lewis 1994 (normalized Phong); Akenine-Moller et al., Real-Time Rendering 4th ed., Sec. 9.8.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.special import roots_legendre

from domega.brdf import BRDF, GGX, BlinnPhong, Lambert, Phong, parse_brdf
from domega.errors import DomegaError
from domega.estimator.reference import evaluate_brdf

#: twin vs kernel on well-conditioned inputs (n.w >= 0.05, |w_i + w_o|^2 >= 0.2, r.w_i >= 0.3 for
#: powers): a few float64 roundings, amplified at most ~10x by 1/co and by the power x^n
TWIN_RTOL = 1e-12
#: inputs near grazing (n.w_o down to 2e-4) or with |w_i + w_o|^2 down to 1e-4: rounding of the float64
#: dot products themselves is amplified by 1/co and 1/|w_i + w_o|^2 (measured up to 1e-10 at alpha = 0.1)
ILL_CONDITIONED_RTOL = 1e-9
#: reciprocity of the kernel with itself: F_r/ci and F_r/co are computed by different roundings
RECIPROCITY_RTOL = 1e-12
#: Gauss-Legendre (512 in cos theta) x midpoint (1024 in phi, spectral for a periodic integrand):
#: lobes with alpha >= 0.1 or exponent <= 100, w_o up to 80 degrees, are resolved to < 1e-10
#: (test_albedo_grid_is_converged; at 85 degrees alpha = 0.1 would need 2048 in phi)
ALBEDO_QUAD_ATOL = 1e-9

#: every lobe and Fresnel variant, with RGB parameters so a swapped channel shows
SPECS = [
    "lambert:albedo=0.8",
    "lambert:albedo=0.2/0.5/0.9",
    "phong:exponent=1",
    "phong:exponent=100,ks=0.9/0.6/0.3",
    "blinn:exponent=50",
    "ggx:alpha=0.3",
    "ggx:alpha=0.1,f0=0.04",
    "ggx:alpha=0.6,f0=0.9/0.5/0.1,ks=0.5/1/0.7",
    "ggx:alpha=0.2,eta=0.2/0.9/1.1,k=3.9/2.4/2.2",
    "ggx:alpha=0.3,smith=correlated",
    "ggx:alpha=0.5,eta=1.5/0.3/2.0,k=0.5/3.0/1.0,smith=correlated",
    "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04",
]


# ---- the NumPy twin ------------------------------------------------------------------------

def dot(a, b):
    return np.einsum("...k,...k->...", a, b)


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def tan2(c):
    """tan^2 of the angle whose cosine is c."""
    return (1.0 - c * c) / (c * c)


def ggx_D(alpha, nh):
    """Trowbridge-Reitz D(h) = 1 / (pi alpha^2 cos^4 (1 + tan^2 / alpha^2)^2), per sr of h (Walter Eq. 33)."""
    return 1.0 / (np.pi * alpha**2 * nh**4 * (1.0 + tan2(nh) / alpha**2) ** 2)


def smith_G1(alpha, c):
    """Smith masking for GGX, 2 / (1 + sqrt(1 + alpha^2 tan^2)) (Walter Eq. 34)."""
    return 2.0 / (1.0 + np.sqrt(1.0 + alpha**2 * tan2(c)))


def smith_Lambda(alpha, c):
    """(-1 + sqrt(1 + alpha^2 tan^2)) / 2 (Heitz 2014, Eq. 72)."""
    return 0.5 * (-1.0 + np.sqrt(1.0 + alpha**2 * tan2(c)))


def fresnel_conductor_complex(eta, k, c):
    """Unpolarized reflectance from vacuum onto eta + i k, Fresnel's equations in complex form."""
    m = eta + 1j * k
    root = np.sqrt(m * m - (1.0 - c * c))  # m cos(theta_t) by Snell's law
    r_s = (c - root) / (c + root)
    r_p = (m * m * c - root) / (m * m * c + root)
    return 0.5 * (np.abs(r_s) ** 2 + np.abs(r_p) ** 2)


def twin_lobe(lobe, w_o, w_i, n):
    """F_r of one lobe (cosine folded in), (..., 3), from the vectors."""
    ci, co = dot(n, w_i), dot(n, w_o)
    above = (ci > 0) & (co > 0)
    ones = np.ones(3)
    with np.errstate(all="ignore"):
        if isinstance(lobe, Lambert):
            f = (ci / np.pi)[..., None] * np.array(lobe.albedo)
        elif isinstance(lobe, BlinnPhong):
            h = unit(w_i + w_o)
            m = lobe.exponent
            f = ((m + 2) * (m + 4) / (8 * np.pi * (2.0 ** (-m / 2) + m)) * np.maximum(dot(n, h), 0.0) ** m * ci)[..., None] * np.array(lobe.ks)
        elif isinstance(lobe, Phong):
            r = 2.0 * co[..., None] * n - w_o  # mirror of w_o about n
            m = lobe.exponent
            f = ((m + 2) / (2 * np.pi) * np.maximum(dot(r, w_i), 0.0) ** m * ci)[..., None] * np.array(lobe.ks)
        elif isinstance(lobe, GGX):
            a = lobe.alpha
            h = unit(w_i + w_o)
            nh, hi = dot(n, h), dot(h, w_i)
            if lobe.smith == "separable":
                G = smith_G1(a, ci) * smith_G1(a, co)
            else:
                G = 1.0 / (1.0 + smith_Lambda(a, ci) + smith_Lambda(a, co))
            if lobe.fresnel == "none":
                F = ones
            elif lobe.fresnel == "schlick":
                f0 = np.array(lobe.f0)
                F = f0 + (1.0 - f0) * (1.0 - hi[..., None]) ** 5
            else:
                F = np.stack([fresnel_conductor_complex(e, k, hi) for e, k in zip(lobe.eta, lobe.k)], axis=-1)
            # f = D G F / (4 ci co); times ci for the folded cosine
            f = (ggx_D(a, nh) * G / (4.0 * co))[..., None] * F * np.array(lobe.ks)
        else:
            raise TypeError(f"no twin for {lobe!r}")
    return np.where(above[..., None], f, 0.0)


def twin_brdf(brdf: BRDF, w_o, w_i, n):
    """F_r of a sum of lobes, (..., 3)."""
    return sum(twin_lobe(lobe, w_o, w_i, n) for lobe in brdf.lobes)


def random_unit(rng, shape):
    return unit(rng.normal(size=tuple(shape) + (3,)))


def well_conditioned_triples(seed: int, count: int = 6000):
    """Random (w_o, w_i, n) with both directions above the horizon, away from grazing and w_i = -w_o."""
    rng = np.random.default_rng(seed)
    n, w_o, w_i = (random_unit(rng, (count,)) for _ in range(3))
    w_o = np.where((dot(n, w_o) < 0)[:, None], -w_o, w_o)
    w_i = np.where((dot(n, w_i) < 0)[:, None], -w_i, w_i)
    r = 2.0 * dot(n, w_o)[:, None] * n - w_o
    keep = (dot(n, w_o) >= 0.05) & (dot(n, w_i) >= 0.05) & (2.0 + 2.0 * dot(w_o, w_i) >= 0.2) & (dot(r, w_i) >= 0.3)
    return w_o[keep], w_i[keep], n[keep]


@functools.lru_cache(maxsize=2)
def hemisphere_grid(n_mu: int = 512, n_phi: int = 1024):
    """Directions and weights (sr) over the upper hemisphere of +Z: GL in cos theta, midpoint in phi."""
    x, w = roots_legendre(n_mu)
    mu, w_mu = 0.5 * (x + 1.0), 0.5 * w
    phi = (np.arange(n_phi) + 0.5) * (2.0 * np.pi / n_phi)
    s = np.sqrt(1.0 - mu * mu)
    d = np.stack([s[:, None] * np.cos(phi), s[:, None] * np.sin(phi), np.broadcast_to(mu[:, None], (n_mu, n_phi))], axis=-1)
    d, w = d.reshape(-1, 3), np.repeat(w_mu * (2.0 * np.pi / n_phi), n_phi)
    for arr in (d, w):
        arr.setflags(write=False)  # cached: shared by every caller
    return d, w


def albedo(brdf, theta_o: float, grid=None) -> np.ndarray:
    """Directional albedo int F_r(w_o, w_i, n) dw_i (RGB) for n = +Z, w_o at theta_o."""
    d, w = hemisphere_grid() if grid is None else grid
    w_o = np.array([np.sin(theta_o), 0.0, np.cos(theta_o)])
    return w @ evaluate_brdf(brdf, w_o, d, np.array([0.0, 0.0, 1.0]))


# ---- spec strings --------------------------------------------------------------------------

@pytest.mark.parametrize("spec, expected", [
    ("lambert:albedo=0.8", BRDF((Lambert((0.8, 0.8, 0.8)),))),
    ("ggx:alpha=0.3", BRDF((GGX(alpha=0.3, fresnel="none", smith="separable"),))),
    ("ggx:alpha=0.1,f0=0.04", BRDF((GGX(alpha=0.1, fresnel="schlick", f0=0.04),))),
    ("phong:exponent=100", BRDF((Phong(exponent=100.0, ks=1.0),))),
    ("blinn:exponent=20,ks=0.5", BRDF((BlinnPhong(exponent=20.0, ks=0.5),))),
    ("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04",
     BRDF((Lambert(0.5), GGX(alpha=0.2, fresnel="schlick", f0=(0.04, 0.04, 0.04))))),
    ("ggx:alpha=0.2,eta=0.2/0.9/1.1,k=3.9/2.4/2.2",
     BRDF((GGX(alpha=0.2, fresnel="conductor", eta=(0.2, 0.9, 1.1), k=(3.9, 2.4, 2.2)),))),
    ("ggx:alpha=0.3,smith=correlated", BRDF((GGX(alpha=0.3, smith="correlated"),))),
    (" lambert:albedo=0.1/0.2/0.3 ", BRDF((Lambert((0.1, 0.2, 0.3)),))),
])
def test_spec_parses_to_the_lobes_it_names(spec, expected):
    brdf = parse_brdf(spec)
    assert brdf == expected
    assert parse_brdf(brdf.spec) == brdf  # the canonical spec reads back


def test_spec_parameters_reach_the_kernel():
    # Conductor: alpha, ks = 1, eta_rgb, k_rgb in the flat parameter vector the kernels read
    p = parse_brdf("ggx:alpha=0.2,eta=0.2/0.9/1.1,k=3.9/2.4/2.2").params()
    np.testing.assert_array_equal(p, [0.2, 1, 1, 1, 0.2, 0.9, 1.1, 3.9, 2.4, 2.2])
    p = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04").params()
    np.testing.assert_array_equal(p, [0.5, 0.5, 0.5, 0.2, 1, 1, 1, 0.04, 0.04, 0.04])


LOBE_NAMES = ("lambert", "phong", "blinn", "ggx")


@pytest.mark.parametrize("spec, must_name", [
    ("bogus", LOBE_NAMES),  # unknown lobe: the grammar
    ("bogus:alpha=0.3", LOBE_NAMES),
    ("lambert:albedo=0.5+", LOBE_NAMES),  # an empty lobe after '+'
    ("", LOBE_NAMES),  # empty
    ("   ", LOBE_NAMES),
    ("ggx:alpha=abc", LOBE_NAMES),  # bad number: the grammar
    ("lambert:rho=0.5", ("albedo",)),  # unknown key: the keys of that lobe
    ("ggx:alpha=0.3,roughness=2", ("alpha", "f0", "eta", "k", "smith", "ks")),
    ("lambert:albedo", ("albedo",)),  # key without '='
    ("ggx:f0=0.04", ("alpha=",)),  # missing alpha
    ("phong:ks=0.5", ("exponent=",)),
    ("ggx:alpha=0", ("[0.0001, 1]",)),
    ("ggx:alpha=1e-5", ("[0.0001, 1]", "narrower than a cell")),
    ("ggx:alpha=1.5", ("[0.0001, 1]",)),
    ("ggx:alpha=0.3,smith=uncorrelated", ("separable", "correlated")),
    ("ggx:alpha=0.3,f0=0.04,eta=1/1/1", ("f0", "eta,k")),
    ("lambert:albedo=0.1/0.2", ("r/g/b",)),
    ("lambert:albedo=inf", ("finite",)),
    ("phong:exponent=-1", (">= 0",)),
])
def test_bad_spec_says_what_is_accepted(spec, must_name):
    with pytest.raises(DomegaError) as e:
        parse_brdf(spec)
    msg = str(e.value)
    assert "\n" not in msg
    for word in must_name:
        assert word in msg, msg


# ---- each lobe against the twin -------------------------------------------------------------

@pytest.mark.parametrize("spec", SPECS)
def test_lobe_matches_textbook_twin(spec):
    brdf = parse_brdf(spec)
    w_o, w_i, n = well_conditioned_triples(seed=11)
    assert len(n) > 1000
    got = evaluate_brdf(brdf, w_o, w_i, n)
    want = twin_brdf(brdf, w_o, w_i, n)
    assert np.all(want > 0)
    np.testing.assert_allclose(got, want, rtol=TWIN_RTOL, atol=0)


@pytest.mark.parametrize("spec", [s for s in SPECS if s.startswith("ggx") or "+" in s])
def test_ggx_matches_twin_at_grazing_and_back_scattering(spec):
    # w_o within 0.01-5 degrees of the horizon, w_i anywhere above it, and pairs with w_i ~ -w_o.
    brdf = parse_brdf(spec)
    rng = np.random.default_rng(12)
    m = 4000
    n = np.broadcast_to([0.0, 0.0, 1.0], (m, 3))
    tilt = np.deg2rad(rng.uniform(0.01, 5.0, m))
    az = rng.uniform(0, 2 * np.pi, m)
    w_o = np.stack([np.cos(tilt) * np.cos(az), np.cos(tilt) * np.sin(az), np.sin(tilt)], axis=1)
    w_i = random_unit(rng, (m,))
    w_i[:, 2] = np.abs(w_i[:, 2]) + 1e-3
    w_i = unit(w_i)
    back = unit(-w_o + rng.normal(scale=0.05, size=(m, 3)) + [0, 0, 0.05])
    w_i[: m // 2] = np.where((back[: m // 2, 2] > 1e-3)[:, None], back[: m // 2], w_i[: m // 2])
    got = evaluate_brdf(brdf, w_o, w_i, n)
    want = twin_brdf(brdf, w_o, w_i, n)
    assert np.all(np.isfinite(got)) and np.all(want > 0)
    np.testing.assert_allclose(got, want, rtol=ILL_CONDITIONED_RTOL, atol=0)


@pytest.mark.parametrize("spec", SPECS)
def test_zero_below_either_horizon(spec):
    brdf = parse_brdf(spec)
    rng = np.random.default_rng(13)
    n = random_unit(rng, (3000,))
    up = random_unit(rng, (3000,))
    up = np.where((dot(up, n) < 0)[:, None], -up, up)
    down = -up
    for w_o, w_i in ((up, down), (down, up), (down, down)):
        f = evaluate_brdf(brdf, w_o, w_i, n)
        assert np.all(f == 0.0), (spec, np.abs(f).max())
    mirror = 2.0 * dot(n, up)[:, None] * n - up
    assert np.all(evaluate_brdf(brdf, up, mirror, n) > 0)  # and not zero where every lobe peaks
    # exactly on the horizon (n.w = 0 in float64): n = +Z, the other direction with z = 0
    z = np.array([0.0, 0.0, 1.0])
    flat = unit(np.concatenate([rng.normal(size=(3000, 2)), np.zeros((3000, 1))], axis=1))
    up_z = np.where((up[:, 2] < 0)[:, None], -up, up)
    for w_o, w_i in ((flat, up_z), (up_z, flat)):
        assert np.all(evaluate_brdf(brdf, w_o, w_i, z) == 0.0)


@pytest.mark.parametrize("spec", SPECS)
def test_reciprocity(spec):
    # f = F_r / cos_i is symmetric: F_r(w_o, w_i) / (n.w_i) = F_r(w_i, w_o) / (n.w_o)
    brdf = parse_brdf(spec)
    w_o, w_i, n = well_conditioned_triples(seed=14)
    f_oi = evaluate_brdf(brdf, w_o, w_i, n) / dot(n, w_i)[:, None]
    f_io = evaluate_brdf(brdf, w_i, w_o, n) / dot(n, w_o)[:, None]
    np.testing.assert_allclose(f_oi, f_io, rtol=RECIPROCITY_RTOL, atol=0)


def test_evaluate_broadcasts_and_keeps_shape():
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    rng = np.random.default_rng(15)
    w_i = random_unit(rng, (4, 5))
    w_i[..., 2] = np.abs(w_i[..., 2])
    n = np.array([0.0, 0.0, 1.0])
    w_o = unit(np.array([0.3, 0.1, 0.9]))
    got = evaluate_brdf(brdf, w_o, w_i, n)
    assert got.shape == (4, 5, 3)
    np.testing.assert_allclose(got, twin_brdf(brdf, np.broadcast_to(w_o, w_i.shape), w_i,
                                              np.broadcast_to(n, w_i.shape)), rtol=TWIN_RTOL)


# ---- energy -----------------------------------------------------------------------------------

THETA_O = np.deg2rad([0.0, 30.0, 60.0, 75.0, 80.0])


def test_albedo_grid_is_converged():
    # the quadrature itself, on the sharpest lobes used below: doubling both axes changes < 1e-10
    fine = hemisphere_grid(1024, 2048)
    for spec in ("ggx:alpha=0.1", "phong:exponent=100"):
        brdf = parse_brdf(spec)
        for t in THETA_O[[0, -1]]:  # the two ends: the narrowest lobes in theta and in phi
            assert abs(albedo(brdf, t)[0] - albedo(brdf, t, fine)[0]) < ALBEDO_QUAD_ATOL / 10


@pytest.mark.parametrize("spec", ["ggx:alpha=0.1", "ggx:alpha=0.3", "ggx:alpha=1",
                                  "ggx:alpha=0.1,smith=correlated", "ggx:alpha=0.5,smith=correlated",
                                  "ggx:alpha=0.3,f0=1", "ggx:alpha=0.3,eta=0.2/0.9/1.1,k=3.9/2.4/2.2",
                                  "phong:exponent=1", "phong:exponent=10", "phong:exponent=100",
                                  "lambert:albedo=1"])
def test_directional_albedo_at_most_one(spec):
    brdf = parse_brdf(spec)
    a = np.array([albedo(brdf, t) for t in THETA_O])
    assert np.all(a <= 1.0 + ALBEDO_QUAD_ATOL), a.max()
    assert np.all(a > 0.05)  # and the lobe does reflect something


# With the approximate (n+8)/(8 pi) normalization this failed: albedo 1.024 (n=1), 1.075 (n=10), 1.018 (n=100).
@pytest.mark.parametrize("exponent", [1, 10, 100])
def test_blinn_phong_directional_albedo_at_most_one(exponent):
    brdf = parse_brdf(f"blinn:exponent={exponent}")
    a = np.array([albedo(brdf, t) for t in THETA_O])
    assert np.all(a <= 1.0 + ALBEDO_QUAD_ATOL), a.max()


def test_known_albedos():
    # Lambert: rho at every angle
    for t in THETA_O:
        np.testing.assert_allclose(albedo(parse_brdf("lambert:albedo=0.2/0.5/0.9"), t), [0.2, 0.5, 0.9],
                                   atol=ALBEDO_QUAD_ATOL)
    # Normalized Phong at normal incidence: (n+2)/(2 pi) int cos^(n+1) = 1 exactly (Lewis 1994)
    for m in (1, 10, 100):
        assert albedo(parse_brdf(f"phong:exponent={m}"), 0.0)[0] == pytest.approx(1.0, abs=ALBEDO_QUAD_ATOL)
    # GGX at normal incidence: Lambda(w_o) = 0, so the separable and correlated G coincide
    sep = albedo(parse_brdf("ggx:alpha=0.4"), 0.0)
    cor = albedo(parse_brdf("ggx:alpha=0.4,smith=correlated"), 0.0)
    np.testing.assert_allclose(sep, cor, atol=ALBEDO_QUAD_ATOL)
    # and away from it, correlated G2 >= G1 G1, so it reflects strictly more
    for t in THETA_O[1:]:
        assert albedo(parse_brdf("ggx:alpha=0.4,smith=correlated"), t)[0] > albedo(parse_brdf("ggx:alpha=0.4"), t)[0]


#: sqrt_nr against math.sqrt, in ulp of the result (its docstring's promise)
SQRT_NR_ULP = 2
#: sincos_turns against cos/sin of 2 pi t (absolute: the values are in [-1, 1])
SINCOS_ATOL = 2e-15


def test_sqrt_nr_is_within_two_ulp_of_the_square_root_everywhere():
    """The reference kernels' Newton square root on normal numbers and 0 (ggx.ALPHA_MIN keeps its
    arguments there; subnormals are outside its domain)."""
    from numba import njit

    from domega.brdf.lobes import sqrt_nr

    @njit
    def roots(x):
        out = np.empty_like(x)
        for i in range(x.size):
            out[i] = sqrt_nr(x[i])
        return out

    rng = np.random.default_rng(7)
    x = np.concatenate([rng.random(20000), 10.0 ** rng.uniform(-300, 300, 20000), [2.3e-308, 1e-290, 1.0, 4.0,
                        1.7e308]])
    got, want = roots(x), np.sqrt(x)
    assert np.all(np.abs(got - want) <= SQRT_NR_ULP * np.spacing(want)), np.max(np.abs(got - want) / np.spacing(want))
    assert roots(np.array([0.0]))[0] == 0.0


def test_sincos_turns_is_cos_and_sin_of_the_turn():
    from numba import njit

    from domega.brdf.lobes import sincos_turns

    @njit
    def both(t):
        c, s = np.empty_like(t), np.empty_like(t)
        for i in range(t.size):
            c[i], s[i] = sincos_turns(t[i])
        return c, s

    t = np.concatenate([np.random.default_rng(8).random(20000), np.arange(64) / 64, [np.nextafter(1.0, 0.0)]])
    c, s = both(t)
    np.testing.assert_allclose(c, np.cos(2 * np.pi * t), rtol=0, atol=SINCOS_ATOL)
    np.testing.assert_allclose(s, np.sin(2 * np.pi * t), rtol=0, atol=SINCOS_ATOL)


#: the GGX lobe's point-and-pair split (CONV-GGXPAIR) against D G / (4 co) from the half vector, relative;
#: at the peak the twin's 1 + (n.h)^2 (alpha^2 - 1) ~ alpha^2 cancels, so its own rounding grows like 1 / alpha^2
GGX_SPLIT_RTOL = 1e-13
GGX_SPLIT_PEAK = 2e-15


@pytest.mark.parametrize("smith", ["separable", "correlated"])
def test_ggx_point_and_pair_factors_are_d_g_over_four_co(smith):
    """k(co) s(ci, co, cio) against the textbook product over the normalised half vector: D(n.h) G1(ci)
    G1(co) / (4 co), or D G2 / (4 co) with G2 = 1 / (1 + Lambda(ci) + Lambda(co)); 0 below either horizon."""
    from numba import njit

    from domega.brdf import ggx

    point, pair = getattr(ggx, f"ggx_{smith}_point"), getattr(ggx, f"ggx_{smith}_pair")

    @njit
    def split(alpha, ci, co, cio):
        out = np.empty(ci.size)
        for i in range(ci.size):
            if smith == "separable":
                out[i] = point(alpha, co[i]) * pair(alpha, ci[i], co[i], cio[i])
            else:
                k, lam = point(alpha, co[i])
                out[i] = k * pair(alpha, lam, ci[i], co[i], cio[i])
        return out

    rng = np.random.default_rng(11)
    m = 4000
    n = np.array([0.0, 0.0, 1.0])
    wi, wo = rng.normal(size=(m, 3)), rng.normal(size=(m, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    ci, co, cio = wi @ n, wo @ n, np.einsum("ij,ij->i", wi, wo)
    for alpha in (0.05, 0.2, 0.7, 1.0):
        got = split(alpha, ci, co, cio)
        h = wi + wo
        nh = (h @ n) / np.linalg.norm(h, axis=1)
        a2 = alpha * alpha
        d = a2 / (np.pi * (nh * nh * (a2 - 1.0) + 1.0) ** 2)
        up = (ci > 0) & (co > 0)
        c_i, c_o = np.where(up, ci, 1.0), np.where(up, co, 1.0)
        if smith == "separable":
            g1 = lambda c: 2.0 * c / (c + np.sqrt(a2 + (1.0 - a2) * c * c))  # noqa: E731
            g = g1(c_i) * g1(c_o)
        else:
            lam = lambda c: 0.5 * (np.sqrt(1.0 + a2 * (1.0 - c * c) / (c * c)) - 1.0)  # noqa: E731
            g = 1.0 / (1.0 + lam(c_i) + lam(c_o))
        want = np.where(up, d * g / (4.0 * c_o), 0.0)
        np.testing.assert_allclose(got, want, rtol=max(GGX_SPLIT_RTOL, GGX_SPLIT_PEAK / a2), atol=0)
        assert np.all(got[~up] == 0.0) and np.count_nonzero(got) == np.count_nonzero(up)


def test_scaled_fresnel_is_the_weight_times_fresnel():
    """fresnel_X_scaled(p, o, w, cd) = w F(cd) per channel (the GGX lobe's weights, CONV-GGXPAIR)."""
    from numba import njit

    from domega.brdf import fresnel

    p = np.array([0.04, 0.5, 0.95, 0.2, 0.9, 1.1, 3.9, 2.4, 2.2])
    cd = np.linspace(0.0, 1.0, 257)
    for name, o in (("none", 0), ("schlick", 0), ("conductor", 3)):
        plain, scaled = getattr(fresnel, f"fresnel_{name}"), getattr(fresnel, f"fresnel_{name}_scaled")

        @njit
        def both(p, cd):
            a, b = np.empty((cd.size, 3)), np.empty((cd.size, 3))
            for i in range(cd.size):
                a[i, 0], a[i, 1], a[i, 2] = plain(p, o, cd[i])
                b[i, 0], b[i, 1], b[i, 2] = scaled(p, o, 0.3, 2.0, 7.0, cd[i])
            return a, b

        f, fw = both(p, cd)
        np.testing.assert_allclose(fw, f * np.array([0.3, 2.0, 7.0]), rtol=1e-15, atol=1e-16)


def test_sqrt_divider_is_left_alone_by_the_vector_sqrt_rewrite():
    """The vectorized float64 kernels' rewrite turns math.sqrt into sqrt_nr and keeps sqrt_divider (the
    hardware root) as it is (CONV-GGXPAIR: one root of each kind per GGX pair)."""
    import inspect

    from domega.brdf import ggx
    from domega.estimator.build import vector_sqrt_source

    text = vector_sqrt_source(inspect.getsource(ggx), package="domega.brdf")
    assert "sqrt_divider(a2 + (1.0 - a2) * ci * ci)" in text and "_sqrt_nr(" in text
