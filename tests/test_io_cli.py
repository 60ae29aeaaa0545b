"""HDR I/O, image layouts, load policies and ``domega info``.

Files are written here by writers independent of domega's (the ``OpenEXR`` bindings, and
hand-written PFM and Radiance RGBE), so a reader that flips, mirrors or misplaces a face fails.
Every bad input goes through the command line and must end in one line on stderr naming the
file, exit status 2 and no traceback.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from domega.environment import EnvironmentMap
from domega.environment.io import load_environment, save_environment, tonemap, write_exr, write_png
from domega.environment.resample import resample
from domega.errors import DomegaError
from domega.sphere import Cubemap, LatLong, rotation_yaw

FOUR_PI = 4.0 * np.pi
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709

#: power recomputed here: float64 sums of <= 131k terms in another order, cos differences near the poles
POWER_RTOL = 1e-10
#: Radiance RGBE keeps 8-bit mantissas on a shared exponent: the largest channel has >= 128 levels and
#: encoders and decoders that truncate lose at most one of them
RGBE_RTOL = 2.0 ** -7
#: DWAB quantises DCT coefficients of the R, G, B channels (level 45, half and float alike): on these
#: smooth images of values 0.5-1.5 it errs by up to ~1.1e-2 per pixel and ~1e-4 in power
DWAB_ATOL = 2e-2
DWAB_POWER_RTOL = 1e-3
#: a direction's texel read back: its centre is within half a texel diagonal (< 1 texel angle) of it
DOT_ANGLE = np.deg2rad(90.0 / 8)

# Cross layouts as CONV-CUBE draws them: face index -> (block row, block column).
CROSS_H = {0: (1, 2), 1: (1, 0), 2: (0, 1), 3: (2, 1), 4: (1, 3), 5: (1, 1)}
CROSS_V = {0: (1, 2), 1: (1, 0), 2: (0, 1), 3: (2, 1), 4: (3, 1), 5: (1, 1)}  # +Z turned 180 degrees
FACE_TAGS = ("px", "nx", "py", "ny", "pz", "nz")
# Faces as CONV-CUBE states them: forward F, image-up U, image-right R (looking out of the cube).
CUBE_FACES = {
    0: ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    1: ((-1, 0, 0), (0, 1, 0), (0, 0, -1)),
    2: ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
    3: ((0, -1, 0), (0, 0, -1), (1, 0, 0)),
    4: ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),
    5: ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
}


# ---- independent writers and readers ---------------------------------------------------------------

def write_exr_openexr(path: Path, pixels: np.ndarray, compression: str = "ZIP", half: bool = False) -> Path:
    """An RGB EXR written with the OpenEXR bindings (not domega's writer)."""
    header = {"compression": getattr(OpenEXR, f"{compression}_COMPRESSION"), "type": OpenEXR.scanlineimage}
    data = np.ascontiguousarray(pixels, dtype=np.float16 if half else np.float32)
    OpenEXR.File(header, {"RGB": data}).write(str(path))
    return path


def read_exr_openexr(path: Path) -> np.ndarray:
    """RGB pixels (H, W, 3) as float64, read with the OpenEXR bindings."""
    return np.asarray(OpenEXR.File(str(path)).channels()["RGB"].pixels, dtype=np.float64)


def write_pfm(path: Path, pixels: np.ndarray) -> Path:
    """Portable float map: little-endian float32, rows stored bottom to top."""
    h, w = pixels.shape[:2]
    with open(path, "wb") as f:
        f.write(f"PF\n{w} {h}\n-1.0\n".encode())
        f.write(np.ascontiguousarray(pixels[::-1], dtype="<f4").tobytes())
    return path


def write_rgbe(path: Path, pixels: np.ndarray) -> Path:
    """Radiance .hdr with flat (not run-length encoded) RGBE scanlines, top row first."""
    h, w = pixels.shape[:2]
    m = pixels.max(axis=-1)
    mantissa, exponent = np.frexp(m)
    scale = np.where(m > 1e-32, mantissa * 256.0 / np.where(m > 0, m, 1.0), 0.0)
    rgbe = np.zeros((h, w, 4), dtype=np.uint8)
    rgbe[..., :3] = np.floor(pixels * scale[..., None])
    rgbe[..., 3] = np.where(m > 1e-32, exponent + 128, 0)
    with open(path, "wb") as f:
        f.write(f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n".encode())
        f.write(rgbe.tobytes())
    return path


def smooth_image(h: int, w: int, seed: int) -> np.ndarray:
    """A smooth positive RGB image (low-frequency cosines), kind to lossy codecs."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w] / np.array([h, w])[:, None, None]
    img = np.empty((h, w, 3))
    for c in range(3):
        a, b, p = rng.uniform(0.5, 2.0, 3)
        img[..., c] = 1.0 + 0.5 * np.cos(2 * np.pi * (a * x + p)) * np.cos(np.pi * b * y)
    return img


def latlong_row_solid_angles(w: int, h: int) -> np.ndarray:
    """(2 pi / W)(cos theta_j - cos theta_j+1): sin(theta) integrated exactly over each row (seed Eq. 6)."""
    theta = np.linspace(0.0, np.pi, h + 1)
    return (2.0 * np.pi / w) * (np.cos(theta[:-1]) - np.cos(theta[1:]))


def latlong_power(img: np.ndarray) -> np.ndarray:
    """sum R dw (RGB) of a lat-long image (H, W, 3), box reading."""
    h, w = img.shape[:2]
    return np.einsum("hwc,h->c", img, latlong_row_solid_angles(w, h))


def pixel_direction(i: int, j: int, w: int, h: int) -> np.ndarray:
    """Centre direction of lat-long pixel (column i, row j): CONV-LATLONG."""
    theta, phi = (j + 0.5) * np.pi / h, (i + 0.5) * 2 * np.pi / w
    return np.array([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)])


def angle(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def info_json(cli, *argv) -> tuple[dict, str]:
    r = cli("info", *argv, "--json")
    assert r.code == 0, r.err
    return json.loads(r.out), r.err


def assert_user_error(result, path, *phrases):
    """One line on stderr that names the file and the problem; exit status 2; no traceback."""
    assert result.code == 2, (result.code, result.err)
    lines = result.err.strip().splitlines()
    assert len(lines) == 1, result.err
    assert lines[0].startswith("domega: error: ") and str(path) in lines[0], lines[0]
    for phrase in phrases:
        assert phrase in lines[0], (phrase, lines[0])
    assert "Traceback" not in result.err
    assert result.out == ""


# ---- the shared maps ------------------------------------------------------------------------------

INFO_KEYS = {"width", "height", "layout", "cells", "solid_angle_sum", "power", "negative_pixels",
             "nonfinite_pixels", "max_radiance", "brightest_direction"}


def test_info_of_every_shared_map_matches_numpy(cli, hdri_map):
    raw = read_exr_openexr(hdri_map)
    h, w = raw.shape[:2]
    info, err = info_json(cli, hdri_map, "--negative", "clamp")
    assert INFO_KEYS <= info.keys()
    assert (info["width"], info["height"], info["layout"], info["cells"]) == (w, h, "latlong", w * h)
    assert abs(info["solid_angle_sum"] - FOUR_PI) <= 1e-12 * FOUR_PI
    assert info["nonfinite_pixels"] == int((~np.isfinite(raw)).any(axis=-1).sum()) == 0

    # Clamp policy: negatives set to 0, then sum R dw with exact row solid angles.
    negative = raw < 0.0
    assert info["negative_pixels"] == int(negative.any(axis=-1).sum())
    clamped = np.maximum(raw, 0.0)
    row_sa = latlong_row_solid_angles(w, h)
    power = np.einsum("hwc,h->c", clamped, row_sa)
    np.testing.assert_allclose(info["power"], power, rtol=POWER_RTOL)
    assert info["max_radiance"] == clamped.max()

    lum = clamped @ LUMINANCE
    j, i = np.unravel_index(np.argmax(lum), lum.shape)
    np.testing.assert_allclose(info["brightest_direction"], pixel_direction(i, j, w, h), atol=1e-12)

    # One warning line with the count and the power the clamp added.
    warnings = [line for line in err.splitlines() if "warning" in line]
    if info["negative_pixels"]:
        signed = np.einsum("hwc,h->c", raw, row_sa) @ LUMINANCE
        added = -np.einsum("hwc,h->c", np.where(negative, raw, 0.0), row_sa) @ LUMINANCE
        assert len(warnings) == 1 and f"clamped {info['negative_pixels']} negative" in warnings[0]
        assert f"{100 * added / signed:.3g}%" in warnings[0]
    else:
        assert warnings == []


@pytest.mark.parametrize("name", ["sky", "studio", "park"])
def test_info_default_absorb_keeps_the_signed_power(cli, hdri_dir, name):
    path = hdri_dir / f"{name}.exr"
    raw = read_exr_openexr(path)
    info, err = info_json(cli, path)
    signed = np.einsum("hwc,h->c", raw, latlong_row_solid_angles(512, 256))
    # Absorbing moves energy but never creates or destroys it (1e-9 per channel allowed).
    np.testing.assert_allclose(info["power"], signed, rtol=1e-9)
    assert info["negative_policy"] == "absorb"
    assert f"absorbed {info['negative_pixels']} negative" in err
    pol = info["policies"]
    assert pol["absorb"]["negative_values_left"] == 0 and pol["keep"]["negative_values_left"] > 0
    np.testing.assert_allclose(pol["clamp"]["power"], np.einsum("hwc,h->c", np.maximum(raw, 0), latlong_row_solid_angles(512, 256)), rtol=POWER_RTOL)
    # Energy moves less than two pixels (0.703 deg per pixel at 512x256).
    assert 0 < pol["absorb"]["absorb_max_angle_deg"] < 1.5


def test_info_keep_policy_gives_the_signed_power(cli, hdri_dir):
    path = hdri_dir / "sky.exr"
    raw = read_exr_openexr(path)
    info, err = info_json(cli, path, "--negative", "keep")
    assert "warning" not in err
    np.testing.assert_allclose(info["power"], np.einsum("hwc,h->c", raw, latlong_row_solid_angles(512, 256)),
                               rtol=POWER_RTOL)
    assert info["negative_pixels"] > 0


def test_info_as_a_fresh_process(cli_subprocess, hdri_dir):
    r = cli_subprocess("info", hdri_dir / "studio.exr", "--json")
    assert r.code == 0, r.err
    assert INFO_KEYS <= json.loads(r.out).keys()
    assert "Traceback" not in r.err


# ---- bad input through the command line -------------------------------------------------------------

def _truncated(tmp_path, keep: float) -> Path:
    path = write_exr(tmp_path / "whole.exr", smooth_image(32, 64, seed=1))
    data = path.read_bytes()
    cut = tmp_path / "cut.exr"
    cut.write_bytes(data[: int(len(data) * keep)])
    return cut


BAD_FILES = {
    "truncated-data": (lambda d: _truncated(d, 0.6), (), ("truncated",)),
    "truncated-header": (lambda d: _truncated(d, 0.01), (), ()),
    "text-named-exr": (lambda d: (d / "notes.exr").write_text("not an image\n" * 20) and d / "notes.exr", (), ("not a readable image",)),
    "empty-file": (lambda d: (d / "empty.exr").write_bytes(b"") or d / "empty.exr", (), ("empty",)),
    "missing-file": (lambda d: d / "missing.exr", (), ("no such file",)),
    "aspect-latlong": (lambda d: write_exr(d / "odd.exr", np.ones((20, 30, 3))), ("--layout", "latlong"),
                       ("30x20", "wrong aspect ratio", "latlong")),
    "aspect-auto": (lambda d: write_exr(d / "odd.exr", np.ones((20, 30, 3))), (), ("30x20", "--layout")),
    "aspect-cross": (lambda d: write_exr(d / "wide.exr", np.ones((16, 32, 3))), ("--layout", "cross-h"),
                     ("wrong aspect ratio", "cross-h")),
    "directory": (lambda d: d, (), ("directory",)),
}


@pytest.mark.parametrize("case", BAD_FILES, ids=str)
def test_bad_file_is_one_line_exit_2_no_traceback(cli_subprocess, tmp_path, case):
    make, args, phrases = BAD_FILES[case]
    path = make(tmp_path)
    assert_user_error(cli_subprocess("info", path, *args), path, *phrases)


def _with_nonfinite(tmp_path) -> tuple[Path, np.ndarray]:
    img = smooth_image(16, 32, seed=2)
    img[3, 5, 1] = np.nan
    img[3, 9] = np.inf
    img[10, 2, 2] = -np.inf
    return write_exr(tmp_path / "nan.exr", img), img


def test_nonfinite_pixels_are_an_error_with_count_and_first_pixel(cli_subprocess, tmp_path):
    path, _ = _with_nonfinite(tmp_path)
    assert_user_error(cli_subprocess("info", path), path, "3 pixel(s)", "NaN or Inf", "x=5, y=3", "--nonfinite zero")


def test_nonfinite_zero_sets_them_to_zero(cli, tmp_path):
    path, img = _with_nonfinite(tmp_path)
    info, _ = info_json(cli, path, "--nonfinite", "zero")
    assert info["nonfinite_pixels"] == 3
    zeroed = np.where(np.isfinite(img).all(axis=-1, keepdims=True), img.astype(np.float32), 0.0)
    np.testing.assert_allclose(info["power"], np.einsum("hwc,h->c", zeroed, latlong_row_solid_angles(32, 16)),
                               rtol=POWER_RTOL)


def _with_negatives(tmp_path) -> tuple[Path, np.ndarray]:
    img = smooth_image(16, 32, seed=3).astype(np.float32).astype(np.float64)
    img[2, 7] = [-0.5, 0.25, 1.0]
    img[12, 30, 0] = -2.0
    return write_exr(tmp_path / "neg.exr", img), img


def test_negative_error_policy_fails(cli_subprocess, tmp_path):
    path, _ = _with_negatives(tmp_path)
    assert_user_error(cli_subprocess("info", path, "--negative", "error"), path, "2 pixel(s)", "negative", "min -2")


def test_negative_clamp_warns_once_with_count_and_fraction(cli, tmp_path):
    path, img = _with_negatives(tmp_path)
    info, err = info_json(cli, path, "--negative", "clamp")
    row_sa = latlong_row_solid_angles(32, 16)
    signed = np.einsum("hwc,h->c", img, row_sa) @ LUMINANCE
    added = -np.einsum("hwc,h->c", np.minimum(img, 0.0), row_sa) @ LUMINANCE
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("domega: warning: ") and str(path) in lines[0]
    assert "clamped 2 negative pixel(s)" in lines[0] and f"{100 * added / signed:.3g}%" in lines[0]
    assert info["negative_pixels"] == 2
    assert info["negative_power_fraction"] == pytest.approx(added / signed, rel=POWER_RTOL)
    np.testing.assert_allclose(info["power"], np.einsum("hwc,h->c", np.maximum(img, 0), row_sa), rtol=POWER_RTOL)


def test_negative_keep_keeps_signed_values(cli, tmp_path):
    path, img = _with_negatives(tmp_path)
    info, err = info_json(cli, path, "--negative", "keep")
    assert err == ""
    assert info["negative_pixels"] == 2
    np.testing.assert_allclose(info["power"], np.einsum("hwc,h->c", img, latlong_row_solid_angles(32, 16)),
                               rtol=POWER_RTOL)


def test_missing_cube_face_names_that_file(cli, tmp_path):
    for tag in FACE_TAGS[:-1]:
        write_exr(tmp_path / f"env_{tag}.exr", np.ones((4, 4, 3)))
    r = cli("info", tmp_path / "env_{face}.exr")
    assert_user_error(r, tmp_path / "env_nz.exr", "no such file")


def test_yaw_turns_the_brightest_direction(cli, tmp_path):
    img = np.ones((32, 64, 3))
    img[8, 40] = 50.0
    path = write_exr(tmp_path / "dot.exr", img)
    base, _ = info_json(cli, path)
    turned, _ = info_json(cli, path, "--yaw", "30")
    np.testing.assert_allclose(turned["brightest_direction"], rotation_yaw(30) @ base["brightest_direction"], atol=1e-12)
    np.testing.assert_allclose(turned["power"], base["power"], rtol=1e-15)


# ---- round trips through files ----------------------------------------------------------------------

@pytest.mark.parametrize("compression", ["NO", "ZIP", "PIZ", "DWAB"])
@pytest.mark.parametrize("half", [False, True], ids=["float", "half"])
def test_exr_compressions_round_trip(tmp_path, compression, half):
    img = smooth_image(32, 64, seed=4)
    path = write_exr_openexr(tmp_path / "img.exr", img, compression, half)
    env = load_environment(path, warn=False)
    stored = img.astype(np.float16 if half else np.float32).astype(np.float64)
    if compression == "DWAB":  # lossy
        np.testing.assert_allclose(env.image, stored, rtol=0, atol=DWAB_ATOL)
        np.testing.assert_allclose(env.power, latlong_power(stored), rtol=DWAB_POWER_RTOL)
    else:
        np.testing.assert_array_equal(env.image, stored)
    np.testing.assert_array_equal(env.image, np.maximum(read_exr_openexr(path), 0.0))


@pytest.mark.parametrize("half", [False, True], ids=["float", "half"])
def test_domega_exr_writer_round_trip(tmp_path, half):
    img = smooth_image(8, 16, seed=5)
    path = write_exr(tmp_path / "w.exr", img, half=half)
    np.testing.assert_array_equal(read_exr_openexr(path), img.astype(np.float16 if half else np.float32))
    assert not list(tmp_path.glob(".domega-*")), "temporary file left behind"


def test_pfm_round_trip_keeps_row_order(tmp_path):
    img = smooth_image(6, 12, seed=6) * np.arange(1, 7)[:, None, None]  # rows differ: a flip is visible
    env = load_environment(write_pfm(tmp_path / "img.pfm", img), warn=False)
    np.testing.assert_array_equal(env.image, img.astype(np.float32))


def test_rgbe_round_trip_within_mantissa_precision(tmp_path):
    img = smooth_image(16, 32, seed=7) * np.array([1.0, 10.0, 100.0])
    img[0, 0] = 0.0
    env = load_environment(write_rgbe(tmp_path / "img.hdr", img), warn=False)
    err = np.abs(env.image - img) / np.maximum(img.max(axis=-1, keepdims=True), 1e-30)
    assert err.max() <= RGBE_RTOL
    assert np.all(env.image[0, 0] == 0.0)
    # Each channel's power moves by at most RGBE_RTOL of the power of the pixels' largest channel.
    bound = RGBE_RTOL * latlong_power(np.repeat(img.max(axis=-1, keepdims=True), 3, axis=-1))
    assert np.all(np.abs(env.power - latlong_power(img)) <= bound)


def test_png_preview_is_the_tone_map(tmp_path):
    img = smooth_image(4, 8, seed=8) * 0.6
    path = write_png(tmp_path / "p.png", img, exposure=-0.5)
    inp = oiio.ImageInput.open(str(path))
    got = inp.read_image(0, 0, 0, 3, oiio.UINT8)
    inp.close()
    np.testing.assert_array_equal(got, tonemap(img, -0.5))
    np.testing.assert_array_equal(tonemap(np.array([[[0.0, 1.0, 4.0]]])), [[[0, 255, 255]]])


# ---- cubemap layouts --------------------------------------------------------------------------------

def cross_image(faces: np.ndarray, layout: str) -> np.ndarray:
    """A cross assembled here from CONV-CUBE's drawing, not with domega's layout code."""
    n = faces.shape[1]
    table, shape = (CROSS_H, (3 * n, 4 * n)) if layout == "cross-h" else (CROSS_V, (4 * n, 3 * n))
    image = np.zeros(shape + (3,), dtype=np.float32)
    for f, (r, c) in table.items():
        block = faces[f][::-1, ::-1] if layout == "cross-v" and f == 4 else faces[f]
        image[r * n:(r + 1) * n, c * n:(c + 1) * n] = block
    return image


@pytest.mark.parametrize("n", [1, 5])
def test_cross_and_face_files_load_to_the_same_cubemap(tmp_path, n):
    faces = np.random.default_rng(9).random((6, n, n, 3)).astype(np.float32)
    want = faces.reshape(-1, 3).astype(np.float64)
    h_path = write_exr(tmp_path / "h.exr", cross_image(faces, "cross-h"))
    v_path = write_exr(tmp_path / "v.exr", cross_image(faces, "cross-v"))
    for tag, face in zip(FACE_TAGS, faces):
        write_exr(tmp_path / f"env_{tag}.exr", face)
    loads = {
        "cross-h auto": load_environment(h_path),
        "cross-h": load_environment(h_path, layout="cross-h"),
        "cross-v auto": load_environment(v_path),
        "cross-v": load_environment(v_path, layout="cross-v"),
        "faces auto": load_environment(tmp_path / "env_{face}.exr"),
        "faces": load_environment(str(tmp_path / "env_{face}.exr"), layout="faces"),
    }
    for name, env in loads.items():
        assert env.partition == Cubemap(n), name
        np.testing.assert_array_equal(env.radiance, want, err_msg=name)
    assert loads["cross-v auto"].report["layout"] == "cross-v"
    # And domega's own writer puts the faces back where this test's drawing has them.
    save_environment(tmp_path / "saved.exr", loads["faces"])
    np.testing.assert_array_equal(read_exr_openexr(tmp_path / "saved.exr"), cross_image(faces, "cross-h"))


def test_nonfinite_zero_counts_pixels_in_face_files(cli, tmp_path):
    for k, tag in enumerate(FACE_TAGS):
        face = np.ones((4, 4, 3))
        if k in (1, 4):
            face[2, 3, 0] = np.nan
        write_exr(tmp_path / f"env_{tag}.exr", face)
    info, _ = info_json(cli, tmp_path / "env_{face}.exr", "--nonfinite", "zero")
    assert info["nonfinite_pixels"] == 2
    np.testing.assert_allclose(info["power"], FOUR_PI - 2 * Cubemap(4).solid_angles[2 * 4 + 3], rtol=POWER_RTOL)


@pytest.mark.parametrize("layout", ["cross-h", "cross-v"])
@pytest.mark.parametrize("face", range(6), ids=lambda f: FACE_TAGS[f])
def test_direction_lands_on_the_right_cross_pixel(tmp_path, layout, face):
    """A dot lit in a lat-long map at F + 0.375 R + 0.125 U shows up at that spot of face F in the cross.

    The offsets differ in size and sign from their mirror images and transposes, so a mirrored, turned
    or misplaced face moves the dot. On an 8-texel face, x = 0.375, y = 0.125 is texel column 5, row 3.
    """
    n = 8
    f, u, r = (np.array(v, dtype=float) for v in CUBE_FACES[face])
    d = f + 0.375 * r + 0.125 * u
    d /= np.linalg.norm(d)
    src = LatLong(512, 256)
    radiance = np.zeros((src.size, 3))
    radiance[src.locate(d)] = 1000.0
    cube = resample(EnvironmentMap(src, radiance), Cubemap(n))
    image = cross_image(cube.image.astype(np.float32), layout)  # (block placement as drawn)
    path = write_exr(tmp_path / "dot.exr", image)

    # The brightest pixel of the file is where this test's drawing says.
    raw = read_exr_openexr(path)[..., 0]
    row, col = np.unravel_index(np.argmax(raw), raw.shape)
    br, bc = (CROSS_H if layout == "cross-h" else CROSS_V)[face]
    tr, tc = 3, 5
    if layout == "cross-v" and face == 4:
        tr, tc = n - 1 - tr, n - 1 - tc
    assert (row, col) == (br * n + tr, bc * n + tc)

    # Loading the file puts the dot back in the direction it came from.
    env = load_environment(path, warn=False)
    assert env.report["layout"] == layout
    assert angle(env.brightest()[1], d) < DOT_ANGLE
    assert int(env.partition.locate(d)) == env.brightest()[0]


@pytest.mark.parametrize("name, column, row, direction", [
    ("-Z at the left edge", 0, 16, (0, 0, -1)),
    ("+X at u = 1/4", 16, 16, (1, 0, 0)),
    ("+Z in the centre", 32, 16, (0, 0, 1)),
    ("-X at u = 3/4", 48, 16, (-1, 0, 0)),
    ("+Y on the top row", 10, 0, (0, 1, 0)),
    ("-Y on the bottom row", 50, 31, (0, -1, 0)),
])
def test_latlong_file_orientation(cli, tmp_path, name, column, row, direction):
    """CONV-LATLONG, as Mitsuba 3 reads a map: u = atan2(x, -z)/2 pi, v = acos(y)/pi."""
    img = np.full((32, 64, 3), 0.1)
    img[row, column] = 100.0
    info, _ = info_json(cli, write_exr(tmp_path / "dot.exr", img))
    # The pixel spans 1/64 of a turn in u and 1/32 in v, the dot's direction is its corner-most edge.
    assert angle(info["brightest_direction"], direction) < np.deg2rad(360 / 64 + 1e-9), name


def test_load_rejects_unknown_policies_and_layouts(tmp_path):
    path = write_exr(tmp_path / "a.exr", np.ones((4, 8, 3)))
    with pytest.raises(DomegaError, match="--layout"):
        load_environment(path, layout="sideways")
    with pytest.raises(DomegaError, match="--negative"):
        load_environment(path, negative="ignore")
    with pytest.raises(DomegaError, match="--nonfinite"):
        load_environment(path, nonfinite="ignore")
    with pytest.raises(DomegaError, match=r"\{face\}"):
        load_environment(path, layout="faces")
