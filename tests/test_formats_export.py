"""Export of a whole bake to a folder: every file, whole or not at all, checked before the work."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from domega.engine.export import Export, output_files
from domega.errors import DomegaError
from ibl_readers import read_dds, read_ktx2, synthetic_bake


def _all_files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def _flat(files):
    out = []
    for v in files.values():
        out += [v] if isinstance(v, str) else [x for y in v for x in ([y] if isinstance(y, str) else y)]
    return out


@pytest.mark.parametrize("sun", [False, True])
def test_every_file_is_written_and_read_back(tmp_path, sun):
    bake = synthetic_bake(size=8, mips=4, sun=sun)
    ex = Export(tmp_path / "out", mips=4, sun=sun)
    written = ex.write(bake, run_key="k123")
    out = tmp_path / "out"
    want = sorted(_flat(output_files(4, sun)))
    assert _all_files(out) == want  # and no temporary file
    assert written[-1].name == "ibl.json"
    assert len(want) == 9 + 4 * 7 + 6 + (1 if sun else 0)

    ktx = read_ktx2((out / "specular.ktx2").read_bytes())
    assert len(ktx["levels"]) == 4 and ktx["vkFormat"] == 97
    assert read_ktx2((out / "irradiance.ktx2").read_bytes())["faces"] == 6
    assert read_ktx2((out / "dfg.ktx2").read_bytes())["faces"] == 1
    assert read_dds((out / "specular.dds").read_bytes())["mips"] == 4

    ibl = json.loads((out / "ibl.json").read_text())
    assert ibl["format"] == "domega-ibl" and ibl["run_key"] == "k123" and ibl["pixel_format"] == "rgba16f"
    table = ibl["specular"]["levels"]
    assert [r["size"] for r in table] == [8, 4, 2, 1]
    assert [r["roughness"] for r in table] == pytest.approx([0, 1 / 3, 2 / 3, 1])
    assert all(r["alpha"] == pytest.approx(r["roughness"] ** 2) for r in table)
    np.testing.assert_allclose(ibl["sh"]["coefficients"], bake.sh)
    np.testing.assert_allclose(ibl["sh"]["conventions"]["threejs"], bake.sh_conventions["threejs"])
    assert ibl["provenance"]["env_power"] == [1.0, 2.0, 3.0] and ibl["provenance"]["timings"]["total"] == 1.5
    for rel in _flat(ibl["files"]):
        assert (out / rel).is_file(), rel

    g = json.loads((out / "ibl.gltf").read_text())
    light = g["extensions"]["EXT_lights_image_based"]["lights"][0]
    assert light["rotation"] == [0, 0, 0, 1] and light["specularImageSize"] == 8
    assert len(light["specularImages"]) == 4 and all(len(m) == 6 for m in light["specularImages"])
    for k, mip in enumerate(light["specularImages"]):
        for f, i in enumerate(mip):
            uri = g["images"][i]["uri"]
            assert uri == f"faces/specular_m{k}_{('px', 'nx', 'py', 'ny', 'pz', 'nz')[f]}.exr" and (out / uri).is_file()
    # irradiance coefficients: E_lm = A_l L_lm, A = (pi, 2 pi/3, pi/4) (Ramamoorthi and Hanrahan 2001)
    a = np.array([math.pi] + [2 * math.pi / 3] * 3 + [math.pi / 4] * 5)
    np.testing.assert_allclose(light["irradianceCoefficients"], bake.sh_conventions["threejs"][:9] * a[:, None], rtol=1e-12)
    assert g["scenes"][0]["extensions"]["EXT_lights_image_based"]["light"] == 0
    assert g["extras"]["domega"]["ktx2"]["specular"] == "specular.ktx2" and g["extras"]["domega"]["yaw_deg"] == 30.0

    if sun:
        from domega.selection.lightset import load_lights

        assert "KHR_lights_punctual" in g["extensionsUsed"]
        punctual = g["extensions"]["KHR_lights_punctual"]["lights"]
        assert len(punctual) == 1 and punctual[0]["type"] == "directional"
        assert punctual[0]["intensity"] == pytest.approx(300.0)
        assert g["nodes"][0]["extensions"]["KHR_lights_punctual"]["light"] == 0
        ls = load_lights(out / "lights.json")  # the strict loader of domega render --lights
        np.testing.assert_allclose(ls.power[0], bake.sun.irradiance)
        np.testing.assert_allclose(ls.directions[0], bake.sun.direction)
        rho = math.radians(0.53) / 2
        assert ls.solid_angle[0] == pytest.approx(2 * math.pi * (1 - math.cos(rho)))
        assert ibl["sun"]["angular_diameter"] == 0.53 and ibl["sun"]["irradiance"] == [300.0, 280.0, 250.0]
    else:
        assert ibl["sun"] is None and "KHR_lights_punctual" not in g["extensionsUsed"]


def test_a_texel_above_half_max_names_both_ways_out(tmp_path):
    bake = synthetic_bake(size=8, mips=2)
    bake.specular[1][2, 0, 0, 1] = 1e5
    ex = Export(tmp_path / "out", mips=2, sun=False)
    with pytest.raises(DomegaError, match=r"--format rgba32f.*--sun auto") as e:
        ex.write(bake)
    assert "specular mip 1" in str(e.value) and "65504" in str(e.value)
    assert _all_files(tmp_path / "out") == []  # nothing written, no temporary file
    Export(tmp_path / "out", mips=2, sun=False, pixel_format="rgba32f").write(bake)
    assert read_ktx2((tmp_path / "out" / "specular.ktx2").read_bytes())["levels"][1][2, 0, 0, 1] == 1e5


def test_outputs_are_checked_before_the_bake(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "faces").write_text("a file where a folder goes")
    with pytest.raises(DomegaError, match="-o .*faces"):
        Export(tmp_path / "out", mips=2, sun=False)
    assert _all_files(tmp_path / "out") == ["faces"]


def test_a_failure_midway_keeps_the_old_files(tmp_path, monkeypatch):
    import domega.engine.export as export

    out = tmp_path / "out"
    Export(out, mips=2, sun=False).write(synthetic_bake(size=8, mips=2, seed=1))
    before = {p: (out / p).read_bytes() for p in _all_files(out)}
    calls = []

    def failing(path, *a, **k):
        calls.append(path)
        if len(calls) == 5:
            raise OSError(28, "No space left on device")
        return real(path, *a, **k)

    real = export.write_exr_file
    monkeypatch.setattr(export, "write_exr_file", failing)
    with pytest.raises(OSError):
        Export(out, mips=2, sun=False).write(synthetic_bake(size=8, mips=2, seed=2))
    assert {p: (out / p).read_bytes() for p in _all_files(out)} == before


def test_sun_asked_for_but_none_found(tmp_path):
    # --sun auto on a map without a compact source: no lights.json, ibl.json says so, nothing left over
    bake = synthetic_bake(size=8, mips=2, sun=False)
    Export(tmp_path / "out", mips=2, sun=True).write(bake)
    files = _all_files(tmp_path / "out")
    assert "lights.json" not in files and "ibl.json" in files
    ibl = json.loads((tmp_path / "out" / "ibl.json").read_text())
    assert ibl["sun"] is None and "lights_json" not in ibl["files"]


def test_map_folders():
    from domega.analysis.prefilter_maps import map_folders, map_name

    assert map_name("/a/b/sky_{face}.exr") == "sky" and map_name("/a/sunset.hdr") == "sunset"
    assert map_folders(["/a/x.exr"], "out") == {"/a/x.exr": __import__("pathlib").Path("out")}
    assert {str(v) for v in map_folders(["/a/x.exr", "/b/y.exr"], "out").values()} == {"out/x", "out/y"}
    with pytest.raises(DomegaError, match="different file names"):
        map_folders(["/a/x.exr", "/b/x.exr"], "out")


def test_irradiance_coefficients_of_a_low_order_bake():
    from domega.engine.formats.gltf import irradiance_coefficients

    c = irradiance_coefficients({"threejs": np.array([[1.0, 2.0, 3.0]])})  # --sh-order 0
    assert len(c) == 9 and c[0] == pytest.approx([math.pi, 2 * math.pi, 3 * math.pi]) and c[1:] == [[0.0] * 3] * 8
    assert irradiance_coefficients({"gltf": np.ones((9, 3)), "threejs": np.zeros((9, 3))}) == [[1.0] * 3] * 9


def test_the_sun_lights_json_renders_as_its_directional_light(cli, tmp_path):
    # domega render --lights reads the sun back: a Lambert sphere (albedo 1) shows E = power (n.d)+ / pi
    import OpenImageIO as oiio

    from domega.environment.io import write_exr
    from domega.shading.points import orthographic_sphere

    bake = synthetic_bake(size=8, mips=2, sun=True)
    Export(tmp_path / "b", 2, sun=True).write(bake)
    env = write_exr(tmp_path / "m.exr", np.full((8, 16, 3), 1e-3))
    r = cli("render", env, "--lights", tmp_path / "b" / "lights.json", "--brdf", "lambert:albedo=1", "--res", "16",
            "-o", tmp_path / "r.exr")
    assert r.code == 0, r.err
    img = oiio.ImageBuf(str(tmp_path / "r.exr")).get_pixels(oiio.FLOAT)
    p = orthographic_sphere(16)
    want = p.to_image(np.maximum(p.normals @ bake.sun.direction, 0)[:, None] * bake.sun.irradiance / np.pi)
    np.testing.assert_allclose(img, want, rtol=1e-6, atol=1e-5)  # a float32 EXR of values up to 95
