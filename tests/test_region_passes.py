"""The box light sets' fused, parallel region passes (issue 13, items 1 and 7) against their serial twins.

``region_lights`` sums its regions in five fused passes, parallel by region ownership
(``_stats.region_pass_*``). Its twin here is the serial code they replaced, built from
``region_stats``, ``region_spread`` and ``lobe_moments`` (nine passes, one core): every light's
direction, power, solid angle, spread, sharpness, representative cell and lobes must be equal bit
for bit, for any number of chunks (threads), on lat-long maps in their own frame (directions from
row/column tables) and turned ones (explicit directions), for median-cut rectangles and for
arbitrary labels. Also: the luminance handed over by ``split_map`` is the one ``region_lights``
computes, and the blocked, threaded ``radiance_hash`` is blake2b of the whole float64 radiance.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from domega.environment import EnvironmentMap
from domega.selection import lightset
from domega.selection.lightset import LOBE_SPLIT, region_lights
from domega.sphere import LatLong, rotation_yaw


def _serial_twin(labels, count, env):
    """region_lights as it was before the fused passes (the serial kernels, nine passes)."""
    from domega.environment.envmap import positive_luminance
    from domega.selection._stats import cell_geometry, cell_irradiance, lobe_moments, region_spread, region_stats

    labels = np.ascontiguousarray(labels, dtype=np.int64)
    sa = np.ascontiguousarray(env.partition.solid_angles)
    own = env.partition.grid_shape(env.to_world) is not None
    geo = cell_geometry(partition=env.partition) if own else cell_geometry(env.directions)
    ev = cell_irradiance(env.radiance, sa)
    lum = positive_luminance(env.radiance, sa)
    n, power, omega, c, wsum, lum_sum, first = region_stats(labels, geo, ev, lum, sa, count)
    norm = np.linalg.norm(c, axis=1)
    rbar = np.clip(norm / wsum, 0.0, 1.0)
    with np.errstate(divide="ignore"):
        kappa = np.where(rbar < 1.0 - 1e-13, rbar * (3.0 - rbar * rbar) / (1.0 - rbar * rbar), np.inf)
    first_dir = env.partition.directions_of(first) if own else geo[0][first]
    c = np.ascontiguousarray(np.where(norm[:, None] > 1e-12, c / np.maximum(norm, 1e-300)[:, None], first_dir))
    s2, rep = region_spread(labels, geo, lum, sa, lum_sum, c, count)
    spread = np.sqrt(s2 / wsum)
    spread[n == 1] = 0.0
    n4, p4, z4, t4, sig4 = lobe_moments(labels, geo, ev, lum, sa, lum_sum, omega, c, count, LOBE_SPLIT)
    keep = n4 > 0
    return {"directions": c, "power": power, "solid_angle": omega, "spread": spread, "sharpness": kappa,
            "representative": rep, "lobe_light": np.flatnonzero(keep) // 4, "lobe_direction": z4[keep],
            "lobe_tangent": t4[keep], "lobe_sigma": sig4[keep], "lobe_power": p4[keep]}


def _fields(ls):
    lb = ls.lobes
    return {"directions": ls.directions, "power": ls.power, "solid_angle": ls.solid_angle, "spread": ls.spread,
            "sharpness": ls.sharpness, "representative": ls.selection.representative, "lobe_light": lb.light,
            "lobe_direction": lb.direction, "lobe_tangent": lb.tangent, "lobe_sigma": lb.sigma,
            "lobe_power": lb.power}


def _assert_same_bits(a, b):
    assert a.keys() == b.keys()
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.shape == y.shape, key
        assert np.array_equal(x.view(np.uint8) if x.dtype.kind == "f" else x,
                              y.view(np.uint8) if y.dtype.kind == "f" else y), key  # bits, -0.0 and NaN included


@pytest.fixture(scope="module")
def maps():
    from conftest import HDRI_DIR, shared_maps

    from domega.environment.io import load_environment

    if not shared_maps():
        pytest.skip(f"no shared maps in {HDRI_DIR}")
    sky = load_environment(HDRI_DIR / "sky.exr", warn=False)  # float32, 512x256, a sun
    rng = np.random.default_rng(7)
    part = LatLong(48, 24)
    rad = rng.lognormal(0.0, 2.0, (part.size, 3))
    rad[rng.random(part.size) < 0.2] = 0.0  # cells without energy; whole regions of them below
    return {"sky": sky, "sky_turned": sky.rotated(rotation_yaw(30.0)),
            "random": EnvironmentMap(part, rad), "random_turned": EnvironmentMap(part, rad).rotated(rotation_yaw(-71.0))}


@pytest.mark.parametrize("name", ["sky", "sky_turned", "random", "random_turned"])
@pytest.mark.parametrize("chunks", [1, 2, 3])
@pytest.mark.parametrize("method", ["median_cut", "variance"])
def test_fused_passes_equal_the_serial_kernels(maps, name, chunks, method, monkeypatch):
    from domega.selection.regions import split_map

    env = maps[name]
    count = 37
    extras = {}
    labels = split_map(env, count, method, extras=extras)
    assert ("rects" in extras) == (not name.endswith("turned"))  # a map in its own frame is its own grid
    monkeypatch.setattr(lightset, "_chunks", lambda *_: chunks)
    twin = _serial_twin(labels, count, env)
    _assert_same_bits(_fields(region_lights(labels, count, env, method)), twin)  # every cell's label read
    _assert_same_bits(_fields(region_lights(labels, count, env, method, **extras)), twin)  # the rectangles


def test_rectangles_that_do_not_match_the_labels_are_not_used(maps, monkeypatch):
    from domega.selection._stats import cell_geometry
    from domega.selection.regions import split_map

    env = maps["random"]
    extras = {}
    labels = split_map(env, 9, extras=extras)
    rects = extras["rects"]
    n = np.bincount(labels, minlength=9)
    geo = cell_geometry(partition=env.partition)
    assert lightset._rectangles(rects, n, geo).shape == (9, 4)
    bad = rects.copy()
    bad[0, 1] += 1  # one column more than region 0 holds
    assert lightset._rectangles(bad, n, geo).shape == (0, 4)
    assert lightset._rectangles(rects, n, cell_geometry(env.directions)).shape == (0, 4)  # explicit directions
    _assert_same_bits(_fields(region_lights(labels, 9, env, "x", rects=bad)), _serial_twin(labels, 9, env))


@pytest.mark.parametrize("chunks", [1, 2, 5])
def test_fused_passes_on_scattered_labels(maps, chunks, monkeypatch):
    """Regions that are not rectangles, interleaved cell by cell, some without energy."""
    env = maps["random"]
    count = 11
    rng = np.random.default_rng(3)
    labels = rng.integers(0, count, env.partition.size)
    labels[: count] = np.arange(count)  # every region holds a cell
    dark = env.radiance.sum(axis=1) == 0.0
    labels[dark & (rng.random(env.partition.size) < 0.5)] = count - 1  # a region mostly dark
    monkeypatch.setattr(lightset, "_chunks", lambda *_: chunks)
    _assert_same_bits(_fields(region_lights(labels, count, env, "x")), _serial_twin(labels, count, env))


def test_results_do_not_depend_on_the_thread_count(maps):
    import numba

    from domega.selection.regions import split_map

    env = maps["sky"]
    labels = split_map(env, 64)
    before = numba.get_num_threads()
    try:
        out = []
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            out.append(_fields(region_lights(labels, 64, env, "median_cut")))
    finally:
        numba.set_num_threads(before)
    _assert_same_bits(out[0], out[-1])


def test_split_map_hands_over_region_lights_luminance(maps):
    from domega.environment.envmap import positive_luminance
    from domega.selection.regions import split_map

    env = maps["sky"]
    extras = {}
    labels = split_map(env, 16, extras=extras)
    assert np.array_equal(extras["energy"], positive_luminance(env.radiance, env.partition.solid_angles))
    a = region_lights(labels, 16, env, "median_cut", energy=extras["energy"])
    b = region_lights(labels, 16, env, "median_cut")
    _assert_same_bits(_fields(a), _fields(b))


def test_bad_labels_are_refused(maps):
    from domega.errors import DomegaError

    env = maps["random"]
    labels = np.zeros(env.partition.size, dtype=np.int64)
    labels[5] = 4
    with pytest.raises(DomegaError, match="integers in"):
        region_lights(labels, 4, env, "x")
    labels[5] = -1
    with pytest.raises(DomegaError, match="integers in"):
        region_lights(labels, 4, env, "x")
    labels[5] = 2
    with pytest.raises(DomegaError, match="non-empty regions"):
        region_lights(labels, 4, env, "x")


@pytest.mark.parametrize("cells", [1, 5, (1 << 15) - 1, 1 << 15, (1 << 15) + 7, 3 * (1 << 15)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_radiance_hash_is_blake2b_of_the_float64_radiance(cells, dtype):
    rng = np.random.default_rng(cells)
    part = LatLong(cells, 1)
    rad = rng.normal(size=(cells, 3)).astype(dtype)
    rad.setflags(write=False)
    want = hashlib.blake2b(rad.astype(np.float64).tobytes(), digest_size=16).hexdigest()
    assert EnvironmentMap(part, rad).radiance_hash == want
    env = EnvironmentMap(part, rad)
    env.start_radiance_hash()
    env.start_radiance_hash()  # once only
    assert env.radiance_hash == want
    assert "_radiance_hash_job" not in env.__dict__
