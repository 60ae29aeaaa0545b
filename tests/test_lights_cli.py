"""Light-set files and the commands that make and use them.

``lights.json`` must carry the contract keys and read back into the same renders, bit for bit;
the glTF export must place each ``KHR_lights_punctual`` directional light so that its local -Z
(the direction light travels) is -direction; the Mitsuba dict must hold ``directional`` emitters
whose irradiance is domega's power. The units conversion is then checked end to end: Mitsuba 3
renders a diffuse sphere under the exported emitters and must agree with domega's Eq. 16 sum.
On the command line every estimator renders, and every user error is one line, exit status 2,
no traceback.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap
from domega.environment.io import read_image, save_environment
from domega.environment.procedural import sky
from domega.environment.resample import resample
from domega.errors import DomegaError, DomegaWarning
from domega.estimator.approximations import ESTIMATORS, NEEDS_BOX, estimate
from domega.selection import build_lights, load_lights
from domega.selection.lightset import _quat_from_to
from domega.shading import orthographic_sphere
from domega.sphere import Cubemap, LatLong

#: rotating a unit vector by a float64 quaternion: a few roundings
ROTATION_ATOL = 1e-12
#: Mitsuba scalar_rgb works in float32 (~6e-8 relative per operation, a few hundred operations per
#: pixel) against domega's float64; measured agreement 4e-7 of the brightest pixel
MITSUBA_RTOL = 1e-3
#: the EXR written by ``domega render`` stores float32
EXR_RTOL = 1e-6

CONTRACT_LIGHT_KEYS = {"direction", "power", "solid_angle", "spread"}
CONTRACT_KEYS = {"lights", "method", "count", "env_power", "partition", "model"}


def sky_env(part) -> EnvironmentMap:
    return resample(sky(128, 64), part)


@pytest.fixture(scope="module")
def env() -> EnvironmentMap:
    return sky_env(LatLong(32, 16))


@pytest.fixture(scope="module")
def env_file(tmp_path_factory, env):
    return save_environment(tmp_path_factory.mktemp("map") / "sky.exr", env)


def quat_rotate(q, v) -> np.ndarray:
    """Rotate v by the unit quaternion q = (x, y, z, w) (glTF's order): v + 2 u x (u x v + w v)."""
    u, w = np.asarray(q[:3], float), float(q[3])
    v = np.asarray(v, float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


# ---- lights.json ------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ("median_cut", "kmeans", "grid", "importance"))
def test_lights_json_has_the_contract_keys(tmp_path, env, method):
    ls = build_lights(env, method, 10, seed=1)
    data = json.loads(ls.save(tmp_path / "l.json").read_text())
    assert CONTRACT_KEYS <= set(data)
    assert data["count"] == 10 and len(data["lights"]) == 10
    assert data["method"] == method and data["partition"] == "latlong:32x16" and data["model"] == "box"
    np.testing.assert_array_equal(data["env_power"], env.power)
    for light, d, p, sa, s in zip(data["lights"], ls.directions, ls.power, ls.solid_angle, ls.spread):
        assert CONTRACT_LIGHT_KEYS <= set(light)
        np.testing.assert_array_equal(light["direction"], d)
        np.testing.assert_array_equal(light["power"], p)
        assert light["solid_angle"] == sa and light["spread"] == s


@pytest.mark.parametrize("method", ("median_cut", "variance", "equal_area", "stratified", "importance"))
def test_lights_json_round_trip_reproduces_every_render_exactly(tmp_path, env, method):
    ls = build_lights(env, method, 12, seed=2)
    back = load_lights(ls.save(tmp_path / "l.json"), env)
    assert back.selection.kind == ls.selection.kind and back.count == ls.count
    for name in ("directions", "power", "solid_angle", "spread", "env_power", "sharpness"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ls, name))
    if ls.selection.kind == "box":
        np.testing.assert_array_equal(back.selection.labels, ls.selection.labels)
        np.testing.assert_array_equal(back.selection.representative, ls.selection.representative)
        for name in ("light", "direction", "tangent", "sigma", "power"):
            np.testing.assert_array_equal(getattr(back.lobes, name), getattr(ls.lobes, name))
    else:
        assert ls.lobes is None and back.lobes is None
    brdf, pts = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"), orthographic_sphere(12)
    names = [n for n in ESTIMATORS if n not in ("eq3-unweighted", "eq7-weighted")
             and (ls.selection.kind == "box" or n not in NEEDS_BOX)]
    for name in names:
        a = estimate(name, env, brdf, pts, ls, seed=3).radiance
        b = estimate(name, env, brdf, pts, back, seed=3).radiance
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_load_lights_refuses_bad_files_and_other_maps(tmp_path, env):
    ls = build_lights(env, "median_cut", 8)
    path = ls.save(tmp_path / "l.json")
    with pytest.raises(DomegaError, match=r"was built on latlong:32x16, the map is latlong:64x32"):
        load_lights(path, sky_env(LatLong(64, 32)))
    with pytest.raises(DomegaError, match="no such file"):
        load_lights(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DomegaError, match="not a domega lights.json"):
        load_lights(tmp_path / "bad.json")
    data = json.loads(path.read_text())
    data["count"] = 9
    (tmp_path / "count.json").write_text(json.dumps(data))
    with pytest.raises(DomegaError, match="says count 9 but holds 8 lights"):
        load_lights(tmp_path / "count.json")


# ---- glTF and Mitsuba exports ----------------------------------------------------------------------

@pytest.mark.parametrize("method", ("variance", "fibonacci"))
def test_gltf_directional_lights_point_along_minus_direction(env, method):
    ls = build_lights(env, method, 24, seed=0)
    doc = ls.to_gltf()
    assert doc["asset"]["version"] == "2.0"
    assert "KHR_lights_punctual" in doc["extensionsUsed"]
    lights = doc["extensions"]["KHR_lights_punctual"]["lights"]
    assert len(lights) == 24 and len(doc["nodes"]) == 24
    assert sorted(doc["scenes"][doc["scene"]]["nodes"]) == list(range(24))
    for node in doc["nodes"]:
        i = node["extensions"]["KHR_lights_punctual"]["light"]
        light = lights[i]
        assert light["type"] == "directional"
        q = np.asarray(node["rotation"])
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=ROTATION_ATOL)
        # glTF: a directional light shines along its node's local -Z
        np.testing.assert_allclose(quat_rotate(q, [0.0, 0.0, -1.0]), -ls.directions[i], atol=ROTATION_ATOL)
        assert max(light["color"]) == pytest.approx(1.0) or ls.power[i].max() == 0.0
        np.testing.assert_allclose(np.asarray(light["color"]) * light["intensity"], ls.power[i], rtol=1e-15, atol=0)


def test_gltf_rotation_for_lights_along_the_z_axis():
    # where -Z and -direction are parallel or opposite, the rotation axis is not their cross product
    for d in ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]):
        d = np.asarray(d)
        q = _quat_from_to([0.0, 0.0, -1.0], -d)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=ROTATION_ATOL)
        np.testing.assert_allclose(quat_rotate(q, [0.0, 0.0, -1.0]), -d, atol=ROTATION_ATOL)
    # within 1.4e-6 rad of +Z (1 + cos < 1e-12) the light is turned by exactly pi: at most that far off
    d = np.array([1e-9, 0.0, -1.0])
    np.testing.assert_allclose(quat_rotate(_quat_from_to([0.0, 0.0, -1.0], -d), [0.0, 0.0, -1.0]), -d, atol=1.5e-6)


def test_mitsuba_dict_holds_directional_emitters_of_the_lights_power(env):
    ls = build_lights(env, "kmeans", 9, seed=0)
    scene = ls.to_mitsuba()
    assert len(scene) == 9
    for i, (key, emitter) in enumerate(scene.items()):
        assert key == f"light{i}" and emitter["type"] == "directional"
        np.testing.assert_array_equal(emitter["direction"], -ls.directions[i])  # direction of travel
        assert emitter["irradiance"]["type"] == "rgb"
        np.testing.assert_array_equal(emitter["irradiance"]["value"], ls.power[i])


def test_mitsuba_renders_the_exported_lights_as_domega_does(env):
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    res, albedo = 16, 0.8
    ls = build_lights(env, "median_cut", 6)
    pts = orthographic_sphere(res)
    want = estimate("eq16-dirac", env, parse_brdf(f"lambert:albedo={albedo}"), pts, ls).image(pts)
    # Mitsuba picks one emitter per sample at random: render each light alone and add the images.
    # A one-sample, unjittered stratified sampler puts the sample at the pixel centre, where domega
    # shades, and a directional light is sampled deterministically by the direct integrator.
    got = np.zeros((res, res, 3))
    for name, emitter in ls.to_mitsuba().items():
        scene = mi.load_dict({
            "type": "scene",
            "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
            "sensor": {
                "type": "orthographic",
                "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
                "film": {"type": "hdrfilm", "width": res, "height": res, "rfilter": {"type": "box"},
                         "pixel_format": "rgb"},
                "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
            },
            "sphere": {"type": "sphere",
                       "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [albedo] * 3}}},
            name: emitter,
        })
        got += np.asarray(mi.render(scene, spp=1), dtype=np.float64)
    x = -1.0 + (2 * np.arange(res) + 1) / res
    inside = (x[None, :] ** 2 + x[:, None] ** 2) < 0.9  # off the silhouette's float32 hit/miss ties
    err = np.abs(got - want)[inside].max() / want[inside].max()
    assert err < MITSUBA_RTOL, err


# ---- the command line --------------------------------------------------------------------------------

def assert_user_error(result, *phrases):
    """One line on stderr naming the problem; exit status 2; no traceback."""
    assert result.code == 2, (result.code, result.err)
    lines = result.err.strip().splitlines()
    assert len(lines) == 1, result.err
    assert lines[0].startswith("domega: error: "), lines[0]
    for phrase in phrases:
        assert phrase in lines[0], (phrase, lines[0])
    assert "Traceback" not in result.err


def test_lights_command_writes_json_gltf_and_mitsuba(cli, tmp_path, env, env_file):
    out, gltf, mts = tmp_path / "l.json", tmp_path / "x.gltf", tmp_path / "m.json"
    r = cli("lights", env_file, "--method", "median_cut", "--count", 16, "-o", out, "--gltf", gltf, "--mitsuba", mts)
    assert r.code == 0, r.err
    assert "16 lights by median_cut (box); power 1.000000000 of the map's" in r.out
    data = json.loads(out.read_text())
    assert CONTRACT_KEYS <= set(data) and data["count"] == 16
    # The file was built from the EXR (float32 pixels), ``env`` is the float64 map it came from:
    # the same layout and size but another content hash, which loading names.
    with pytest.warns(DomegaWarning, match="content hash"):
        loaded = load_lights(out, env)
    ls = build_lights(env, "median_cut", 16)  # the file's map is float32: compare loosely
    np.testing.assert_allclose(loaded.power, ls.power, rtol=EXR_RTOL)
    doc = json.loads(gltf.read_text())
    assert len(doc["extensions"]["KHR_lights_punctual"]["lights"]) == 16
    emitters = json.loads(mts.read_text())
    assert len(emitters) == 16 and all(e["type"] == "directional" for e in emitters.values())


@pytest.mark.parametrize("method", ("stratified", "importance", "kmeans"))
def test_lights_command_seed_is_passed_to_the_builder(cli, tmp_path, env_file, method):
    paths = [tmp_path / f"{s}.json" for s in ("a", "b", "c")]
    for path, seed in zip(paths, (4, 4, 5)):
        assert cli("lights", env_file, "--method", method, "--count", 10, "--seed", seed, "-o", path).code == 0
    a, b, c = (json.loads(p.read_text())["lights"] for p in paths)
    assert a == b and a != c


@pytest.fixture(scope="module")
def light_files(tmp_path_factory, env_file):
    from domega.cli import main

    d = tmp_path_factory.mktemp("lights")
    box, dirac = d / "box.json", d / "dirac.json"
    assert main(["lights", str(env_file), "--method", "variance", "--count", "12", "-o", str(box)]) == 0
    assert main(["lights", str(env_file), "--method", "grid", "--count", "12", "-o", str(dirac)]) == 0
    return box, dirac


@pytest.mark.parametrize("name", ESTIMATORS)
def test_render_with_every_estimator(cli, tmp_path, env_file, light_files, name):
    from domega.estimator.registry import REGISTRY

    box, _ = light_files
    out = tmp_path / "out.exr"
    spec = "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"
    takes = REGISTRY[name].takes_lights
    lights = ["--lights", box]
    if not takes:  # a light set it would not read is refused, and the render runs without one
        r = cli("render", env_file, "--brdf", spec, *lights, "--estimator", name, "--res", 16, "-o", out)
        assert r.code == 2 and f"--estimator {name} uses no light set" in r.err and not out.exists(), r.err
        lights = []
    r = cli("render", env_file, "--brdf", spec, *lights, "--estimator", name, "--res", 16, "-o", out)
    assert r.code == 0, r.err
    img = read_image(out)
    assert img.shape == (16, 16, 3)
    # the same numbers as the API on the map as the file stores it
    from domega.environment.io import load_environment

    file_env = load_environment(env_file)
    pts = orthographic_sphere(16)
    want = estimate(name, file_env, parse_brdf(spec), pts, load_lights(box, file_env) if takes else None).image(pts)
    np.testing.assert_allclose(img, want, rtol=EXR_RTOL, atol=EXR_RTOL * want.max())


def test_render_without_estimator_uses_eq16_with_lights(cli, tmp_path, env_file, light_files):
    _, dirac = light_files
    r = cli("render", env_file, "--brdf", "lambert:albedo=0.8", "--lights", dirac, "--res", 8, "-o", tmp_path / "o.exr")
    assert r.code == 0 and "eq16-dirac" in r.out, r.err


@pytest.fixture
def small_map(tmp_path):
    return save_environment(tmp_path / "small.exr", sky_env(LatLong(16, 8)))


LIGHTS_ERRORS = {
    "bad-method": (("--method", "median-cut", "--count", "4"), ("unknown --method 'median-cut'", "median_cut")),
    "count-zero": (("--method", "median_cut", "--count", "0"), ("--count must be a positive integer, got 0",)),
    "count-negative": (("--method", "grid", "--count", "-3"), ("--count must be a positive integer, got -3",)),
    "count-above-k": (("--method", "kmeans", "--count", "129"), ("--count 129 is more than the map's 128 cells",)),
    "equal-area-too-many": (("--method", "equal_area", "--count", "100"), ("equal-area regions hold no cell centre",)),
}


@pytest.mark.parametrize("case", LIGHTS_ERRORS)
def test_lights_command_user_errors(cli, tmp_path, small_map, case):
    args, phrases = LIGHTS_ERRORS[case]
    out = tmp_path / "l.json"
    assert_user_error(cli("lights", small_map, *args, "-o", out), *phrases)
    assert not out.exists()


def test_bad_method_as_a_fresh_process(cli_subprocess, tmp_path, small_map):
    # not an argparse choice list: argparse would print its usage block above the error line
    r = cli_subprocess("lights", small_map, "--method", "mediancut", "--count", "4", "-o", tmp_path / "l.json")
    assert_user_error(r, "unknown --method 'mediancut'; use one of grid, stratified, importance, fibonacci, "
                         "median_cut, median_cut_unweighted, variance, kmeans, equal_area")


def test_lights_command_on_a_cubemap_file(cli, tmp_path):
    path = save_environment(tmp_path / "cube.exr", sky_env(Cubemap(8)))
    r = cli("lights", path, "--method", "variance", "--count", 20, "-o", tmp_path / "l.json")
    assert r.code == 0, r.err
    assert json.loads((tmp_path / "l.json").read_text())["partition"] == "cubemap:8"


def test_render_user_errors(cli, tmp_path, small_map):
    from domega.cli import main

    dirac, box = tmp_path / "dirac.json", tmp_path / "box.json"
    assert main(["lights", str(small_map), "--method", "fibonacci", "--count", "6", "-o", str(dirac)]) == 0
    assert main(["lights", str(small_map), "--method", "median_cut", "--count", "6", "-o", str(box)]) == 0
    other = save_environment(tmp_path / "other.exr", sky_env(LatLong(32, 16)))
    render = ("render", small_map, "--brdf", "lambert:albedo=0.5", "--res", "8", "-o", tmp_path / "o.exr")
    cases = [
        (("--lights", dirac, "--estimator", "eq18-box-point"),
         ("--estimator eq18-box-point needs a box light set", "fibonacci is a Dirac set")),
        (("--lights", dirac, "--estimator", "sec4-filter-lighting-cheap"), ("needs a box light set",)),
        (("--lights", tmp_path / "missing.json"), ("missing.json: no such file",)),
        (("--estimator", "eq16-dirac"), ("--estimator eq16-dirac needs --lights lights.json",)),
        (("--lights", box, "--estimator", "eq99"), ("unknown --estimator 'eq99'",)),
        (("--lights", box, "--estimator", "sec4-filter-count-cheap", "--samples", "0"), ("--samples must be >= 1",)),
    ]
    for extra, phrases in cases:
        assert_user_error(cli(*render, *extra), *phrases)
    (tmp_path / "garbage.json").write_text("garbage")
    assert_user_error(cli(*render, "--lights", tmp_path / "garbage.json"), "not a domega lights.json")
    moved = ("render", other, *render[2:])
    assert_user_error(cli(*moved, "--lights", box), "was built on latlong:16x8, the map is latlong:32x16")
    assert not (tmp_path / "o.exr").exists()
