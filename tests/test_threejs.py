"""The bake in a real engine: three.js (npm, vendored at test time) renders domega's orthographic
sphere from the KTX2 cube, the DFG LUT and the SH (src/domega/engine/viewer/), in Debian's chromium
driven by Playwright. The page's linear pixels are read from a float render target.

Without the bake (synthetic Bakes, closed forms):
* a constant environment: every pixel on the sphere is spec + diffuse = L (A + B) + albedo L;
* a mirror sphere (roughness 0) in a cube whose texels hold their own direction d as (d + 1)/2:
  each pixel holds (r + 1)/2, r the reflection of +Z about n. This pins the face order and
  orientation in the browser to CONV-KTXCUBE.
With the bake (after the merge): the page against domega's own ``split-sum`` render.
"""

from __future__ import annotations

import importlib.util
import mimetypes
import shutil
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from node_support import NODE_MODULES, needs_node

CHROMIUM = shutil.which("chromium")
VIEWER = Path(__file__).resolve().parents[1] / "src" / "domega" / "engine" / "viewer"
ORIGIN = "http://domega.test"
HAS_BAKE = importlib.util.find_spec("domega.engine.prefilter") is not None

pytestmark = [pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed (apt-get install chromium)"),
              needs_node("three", "ktx-parse")]


def _bake(cube_levels, lut, sh_threejs, roughness):
    from domega.engine.types import Bake

    return Bake(specular=[np.asarray(c, np.float32) for c in cube_levels], roughness=np.asarray(roughness, float),
                roughness_map="linear", irradiance=np.ones((6, 4, 4, 3), np.float32), sh=np.asarray(sh_threejs),
                sh_conventions={"threejs": np.asarray(sh_threejs)}, lut=np.asarray(lut, np.float32),
                meta={"map": "synthetic"})


@pytest.fixture(scope="module")
def browser():
    """One headless chromium (SwiftShader's WebGL 2) for the module's pages."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--use-angle=swiftshader",
                                                              "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"])
        try:
            yield b
        finally:
            b.close()


def _render(browser, folder: Path, query: str, size: int) -> tuple[np.ndarray, list]:
    """The page's linear RGB (size, size, 3) for the bake in ``folder``, and its console errors."""
    def serve(route):
        path = urlparse(route.request.url).path.lstrip("/")
        if path.startswith("node_modules/"):
            file = NODE_MODULES.parent / path
        elif path.startswith("bake/"):
            file = folder / path[len("bake/"):]
        else:
            file = VIEWER / path
        if not file.is_file():
            return route.fulfill(status=404, body="not found")
        kind = "text/javascript" if file.suffix in (".js", ".mjs") else mimetypes.guess_type(file.name)[0]
        route.fulfill(status=200, body=file.read_bytes(), content_type=kind or "application/octet-stream")

    problems = []
    page = browser.new_page(viewport={"width": size + 16, "height": size + 64})
    try:
        page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        page.route(f"{ORIGIN}/**", serve)
        page.goto(f"{ORIGIN}/index.html?size={size}&{query}", wait_until="load")
        page.wait_for_function("window.domegaReady === true || window.domegaError !== undefined", timeout=60_000)
        error = page.evaluate("window.domegaError")
        assert error is None, error
        rgb = np.array(page.evaluate("window.domega.readLinear()"), dtype=np.float64).reshape(size, size, 3)
    finally:
        page.close()
    return rgb, problems


def _disc(size):
    from domega.shading.points import orthographic_sphere

    pts = orthographic_sphere(size)
    inside = np.zeros(size * size, bool)
    inside[pts.pixels] = True
    return pts, inside.reshape(size, size)


def test_constant_environment_closed_form(browser, tmp_path):
    from domega.engine.export import Export

    L, albedo, size = 2.0, 0.5, 32
    cube = [np.full((6, n, n, 3), L) for n in (16, 8, 4)]
    lut = np.zeros((8, 8, 4))
    lut[..., 0], lut[..., 1] = 0.625, 0.375  # A + B = 1, exact in half floats
    sh = np.zeros((9, 3))
    sh[0] = L * 2.0 * np.sqrt(np.pi)  # L_00 of a constant L: L * integral of Y_00 = L * 0.282095 * 4 pi
    Export(tmp_path / "bake", 3, sun=False).write(_bake(cube, lut, sh, [0.0, 0.5, 1.0]))
    rgb, problems = _render(browser, tmp_path / "bake", f"roughness=0.3&f0=1&albedo={albedo}", size)
    assert not problems, problems
    _, inside = _disc(size)
    # spec L (A + B) = 2, diffuse albedo/pi * pi L = 1: 3 on the sphere; three.js's SH constants
    # have 6 digits (0.886227 for sqrt(pi)/2): 1e-5 relative, plus float32 shading
    np.testing.assert_allclose(rgb[inside], L * 1.0 + albedo * L, rtol=1e-4)
    assert np.all(rgb[~inside] == 0.0)


def test_mirror_sphere_pins_the_face_convention(browser, tmp_path):
    from ibl_readers import ktx_texel_directions
    from domega.engine.export import Export

    size, n = 64, 64
    cube = [(ktx_texel_directions(m) + 1.0) / 2.0 for m in (n, n // 2, n // 4)]
    lut = np.zeros((8, 8, 4))
    lut[..., 0] = 1.0  # A = 1, B = 0
    Export(tmp_path / "bake", 3, sun=False, pixel_format="rgba32f").write(_bake(cube, lut, np.zeros((9, 3)), [0.0, 0.5, 1.0]))
    rgb, problems = _render(browser, tmp_path / "bake", "roughness=0&f0=1&diffuse=0", size)
    assert not problems, problems
    pts, inside = _disc(size)
    n_ = pts.normals
    r = 2.0 * n_[:, 2:3] * n_ - np.array([0.0, 0.0, 1.0])
    want = np.zeros((size * size, 3))
    want[pts.pixels] = (r + 1.0) / 2.0
    err = np.abs(rgb.reshape(-1, 3) - want)[inside.ravel()].max(axis=1)
    # Bilinear interpolation of a unit-vector field between texel centres (spacing 2/n in s, t): the
    # chord error is below (pi/(2n))^2 / 2 ~ 3e-4 (measured: median 5e-5, max 1.5e-3 on SwiftShader,
    # the largest where the GPU's lod picks mip 1 near the rim); a swapped face is off by ~1, a
    # mirrored one by ~0.6 (both measured), so 0.02 separates them with room for another GPU's lod
    assert np.median(err) < 5e-4, np.median(err)
    assert err.max() < 0.02, err.max()


needs_bake = pytest.mark.skipif(not HAS_BAKE, reason="domega.engine.prefilter.bake is not in this tree yet (branch "
                                                     "bake; runs after the merge)")


def _sky_bake(tmp_path):
    from domega import api
    from domega.cli import main
    from domega.environment.io import write_exr

    img = np.full((32, 64, 3), 0.3)
    img[:16] = [0.4, 0.6, 1.0]
    img[6:9, 20:24] = [40.0, 30.0, 20.0]
    path = write_exr(tmp_path / "sky.exr", img)
    # the size and mips the split-sum estimator bakes with (engine/split_sum.py FACE_SIZE = 128, MIPS = 8,
    # its LUT): another mip table would make the two trilinear lookups differ by more than the filtering
    from domega.engine.split_sum import FACE_SIZE, MIPS

    assert main(["prefilter", str(path), "-o", str(tmp_path / "bake"), "--size", str(FACE_SIZE), "--mips", str(MIPS),
                 "--scheduler", "sync", "--quiet"]) == 0
    return api.load_environment(str(path)), tmp_path / "bake"


@needs_bake
def test_page_diffuse_matches_domega_split_sum(browser, tmp_path):
    # Both evaluate three.js's SH irradiance of the same nine coefficients (float32 in the page, with
    # three's 6-digit constants): measured 4e-7 relative L2 on SwiftShader
    from domega import api

    env, folder = _sky_bake(tmp_path)
    size = 64
    rgb, problems = _render(browser, folder, "roughness=0.5&albedo=1&specular=0", size)
    assert not problems, problems
    ref = np.asarray(api.render(env, "lambert:albedo=1", res=size, estimator="split-sum").image)
    assert np.linalg.norm(rgb - ref) / np.linalg.norm(ref) < 1e-4


@needs_bake
@pytest.mark.parametrize("roughness", [0.25, 0.6])
def test_page_matches_domega_split_sum(browser, tmp_path, roughness):
    """three.js against ``domega.api.render(..., estimator="split-sum")`` on the same sphere.

    Tolerance: both evaluate the same split sum from the same cube (8 mips, 128^2 to 1^2) and LUT,
    both filtering seamlessly across faces; they differ by the GPU's own lod rounding and filtering
    precision, the half-float texels (2^-11 relative) and the LUT's bilinear lookup: 1.5% relative L2
    over the sphere, the rim (n.v < 0.1) left out, where a lookup's footprint varies fastest.
    Measured on SwiftShader: 0.02% at roughness 0.25, 0.8% at 0.6 (3% and 1.7% / 0.9% before domega's
    lookup was seamless). At 0.9 (lod 6.3: the 2^2 and 1^2 mips, where every tap is an edge or
    corner tap) it is 6%: WebGL's corner rule there is not the GL average that domega's uses.
    """
    from domega import api

    env, folder = _sky_bake(tmp_path)
    size = 64
    rgb, problems = _render(browser, folder, f"roughness={roughness}&f0=1&diffuse=0", size)
    assert not problems, problems
    ref = np.asarray(api.render(env, f"ggx:alpha={roughness ** 2}", res=size, estimator="split-sum").image)
    pts, inside = _disc(size)
    keep = np.zeros(size * size, bool)
    keep[pts.pixels[pts.normals[:, 2] > 0.1]] = True
    a, b = rgb.reshape(-1, 3)[keep], ref.reshape(-1, 3)[keep]
    err = np.linalg.norm(a - b) / np.linalg.norm(b)
    print(f"three.js vs split-sum, roughness {roughness}: {err:.4f}")
    assert err < 0.015
