"""Inputs that were accepted but wrong (issue 12, items 4 and 7): each is now an error or a named warning.

* Counts: every count a user gives has an upper limit (:mod:`domega.limits`), refused at once,
  before any map is read, by a message naming the flag, the limit and what the value would need;
  a BRDF sum has at most 64 lobes. The limits refuse nothing the tests, docs or benchmarks use.
* BRDF values: each lobe's class checks its ranges (albedo >= 0, warned above 1; f0 in [0, 1];
  eta > 0, k >= 0); a key given twice and a NaN/inf value are errors.
* Float flags (--yaw, --exposure) must be finite, and the error names the flag.
* An LDR image (PNG/JPEG) given as ENV is read, with a warning that says what it is and what to use.
* A map without power: every command warns; ``lights`` writes zero-power lights (``importance``
  refuses) and prints power 0, not nan; ``compare`` refuses it (its relative errors would be 0 / 0).
* ``info --negative clamp`` on an all-negative map prints no ``inf%`` and writes valid JSON.
* ``compare`` takes every map flag of ``render`` (--layout, --negative, --nonfinite, --yaw),
  passes them to every load, and records them in results.json's spec.

CLI errors are one line, exit 2, no traceback, and nothing is written.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from domega import limits
from domega.brdf import BRDF, parse_brdf
from domega.brdf.ggx import GGX
from domega.brdf.lambert import Lambert
from domega.brdf.phong import Phong
from domega.environment.io import _write, load_environment, write_exr
from domega.errors import DomegaError, DomegaWarning


def assert_one_line_error(result, *phrases):
    assert result.code == 2, (result.code, result.out, result.err)
    assert "Traceback" not in result.err
    lines = [ln for ln in result.err.strip().splitlines() if not ln.startswith("domega: warning: ")]
    assert len(lines) == 1, result.err
    assert lines[0].startswith("domega: error: "), lines[0]
    for phrase in phrases:
        assert phrase in lines[0], lines[0]


def warning_lines(result) -> list[str]:
    return [ln for ln in result.err.splitlines() if ln.startswith("domega: warning: ")]


@pytest.fixture
def sky(tmp_path) -> Path:
    """A 16 x 8 lat-long EXR with some structure and positive power."""
    y, x = np.mgrid[0:8, 0:16]
    img = np.stack([1.0 + np.sin(x / 3.0), 1.0 + np.cos(y / 2.0), np.full(x.shape, 0.5)], -1)
    return write_exr(tmp_path / "sky.exr", img)


@pytest.fixture
def zero_map(tmp_path) -> Path:
    return write_exr(tmp_path / "zero.exr", np.zeros((8, 16, 3)))


@pytest.fixture
def negative_map(tmp_path) -> Path:
    return write_exr(tmp_path / "negative.exr", -np.ones((8, 16, 3)))


def files_in(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


# ---- item 4: bounds on counts and lobes -------------------------------------------------------

def test_a_sum_of_65_lobes_is_refused_at_once_64_is_accepted():
    spec64 = "+".join(["lambert:albedo=0.01"] * 64)
    assert len(parse_brdf(spec64).lobes) == 64  # parsed, never compiled here
    with pytest.raises(DomegaError, match=r"65 lobes is above the limit of 64 lobes.*GiB|65 lobes is above the limit of 64 lobes.*MiB"):
        parse_brdf(spec64 + "+lambert:albedo=0.01")
    # The limit comes before any lobe is parsed: a long garbage sum gets the lobe error, not 2000 parse errors.
    with pytest.raises(DomegaError, match="2000 lobes is above the limit of 64"):
        parse_brdf("+".join(["nosuchlobe:x=1"] * 2000))


def test_the_brdf_class_itself_is_bounded():
    with pytest.raises(DomegaError, match="65 lobes is above the limit of 64"):
        BRDF((Lambert(),) * 65)
    with pytest.raises(DomegaError, match="65 lobes"):
        BRDF((Lambert(),) * 40) + BRDF((Lambert(),) * 25)
    with pytest.raises(DomegaError, match="sum of Lobe objects"):
        BRDF(("lambert:albedo=0.5",))


def test_render_refuses_too_many_lobes_before_loading(cli, tmp_path):
    out = tmp_path / "out.exr"
    spec = "+".join(["lambert:albedo=0.01"] * 100)
    r = cli("render", tmp_path / "no-such-map.exr", "--brdf", spec, "-o", out)
    assert_one_line_error(r, "100 lobes", "limit of 64")
    assert "no-such-map" not in r.err and not out.exists()


@pytest.mark.parametrize("args, phrases", [
    (("--res", "9000"), ("--res 9000", "limit of 8192", "GiB", "pairs")),
    (("--subdivisions", "65"), ("--subdivisions 65", "limit of 64", "nodes", "GiB")),
    (("--estimator", "mis-balance", "--count", str(2 ** 21)), (f"--count {2 ** 21}", f"limit of {2 ** 20}", "BRDF evaluations")),
    # brdf-aggregate takes --samples (mis-* refuse it: their --count is the samples per point)
    (("--estimator", "brdf-aggregate", "--samples", "70000"), ("--samples 70000", "limit of 65536", "BRDF evaluations")),
], ids=["res", "subdivisions", "count", "samples"])
def test_render_counts_above_their_limit_fail_before_loading(cli, tmp_path, args, phrases):
    out = tmp_path / "out.exr"
    r = cli("render", tmp_path / "no-such-map.exr", "--brdf", "lambert:albedo=0.5", "-o", out, *args)
    assert_one_line_error(r, *phrases)
    assert "no-such-map" not in r.err and not out.exists()


def test_lights_count_above_the_limit_fails_before_loading(cli, tmp_path):
    out = tmp_path / "lights.json"
    r = cli("lights", tmp_path / "no-such-map.exr", "--method", "grid", "--count", str(2 ** 28), "-o", out)
    assert_one_line_error(r, f"--count {2 ** 28}", f"limit of {2 ** 27}", "GiB")
    assert "no-such-map" not in r.err and not out.exists()


def test_demo_res_above_the_limit_makes_no_folder(cli, tmp_path):
    out = tmp_path / "demo"
    r = cli("demo", "--res", "10000", "-o", out)
    assert_one_line_error(r, "--res 10000", "limit of 8192")
    assert not out.exists()


@pytest.mark.parametrize("args, phrases", [
    (("--res", "5000"), ("--res 5000", "limit of 4096")),
    (("--counts", f"4,{2 ** 21}"), (f"--counts {2 ** 21}", f"limit of {2 ** 20}")),
    (("--samples", "100000"), ("--samples 100000", "limit of 65536")),
], ids=["res", "counts", "samples"])
def test_compare_counts_above_their_limit_fail_before_work(cli, sky, tmp_path, args, phrases):
    out = tmp_path / "out"
    r = cli("compare", sky, "--brdf", "lambert:albedo=0.5", "--scheduler", "sync", "-o", out, *args)
    assert_one_line_error(r, *phrases)
    assert not out.exists()


def test_the_api_is_bounded_too(sky):
    import domega

    env = domega.load_environment(sky)
    with pytest.raises(DomegaError, match="--res 9000 is above the limit of 8192"):
        domega.render(env, "lambert:albedo=0.5", res=9000)
    with pytest.raises(DomegaError, match="--count .* is above the limit"):
        domega.render(env, "lambert:albedo=0.5", res=8, estimator="mis-balance", count=2 ** 21)
    with pytest.raises(DomegaError, match="--samples 70000 is above the limit"):
        domega.render(env, "lambert:albedo=0.5", res=8, estimator="brdf-aggregate", samples=70000)
    with pytest.raises(DomegaError, match="--subdivisions 100 is above the limit of 64"):
        domega.render(env, "lambert:albedo=0.5", res=8, subdivisions=100)
    with pytest.raises(DomegaError, match="--count .* is above the limit of 134217728"):
        domega.build_lights(env, "grid", 2 ** 28)
    from domega.shading import shading_points

    with pytest.raises(DomegaError, match="--count .* is above the limit"):
        domega.estimate("mis-balance", env, "lambert:albedo=0.5", shading_points("ortho", 4), count=2 ** 21)
    with pytest.raises(DomegaError, match="--res 5000 is above the limit of 4096"):
        domega.compare([sky], ["lambert:albedo=0.5"], sky.parent / "c", res=5000)
    assert not (sky.parent / "c").exists()
    # The quadrature itself checks, with the map's own cell count in the estimate.
    from domega.environment import quadrature

    with pytest.raises(DomegaError, match=r"nodes for a 128-cell map"):
        quadrature(env, "box", 65)


def test_mips_has_a_bound_ready():
    assert limits.check_mips(limits.MAX_MIPS) == limits.MAX_MIPS
    with pytest.raises(DomegaError, match="--mips must be between 1 and 16"):
        limits.check_mips(17)


def test_the_limits_refuse_nothing_the_tests_docs_and_benchmarks_use():
    # The largest values used (grep of tests/, docs/, README.md, bench/, docs/RESULTS.md): render
    # --res 8192 (the old bound), compare --res 4096, light counts up to 131072 (RESULTS' K) and 4096
    # (tests), estimator counts up to 1024, --samples up to 1024, --subdivisions up to 3.
    assert limits.check_res(8192) == 8192
    assert limits.check_res(4096, limit=limits.MAX_COMPARE_RES) == 4096
    assert limits.check_lights(131072) == 131072
    assert limits.check_count(131072) == 131072 and limits.check_count(1024) == 1024
    assert limits.check_samples(1024) == 1024
    assert limits.check_subdivisions(3) == 3
    limits.check_lobes(3)


# ---- item 7: BRDF values ---------------------------------------------------------------------

@pytest.mark.parametrize("spec, phrase", [
    ("lambert:albedo=-1", "lambert albedo must be >= 0, got -1"),
    ("lambert:albedo=0.5/0.5/-0.1", "lambert albedo must be >= 0"),
    ("ggx:alpha=0.2,f0=2", "ggx f0 must be in [0, 1], got 2"),
    ("ggx:alpha=0.2,f0=-0.1", "ggx f0 must be in [0, 1]"),
    ("ggx:alpha=0.2,eta=-1", "ggx eta must be > 0, got -1"),
    ("ggx:alpha=0.2,eta=0,k=1", "ggx eta must be > 0"),
    ("ggx:alpha=0.2,eta=1.5,k=-1", "ggx k must be >= 0"),
    ("ggx:alpha=0.2,ks=-1", "ggx ks must be >= 0"),
    ("phong:exponent=10,ks=-0.5", "phong ks must be >= 0"),
    ("ggx:alpha=0.1,alpha=0.2", "ggx has alpha twice"),
    ("lambert:albedo=0.5,albedo=0.5", "lambert has albedo twice"),
    ("ggx:alpha=nan", "alpha='nan'"),
    ("ggx:alpha=0.2,f0=inf", "f0='inf'"),
    ("lambert:albedo=1e999", "not a finite number"),
    ("lambert:albedo=0.5/nan/0.5", "not a finite number"),
    ("phong:exponent=-inf", "not a finite number"),
    ("phong:exponent=1/2/3", "phong exponent takes one number"),
    ("ggx:alpha=0.1/0.2/0.3", "ggx alpha takes one number"),
])
def test_bad_brdf_values_are_errors(spec, phrase):
    with pytest.raises(DomegaError) as e:
        parse_brdf(spec)
    assert phrase in str(e.value)


@pytest.mark.parametrize("spec, phrase", [
    ("lambert:albedo=2", "lambert albedo = 2 is above 1"),
    ("lambert:albedo=0.5/1.2/0.5", "lambert albedo = 0.5/1.2/0.5 is above 1"),
    ("ggx:alpha=0.3,ks=1.5", "ggx ks = 1.5 is above 1"),
    ("phong:exponent=8,ks=3", "phong ks = 3 is above 1"),
])
def test_reflectance_above_one_is_a_named_warning(spec, phrase):
    with pytest.warns(DomegaWarning, match="energy") as rec:
        brdf = parse_brdf(spec)
    assert any(phrase in str(w.message) for w in rec), [str(w.message) for w in rec]
    assert brdf.spec  # legal: the BRDF is made


def test_the_ranges_live_in_the_lobe_classes():
    with pytest.raises(DomegaError, match="lambert albedo must be >= 0"):
        Lambert(albedo=-1.0)
    with pytest.raises(DomegaError, match="ggx f0 must be in"):
        GGX(alpha=0.2, fresnel="schlick", f0=2.0)
    with pytest.raises(DomegaError, match="ggx eta must be > 0"):
        GGX(alpha=0.2, fresnel="conductor", eta=-1.0, k=1.0)
    with pytest.raises(DomegaError, match="phong exponent must be finite"):
        Phong(exponent=float("inf"))
    with pytest.raises(DomegaError, match="ggx alpha must be finite"):
        GGX(alpha=float("nan"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Lambert(albedo=1.0), GGX(alpha=0.2, fresnel="schlick", f0=1.0), GGX(alpha=0.2, fresnel="conductor", k=0.0)


def test_render_with_a_bad_brdf_value_writes_nothing(cli, sky, tmp_path):
    out = tmp_path / "out.exr"
    r = cli("render", sky, "--brdf", "ggx:alpha=0.2,f0=2", "--res", "8", "-o", out)
    assert_one_line_error(r, "f0", "[0, 1]")
    assert not out.exists()


def test_render_with_albedo_two_warns_and_renders(cli, sky, tmp_path):
    out = tmp_path / "out.exr"
    r = cli("render", sky, "--brdf", "lambert:albedo=2", "--res", "8", "-o", out)
    assert r.code == 0, r.err
    assert any("albedo = 2 is above 1" in ln for ln in warning_lines(r)), r.err
    assert out.exists()


# ---- item 7: float flags ---------------------------------------------------------------------

@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_exposure_must_be_finite(cli, sky, tmp_path, value):
    out, png = tmp_path / "out.exr", tmp_path / "out.png"
    r = cli("render", sky, "--brdf", "lambert:albedo=0.5", "--res", "8", "-o", out, "--png", png, f"--exposure={value}")
    assert_one_line_error(r, "--exposure", value)
    assert not out.exists() and not png.exists()


def test_exposure_beyond_64_stops_is_refused(cli, sky, tmp_path):
    r = cli("render", sky, "--brdf", "lambert:albedo=0.5", "--res", "8", "-o", tmp_path / "o.exr",
            "--png", tmp_path / "o.png", "--exposure", "10000")
    assert_one_line_error(r, "--exposure", "-64 and 64")


@pytest.mark.parametrize("command", ["info", "render", "lights", "compare"])
@pytest.mark.parametrize("value", ["nan", "inf"])
def test_yaw_must_be_finite_and_the_error_names_it(cli, sky, tmp_path, command, value):
    out = tmp_path / "out"
    extra = {"info": (), "render": ("--brdf", "lambert:albedo=0.5", "--res", "8", "-o", f"{out}.exr"),
             "lights": ("--method", "grid", "--count", "4", "-o", f"{out}.json"),
             "compare": ("--brdf", "lambert:albedo=0.5", "--counts", "4", "--scheduler", "sync", "-o", out)}[command]
    r = cli(command, sky, f"--yaw={value}", *extra)
    assert_one_line_error(r, "--yaw", value)
    assert "proper rotation" not in r.err
    assert files_in(tmp_path) == {"sky.exr"}


def test_load_environment_names_yaw():
    with pytest.raises(DomegaError, match="--yaw must be a finite number of degrees, got nan"):
        load_environment("no-such.exr", yaw=float("nan"))


# ---- item 7: LDR maps ------------------------------------------------------------------------

@pytest.mark.parametrize("name, fmt, bits", [("env.png", oiio.UINT8, 8), ("env.jpg", oiio.UINT8, 8),
                                             ("env16.png", oiio.UINT16, 16)])
def test_an_ldr_map_is_read_with_a_named_warning(cli, tmp_path, name, fmt, bits):
    path = tmp_path / name
    y, x = np.mgrid[0:8, 0:16]
    scale = 255 if bits == 8 else 65535
    _write(str(path), (np.stack([x, y, x + y], -1) * scale // 30).astype(np.uint8 if bits == 8 else np.uint16), fmt, {})
    r = cli("info", path)
    assert r.code == 0, r.err
    (line,) = [ln for ln in warning_lines(r) if "LDR" in ln]
    for phrase in (str(path), f"{bits}-bit", "display-referred", "linear radiance", ".exr"):
        assert phrase in line, line
    with pytest.warns(DomegaWarning, match="LDR"):
        load_environment(path)


def test_an_hdr_map_gets_no_ldr_warning(sky):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_environment(sky)


# ---- item 7: a map without power --------------------------------------------------------------

def test_info_on_an_all_zero_map_warns_and_prints_no_nan(cli, zero_map):
    r = cli("info", zero_map)
    assert r.code == 0, r.err
    assert any("0 in every pixel" in ln and str(zero_map) in ln for ln in warning_lines(r)), r.err
    assert "nan" not in r.out.lower() and "RuntimeWarning" not in r.err
    r = cli("info", zero_map, "--json")
    assert json.loads(r.out)["power"] == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("method", ["grid", "median_cut", "kmeans"])
def test_lights_on_an_all_zero_map_are_zero_power_lights_without_nan(cli, zero_map, tmp_path, method):
    # Zero-power lights, as tests/test_selection.py asks of the API: they render what the map does
    # (black); the load's warning says the map has none, and the power line says 0, not nan.
    out = tmp_path / "lights.json"
    r = cli("lights", zero_map, "--method", method, "--count", "4", "-o", out)
    assert r.code == 0, r.err
    assert any("0 in every pixel" in ln and str(zero_map) in ln for ln in warning_lines(r)), r.err
    assert "nan" not in (r.out + r.err).lower() and "RuntimeWarning" not in r.err
    assert "power 0 (the map has none)" in r.out
    data = json.loads(out.read_text(), parse_constant=lambda name: pytest.fail(f"not JSON: {name}"))
    assert "NaN" not in out.read_text() and data


def test_importance_lights_on_an_all_zero_map_are_an_error(cli, zero_map, tmp_path):
    out = tmp_path / "lights.json"
    r = cli("lights", zero_map, "--method", "importance", "--count", "4", "-o", out)
    assert_one_line_error(r, "positive power")
    assert not out.exists()


def test_render_under_an_all_zero_map_is_black_with_a_warning(cli, zero_map, tmp_path):
    from domega.environment.io import read_image

    out = tmp_path / "out.exr"
    r = cli("render", zero_map, "--brdf", "lambert:albedo=0.5", "--res", "8", "-o", out)
    assert r.code == 0, r.err
    assert any("0 in every pixel" in ln for ln in warning_lines(r)), r.err
    assert "RuntimeWarning" not in r.err
    assert not np.any(read_image(out))


def test_compare_refuses_an_all_zero_map(cli, zero_map, tmp_path):
    out = tmp_path / "out"
    r = cli("compare", zero_map, "--brdf", "lambert:albedo=0.5", "--counts", "4", "--scheduler", "sync", "-o", out)
    assert_one_line_error(r, str(zero_map), "relative errors")
    assert not out.exists()


# ---- item 7: info on an all-negative map -----------------------------------------------------

@pytest.mark.parametrize("policy", ["clamp", "keep"])
def test_info_on_an_all_negative_map_prints_no_inf(cli, negative_map, policy):
    r = cli("info", negative_map, "--negative", policy)
    assert r.code == 0, r.err
    assert "inf%" not in r.out + r.err and "Infinity" not in r.out, r.out + r.err
    assert "signed total is not positive" in r.out
    r = cli("info", negative_map, "--negative", policy, "--json")

    def strict(name):
        raise AssertionError(f"not JSON: {name}")

    d = json.loads(r.out, parse_constant=strict)
    assert d["negative_power_fraction"] is None and d["negative_pixels"] == 128


# ---- item 7: compare takes every map flag of render -------------------------------------------

def test_compare_has_every_map_flag_of_render():
    from domega.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices

    def flags(name):
        return {o for a in sub[name]._actions for o in a.option_strings}

    map_flags = {"--layout", "--negative", "--nonfinite", "--yaw"}
    assert map_flags <= flags("render")
    assert map_flags <= flags("compare")


def _compare(cli, env, out, *extra):
    return cli("compare", env, "--brdf", "lambert:albedo=0.5", "--counts", "4", "--res", "8", "--methods", "grid",
               "--estimators", "eq16-dirac", "--scheduler", "sync", "--quiet", "-o", out, *extra)


def test_compare_nonfinite_zero_is_what_its_error_suggests(cli, tmp_path):
    img = np.ones((8, 16, 3))
    img[3, 5] = np.nan
    env = write_exr(tmp_path / "nan.exr", img)
    r = _compare(cli, env, tmp_path / "a")
    assert_one_line_error(r, "--nonfinite zero")
    r = _compare(cli, env, tmp_path / "b", "--nonfinite", "zero")
    assert r.code == 0, r.err
    spec = json.loads((tmp_path / "b" / "results.json").read_text())["spec"]
    assert spec["nonfinite"] == "zero"


def test_compare_layout_yaw_and_negative_reach_the_loads_and_results(cli, sky, tmp_path):
    r = _compare(cli, sky, tmp_path / "a", "--layout", "cross-h")
    assert_one_line_error(r, "--layout cross-h")
    rows = {}
    for yaw in ("0", "90"):
        out = tmp_path / f"yaw{yaw}"
        r = _compare(cli, sky, out, "--yaw", yaw, "--layout", "latlong", "--negative", "clamp")
        assert r.code == 0, r.err
        data = json.loads((out / "results.json").read_text())
        assert (data["spec"]["yaw"], data["spec"]["layout"], data["spec"]["negative"]) == (float(yaw), "latlong", "clamp")
        rows[yaw] = data["rows"][0]
    # The reference was computed on the turned map (the cache is keyed by the map's frame).
    assert rows["0"]["rel_l2"] != rows["90"]["rel_l2"]


def test_the_api_compare_takes_the_map_flags(sky, tmp_path):
    import domega

    domega.compare([sky], ["lambert:albedo=0.5"], tmp_path / "c", methods=["grid"], estimators=["eq16-dirac"],
                   counts=[4], res=8, layout="latlong", nonfinite="zero", yaw=30.0)
    spec = json.loads((tmp_path / "c" / "results.json").read_text())["spec"]
    assert (spec["layout"], spec["nonfinite"], spec["yaw"]) == ("latlong", "zero", 30.0)
