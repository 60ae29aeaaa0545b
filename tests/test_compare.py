"""The comparison harness (``domega compare``): its numbers are the estimators' own, its reference
cache changes nothing but the time, Dask (local processes or a remote scheduler) gives the rows
of the in-process run exactly, and bad input fails on one line before any work.

Small on purpose: two 64x32 maps written here, spheres of 8x8 pixels, counts 4 and 16.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from domega.analysis import compare
from domega.analysis.compare import SweepSpec, run_sweep
from domega.analysis.metrics import energy_ratio, max_relative, relative_l2
from domega.environment import LUMINANCE_WEIGHTS
from domega.environment.io import write_exr

#: Same kernels on the same inputs in the same order: only the last bits may differ.
SAME_NUMBER = dict(rel=1e-12, abs=1e-15)
#: Row fields that measure time or the cache, not the approximation.
TIMING_KEYS = {"seconds", "build_seconds", "reference_seconds", "reference_cached"}
METHODS = ("grid", "importance", "median_cut", "equal_area")
BRDFS = ("lambert:albedo=0.8", "ggx:alpha=0.3")


def _sky(width: int, height: int, sun: tuple[int, int], seed: int) -> np.ndarray:
    """A lat-long sky: bluish gradient, a warm ground, noise, and a small bright sun."""
    rng = np.random.default_rng(seed)
    v = (np.arange(height) + 0.5) / height
    img = np.empty((height, width, 3))
    img[...] = np.where(v[:, None, None] < 0.5, [0.3, 0.5, 1.0], [0.4, 0.3, 0.2]) * (1.2 - v[:, None, None])
    img *= 1.0 + 0.3 * rng.random((height, width, 1))
    j, i = sun
    img[j:j + 2, i:i + 2] = [400.0, 350.0, 300.0]
    return img


@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> tuple[str, str]:
    d = tmp_path_factory.mktemp("maps")
    a = write_exr(d / "alpha.exr", _sky(64, 32, (6, 10), seed=1))
    b = write_exr(d / "beta.exr", _sky(64, 32, (12, 40), seed=2))
    return str(a), str(b)


def _spec(maps, **kw) -> SweepSpec:
    from domega.estimator.approximations import ESTIMATORS

    base = dict(maps=tuple(maps), brdfs=BRDFS, methods=METHODS, estimators=ESTIMATORS, counts=(4, 16), res=8)
    return SweepSpec(**{**base, **kw})


def _measures(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rows]


# A kernel freshly JIT-compiled in one process and the same kernel loaded from Numba's disk cache in
# another can differ in the last bit (measured: 1.8e-15 absolute on radiance ~1), so rows from other
# processes agree to rounding, not bitwise, on a cold cache. Within one process results are bitwise.
ACROSS_PROCESSES_RTOL = 1e-12


def _assert_same_rows(a: list[dict], b: list[dict]) -> None:
    a, b = _measures(a), _measures(b)
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert ra.keys() == rb.keys()
        for k in ra:
            if isinstance(ra[k], float):
                assert ra[k] == pytest.approx(rb[k], rel=ACROSS_PROCESSES_RTOL, abs=1e-15), (k, ra, rb)
            else:
                assert ra[k] == rb[k], (k, ra, rb)


@pytest.fixture(scope="module")
def sync_run(maps, tmp_path_factory):
    out = tmp_path_factory.mktemp("sync")
    spec = _spec(maps)
    return spec, out, run_sweep(spec, out, scheduler="sync", progress=False)


def test_harness_numbers_are_the_estimators_own(sync_run, maps):
    from domega.brdf import parse_brdf
    from domega.shading import shading_points
    from domega.environment import quadrature
    from domega.environment.io import load_environment
    from domega.estimator import approximations as approx
    from domega.estimator.approximations import NEEDS_BOX, NEEDS_LIGHTS, estimate
    from domega.estimator.reference import reference
    from domega.selection import DIRAC_METHODS, build_lights

    spec, _, rows = sync_run
    env = load_environment(maps[0], negative=spec.negative, warn=False)
    brdf = parse_brdf(BRDFS[1])
    points = shading_points(spec.camera, spec.res)
    ref = reference(quadrature(env, spec.model), brdf, points, progress=False).radiance
    mine = [r for r in rows if r["map"] == env.name and r["brdf"] == brdf.spec]
    # Estimators that take a count but no light set (BRDF-built regions, Monte Carlo samples).
    no_lights = tuple(getattr(approx, "FROM_BRDF", ())) + tuple(getattr(approx, "MONTE_CARLO", ())) + tuple(getattr(approx, "ADAPTIVE", ()))
    # Every combination is measured once: the all-cells sums once, the no-lights ones per count,
    # each light-set estimator per method and count (those needing a box selection on box sets).
    per_count = len(no_lights) + sum(len(NEEDS_LIGHTS) - (len(NEEDS_BOX) if m in DIRAC_METHODS else 0) for m in METHODS)
    n_flat = len(spec.estimators) - len(NEEDS_LIGHTS) - len(no_lights)
    assert len(mine) == n_flat + len(spec.counts) * per_count
    lum = env.irradiance @ LUMINANCE_WEIGHTS
    for r in mine:
        if r["method"] == "all-cells":
            est = estimate(r["estimator"], env, brdf, points, model=spec.model)
        elif r["estimator"] in no_lights:
            est = estimate(r["estimator"], env, brdf, points, samples=spec.samples, seed=spec.seed, count=r["count"])
        else:
            lights = build_lights(env, r["method"], r["count"], spec.seed)
            est = estimate(r["estimator"], env, brdf, points, lights, samples=spec.samples, seed=spec.seed)
            if r["method"] == "grid":  # seed Sec. 3.1: S S^T keeps the sampled cells' power only
                kept = lum[np.unique(lights.selection.cells)].sum() / lum.sum()
                assert r["ssplus_energy_lost"] == pytest.approx(1.0 - kept, **SAME_NUMBER)
            if r["estimator"] == "eq18-box-point":  # Eq. 20: rows of S_box S_delta^T sum to 1
                assert r["ssplus_energy_lost"] == pytest.approx(0.0, abs=1e-12)
        assert r["estimator"] in NEEDS_LIGHTS + no_lights or r["method"] == "all-cells"
        assert r["rel_l2"] == pytest.approx(relative_l2(est.radiance, ref), **SAME_NUMBER), r
        assert r["max_rel"] == pytest.approx(max_relative(est.radiance, ref), **SAME_NUMBER), r
        assert r["energy_ratio"] == pytest.approx(energy_ratio(est.radiance, ref), **SAME_NUMBER), r
    # The all-cells Eq. 7 sum is the reference itself.
    eq7 = next(r for r in mine if r["estimator"] == "eq7-weighted")
    assert eq7["rel_l2"] == 0.0 and eq7["count"] == env.partition.size


def test_outputs_on_disk(sync_run):
    spec, out, rows = sync_run
    data = json.loads((out / "results.json").read_text())
    assert data["rows"] == json.loads(json.dumps(rows))
    assert data["meta"]["report_count"] == spec.chosen_count == 16
    assert (out / "results.csv").read_text().count("\n") == len(rows) + 1
    with np.load(out / "images" / "alpha__ggx_alpha_0.3.npz") as z:
        assert z["reference"].shape == (len(z["pixels"]), 3)
        assert "median_cut__sec4-filter-lighting" in z.files and "importance__eq16-dirac" in z.files
    for m in METHODS:
        assert (out / "lights" / f"alpha_{m}.json").is_file()


def test_reference_cache_changes_only_the_time(sync_run, maps):
    spec, out, rows = sync_run
    again = run_sweep(spec, out, scheduler="sync", progress=False)
    assert not any(r["reference_cached"] for r in rows)
    assert all(r["reference_cached"] for r in again)
    assert all(r["reference_seconds"] == 0.0 for r in again)
    assert _measures(again) == _measures(rows)
    assert len(list((out / "cache").glob("ref_*.npy"))) == len(maps) * len(BRDFS)


#: the Dask runs of the default suite: one estimator of each family (all cells, a Dirac set, a box
#: set, Monte Carlo, the light tree, the BRDF's regions: brdf-aggregate, whose seeded regions each
#: worker process draws and caches again); every estimator under Dask is the slow case (each Dask
#: worker process builds every kernel again)
DASK_ESTIMATORS = ("eq7-weighted", "eq16-dirac", "eq18-box-point", "mis-balance", "cut", "brdf-aggregate")
DASK_CASES = [pytest.param(DASK_ESTIMATORS, id="one-per-family"), pytest.param(None, id="all", marks=pytest.mark.slow)]


def _sync_rows(sync_run, maps, estimators, tmp_path_factory):
    """The in-process run's spec and rows: the module's (every estimator), or those of ``estimators``."""
    spec, _, rows = sync_run
    if estimators is None:
        return spec, rows
    spec = _spec(maps, estimators=estimators)
    return spec, run_sweep(spec, tmp_path_factory.mktemp("sync"), scheduler="sync", progress=False)


@pytest.mark.parametrize("estimators", DASK_CASES)
def test_dask_local_processes_equal_sync(sync_run, maps, tmp_path, tmp_path_factory, estimators):
    spec, rows = _sync_rows(sync_run, maps, estimators, tmp_path_factory)
    dask_rows = run_sweep(spec, tmp_path, scheduler="local", progress=False)  # a LocalCluster of 2 workers
    _assert_same_rows(dask_rows, rows)
    assert json.loads((tmp_path / "results.json").read_text())["meta"]["scheduler"] == "local"


@pytest.mark.parametrize("estimators", DASK_CASES)
def test_dask_scheduler_address_equals_sync(sync_run, maps, tmp_path, tmp_path_factory, estimators):
    from dask.distributed import LocalCluster

    spec, rows = _sync_rows(sync_run, maps, estimators, tmp_path_factory)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://")
        remote = run_sweep(spec, tmp_path, scheduler=address, progress=False)
    _assert_same_rows(remote, rows)


# ---- bad input: one line, exit 2, nothing computed --------------------------------------------

@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if the harness starts measuring anything."""

    def boom(*a, **k):
        raise AssertionError("compare started work on bad input")

    monkeypatch.setattr(compare, "run_map", boom)
    monkeypatch.setattr(compare, "cached_reference", boom)


@pytest.mark.parametrize("change, culprit", [
    ({"map": "missing.exr"}, "missing.exr"),
    ({"brdf": "ggx:alpha=-1"}, "alpha"),
    ({"brdf": "plastic:shiny=1"}, "plastic"),
    ({"methods": "median_cut nosuchmethod"}, "nosuchmethod"),
    ({"estimators": "eq16-dirac eq99"}, "eq99"),
    ({"counts": "4,x"}, "--counts"),
    ({"counts": "0,4"}, "--counts"),
    ({"counts": ","}, "--counts"),
    ({"counts": "4,4096"}, "2048 cells"),
], ids=["missing-map", "brdf-value", "brdf-lobe", "method", "estimator", "counts-text", "counts-zero",
        "counts-empty", "count-above-K"])
def test_compare_bad_input_fails_before_work(cli, maps, tmp_path, no_work, change, culprit):
    out = tmp_path / "out"
    env = [change.get("map", maps[0])]
    argv = ["compare", *env, "--brdf", change.get("brdf", "lambert:albedo=0.8"),
            "--methods", *change.get("methods", "median_cut").split(),
            "--counts", change.get("counts", "4,16"), "--res", "8", "--scheduler", "sync", "--quiet", "-o", str(out)]
    if "estimators" in change:
        argv += ["--estimators", *change["estimators"].split()]
    r = cli(*argv)
    assert r.code == 2, r
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("domega: error: "), r.err
    assert culprit in lines[0], lines[0]
    assert "Traceback" not in r.err and r.out == ""
    assert not (out / "results.json").exists()
