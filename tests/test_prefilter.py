"""The engine bake's numbers: the KTX cube convention, the bounded split-sum cut against its
brute-force twin, mip 0's resample, the bake's shape, and the split-sum estimator."""

import warnings

import numpy as np
import pytest

from domega.engine import prefilter as P
from domega.environment import EnvironmentMap, read
from domega.environment.procedural import sky
from domega.errors import DomegaError
from domega.sphere import LatLong
from domega.sphere.cubemap import (ktx_bilinear, ktx_locate, ktx_solid_angles, ktx_texel_centres, ktx_texel_of,
                                   ktx_trilinear)

#: bound check slack: the kernel's sums and the twin's differ by float64 rounding only
ROUND = 1e-10


def _issue_direction(face, i, j, n):
    # The formulas of issue 14, item 6, written out independently of cubemap.py.
    s = 2 * (j + 0.5) / n - 1
    t = 2 * (i + 0.5) / n - 1
    d = {0: (1, -t, -s), 1: (-1, -t, s), 2: (s, 1, t), 3: (s, -1, -t), 4: (s, -t, 1), 5: (-s, -t, -1)}[face]
    d = np.array(d, dtype=float)
    return d / np.linalg.norm(d)


def test_ktx_texel_centres_are_the_issue_formulas():
    n = 5
    d = ktx_texel_centres(n)
    for f in range(6):
        for i in range(n):
            for j in range(n):
                np.testing.assert_allclose(d[f, i, j], _issue_direction(f, i, j, n), atol=1e-15)


def test_ktx_solid_angles_exact():
    # Sum is 4 pi; one texel against a fine midpoint quadrature of its area element.
    n = 8
    sa = ktx_solid_angles(n)
    assert abs(sa.sum() - 4 * np.pi) < 1e-12
    m = 400
    s = -1 + (2 / n) * 2 + (np.arange(m) + 0.5) * (2 / n) / m  # column 2
    t = -1 + (2 / n) * 5 + (np.arange(m) + 0.5) * (2 / n) / m  # row 5
    S, T = np.meshgrid(s, t)
    num = ((2 / n / m) ** 2 / (1 + S ** 2 + T ** 2) ** 1.5).sum()
    assert abs(sa[0, 5, 2] - num) < 1e-7 * num  # the midpoint rule on 400^2 points: error ~ 4e-8
    # exact / cmgen's uniform 4 pi / (6 N^2): 3^-1.5 (6 / pi) at the corners, 6 / pi at the centre for large N
    big = ktx_solid_angles(256) / (4 * np.pi / (6 * 256 ** 2))
    assert abs(big.min() - 3 ** -1.5 * 6 / np.pi) < 0.01 and abs(big.max() - 6 / np.pi) < 0.01


def test_ktx_locate_round_trip_and_bilinear():
    n = 7
    d = ktx_texel_centres(n).reshape(-1, 3)
    assert (ktx_texel_of(d, n) == np.arange(6 * n * n)).all()
    face, s, t = ktx_locate(d)
    assert (face == np.repeat(np.arange(6), n * n)).all()
    faces = np.random.default_rng(0).random((6, n, n, 3))
    np.testing.assert_allclose(ktx_bilinear(faces, d), faces.reshape(-1, 3), atol=1e-12)
    # trilinear at an integer lod is that level's bilinear lookup
    mips = [faces, faces[:, ::2, ::2][:, :4, :4]]
    np.testing.assert_allclose(ktx_trilinear(mips, d, np.zeros(len(d))), faces.reshape(-1, 3), atol=1e-12)


def _small_maps():
    rng = np.random.default_rng(3)
    base = sky(64, 32)
    img = base.image.copy()
    img[5, 40] = 5e4  # a sun: one very bright cell
    one_hot = np.zeros((32, 64, 3))
    one_hot[12, 20] = (1.0, 2.0, 3.0)
    noisy = rng.gamma(0.5, 1.0, (32, 64, 3))
    p = LatLong(64, 32)
    return [EnvironmentMap.from_image(p, img, name="sun"), EnvironmentMap.from_image(p, noisy, name="noise"),
            EnvironmentMap.from_image(p, one_hot + 1e-3, name="one-hot")]


@pytest.mark.parametrize("alpha", [None, 0.02, 0.1, 0.4, 1.0])
def test_cut_within_its_bound_of_the_brute_force_sum(alpha):
    rng = np.random.default_rng(1)
    d = rng.normal(size=(150, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tol = 0.005
    for env in _small_maps():
        tree = P.SourceTree.of(env)
        v, b, _ = P.prefilter_cut(tree, d, alpha, tol)
        rd = read(env)
        bf = P.brute_force(d, rd.map.directions, rd.map.irradiance, rd.map.partition.solid_angles, alpha)
        err = np.abs(v - bf)
        assert (err <= b + ROUND * np.abs(bf)).all(), (env.name, alpha, (err - b).max())
        assert (b <= tol * v + ROUND).all(), (env.name, alpha)


def test_cut_with_zero_tolerance_is_the_brute_force_sum():
    env = _small_maps()[1]
    d = ktx_texel_centres(2).reshape(-1, 3)
    v, b, _ = P.prefilter_cut(P.SourceTree.of(env), d, 0.3, 0.0)
    rd = read(env)
    bf = P.brute_force(d, rd.map.directions, rd.map.irradiance, rd.map.partition.solid_angles, 0.3)
    np.testing.assert_allclose(v, bf, rtol=1e-11)


def test_constant_map_prefilters_to_itself():
    env = EnvironmentMap.from_image(LatLong(32, 16), np.full((16, 32, 3), 2.5))
    v, b, _ = P.prefilter_cut(P.SourceTree.of(env), ktx_texel_centres(3).reshape(-1, 3), 0.2, 0.005)
    np.testing.assert_allclose(v, 2.5, rtol=1e-12)  # N = 2.5 D term by term: the quotient is exact


def test_resample_keeps_power_and_nearly_constants():
    # power: sum of radiance x exact texel solid angle, exact; a constant map strays by the
    # polar-angle quadrature only (sub-rows ~1/16 of a texel: measured at most 1.6%)
    env = EnvironmentMap.from_image(LatLong(256, 128), sky(256, 128).image)
    for n in (4, 16):
        faces = P.resample(env, n)
        power = (faces * ktx_solid_angles(n)[..., None]).sum(axis=(0, 1, 2))
        np.testing.assert_allclose(power, env.power, rtol=1e-12)
    const = EnvironmentMap.from_image(LatLong(256, 128), np.full((128, 256, 3), 0.7))
    for n in (8, 32):
        np.testing.assert_allclose(P.resample(const, n), 0.7, rtol=0.02)


def test_roughness_maps_and_their_inverse():
    for m in P.ROUGHNESS_MAPS:
        r = P.mip_roughness(9, m)
        assert r[0] == 0 and abs(r[-1] - 1) < 1e-12 and (np.diff(r) > 0).all()
        np.testing.assert_allclose(P.roughness_to_lod(r, 9, m), np.arange(9), atol=1e-12)
    np.testing.assert_allclose(P.mip_roughness(5, "linear"), [0, 0.25, 0.5, 0.75, 1])


def test_bake_small_map():
    env = _small_maps()[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = P.bake(env, size=16, lut=8, irradiance_size=4)
    assert b.mips == P.default_mips(16) == 3 and b.size == 16
    assert [m.shape for m in b.specular] == [(6, 16, 16, 3), (6, 8, 8, 3), (6, 4, 4, 3)]
    assert b.sh.shape == (9, 3) and b.lut.shape == (8, 8, 4) and b.irradiance.shape == (6, 4, 4, 3)
    assert max(b.meta["max_relative_bound"]) <= 0.005 + 1e-9
    with pytest.raises(DomegaError, match="--mips"):
        P.bake(env, size=16, mips=6)
    with pytest.raises(DomegaError, match="--brdf"):
        P.bake(env, size=16, brdf="phong")


def test_split_sum_on_a_constant_map_is_the_reference():
    # Constant L: the prefiltered chain is L everywhere, so split sum = L ks (F0 A + B) = the exact
    # albedo integral; the reference sums the same integral over the map's cells (tol: the LUT's
    # bilinear interpolation and the cells' quadrature, both below 1% away from grazing).
    from domega.api import render

    env = EnvironmentMap.from_image(LatLong(128, 64), np.full((64, 128, 3), 1.3))
    for brdf in ("ggx:alpha=0.5,f0=0.04", "ggx:alpha=0.8,smith=correlated", "lambert:albedo=0.6"):
        s = render(env, brdf, res=24, estimator="split-sum", count=8).image
        r = render(env, brdf, res=24).image
        inner = np.zeros((24, 24), bool)
        yy, xx = np.mgrid[:24, :24]
        inner[((yy - 11.5) ** 2 + (xx - 11.5) ** 2) < 8.0 ** 2] = True  # n.v > 0.55
        np.testing.assert_allclose(s[inner], r[inner], rtol=0.01, err_msg=brdf)


def test_split_sum_refuses_other_lobes():
    from domega.api import render

    env = sky(16, 8)
    with pytest.raises(DomegaError, match="split-sum covers GGX and Lambert"):
        render(env, "phong:exponent=10", res=4, estimator="split-sum")
    with pytest.raises(DomegaError, match="conductor"):
        render(env, "ggx:alpha=0.3,eta=0.2,k=3", res=4, estimator="split-sum")
