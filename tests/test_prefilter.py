"""The engine bake's numbers: the KTX cube convention, the bounded split-sum cut against its
brute-force twin, mip 0's resample, the bake's shape, and the split-sum estimator."""

import math
import warnings

import numpy as np
import pytest

from domega.engine import prefilter as P
from domega.environment import EnvironmentMap, read
from domega.environment.procedural import sky
from domega.errors import DomegaError
from domega.sphere import LatLong
from domega.sphere.cubemap import (ktx_axes, ktx_bilinear, ktx_locate, ktx_solid_angles, ktx_texel_centres, ktx_texel_of,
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


def test_seamless_bilinear_is_continuous_across_face_edges():
    # Seamless lookup (the engines' default): approaching a face edge or corner from either side gives
    # the same value; the clamped lookup jumps there. A cube of f(d) = a . d at its texel centres is
    # read back to second order in the texel size everywhere, edges included.
    n = 8
    rng = np.random.default_rng(5)
    a = np.array([0.3, -0.7, 0.5])
    centres = ktx_texel_centres(n)
    faces = (centres @ a)[..., None]
    eps = 1e-9
    f = rng.integers(0, 6, 400)
    u = rng.uniform(-1, 1, 400)
    fa, sa_, ta = ktx_axes()
    jumps = {True: 0.0, False: 0.0}
    for edge in (1.0, -1.0):
        for along_s in (True, False):
            s_, t_ = (np.full(400, edge), u) if along_s else (u, np.full(400, edge))
            p = fa[f] + s_[:, None] * sa_[f] + t_[:, None] * ta[f]
            out = p + (eps * (sa_[f] if along_s else ta[f]) * edge)  # just beyond the edge: the next face
            inn = p - (eps * (sa_[f] if along_s else ta[f]) * edge)
            for seamless in (True, False):
                j = np.abs(ktx_bilinear(faces, out, seamless) - ktx_bilinear(faces, inn, seamless)).max()
                jumps[seamless] = max(jumps[seamless], j)
    assert jumps[True] < 1e-7, jumps  # continuous (to the eps step)
    assert jumps[False] > 1e-2, jumps  # the clamped lookup is not
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    err = np.abs(ktx_bilinear(faces, d)[:, 0] - d @ a).max()
    err_clamped = np.abs(ktx_bilinear(faces, d, seamless=False)[:, 0] - d @ a).max()
    assert err < 0.5 * err_clamped and err < 0.05, (err, err_clamped)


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


def _yaw(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_resample_keeps_power_and_constants():
    # Mip 0 is the exact overlap of cells and texels (CONV-PREFILTER): the power (sum of radiance x
    # exact texel solid angle) is the map's and a constant map stays constant, both to rounding; the
    # second is also the statement that a texel's overlaps sum to its exact solid angle. Odd sizes
    # and a yaw put texel edges and corners anywhere in the cells (and across the phi seam).
    env = EnvironmentMap.from_image(LatLong(256, 128), sky(256, 128).image)
    for n in (4, 16):
        faces = P.resample(env, n)
        power = (faces * ktx_solid_angles(n)[..., None]).sum(axis=(0, 1, 2))
        np.testing.assert_allclose(power, env.power, rtol=1e-12)
    for (w, h, n, yaw) in ((256, 128, 8, 0.0), (37, 19, 5, 0.0), (64, 32, 16, 33.3), (20, 10, 16, -71.0)):
        const = EnvironmentMap.from_image(LatLong(w, h), np.full((h, w, 3), 0.7), to_world=_yaw(yaw))
        np.testing.assert_allclose(P.resample(const, n), 0.7, rtol=1e-12, err_msg=f"{w}x{h} -> {n}, yaw {yaw}")


def _fine_twin(env, n, s):
    """Brute-force twin of :func:`resample`: each cell cut into s x s equal-area sub-cells (uniform in
    phi and z = cos theta), each given whole to the texel its centre lies in."""
    p = env.partition
    w, h = p.width, p.height
    u = (np.arange(w * s) + 0.5) / (w * s) * 2 * np.pi
    z = 1.0 - 2.0 * (np.arange(h * s) + 0.5) / (h * s)  # equal steps in z: equal areas
    th = np.arccos(z)
    ph, tt = np.meshgrid(u, th)
    d = np.stack([np.sin(tt) * np.sin(ph), np.cos(tt), -np.sin(tt) * np.cos(ph)], axis=-1).reshape(-1, 3)
    # the sub-cell's parent: z-band rows are not theta rows, so find the row by theta
    row = np.minimum((tt.reshape(-1) / np.pi * h).astype(int), h - 1)
    col = np.minimum((ph.reshape(-1) / (2 * np.pi) * w).astype(int), w - 1)
    area = 4 * np.pi / (w * s * h * s)
    rad = env.image[row, col]
    tex = ktx_texel_of(d @ env.to_world.T, n)
    out = np.stack([np.bincount(tex, weights=rad[:, c] * area, minlength=6 * n * n) for c in range(3)], axis=1)
    return out / ktx_solid_angles(n).reshape(-1, 1)


#: the fine twin's largest texel error over the mean radiance at 64 x 64 sub-cells per cell on the
#: 24 x 12 noise map below (measured 0.046; it halves with each doubling of s: 0.092 at 32, 0.021 at 128)
TWIN_TOL_64 = 0.06


def test_resample_is_the_limit_of_a_fine_subdivision_twin():
    # The twin misplaces only sub-cells cut by a texel edge: its error shrinks like 1 / s, towards
    # the exact overlap.
    rng = np.random.default_rng(3)
    env = EnvironmentMap.from_image(LatLong(24, 12), rng.gamma(0.5, 1.0, (12, 24, 3)), to_world=_yaw(20.0))
    n = 4
    exact = P.resample(env, n).reshape(-1, 3)
    errs = [np.abs(_fine_twin(env, n, s) - exact).max() / exact.mean() for s in (32, 64)]
    assert errs[1] < 0.6 * errs[0], errs  # converging to the exact overlap, like 1 / s
    assert errs[1] < TWIN_TOL_64, errs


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


def test_split_sum_warns_when_count_is_not_a_power_of_two():
    from domega.api import render
    from domega.errors import DomegaWarning

    env = sky(16, 8)
    with pytest.warns(DomegaWarning, match=r"--count.*6 is rounded up to 8"):
        a = render(env, "ggx:alpha=0.3", res=4, estimator="split-sum", count=6).image
    with warnings.catch_warnings():
        warnings.simplefilter("error", DomegaWarning)
        b = render(env, "ggx:alpha=0.3", res=4, estimator="split-sum", count=8).image  # no warning
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("kind", ["lambert", "ggx"])
def test_a_full_heap_keeps_its_nodes_in_the_estimate_and_the_bound(kind):
    """A node that finds the cut's heap full stays in the sums unrefined, its width in the bound;
    the re-sum that confirms a stop must not drop it (the irradiance cube once lost them)."""
    from domega.environment import LUMINANCE_WEIGHTS
    from domega.engine import prefilter as pf

    part = LatLong(64, 32)
    env = EnvironmentMap(part, np.random.default_rng(1).random((part.size, 3)) + 0.1)
    tree = pf.SourceTree.of(env)
    r = np.array([0.3, 0.5, -0.81])
    r /= np.linalg.norm(r)
    alpha = None if kind == "lambert" else 0.3
    exact = pf.brute_force(r[None], env.directions, env.irradiance, part.solid_angles, alpha)[0]
    kind_id, quotient, a2 = (pf.LAMBERT, False, 1.0) if alpha is None else (pf.GGX, True, alpha * alpha)
    heap = 12  # far too small: most children overflow
    (qi, slot), store = pf.bucket_workspace(heap), np.empty((heap, 16))
    free, res = np.empty(heap, dtype=np.int64), np.zeros(7)
    pf._texel_cut(kind_id, quotient, a2, 1e-3, 4_000_000, r[0], r[1], r[2], tree.levels, tree.offsets, tree.node,
                  tree.leaf_start, tree.pt_dir, tree.pt_e, tree.pt_sa, LUMINANCE_WEIGHTS.copy(), qi, slot, store,
                  free, res)
    assert np.all(np.abs(res[:3] - exact) <= res[3:6] * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(res[:3] - exact) < 0.1 * exact)  # an estimate, not the overflow's loss


def test_weight_derivatives_are_those_of_the_weight():
    # _wd's closed forms (one division) against central differences of _w, for GGX and Lambert;
    # each derivative positive and increasing in c (what the enclosures rely on)
    from domega.engine import prefilter as pf

    for kind, a2 in ((pf.GGX, 0.02 ** 2), (pf.GGX, 0.1 ** 2), (pf.GGX, 0.6 ** 2), (pf.LAMBERT, 1.0)):
        c = np.linspace(0.05, 0.95, 37)
        d = np.array([pf._wd(kind, a2, x) for x in c])
        w = np.array([pf._w(kind, a2, x) for x in c])
        np.testing.assert_allclose(d[:, 0], w, rtol=1e-14)
        h = 1e-4
        for order in (1, 2, 3):
            f = pf._w if order == 1 else (lambda k, a, x, o=order: pf._wd(k, a, x)[o - 1])
            num = np.array([(f(kind, a2, x + h) - f(kind, a2, x - h)) / (2 * h) for x in c])
            np.testing.assert_allclose(d[:, order], num, rtol=2e-5, atol=1e-9 * np.abs(d[:, order]).max())
            if kind == pf.GGX:
                assert (d[:, order] > 0).all() and (np.diff(d[:, order]) > 0).all()
        assert pf._wd(kind, a2, -0.1) == (0.0, 0.0, 0.0, 0.0)


def test_bucket_queue_pops_about_the_largest_key():
    # Every pushed slot comes back once; each pop is within a factor 5/4 of the largest key left; the
    # unordered live list holds exactly the slots in the queue; a reset empties it.
    from numba import njit

    from domega.engine.heap import bucket_pop, bucket_push, bucket_reset, bucket_workspace

    @njit
    def run(keys, qi, slot, out_slot, live_ok):
        top = bucket_reset(qi)
        n = 0
        for s in range(keys.shape[0] // 2):
            n, top = bucket_push(qi, slot, n, top, keys[s], s)
        m = 0
        for s in range(keys.shape[0] // 2, keys.shape[0]):  # interleave pushes and pops
            n, top = bucket_push(qi, slot, n, top, keys[s], s)
            out_slot[m], n, top = bucket_pop(qi, slot, n, top)
            live_ok[m] = n
            m += 1
        while n > 0:
            out_slot[m], n, top = bucket_pop(qi, slot, n, top)
            live_ok[m] = n
            m += 1
        return m

    rng = np.random.default_rng(2)
    keys = np.concatenate([10 ** rng.uniform(-30, 10, 400), [0.0, np.inf, 1.0, 1.0]])
    qi, slot = bucket_workspace(len(keys))
    for _ in range(2):  # the second pass checks the reset
        out = np.full(len(keys), -1, dtype=np.int64)
        left = np.zeros(len(keys), dtype=np.int64)
        assert run(keys, qi, slot, out, left) == len(keys)
        assert sorted(out) == list(range(len(keys)))
        # replay: at each pop, the popped key against the largest key in the queue then
        live = set(range(len(keys) // 2))
        m = 0
        for s in list(range(len(keys) // 2, len(keys))) + [None] * (len(keys) // 2):
            if s is not None:
                live.add(s)
            big = max(keys[list(live)])
            assert keys[out[m]] > big / 1.25 or keys[out[m]] == big or (big == np.inf and keys[out[m]] == np.inf)
            live.remove(out[m])
            assert left[m] == len(live)
            m += 1


def test_source_tree_leaf_sums_are_the_bincount_sums():
    # _leaf_sums (one parallel pass) against NumPy bincounts of the same points (its twin)
    from domega.engine import prefilter as pf
    from domega.sphere.cubemap import ktx_texel_of

    env = _small_maps()[0]
    rd = read(env)
    tree = pf.SourceTree.of(env)
    nf = 1 << (tree.levels - 1)
    d, e, a = tree.pt_dir, tree.pt_e, tree.pt_sa
    tex = ktx_texel_of(d, nf)
    assert (np.diff(tex) >= 0).all()
    leaf = tree.node[tree.offsets[-2]:tree.offsets[-1]]

    def bc(x):
        return np.bincount(tex, weights=x, minlength=6 * nf * nf)

    np.testing.assert_allclose(leaf[:, 3], bc(a), rtol=1e-13, atol=1e-300)
    for c in range(3):
        np.testing.assert_allclose(leaf[:, c], bc(e[:, c]), rtol=1e-13, atol=1e-300)
        np.testing.assert_allclose(leaf[:, 18 + 9 * c + 3], bc(e[:, c] * d[:, 0] * d[:, 0]), rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(leaf[:, pf.RSQ + c], bc(e[:, c] * e[:, c] / a), rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(leaf[:, 9 + 8], bc(a * d[:, 1] * d[:, 2]), rtol=1e-12, atol=1e-15)
    assert np.isclose(tree.node[:6, 3].sum(), rd.map.partition.solid_angles.sum(), rtol=1e-12)


@pytest.mark.parametrize("alpha", [0.02, 0.1, 0.5])
def test_cut_on_coarse_leaves_within_its_bound(alpha):
    # A 256x128 map with a sun gets the default tree's coarse leaves (8^2 per face, about 85 points
    # each, summed exactly when split): every direction within its bound of the brute-force quotient,
    # and the bound within tol
    base = sky(256, 128)
    img = base.image.copy()
    img[20, 160:163] = 3e4  # a sun of three cells
    env = EnvironmentMap.from_image(LatLong(256, 128), img, name="sun256")
    tree = P.SourceTree.of(env)
    assert tree.levels == 4 and (np.diff(tree.leaf_start).mean() > 64)
    rng = np.random.default_rng(4)
    d = rng.normal(size=(120, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    v, b, _ = P.prefilter_cut(tree, d, alpha, 0.005)
    rd = read(env)
    bf = P.brute_force(d, rd.map.directions, rd.map.irradiance, rd.map.partition.solid_angles, alpha)
    assert (np.abs(v - bf) <= b + ROUND * np.abs(bf)).all(), (np.abs(v - bf) - b).max()
    assert (b <= 0.005 * v + ROUND).all()
