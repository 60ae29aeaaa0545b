"""``domega render`` and ``domega demo``: images, sidecars and one-line user errors.

Outputs are read back with the OpenEXR bindings and OpenImageIO, not domega's reader. A render of
a constant map is an oracle by itself: a Lambert sphere is rho L on every pixel the sphere covers
(the white furnace, to the box reading's midpoint error) and 0 elsewhere. Bad input must end in
one line on stderr, exit status 2, no traceback, and before any work (a bad output name or BRDF
is reported even when the map does not exist).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest

from domega.environment.io import write_exr

LEVEL = np.array([0.5, 1.0, 2.0])
#: Lambert furnace on a 32 x 16 map: midpoint rule, <= h^2 / 3 of rho L with h = pi / 16 (see
#: test_reference.LAMBERT_FURNACE_C), plus float32 storage in the EXR (6e-8)
FURNACE_RTOL = (np.pi / 16) ** 2 / 3 + 1e-7


@pytest.fixture
def constant_map(tmp_path) -> Path:
    """A 32 x 16 lat-long EXR of constant radiance LEVEL."""
    return write_exr(tmp_path / "const.exr", np.tile(LEVEL, (16, 32, 1)))


def read_exr(path: Path) -> np.ndarray:
    return np.asarray(OpenEXR.File(str(path)).channels()["RGB"].pixels, dtype=np.float64)


def image_size(path: Path) -> tuple[int, int, int]:
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    inp.close()
    return spec.width, spec.height, spec.nchannels


def ortho_sphere_mask(res: int) -> np.ndarray:
    """Pixels whose centre x = -1 + (2i+1)/W, y = 1 - (2j+1)/H falls on the unit disk (Mitsuba's framing)."""
    c = -1.0 + (2 * np.arange(res) + 1) / res
    x, y = np.meshgrid(c, -c)
    return x * x + y * y < 1.0


def assert_one_line_error(result, *phrases):
    assert result.code == 2, (result.code, result.out, result.err)
    assert "Traceback" not in result.err
    lines = result.err.strip().splitlines()
    assert len(lines) == 1, result.err
    assert lines[0].startswith("domega: error: "), lines[0]
    for phrase in phrases:
        assert phrase in lines[0], lines[0]


# ---- render -----------------------------------------------------------------------------------

def test_render_writes_exr_and_png(cli, constant_map, tmp_path):
    out, png = tmp_path / "out.exr", tmp_path / "out.png"
    r = cli("render", constant_map, "--brdf", "lambert:albedo=0.8", "--res", "32", "-o", out, "--png", png)
    assert r.code == 0, r.err
    assert str(out) in r.out and str(png) in r.out
    img = read_exr(out)
    assert img.shape == (32, 32, 3)
    assert image_size(png) == (32, 32, 3)
    on = ortho_sphere_mask(32)
    np.testing.assert_allclose(img[on], np.broadcast_to(0.8 * LEVEL, img[on].shape), rtol=FURNACE_RTOL)
    assert np.all(img[~on] == 0.0)


@pytest.mark.parametrize("camera, model", [("persp", "box"), ("ortho", "bilinear"), ("persp", "bilinear")])
def test_render_cameras_and_readings_on_a_constant_map(cli, constant_map, tmp_path, camera, model):
    # Any camera, any reading: a Lambert sphere under constant L is rho L wherever it is seen
    out = tmp_path / "out.exr"
    r = cli("render", constant_map, "--brdf", "lambert:albedo=0.8", "--res", "24", "--camera", camera,
            "--model", model, "-o", out)
    assert r.code == 0, r.err
    assert f"model {model}" in r.out
    img = read_exr(out)
    on = img[..., 1] > 0
    lit = on.sum()
    assert (lit < ortho_sphere_mask(24).sum()) if camera == "persp" else (lit == ortho_sphere_mask(24).sum())
    assert lit > 20
    np.testing.assert_allclose(img[on], np.broadcast_to(0.8 * LEVEL, img[on].shape), rtol=FURNACE_RTOL)


def test_render_of_a_specular_brdf_is_finite_and_bounded(cli, constant_map, tmp_path):
    # F <= 1 under constant L: 0 <= I <= L (the GGX white furnace through the command line)
    out = tmp_path / "ggx.exr"
    r = cli("render", constant_map, "--brdf", "ggx:alpha=0.3", "--res", "16", "-o", out)
    assert r.code == 0, r.err
    img = read_exr(out)
    assert np.all(np.isfinite(img)) and np.all(img >= 0)
    assert np.all(img <= LEVEL * (1 + 1e-6))
    assert np.all(img[ortho_sphere_mask(16)] > 0.5 * LEVEL)


def test_render_in_float32_agrees_with_float64(cli, constant_map, tmp_path):
    spec = "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"
    images = {}
    for precision in ("float64", "float32"):
        out = tmp_path / f"{precision}.exr"
        r = cli("render", constant_map, "--brdf", spec, "--res", "16", "--precision", precision, "-o", out)
        assert r.code == 0, r.err
        assert f"F_r in {precision}" in r.out
        images[precision] = read_exr(out)
    # the EXR stores float32 either way; float32 F_r is within test_kernels.FLOAT32_RTOL of float64
    np.testing.assert_allclose(images["float32"], images["float64"], rtol=1e-4, atol=0)
    assert not np.array_equal(images["float32"], images["float64"])  # inputs and F_r were float32


@pytest.mark.parametrize("args, phrases", [
    (["-o", "{tmp}/out.exr", "--precision", "float32", "--estimator", "eq3-unweighted"],
     ["--precision float32", "eq7-weighted"]),
    (["-o", "{tmp}/out.txt"], ["-o", "out.txt", ".exr"]),
    (["-o", "{tmp}/out.exr", "--png", "{tmp}/out.jpg"], ["--png", "out.jpg", ".png"]),
    (["-o", "{tmp}"], ["-o", ".exr"]),  # a folder
    (["-o", "{tmp}/out.exr", "--res", "0"], ["--res", "0"]),
    (["-o", "{tmp}/out.exr", "--res", "100000"], ["--res", "100000"]),
    (["-o", "{tmp}/out.exr", "--estimator", "bogus"], ["--estimator", "bogus"]),
])
def test_bad_render_arguments_fail_before_loading(cli, tmp_path, args, phrases):
    # The map does not exist: if the command loaded it first, the error would name it instead
    missing = tmp_path / "no-such-map.exr"
    args = [a.format(tmp=tmp_path) for a in args]
    r = cli("render", missing, "--brdf", "lambert:albedo=0.8", *args)
    assert_one_line_error(r, *phrases)
    assert "no-such-map" not in r.err
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("spec", ["bogus", "ggx:alpha=abc", "lambert:rho=1", "ggx:f0=0.04", ""])
def test_bad_brdf_fails_before_loading(cli, tmp_path, spec):
    r = cli("render", tmp_path / "no-such-map.exr", "--brdf", spec, "-o", tmp_path / "out.exr")
    assert_one_line_error(r, "BRDF")
    assert "no-such-map" not in r.err
    assert not (tmp_path / "out.exr").exists()


def test_bogus_brdf_as_a_fresh_process_lists_what_is_accepted(cli_subprocess, constant_map, tmp_path):
    r = cli_subprocess("render", constant_map, "--brdf", "bogus", "--res", "8", "-o", tmp_path / "out.exr")
    assert_one_line_error(r, "'bogus'", "lambert:albedo=", "ggx:alpha=", "phong:exponent=")
    assert not (tmp_path / "out.exr").exists()


def test_missing_env_as_a_fresh_process(cli_subprocess, tmp_path):
    missing = tmp_path / "nowhere.exr"
    r = cli_subprocess("render", missing, "--brdf", "lambert:albedo=0.8", "--res", "8", "-o", tmp_path / "out.exr")
    assert_one_line_error(r, str(missing), "no such file")
    assert not (tmp_path / "out.exr").exists()


# ---- demo -----------------------------------------------------------------------------------------

def test_demo_writes_and_prints_its_files(cli, tmp_path):
    outdir = tmp_path / "demo"
    r = cli("demo", "-o", outdir, "--res", "32")
    assert r.code == 0, r.err
    printed = [Path(p) for p in re.findall(r"^wrote (.+)$", r.out, flags=re.M)]
    assert sorted(printed) == sorted(outdir.iterdir())  # every file printed, every printed file there
    names = {p.name for p in printed}
    assert {"sky.exr", "sky.png", "demo.png"} <= names
    spheres = sorted(p for p in printed if p.name.startswith("sphere_") and p.suffix == ".exr")
    assert len(spheres) == 3  # one per BRDF, each with its PNG
    for exr in spheres:
        assert exr.with_suffix(".png") in printed
        assert image_size(exr.with_suffix(".png")) == (32, 32, 3)
        img = read_exr(exr)
        on = ortho_sphere_mask(32)
        assert img.shape == (32, 32, 3) and np.all(np.isfinite(img))
        assert np.all(img[on] > 0) and np.all(img[~on] == 0)
    width, height, channels = image_size(outdir / "sky.exr")
    assert width == 2 * height and channels == 3
