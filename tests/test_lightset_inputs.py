"""Light sets that carry the map's power, and lights.json files that are refused when they are wrong.

Issue 12, item 6: a Dirac set under the seed's S^+ = S^T (Sec. 3.1) keeps only its own cells'
power, so ``domega lights`` warns under half the map's power and says what to use; with
``--weights voronoi`` each light carries the power of its Voronoi region on the sphere and the set
carries the whole map's power. Oracles: the total equals the map's power; the assignment equals a
brute-force nearest direction by angle; one light per cell reproduces the cells; Eq. 16 at the
lights equals Eq. 18 of the Voronoi selection, and with L = K every estimator of the set equals
the reference.

Item 7: every malformed or inconsistent lights.json is a DomegaError naming the file (a non-unit
direction says "direction"), and a file used with a map other than its own is a DomegaWarning
naming what differs.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap
from domega.environment.io import save_environment
from domega.environment.procedural import sky
from domega.environment.resample import resample
from domega.errors import DomegaError, DomegaWarning
from domega.estimator.approximations import estimate
from domega.selection import DIRAC_METHODS, build_lights, load_lights
from domega.selection.dirac import voronoi_labels
from domega.shading import orthographic_sphere
from domega.sphere import Cubemap, LatLong, rotation_yaw

#: sums of the same R^Delta in two orders: float64 rounding, a few ulps per cell
POWER_RTOL = 1e-12
#: two estimators summing the same terms in different orders
SUM_RTOL = 1e-12

BRDF = "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"


def sky_env(part) -> EnvironmentMap:
    return resample(sky(128, 64), part)


@pytest.fixture(scope="module")
def env() -> EnvironmentMap:
    return sky_env(LatLong(16, 8))


# ---- item 6: --weights voronoi -------------------------------------------------------------------

@pytest.mark.parametrize("part", (LatLong(16, 8), Cubemap(4)), ids=("latlong", "cubemap"))
@pytest.mark.parametrize("method", DIRAC_METHODS)
def test_voronoi_weights_carry_the_maps_power_exactly(part, method):
    env = sky_env(part)
    transpose = build_lights(env, method, 10, seed=3)
    ls = build_lights(env, method, 10, seed=3, weights="voronoi")
    np.testing.assert_allclose(ls.total_power, env.power, rtol=POWER_RTOL)
    assert ls.weights == "voronoi" and transpose.weights == "transpose"
    # the same lights, pointing where the transposed set's point
    np.testing.assert_array_equal(ls.directions, transpose.directions)
    np.testing.assert_array_equal(ls.selection.representative, transpose.selection.cells)
    # each light's power and solid angle are its region's sums
    labels = ls.selection.labels
    for i in range(ls.count):
        np.testing.assert_allclose(ls.power[i], env.irradiance[labels == i].sum(axis=0), rtol=POWER_RTOL, atol=0)
        assert ls.solid_angle[i] == pytest.approx(env.partition.solid_angles[labels == i].sum(), rel=POWER_RTOL)
    assert ls.solid_angle.sum() == pytest.approx(4 * np.pi, rel=POWER_RTOL)


def test_voronoi_regions_are_the_nearest_light_by_angle(env):
    ls = build_lights(env, "stratified", 13, seed=7, weights="voronoi")
    angle = np.arccos(np.clip(env.directions @ ls.directions.T, -1.0, 1.0))  # (K, L): brute force
    chosen = angle[np.arange(env.partition.size), ls.selection.labels]
    np.testing.assert_allclose(chosen, angle.min(axis=1), rtol=0, atol=1e-12)
    # where the choice is not numpy's argmin, two lights are equally near (a tie may go either way)
    two = np.sort(angle, axis=1)[:, :2]
    tie = two[:, 1] - two[:, 0] <= 1e-12
    assert np.all((ls.selection.labels == angle.argmin(axis=1)) | tie)
    np.testing.assert_array_equal(voronoi_labels(env, ls.directions), ls.selection.labels)


def test_one_voronoi_light_per_cell_reproduces_the_cells(env):
    k = env.partition.size
    ls = build_lights(env, "grid", k, weights="voronoi")
    cells = ls.selection.representative
    np.testing.assert_array_equal(np.sort(cells), np.arange(k))
    np.testing.assert_array_equal(ls.selection.labels[cells], np.arange(ls.count))
    np.testing.assert_array_equal(ls.power, env.irradiance[cells])
    np.testing.assert_array_equal(ls.solid_angle, env.partition.solid_angles[cells])
    brdf, pts = parse_brdf(BRDF), orthographic_sphere(8)
    ref = estimate("eq7-weighted", env, brdf, pts).radiance
    for name in ("eq16-dirac", "eq18-box-point", "sec4-filter-count", "sec4-filter-lighting", "sg-extent"):
        got = estimate(name, env, brdf, pts, ls).radiance
        np.testing.assert_allclose(got, ref, rtol=SUM_RTOL, atol=SUM_RTOL * ref.max(), err_msg=name)


def test_voronoi_set_is_a_box_selection_with_the_dirac_pseudo_inverse(env):
    ls = build_lights(env, "fibonacci", 9, weights="voronoi")
    brdf, pts = parse_brdf(BRDF), orthographic_sphere(8)
    # Eq. 16 at the lights' directions is Eq. 18 (S_box S_delta^T) of the Voronoi regions
    np.testing.assert_array_equal(estimate("eq16-dirac", env, brdf, pts, ls).radiance,
                                  estimate("eq18-box-point", env, brdf, pts, ls).radiance)
    lum = env.irradiance @ LUMINANCE_WEIGHTS
    for pinv in (None, "count", "lighting"):
        d = ls.selection.diagnostics(lum, env.partition.solid_angles, pinv)
        assert d["energy_kept"] == pytest.approx(1.0, rel=1e-12)
    # the transposed set of the same cells keeps only those cells' energy
    t = build_lights(env, "fibonacci", 9)
    kept = t.selection.diagnostics(lum, env.partition.solid_angles)["energy_kept"]
    assert kept == pytest.approx(lum[t.selection.cells].sum() / lum.sum(), rel=1e-12)


def test_importance_with_voronoi_weights_puts_a_repeated_cell_once(env):
    ls = build_lights(env, "importance", 40, seed=0, weights="voronoi")
    cells = ls.selection.representative
    np.testing.assert_allclose(ls.total_power, env.power, rtol=POWER_RTOL)
    _, first = np.unique(cells, return_index=True)
    repeated = np.setdiff1d(np.arange(ls.count), first)
    assert repeated.size > 0  # the sun's cells are drawn more than once at L = 40 on 128 cells
    assert np.all(ls.power[repeated] == 0.0)


def test_box_methods_refuse_weights(env):
    with pytest.raises(DomegaError, match=r"--weights voronoi: median_cut is a box method, its lights already carry"):
        build_lights(env, "median_cut", 4, weights="voronoi")
    with pytest.raises(DomegaError, match=r"unknown --weights 'nearest'; use one of transpose, voronoi"):
        build_lights(env, "grid", 4, weights="nearest")


def test_voronoi_lights_json_round_trip(tmp_path, env):
    ls = build_lights(env, "stratified", 11, seed=1, weights="voronoi")
    data = json.loads(ls.save(tmp_path / "v.json").read_text())
    assert data["weights"] == "voronoi" and data["kind"] == "box"
    assert [light["cell"] for light in data["lights"]] == ls.selection.representative.tolist()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # its own map: no warning
        back = load_lights(tmp_path / "v.json", env)
    assert back.weights == "voronoi"
    np.testing.assert_array_equal(back.selection.labels, ls.selection.labels)
    brdf, pts = parse_brdf(BRDF), orthographic_sphere(6)
    for name in ("eq16-dirac", "eq18-box-point", "sec4-filter-solid-angle"):
        np.testing.assert_array_equal(estimate(name, env, brdf, pts, back).radiance,
                                      estimate(name, env, brdf, pts, ls).radiance)


@pytest.fixture
def map_file(tmp_path):
    return save_environment(tmp_path / "m.exr", sky_env(LatLong(32, 16)))


def test_lights_warns_when_a_set_carries_under_half_the_power(cli, tmp_path, map_file):
    r = cli("lights", map_file, "--method", "grid", "--count", 16, "-o", tmp_path / "g.json")
    assert r.code == 0, r.err
    warning = [line for line in r.err.splitlines() if line.startswith("domega: warning: ")]
    assert len(warning) == 1, r.err
    for phrase in ("16 grid lights carry", "of the map's power", "own cells' power", "Sec. 3.1",
                   "--weights voronoi", "median_cut"):
        assert phrase in warning[0], (phrase, warning[0])
    assert "(dirac, transpose weights)" in r.out
    for args in (("--method", "grid", "--weights", "voronoi"), ("--method", "median_cut"),
                 ("--method", "importance")):
        r = cli("lights", map_file, *args, "--count", 16, "-o", tmp_path / "v.json")
        assert r.code == 0 and r.err == "", (args, r.err)
    r = cli("lights", map_file, "--method", "fibonacci", "--weights", "voronoi", "--count", 16, "-o", tmp_path / "v.json")
    assert "(dirac, voronoi weights); power 1.000000000 of the map's" in r.out


def test_lights_weights_user_errors(cli, tmp_path, map_file):
    from test_lights_cli import assert_user_error

    out = tmp_path / "l.json"
    assert_user_error(cli("lights", map_file, "--method", "kmeans", "--count", 4, "--weights", "voronoi", "-o", out),
                      "--weights voronoi: kmeans is a box method")
    assert_user_error(cli("lights", map_file, "--method", "grid", "--count", 4, "--weights", "Voronoi", "-o", out),
                      "unknown --weights 'Voronoi'; use one of transpose, voronoi")
    assert not out.exists()


# ---- item 7: lights.json values ---------------------------------------------------------------------

def _file(tmp_path, data, name="bad.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


@pytest.fixture
def dirac_data(tmp_path, env):
    return json.loads(build_lights(env, "grid", 6).save(tmp_path / "d.json").read_text())


@pytest.fixture
def box_data(tmp_path, env):
    return json.loads(build_lights(env, "median_cut", 6).save(tmp_path / "b.json").read_text())


def _edit(data, fn):
    data = json.loads(json.dumps(data))
    fn(data)
    return data


def _set(where, value):
    def fn(d):
        *path, last = where
        for key in path:
            d = d[key]
        d[last] = value
    return fn


def _del(where):
    def fn(d):
        *path, last = where
        for key in path:
            d = d[key]
        del d[last]
    return fn


BAD_DIRAC = {
    "direction-x10": (lambda d: d["lights"][2].__setitem__("direction", [10 * v for v in d["lights"][2]["direction"]]),
                      ("light 2", '"direction"', "has length 10", "not 1", "unit")),
    "direction-zero": (_set(("lights", 0, "direction"), [0, 0, 0]), ("light 0", '"direction" is the zero vector')),
    "direction-nan": (_set(("lights", 1, "direction", 0), float("nan")), ('light 1: "direction"[0] must be finite',)),
    "direction-short": (_set(("lights", 1, "direction"), [1, 0]), ('light 1: "direction" must be a list of 3',)),
    "direction-string": (_set(("lights", 1, "direction"), "up"), ('"direction" must be a list of 3 numbers',)),
    "direction-bool": (_set(("lights", 1, "direction", 0), True), ('"direction"[0] must be a number, got true',)),
    "power-nan": (_set(("lights", 3, "power", 1), float("nan")), ('light 3: "power"[1] must be finite',)),
    "power-inf": (_set(("lights", 3, "power", 1), float("inf")), ("must be finite",)),
    "power-negative": (_set(("lights", 4, "power", 0), -1.0), ('light 4: "power"', "is negative", "--negative")),
    "power-huge-int": (_set(("lights", 4, "power", 0), 10 ** 400), ('"power"[0] is too large',)),
    "power-missing": (_del(("lights", 0, "power")), ('light 0 has no "power"',)),
    "cell-1e9": (_set(("lights", 0, "cell"), 10 ** 9), ('light 0: "cell" is 1000000000, out of range [0, 128)',)),
    "cell-minus-1": (_set(("lights", 5, "cell"), -1), ('light 5: "cell" is -1, out of range',)),
    "cell-float": (_set(("lights", 5, "cell"), 2.5), ('"cell" must be an integer',)),
    "solid-angle-negative": (_set(("lights", 0, "solid_angle"), -0.1), ('"solid_angle" must be >= 0',)),
    "sharpness-negative": (_set(("lights", 0, "sharpness"), -3), ('"sharpness" must be >= 0',)),
    "empty": (_set(("lights",), []), ('"lights" is empty',)),
    "lights-object": (_set(("lights",), {"a": 1}), ('"lights" must be a list',)),
    "no-lights": (_del(("lights",)), ('no "lights" list',)),
    "light-number": (_set(("lights", 0), 3), ("light 0 must be an object",)),
    "count-string": (_set(("count",), "6"), ('says count "6" but holds 6 lights',)),
    "kind-bogus": (_set(("kind",), "spot"), ('"kind" must be "dirac" or "box"',)),
    "method-number": (_set(("method",), 7), ('"method" must be a string',)),
    "env-power-nan": (_set(("env_power", 2), float("nan")), ('"env_power"[2] must be finite',)),
    "params-list": (_set(("params",), []), ('"params" must be an object',)),
    "weights-bogus": (_set(("weights",), "magic"), ('"weights" must be one of',)),
    "source-yaw-string": (_set(("source", "yaw"), "north"), ('"source.yaw" must be a number',)),
    "source-rotation-short": (_set(("source", "to_world"), [[1, 0, 0]]), ('"source.to_world" must be a 3x3',)),
}

BAD_BOX = {
    "power-negative-policy-not-keep": (_set(("lights", 0, "power", 2), -5.0),
                                    ('light 0: "power"', "is negative, but this file does not record a map loaded "
                                     "with --negative keep")),
    "labels-short": (_set(("labels_rle",), [0, 3, 1, 4]), ("region labels cover 7 cells, the map has 128",)),
    "labels-huge-run": (_set(("labels_rle",), [0, 10 ** 18]), ("region labels cover 1000000000000000000 cells",)),
    "labels-region-out-of-range": (_set(("labels_rle", 0), 6), ('"labels_rle"[0] (a region) is 6, out of range [0, 6)',)),
    "labels-odd": (_set(("labels_rle",), [0, 3, 1]), ('"labels_rle" must be a list of [region, length',)),
    "labels-zero-run": (_set(("labels_rle", 1), 0), ('(a run length) is 0, out of range',)),
    "representative-missing": (_del(("lights", 3, "representative_cell")), ('5 of 6 lights carry "representative_cell"',)),
    "representative-1e9": (_set(("lights", 3, "representative_cell"), 10 ** 9), ('"representative_cell" is 1000000000',)),
    "lobe-nan": (_set(("lights", 0, "lobes", 0, "sigma", 0), float("nan")), ("lobe 0: values must be finite",)),
    "lobe-string": (_set(("lights", 0, "lobes", 0, "power", 0), "a lot"), ('malformed "lobes"',)),
    "lobe-huge": (_set(("lights", 0, "lobes", 0, "direction"), [1e300, 1e300, 0]), ('"direction" is not a unit',)),
}


def _all_powers(value):
    def fn(d):
        for light in d["lights"]:
            light["power"] = [value] * 3
    return fn


BAD_DIRAC.update({
    # found by tests/test_fuzz_lights.py: NumPy overflow warnings before the error
    "direction-1e300": (_set(("lights", 0, "direction"), [1e300, 1e300, 0.0]), ('"direction"', "has length 1.41421356e+300")),
    "power-sum-overflows": (_all_powers(1e308), ("the lights' powers sum to [inf, inf, inf]: too large",)),
})


@pytest.mark.parametrize("case", BAD_DIRAC)
def test_bad_dirac_lights_json_is_an_error_naming_the_file(tmp_path, env, dirac_data, case):
    edit, phrases = BAD_DIRAC[case]
    path = _file(tmp_path, _edit(dirac_data, edit))
    with pytest.raises(DomegaError) as info, warnings.catch_warnings():
        warnings.simplefilter("error")  # no NumPy RuntimeWarning on the way to the error
        load_lights(path, env)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
    for phrase in phrases:
        assert phrase in msg, (phrase, msg)


@pytest.mark.parametrize("case", BAD_BOX)
def test_bad_box_lights_json_is_an_error_naming_the_file(tmp_path, env, box_data, case):
    edit, phrases = BAD_BOX[case]
    path = _file(tmp_path, _edit(box_data, edit))
    with pytest.raises(DomegaError) as info, warnings.catch_warnings():
        warnings.simplefilter("error")
        load_lights(path, env)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
    for phrase in phrases:
        assert phrase in msg, (phrase, msg)


def test_cell_out_of_range_is_caught_without_a_map_too(tmp_path, dirac_data):
    # the file records its map's cell count, so the range is known without loading the map
    path = _file(tmp_path, _edit(dirac_data, _set(("lights", 0, "cell"), 10 ** 9)))
    with pytest.raises(DomegaError, match=r'"cell" is 1000000000, out of range \[0, 128\)'):
        load_lights(path)
    path = _file(tmp_path, _edit(dirac_data, _set(("lights", 0, "cell"), -1)))
    with pytest.raises(DomegaError, match=r'"cell" is -1'):
        load_lights(path)


@pytest.mark.parametrize("content", (b"{not json", b"\xff\xfe\x00garbage", b"", b"[" * 100_000, b"null", b"[1, 2]",
                                     b'"lights"', b'{"lights": [{"direction": [1, 0, 0], "power": [1, 1, 1]}]} x'))
def test_malformed_json_is_an_error_naming_the_file(tmp_path, content):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(DomegaError, match="not a domega lights.json") as info:
        load_lights(path)
    assert str(info.value).startswith(f"{path}: ")


def test_a_folder_is_an_error(tmp_path):
    with pytest.raises(DomegaError, match=r"cannot read it"):
        load_lights(tmp_path)


def test_negative_power_is_legal_on_a_map_kept_signed(tmp_path):
    # A map loaded with --negative keep has negative R^Delta cells: its lights may carry negative power.
    img = sky(32, 16).image.copy()
    img[2:4, 5:9] = -0.5
    part = LatLong(32, 16)
    signed = EnvironmentMap.from_image(part, img, report={"negative_policy": "keep", "layout": "latlong"})
    cell = int(np.flatnonzero((signed.irradiance < 0).any(axis=1))[0])
    for method in ("grid", "median_cut"):
        ls = build_lights(signed, method, 8)
        data = ls.to_dict()
        data["lights"][0]["power"] = signed.irradiance[cell].tolist()  # as a light on that cell would carry
        if method == "median_cut":
            data["lights"][0].pop("lobes")
            for light in data["lights"]:
                light.pop("lobes", None)
        back = load_lights(_file(tmp_path, data, f"{method}.json"), signed)
        assert (back.power[0] < 0).all()
        data["source"]["negative"] = "clamp"
        with pytest.raises(DomegaError, match="is negative, but the map was loaded with --negative clamp"):
            load_lights(_file(tmp_path, data, f"{method}-clamped.json"), signed)


def _old_file(data):
    """The file as domega wrote it before it recorded its map and weights."""
    return _edit(data, lambda d: (d.pop("source"), d.pop("weights")))


def test_old_files_load_without_a_warning(tmp_path, env, dirac_data, box_data):
    for name, data in (("d.json", dirac_data), ("b.json", box_data)):
        path = _file(tmp_path, _old_file(data), name)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            other = replace(env, radiance=env.radiance * 2)
            ls = load_lights(path, other)
        assert ls.source is None and ls.weights is None
    # an old box file from a signed map: negative power cannot be judged, so it is accepted
    old = _old_file(box_data)
    old["lights"][0]["power"][0] = -1.0
    for light in old["lights"]:
        light.pop("lobes")
    assert load_lights(_file(tmp_path, old, "old-signed.json"), env).power[0, 0] == -1.0


def test_lights_json_records_its_map(env):
    data = build_lights(env.rotated(rotation_yaw(30)), "grid", 4).to_dict()
    src = data["source"]
    assert src["partition"] == "latlong:16x8" and src["cells"] == 128
    assert src["yaw"] == pytest.approx(30.0, abs=1e-12)
    assert len(src["radiance_blake2b"]) == 32 and src["radiance_blake2b"] == env.radiance_hash


def _warnings_of(path, env) -> list[str]:
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        load_lights(path, env)
    assert all(issubclass(w.category, DomegaWarning) for w in seen), seen
    return [str(w.message) for w in seen]


def test_a_different_map_is_a_warning_naming_what_differs(tmp_path, env):
    env = replace(env, report={"layout": "latlong", "negative_policy": "absorb"})
    path = build_lights(env, "median_cut", 6).save(tmp_path / "l.json")
    assert _warnings_of(path, env) == []
    cases = {
        "yaw": (env.rotated(rotation_yaw(90)), ("yaw 0 deg (this map: 90 deg)",)),
        "radiance": (replace(env, radiance=env.radiance * 1.5), ("radiance (content hash)",)),
        "layout": (replace(env, radiance=env.radiance[::-1], report={**env.report, "layout": "cross-v"}),
                   ("layout latlong (this map: cross-v)", "radiance (content hash)")),
        "negative": (replace(env, radiance=env.radiance - 0.01, report={**env.report, "negative_policy": "keep"}),
                     ("--negative policy absorb (this map: keep)", "radiance (content hash)")),
    }
    for case, (other, phrases) in cases.items():
        msgs = _warnings_of(path, other)
        assert len(msgs) == 1, (case, msgs)
        assert msgs[0].startswith(f"{path}: built on another map") and "rebuild" in msgs[0], msgs[0]
        for phrase in phrases:
            assert phrase in msgs[0], (case, phrase, msgs[0])
    # the same cells read another way (a layout or policy that changes nothing) hold the same lighting
    for same in (replace(env, report={**env.report, "layout": "cross-v"}),
                 replace(env, report={**env.report, "negative_policy": "keep"})):
        assert _warnings_of(path, same) == []
    # a different size stays an error
    with pytest.raises(DomegaError, match="was built on latlong:16x8, the map is latlong:32x16"):
        load_lights(path, sky_env(LatLong(32, 16)))


def test_render_warns_for_lights_of_another_yaw(cli, tmp_path, map_file):
    lights = tmp_path / "l.json"
    assert cli("lights", map_file, "--method", "median_cut", "--count", 8, "-o", lights).code == 0
    render = ("render", map_file, "--brdf", "lambert:albedo=0.5", "--res", 8, "--lights", lights)
    r = cli(*render, "-o", tmp_path / "a.exr")
    assert r.code == 0 and r.err == "", r.err
    r = cli(*render, "--yaw", 45, "-o", tmp_path / "b.exr")
    assert r.code == 0, r.err
    assert r.err.startswith("domega: warning: ") and "yaw 0 deg (this map: 45 deg)" in r.err, r.err


def test_render_refuses_a_scaled_direction_in_one_line(cli, tmp_path, map_file):
    from test_lights_cli import assert_user_error

    lights = tmp_path / "l.json"
    assert cli("lights", map_file, "--method", "grid", "--count", 8, "--weights", "voronoi", "-o", lights).code == 0
    data = json.loads(lights.read_text())
    data["lights"][0]["direction"] = [10 * v for v in data["lights"][0]["direction"]]
    lights.write_text(json.dumps(data))
    out = tmp_path / "o.exr"
    r = cli("render", map_file, "--brdf", "lambert:albedo=0.5", "--res", 8, "--lights", lights, "-o", out)
    assert_user_error(r, str(lights), "light 0", "direction", "length 10")
    assert not out.exists()


def test_api_takes_weights_and_render_warns_for_a_set_of_another_map(env):
    import domega

    ls = domega.build_lights(env, "fibonacci", 8, weights="voronoi")
    assert ls.weights == "voronoi" and ls.power_fraction == pytest.approx(1.0, rel=POWER_RTOL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        domega.render(env, "lambert:albedo=0.5", res=4, lights=ls)
    with pytest.warns(DomegaWarning, match=r"the light set: built on another map .*yaw 0 deg \(this map: 10 deg\)"):
        domega.render(env.rotated(rotation_yaw(10)), "lambert:albedo=0.5", res=4, lights=ls)
