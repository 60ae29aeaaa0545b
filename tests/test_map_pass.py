"""The load's one statistics pass (``policies.negative_statistics``) and the passes beside it, against
their twins bit for bit: the per-block signed and removed sums against NumPy's sequential
``cumsum`` over the same blocks, the power sums against ``envmap._power`` and ``_power_clamped``, a
lat-long map's row solid angles against its (K,) array, the non-finite count against ``np.isfinite``
and ``domega info``'s blocked brightest cell against ``EnvironmentMap.brightest`` (issue 13 item 1:
the same results from cheaper passes)."""

from __future__ import annotations

import numpy as np
import pytest

from domega.environment import EnvironmentMap
from domega.environment.envmap import _power, _power_clamped
from domega.environment.policies import (STAT_BLOCK, _nonfinite_pixels, cell_power, negative_statistics,
                                         negative_values)
from domega.sphere import LatLong


def _signed_map(w, h, dtype, seed):
    rng = np.random.default_rng(seed)
    r = rng.lognormal(0.0, 2.0, (w * h, 3)).astype(dtype)
    neg = rng.random((w * h, 3)) < 0.01
    r[neg] = -r[neg]
    r[3, 1] = -0.0  # a signed zero: not negative
    return r


def _blocked(e):
    """The pass's blocked sum of (K, 3) values: each block of STAT_BLOCK cells summed in order, then
    the blocks in order (sequential sums, NumPy's cumsum)."""
    sums = [np.cumsum(e[b:b + STAT_BLOCK], axis=0)[-1] for b in range(0, len(e), STAT_BLOCK)]
    return np.cumsum(np.array(sums), axis=0)[-1]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("shape", [(96, 48), (257, 129)])
def test_statistics_pass_has_the_bits_of_its_twins(dtype, shape):
    w, h = shape
    part = LatLong(w, h)
    r = _signed_map(w, h, dtype, w)
    sa = np.ascontiguousarray(part.solid_angles)
    e = r.astype(np.float64) * sa[:, None]
    for stats in (negative_statistics(r, None, part), negative_statistics(r, sa)):  # row tables, (K,) array
        assert np.array_equal(stats.signed, _blocked(e))
        assert np.array_equal(stats.removed, _blocked(-np.where(r < 0, e, 0.0)))
        assert np.array_equal(stats.power, _power(r, sa))
        assert np.array_equal(stats.power_clamped, _power_clamped(r, sa))
        assert stats.negative_values == np.count_nonzero(r < 0) == negative_values(r)
        assert stats.cells == int((r < 0).any(axis=1).sum())
        assert stats.low == float(r.min())
        for c in range(3):
            assert np.array_equal(stats.negatives[c], np.flatnonzero(e[:, c] < 0.0))
    assert np.array_equal(cell_power(r, None, part), _power(r, sa))
    assert np.array_equal(cell_power(r, sa), _power(r, sa))


def test_nonfinite_count_equals_isfinite():
    rng = np.random.default_rng(3)
    px = rng.normal(size=(5000, 3)).astype(np.float32)
    bad = rng.choice(5000, 40, replace=False)
    px[bad[:10], 0] = np.nan
    px[bad[10:20], 1] = np.inf
    px[bad[20:30], 2] = -np.inf
    px[bad[30:], :] = [np.inf, -np.inf, np.nan]
    px[7] = [3.4e38, 3.4e38, 3.4e38]  # large but finite: x * 0 is 0
    assert _nonfinite_pixels(px) == int((~np.isfinite(px).all(axis=1)).sum()) == 40
    stats = negative_statistics(px, None, LatLong(100, 50))  # the read's fused pass counts them too
    assert stats.nonfinite_pixels == 40 and stats.negatives is None
    assert negative_statistics(np.nan_to_num(px, posinf=0.0, neginf=0.0), None, LatLong(100, 50)).nonfinite_pixels == 0


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_blocked_brightest_equals_brightest(monkeypatch, dtype):
    from domega.environment import envmap

    w, h = 300, 150
    r = np.abs(_signed_map(w, h, dtype, 5))
    r[[1000, 40_000]] = r.max() * 2  # two equal maxima in different blocks: the first wins
    env = EnvironmentMap(LatLong(w, h), r)
    monkeypatch.setattr(envmap, "BRIGHTEST_BLOCK", 777)
    k, d, lum = env.brightest()
    lum0 = envmap.luminance(r)  # the whole (K,) luminance, np.argmax's first maximum
    k0 = int(np.argmax(lum0))
    assert (k, lum) == (k0, float(lum0[k0])) == (1000, float(lum0[k0]))
    assert np.array_equal(d, env.partition.directions_of(np.array([k0]))[0] @ env.to_world.T)
    r = r.copy()
    r[5000] = np.nan  # a NaN wins, as np.argmax's
    assert EnvironmentMap(LatLong(w, h), r).brightest()[0] == 5000


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("threads", [1, 2, 3])
def test_parallel_energy_has_the_bits_of_positive_luminance(monkeypatch, dtype, threads):
    """The luminance on several threads (runs of cells, environment.envmap.PARALLEL_CELLS) has the bits
    of one thread's, signed zeros included (one thread's against NumPy's: tests/test_memory_layout.py)."""
    import numba

    from domega.environment import envmap

    part = LatLong(200, 100)
    r = _signed_map(200, 100, dtype, 9)
    sa = part.solid_angles
    one = {s is None: envmap.positive_luminance(r, s) for s in (sa, None)}  # 20000 cells: one thread
    monkeypatch.setattr(envmap, "PARALLEL_CELLS", 1000)
    monkeypatch.setattr(numba, "get_num_threads", lambda: threads)
    for s in (sa, None):
        e = envmap.positive_luminance(r, s)
        assert e.dtype == np.float64 and np.array_equal(e, one[s is None])
        assert np.array_equal(np.signbit(e), np.signbit(one[s is None]))


@pytest.mark.parametrize("negative,yaw", [("absorb", 0.0), ("clamp", 0.0), ("keep", 0.0), ("absorb", 37.0)])
def test_loaded_power_is_the_maps_own_sum(hdri_dir, negative, yaw):
    """The power the load sets (from the statistics pass, or one pass after absorb) has the bits of
    ``EnvironmentMap.power`` summed afresh from the loaded radiance."""
    from domega.environment.io import load_environment

    env = load_environment(hdri_dir / "sky.exr", negative=negative, warn=False, yaw=yaw)
    assert "power" in env.__dict__
    fresh = EnvironmentMap(env.partition, env.radiance, env.to_world)
    assert np.array_equal(env.power, fresh.power)
    assert np.array_equal(env.power, _power(env.radiance, env.partition.solid_angles))


@pytest.mark.parametrize("negative,yaw", [("absorb", 0.0), ("clamp", 0.0), ("keep", 0.0), ("absorb", 37.0)])
def test_loaded_power_of_a_written_signed_map(tmp_path, negative, yaw):
    """The same as above on a map written here (1% negative values, a signed zero), so the fused read
    path (the statistics taken in the read, environment.io) is covered without the shared maps."""
    from domega.environment.io import load_environment, write_exr

    path = write_exr(tmp_path / "signed.exr", _signed_map(96, 48, np.float32, 4).reshape(48, 96, 3))
    env = load_environment(path, negative=negative, warn=False, yaw=yaw)
    assert "power" in env.__dict__
    fresh = EnvironmentMap(env.partition, env.radiance, env.to_world)
    assert np.array_equal(env.power, fresh.power)
    assert np.array_equal(env.power, _power(env.radiance, env.partition.solid_angles))
    if negative == "keep":
        assert (env.radiance < 0).any()  # the negatives were there to be handled
