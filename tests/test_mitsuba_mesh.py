"""domega's reference with visibility against Mitsuba 3 on a mesh (issue 15, item 5): small and fast.

Spot under one shared map, Lambertian, 32 x 32, Mitsuba's ``direct`` integrator at the pixel
centres (1024 samples each, its per-pixel standard error from the samples' spread), domega's
reference with its default visibility (one centre ray per map cell) on the bilinear reading.
chi_rms = RMS((domega - Mitsuba) / stderr) over pixels whose 3 x 3 neighbourhood is on the mesh in
both images must lie in [0.8, 1.3] (1 when domega is exact), and the silhouettes agree on >= 99%
of pixels. The full table (both meshes, two maps, two BRDFs, ground on and off, 64 x 64, 8192
samples) is ``bench/validate_mesh_mitsuba.py`` and docs/VALIDATION.md; ``-m slow`` runs it here.
"""

from __future__ import annotations

import pytest

from conftest import HDRI_DIR, REPO_ROOT

MESH_DIR = REPO_ROOT.parent / "shared" / "data" / "meshes"
#: acceptance band for chi_rms (Mitsuba's stderr from 1024 samples per pixel: null value ~1)
CHI_RMS_RANGE = (0.8, 1.3)
#: the silhouettes (which pixels see the mesh first) must agree on this fraction of pixels
SILHOUETTE = 0.99


@pytest.fixture(scope="module")
def mi():
    from domega.analysis.mitsuba import load_mitsuba

    try:
        mi = load_mitsuba()
    except ImportError as exc:
        pytest.skip(f"the Mitsuba 3 comparison needs the mitsuba package: {exc}")
    if not mi.variant().startswith("llvm"):
        pytest.skip(f"pixel-centre rendering needs Mitsuba's llvm_ad_rgb variant (libllvm19), not {mi.variant()}")
    return mi


def case(name: str, map_name: str):
    mesh, env = MESH_DIR / f"{name}.obj", HDRI_DIR / f"{map_name}.exr"
    for p in (mesh, env):
        if not p.exists():
            pytest.skip(f"shared file {p} is absent")
    from domega.environment.io import load_environment
    from domega.scene import load_mesh

    return load_mesh(mesh), env, load_environment(env, negative="keep", warn=False)


def test_spot_lambert_agrees_with_mitsuba(mi):
    from domega.analysis.mitsuba import LIBRARY, compare_mesh

    mesh, path, env = case("spot", "city")
    a = compare_mesh(mi, path, env, mesh, LIBRARY["diffuse"], ground=False, res=32, spp=1024)
    print(a)
    assert a.pixels >= 80
    assert CHI_RMS_RANGE[0] <= a.chi_rms <= CHI_RMS_RANGE[1], a
    assert a.silhouette >= SILHOUETTE, a


@pytest.mark.slow
@pytest.mark.parametrize("ground", [False, True])
@pytest.mark.parametrize("material", ["diffuse", "ggx-0.2"])
@pytest.mark.parametrize("map_name", ["city", "apartment"])
@pytest.mark.parametrize("name", ["spot", "bunny"])
def test_mesh_table_agrees_with_mitsuba(mi, name, map_name, material, ground):
    from domega.analysis.mitsuba import LIBRARY, compare_mesh

    mesh, path, env = case(name, map_name)
    a = compare_mesh(mi, path, env, mesh, LIBRARY[material], ground=ground, res=64, spp=8192)
    assert CHI_RMS_RANGE[0] <= a.chi_rms <= CHI_RMS_RANGE[1], a
    assert a.silhouette >= SILHOUETTE, a
