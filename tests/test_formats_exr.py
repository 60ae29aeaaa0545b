"""EXR files of a bake (read back with OpenImageIO) and the lat-long resampling of a KTX cube,
checked against CONV-KTXCUBE's texel directions and CONV-LATLONG."""

from __future__ import annotations

import numpy as np
import pytest

from domega.engine.cube_latlong import cube_to_latlong, latlong_directions
from ibl_readers import ktx_face_st, ktx_texel_directions, lookup_bilinear
from domega.engine.formats.exr import write_exr_file


def _read(path):
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(path))
    return buf.spec(), buf.get_pixels(oiio.FLOAT)


@pytest.mark.parametrize("fmt, oiio_type, rtol", [("rgba16f", "half", 2.0 ** -11), ("rgba32f", "float", 0.0)])
def test_face_round_trip(tmp_path, fmt, oiio_type, rtol):
    px = np.random.default_rng(1).random((8, 8, 3)).astype(np.float32) * 100
    write_exr_file(str(tmp_path / "f.exr"), px, fmt)
    spec, back = _read(tmp_path / "f.exr")
    assert str(spec.format) == oiio_type and (spec.width, spec.height, spec.nchannels) == (8, 8, 3)
    np.testing.assert_allclose(back, px, rtol=rtol)


def test_lut_keeps_rgba_order(tmp_path):
    # EXR stores channels sorted by name: the LUT's four terms are R, G, B, A, so every reader keeps their order
    lut = np.random.default_rng(2).random((4, 4, 4)).astype(np.float32)
    write_exr_file(str(tmp_path / "l.exr"), lut, "rgba16f")
    spec, back = _read(tmp_path / "l.exr")
    assert list(spec.channelnames) == ["R", "G", "B", "A"]
    np.testing.assert_allclose(back, lut, rtol=2.0 ** -11, atol=2.0 ** -25)


def test_issue_table_of_face_directions():
    # The centre texel of each face looks along its axis; the top-left texel (row 0, column 0) of
    # +Z is at s = t = -(1 - 1/N): direction (s, -t, 1), i.e. left and up.
    d = ktx_texel_directions(4)
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    centre = d[:, 1:3, 1:3].mean(axis=(1, 2))
    np.testing.assert_allclose(centre / np.linalg.norm(centre, axis=1, keepdims=True), axes, atol=1e-12)
    c = 1 - 1 / 4
    np.testing.assert_allclose(d[4, 0, 0], np.array([-c, c, 1]) / np.linalg.norm([-c, c, 1]), atol=1e-12)
    np.testing.assert_allclose(d[0, 0, 0], np.array([1, c, c]) / np.linalg.norm([1, c, c]), atol=1e-12)  # +X (1, -t, -s)
    np.testing.assert_allclose(d[2, 0, 0], np.array([-c, 1, -c]) / np.linalg.norm([-c, 1, -c]), atol=1e-12)  # +Y (s, 1, t)


def test_lookup_inverts_the_texel_directions():
    # Every texel centre looks itself up: face and (s, t) round trip, and a one-hot cube gives 1 there.
    n = 6
    d = ktx_texel_directions(n)
    face, s, t = ktx_face_st(d)
    np.testing.assert_array_equal(face, np.broadcast_to(np.arange(6)[:, None, None], (6, n, n)))
    c = 2 * (np.arange(n) + 0.5) / n - 1
    np.testing.assert_allclose(s, np.broadcast_to(c[None, None, :], (6, n, n)), atol=1e-12)
    np.testing.assert_allclose(t, np.broadcast_to(c[None, :, None], (6, n, n)), atol=1e-12)
    values = np.arange(6 * n * n, dtype=np.float64).reshape(6, n, n, 1)
    np.testing.assert_allclose(lookup_bilinear(values, d), values, atol=1e-9)


def test_latlong_of_a_direction_cube():
    # A cube whose texels hold their own direction: the lat-long map holds the pixel's direction, to
    # the bilinear error of a smooth field (O(1/N^2) inside a face; O(1/N) at the cube's corners,
    # where the seamless lookup's GL corner rule averages three taps)
    n = 32
    ll = cube_to_latlong(ktx_texel_directions(n))
    assert ll.shape == (2 * n, 4 * n, 3)
    want = latlong_directions(4 * n, 2 * n)
    err = np.linalg.norm(ll - want, axis=-1)
    assert err.max() < 1.5 / n and np.median(err) < 1e-2
    # CONV-LATLONG: the centre column is +Z, a quarter across +X
    np.testing.assert_allclose(ll[n, 2 * n], [0, 0, 1], atol=0.05)
    np.testing.assert_allclose(ll[n, n], [1, 0, 0], atol=0.05)


def test_latlong_of_a_cube_has_no_seams():
    # cube_to_latlong reads the cube with the one seamless lookup (ktx_bilinear's default): a constant
    # cube gives the constant to float32 rounding, and a cube of f(d) = a . d at its texel centres gives
    # a lat-long map within 0.15 / N of a . d at every pixel, with no jump between neighbouring pixels
    # beyond 0.15 / N of the exact field's step (the clamped lookup jumps by about 0.6 / N at face edges).
    from domega.sphere.cubemap import ktx_bilinear

    n = 32
    np.testing.assert_allclose(cube_to_latlong(np.full((6, n, n, 3), 2.5)), 2.5, rtol=1e-7, atol=0)
    a = np.array([0.3, -0.7, 0.5])
    faces = (ktx_texel_directions(n) @ a)[..., None]
    d = latlong_directions(4 * n, 2 * n)
    want = d @ a
    ll = cube_to_latlong(faces)[..., 0].astype(np.float64)
    clamped = ktx_bilinear(faces, d, seamless=False)[..., 0]
    tol = 0.15 / n

    def jump(img):
        return max(np.abs(np.diff(img, axis=1) - np.diff(want, axis=1)).max(),
                   np.abs(np.diff(img, axis=0) - np.diff(want, axis=0)).max(),
                   np.abs((img[:, 0] - img[:, -1]) - (want[:, 0] - want[:, -1])).max())  # the phi wrap

    assert np.abs(ll - want).max() < tol
    assert jump(ll) < tol, jump(ll)
    assert jump(clamped) > 0.5 / n  # the test can fail: the clamped lookup has seams


def test_lookup_is_the_bakes_lookup():
    # One convention: the lat-long resampling's lookup and domega.sphere.cubemap's (bake branch) agree
    cubemap = pytest.importorskip("domega.sphere.cubemap")
    if not hasattr(cubemap, "ktx_bilinear"):
        pytest.skip("domega.sphere.cubemap.ktx_bilinear is not in this tree yet (branch bake; runs after the merge)")
    rng = np.random.default_rng(3)
    faces = rng.random((6, 8, 8, 3))
    d = rng.normal(size=(2000, 3))
    np.testing.assert_allclose(lookup_bilinear(faces, d), cubemap.ktx_bilinear(faces, d, seamless=False), rtol=0, atol=1e-12)
