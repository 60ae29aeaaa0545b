"""Every estimator runs on the reading of the map it is given (issue 12, item 2).

A reading (``--model box|bilinear``, ``--subdivisions``) is a box map of its own points
(:func:`domega.environment.read`); each estimator is checked against the reference OF THAT
READING, on a small procedural sky with a sun (where the box and bilinear readings differ by
about 15% at GGX alpha 0.1):

* exact (EXACT_RTOL) where the estimator is exact for a box map: the light-set forms with every
  point of the reading its own light (a set built on the reading, L = M), the cut at tol = 0,
  Eq. 7 itself; Eq. 3 equals its definition on the reading's points;
* otherwise its error against the given reading's reference falls as the count grows, and at the
  largest count is below its error against the other reading's reference.

A light set built on the map's cells (what ``domega lights`` writes) is read through the reading
by its cells (:mod:`domega.selection.reading`): its powers are the reading's, cell by cell.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.api import build_lights, estimate, render, resolve_estimator
from domega.brdf import parse_brdf
from domega.environment import quadrature, read
from domega.environment.procedural import sky
from domega.errors import DomegaError
from domega.estimator.cut import cut
from domega.estimator.reference import evaluate_brdf, reference
from domega.estimator.registry import NEEDS_BOX, NEEDS_LIGHTS, READING, REGISTRY
from domega.shading import orthographic_sphere

#: the same sum in another order (tiles, groups), against the largest pixel
EXACT_RTOL = 1e-10
#: the readings every estimator is run on: (model, subdivisions)
READINGS = [("box", None), ("bilinear", 2)]
OTHER = {"box": ("bilinear", 2), "bilinear": ("box", None)}
BRDF = "ggx:alpha=0.1"
ENV = sky(32, 16)  # 512 cells; its bilinear reading has 64 x 30 = 1920 points
POINTS = orthographic_sphere(8)


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2) / np.mean(b ** 2)))


_REFS: dict = {}


def ref(model, subdivisions) -> np.ndarray:
    key = (model, subdivisions)
    if key not in _REFS:
        _REFS[key] = reference(quadrature(ENV, model, subdivisions), parse_brdf(BRDF), POINTS).radiance
    return _REFS[key]


def seeded(name: str, seed: int) -> int | None:
    """``seed`` for an estimator that draws from it, None (not given) for a deterministic one, which
    refuses a seed (it would ignore it)."""
    from domega.estimator.registry import REGISTRY

    return seed if REGISTRY[name].seeded else None


def run(name, model, subdivisions, lights=None, **kw):
    if "seed" in kw:
        kw["seed"] = seeded(name, kw["seed"])
    est = estimate(name, ENV, BRDF, POINTS, lights, model=model, subdivisions=subdivisions, **kw)
    assert est.model == model, f"{name} says model {est.model}, was given {model}"
    return est.radiance


def assert_exact(actual, expected):
    assert np.abs(actual - expected).max() <= EXACT_RTOL * np.abs(expected).max()


def assert_converges(errors_own: list[float], error_other: float, what: str):
    """Errors fall with the count; at the largest, closer to the own reading than to the other."""
    assert all(b < a for a, b in zip(errors_own, errors_own[1:])), f"{what}: errors {errors_own} do not fall"
    assert errors_own[-1] < error_other, f"{what}: {errors_own[-1]:.3g} against its reading, {error_other:.3g} the other"


def test_the_readings_differ_on_this_map():
    assert rel(ref("box", None), ref("bilinear", 2)) > 0.05


def test_every_entry_honours_the_reading():
    assert all(READING <= e.honours for e in REGISTRY.values())


@pytest.mark.parametrize("model, subdivisions", READINGS + [("box", 2), ("bilinear", 4)])
def test_the_reading_is_a_box_map_of_its_points(model, subdivisions):
    r = read(ENV, model, subdivisions)
    q = quadrature(ENV, model, subdivisions)
    assert np.abs(r.map.directions - q.directions).max() < 1e-14
    assert np.abs(r.map.irradiance - q.irradiance).max() <= 1e-14 * np.abs(q.irradiance).max()
    # each point lies in its cell, every cell holds a point, and the cells' sums are the reading's power
    assert np.array_equal(ENV.partition.locate(r.map.partition.directions), r.cells)
    assert np.bincount(r.cells, minlength=ENV.partition.size).min() >= 1
    assert np.allclose(r.cell_irradiance.sum(axis=0), q.power, rtol=1e-12)


# ---- the estimators without a light set ----------------------------------------------------------

@pytest.mark.parametrize("model, subdivisions", READINGS + [("box", 2)])
def test_eq7_is_the_reference_of_its_reading(model, subdivisions):
    assert_exact(run("eq7-weighted", model, subdivisions), ref(model, subdivisions))


@pytest.mark.parametrize("model, subdivisions", READINGS)
def test_eq3_sums_the_readings_points_with_weight_4pi_over_m(model, subdivisions):
    r = read(ENV, model, subdivisions)
    m = r.map.partition.size
    f = evaluate_brdf(parse_brdf(BRDF), POINTS.view[:, None, :], r.map.directions[None], POINTS.normals[:, None, :])
    want = np.einsum("pkc,kc->pc", f, r.map.radiance) * (4.0 * np.pi / m)  # seed Eq. 3 over the reading's points
    assert_exact(run("eq3-unweighted", model, subdivisions), want)


@pytest.mark.parametrize("model, subdivisions", READINGS + [("box", 2)])
def test_the_cut_at_tol_zero_is_the_reference_of_its_reading(model, subdivisions):
    est = cut(read(ENV, model, subdivisions).quadrature, parse_brdf(BRDF), POINTS, tol=0.0)
    assert est.model == model
    assert_exact(est.radiance, ref(model, subdivisions))


def integral(model, subdivisions, brdf=BRDF) -> np.ndarray:
    """The integral of the reading's map (each of its points a cell of constant radiance), to
    which Monte Carlo converges; Eq. 7 is its midpoint rule (EXACT for neither on this coarse map)."""
    key = ("integral", model, subdivisions, brdf)
    if key not in _REFS:
        fine = quadrature(read(ENV, model, subdivisions).map, "box", 8)
        _REFS[key] = reference(fine, parse_brdf(brdf), POINTS).radiance
    return _REFS[key]


def target(kind, model, subdivisions, brdf):
    if kind == "integral":
        return integral(model, subdivisions, brdf)
    return reference(quadrature(ENV, model, subdivisions), parse_brdf(brdf), POINTS).radiance


#: (estimator names, counts, BRDF, what they converge to): the count grows, the error falls. The
#: BRDF aggregation uses a rougher lobe: its BRDF regions for GGX alpha 0.1 take half a minute.
CONVERGING = [
    (("cut",), (4, 64, 1024), BRDF, "reference"),
    (("brdf-aggregate-exact", "brdf-aggregate"), (4, 16, 64), "ggx:alpha=0.3", "reference"),
    (tuple(n for n, e in REGISTRY.items() if e.family == "monte-carlo"), (16, 4096), BRDF, "integral"),
]


@pytest.mark.parametrize("names, counts, brdf, kind", CONVERGING, ids=lambda x: x[0] if isinstance(x, tuple) else None)
@pytest.mark.parametrize("model, subdivisions", READINGS)
def test_estimators_without_lights_converge_to_their_readings_reference(names, counts, brdf, kind, model,
                                                                        subdivisions):
    own, other = target(kind, model, subdivisions, brdf), target(kind, *OTHER[model], brdf)
    for name in names:
        runs = [estimate(name, ENV, brdf, POINTS, model=model, subdivisions=subdivisions, count=c,
                         seed=seeded(name, 1)) for c in counts]
        assert all(r.model == model for r in runs)
        assert_converges([rel(r.radiance, own) for r in runs], rel(runs[-1].radiance, other), f"{name} under {model}")


# ---- the estimators of a light set ---------------------------------------------------------------

def _sets(model, subdivisions, count):
    """A box set (median cut) and a Dirac set (grid) of ``count`` lights built on the reading."""
    return {"box": build_lights(ENV, "median_cut", count, model=model, subdivisions=subdivisions),
            "dirac": build_lights(ENV, "grid", count, model=model, subdivisions=subdivisions)}


@pytest.mark.parametrize("model, subdivisions", READINGS)
def test_light_set_estimators_are_exact_with_every_point_of_the_reading_a_light(model, subdivisions):
    m = read(ENV, model, subdivisions).map.partition.size
    sets = _sets(model, subdivisions, m)
    want = ref(model, subdivisions)
    for name in NEEDS_LIGHTS:
        for kind, ls in sets.items():
            if kind == "dirac" and name in NEEDS_BOX:
                continue
            assert ls.model == model
            assert_exact(run(name, model, subdivisions, ls), want)


@pytest.mark.parametrize("model, subdivisions", READINGS)
def test_light_set_estimators_converge_to_their_readings_reference(model, subdivisions):
    m = read(ENV, model, subdivisions).map.partition.size
    counts = (16, 256, m)
    own, other = ref(model, subdivisions), ref(*OTHER[model])
    sets = {c: _sets(model, subdivisions, c)["box"] for c in counts}
    for name in NEEDS_LIGHTS:
        runs = [run(name, model, subdivisions, sets[c], samples=4, seed=2) for c in counts]
        assert_converges([rel(x, own) for x in runs], rel(runs[-1], other), f"{name} under {model}")


# ---- a light set built on the map's cells, read through another reading --------------------------

@pytest.mark.parametrize("method", ("median_cut", "grid", "importance"))
def test_a_set_of_the_maps_cells_takes_the_readings_power_cell_by_cell(method):
    from domega.selection.reading import read_lights

    k = ENV.partition.size
    ls = build_lights(ENV, method, 64 if method == "importance" else k, seed=0)
    assert read_lights(ls, read(ENV, "box")) is ls  # the identity reading: as built
    r = read(ENV, "bilinear", 2)
    got = read_lights(ls, r)
    assert got.model == "bilinear" and got.count == ls.count
    sel = ls.selection
    if sel.kind == "box":
        want = np.stack([np.bincount(sel.labels, weights=r.cell_irradiance[:, c], minlength=ls.count) for c in range(3)], 1)
    else:
        w = np.ones(ls.count) if sel.weights is None else sel.weights
        want = r.cell_irradiance[sel.cells] * w[:, None]
    assert np.allclose(got.power, want, rtol=1e-12, atol=0.0)
    if method != "importance":  # every cell once: the whole power of the reading
        assert np.allclose(got.power.sum(axis=0), r.quadrature.power, rtol=1e-12)


@pytest.mark.parametrize("name", ("sec4-filter-lighting", "sg-extent", "sec4-filter-lighting-cheap"))
def test_a_set_of_the_maps_cells_under_bilinear_is_near_the_bilinear_reference(name):
    # Every cell its own light, read through the bilinear reading: the filters over the cells'
    # points and the lobes fitted to them resolve the reading inside each cell; the point forms
    # (Eqs. 16, 18) cannot (one direction per cell), which is why a set is built on the reading.
    ls = build_lights(ENV, "median_cut", ENV.partition.size)
    est = run(name, "bilinear", 2, ls, samples=16, seed=0)
    assert rel(est, ref("bilinear", 2)) < 0.1 * rel(est, ref("box", None))
    assert rel(run(name, "box", None, ls, samples=16, seed=0), ref("box", None)) < 1e-10


def test_a_set_without_cells_is_refused_under_another_reading(tmp_path):
    from domega.selection import load_lights

    path = build_lights(ENV, "grid", 16).save(tmp_path / "l.json")
    ls = load_lights(path)  # no map given: no cells
    with pytest.raises(DomegaError, match=r"--model bilinear.*rebuild it"):
        estimate("eq16-dirac", ENV, BRDF, POINTS, ls, model="bilinear")


# ---- render, the registry's refusals and the CLI -----------------------------------------------

@pytest.mark.parametrize("name", [n for n in REGISTRY if n not in NEEDS_LIGHTS])
def test_render_passes_the_reading_to_every_estimator(name):
    kw = {"count": 8} if REGISTRY[name].count else {}
    box = render(ENV, BRDF, res=8, estimator=name, **kw)
    bil = render(ENV, BRDF, res=8, estimator=name, model="bilinear", **kw)
    assert (box.estimate.model, bil.estimate.model) == ("box", "bilinear")
    assert rel(bil.image, box.image) > 1e-3


def test_a_flag_an_estimator_does_not_take_is_refused():
    with pytest.raises(DomegaError, match="--estimator eq16-dirac takes no --count"):
        resolve_estimator("eq16-dirac", True, count=8)
    with pytest.raises(DomegaError, match="--estimator cut takes no --samples"):
        resolve_estimator("cut", False, samples=8)
    with pytest.raises(DomegaError, match="--precision float32"):
        resolve_estimator("cut", False, "float32")
    assert resolve_estimator("cut", False, model="bilinear", subdivisions=4, count=8).name == "cut"


def test_cli_render_with_an_estimator_records_the_bilinear_reading(cli, tmp_path):
    from domega.environment.io import read_image, save_environment

    env_path = save_environment(tmp_path / "sky.exr", ENV)
    out = {}
    for model in ("box", "bilinear"):
        r = cli("render", str(env_path), "--brdf", BRDF, "--res", "8", "--model", model, "--estimator", "cut",
                "-o", str(tmp_path / f"{model}.exr"))
        assert r.code == 0, r.err
        assert f"model {model}" in r.out
        out[model] = read_image(tmp_path / f"{model}.exr")
    assert rel(out["bilinear"], out["box"]) > 1e-3


def test_cli_lights_built_on_the_reading_make_render_exact_at_every_point_a_light(cli, tmp_path):
    from domega.environment.io import read_image, save_environment

    env_path = save_environment(tmp_path / "sky.exr", ENV)
    m = read(ENV, "bilinear", 2).map.partition.size
    cells = tmp_path / "cells.json"
    points = tmp_path / "points.json"
    assert cli("lights", str(env_path), "--method", "median_cut", "--count", str(ENV.partition.size),
               "-o", str(cells)).code == 0
    r = cli("lights", str(env_path), "--method", "median_cut", "--count", str(m), "--model", "bilinear",
            "-o", str(points))
    assert r.code == 0, r.err
    common = ("--brdf", BRDF, "--res", "8", "--model", "bilinear")
    assert cli("render", str(env_path), *common, "-o", str(tmp_path / "ref.exr")).code == 0
    want = read_image(tmp_path / "ref.exr")
    for lights, tol in ((points, EXACT_RTOL), (cells, 0.1 * rel(want, read_image(_box_render(cli, env_path, tmp_path))))):
        r = cli("render", str(env_path), *common, "--lights", str(lights), "--estimator", "sec4-filter-lighting",
                "-o", str(tmp_path / "approx.exr"))
        assert r.code == 0, r.err
        assert "model bilinear" in r.out
        assert rel(read_image(tmp_path / "approx.exr"), want) <= tol


def _box_render(cli, env_path, tmp_path):
    out = tmp_path / "box.exr"
    assert cli("render", str(env_path), "--brdf", BRDF, "--res", "8", "-o", str(out)).code == 0
    return out


def test_a_light_set_that_an_estimator_does_not_read_is_refused():
    from domega.errors import DomegaError, DomegaWarning

    ls = build_lights(ENV, "median_cut", 8)
    with pytest.raises(DomegaError, match="--estimator cut uses no light set .*leave --lights out"):
        render(ENV, BRDF, res=4, estimator="cut", lights=ls)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", DomegaWarning)
        render(ENV, BRDF, res=4, estimator="brdf-aggregate-exact", lights=ls)  # its default count is the set's


def test_compare_runs_every_estimator_on_its_model(tmp_path):
    # Without the reading passed on, the cut and the filter ran on the box reading and missed the
    # bilinear reference by the readings' gap (15% here).
    from domega.api import compare
    from domega.environment.io import save_environment

    env_path = save_environment(tmp_path / "sky.exr", ENV)
    rows = compare([env_path], [BRDF], tmp_path / "cmp", methods=["median_cut"],
                   estimators=["cut", "sec4-filter-lighting"], counts=(ENV.partition.size,), res=8, model="bilinear")
    assert {r["estimator"] for r in rows} == {"cut", "sec4-filter-lighting"}
    for r in rows:
        assert r["rel_l2"] < 0.01, r


def test_brdf_aggregate_reads_a_bilinear_map_through_a_full_pyramid():
    # The bilinear reading of a 128 x 64 map is 256 x 126 points, whose pyramid halves once: read
    # as such, the filtered lookups missed by 9.5%; resampled to a power of two, 2.4%.
    env, brdf, pts = sky(128, 64), "ggx:alpha=0.3", orthographic_sphere(8)
    want = reference(quadrature(env, "bilinear"), parse_brdf(brdf), pts).radiance
    got = estimate("brdf-aggregate", env, brdf, pts, model="bilinear", count=16)
    assert got.model == "bilinear" and rel(got.radiance, want) < 0.05


def test_voronoi_point_lights_stay_points_under_another_reading():
    # --weights voronoi: point lights carrying their Voronoi regions' power. Read through the
    # bilinear reading they keep their directions, carry their regions' power under it (so the
    # whole reading's power), and Eq. 18 samples the reading's point nearest each light.
    from domega.environment import read
    from domega.environment.procedural import sky
    from domega.selection import build_lights
    from domega.selection.reading import read_lights

    env = sky(32, 16)
    lights = build_lights(env, "fibonacci", 12, weights="voronoi")
    reading = read(env, "bilinear", 2)
    out = read_lights(lights, reading)
    assert out.weights == "voronoi" and out.model == "bilinear"
    np.testing.assert_array_equal(out.directions, lights.directions)
    np.testing.assert_allclose(out.total_power, reading.map.irradiance.sum(axis=0), rtol=1e-12)
    d = reading.map.directions
    labels = out.selection.labels
    for light in range(out.count):
        members = np.flatnonzero(labels == light)
        if members.size:
            dots = d[members] @ lights.directions[light]
            rep = out.selection.representative[light]
            assert rep in members and d[rep] @ lights.directions[light] >= dots.max() - 1e-12


def test_a_seed_is_refused_by_a_deterministic_estimator_and_honoured_by_a_random_one():
    from domega.errors import DomegaError

    with pytest.raises(DomegaError, match="--estimator eq7-weighted is deterministic: it takes no --seed"):
        render(ENV, BRDF, res=4, seed=3)
    with pytest.raises(DomegaError, match="--estimator cut is deterministic"):
        render(ENV, BRDF, res=4, estimator="cut", seed=0)  # given, even at the default value
    a = render(ENV, BRDF, res=4, estimator="mis-balance", count=4, seed=1).image
    b = render(ENV, BRDF, res=4, estimator="mis-balance", count=4, seed=2).image
    assert not np.array_equal(a, b)  # the seed reaches MIS
    np.testing.assert_array_equal(render(ENV, BRDF, res=4).image, render(ENV, BRDF, res=4, seed=None).image)
    pts = orthographic_sphere(4)
    with pytest.raises(DomegaError, match="--estimator eq7-weighted is deterministic"):  # estimate() as render()
        estimate("eq7-weighted", ENV, BRDF, pts, seed=123)
    with pytest.raises(DomegaError, match="--estimator eq7-weighted uses no light set"):
        estimate("eq7-weighted", ENV, BRDF, pts, build_lights(ENV, "median_cut", 8))
    assert not np.array_equal(estimate("mis-balance", ENV, BRDF, pts, count=4, seed=1).radiance,
                              estimate("mis-balance", ENV, BRDF, pts, count=4, seed=2).radiance)
