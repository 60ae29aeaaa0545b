"""Full-size maps in less memory (issue 13, item 7): float32 storage and on-the-fly geometry change
no result beyond float32 rounding of what the file does not hold.

* a loaded map keeps the file's float32 pixels; its quadrature's weights still sum to 4 pi and its
  R^Delta equals that of a float64 copy of the same pixels bit for bit;
* lat-long directions and solid angles from per-row/column tables equal the per-cell formulas;
* the box light sets' kernels give the same bits with directions and R^Delta formed cell by cell;
* ``domega info``'s one-read policy table equals the table of the old two-read code;
* ``absorb`` on float32 storage keeps each channel's sum (the float64 absorption's) to rounding.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from domega.environment import EnvironmentMap
from domega.environment.io import load_environment, write_exr
from domega.environment.readings import quadrature
from domega.sphere import LatLong
from domega.sphere.partition import Partition

#: float64 rounding of a sum of K <= 2^15 positive terms, relative
SUM_RTOL = 1e-12
#: absorb on float32 storage: the channel sums against the float64 absorption's, relative
ABSORB_SUM_RTOL = 1e-10


@pytest.fixture(scope="module")
def const_map(tmp_path_factory):
    path = tmp_path_factory.mktemp("mem") / "const.exr"
    write_exr(path, np.ones((32, 64, 3), dtype=np.float32))
    return path


def test_float32_storage_keeps_the_quadrature_weights_sum(const_map):
    env = load_environment(const_map, warn=False)
    assert env.radiance.dtype == np.float32 and not env.radiance.flags.writeable
    q = quadrature(env, "box")
    # R = 1: the weights are the solid angles, 4 pi in all (seed Eq. 4)
    np.testing.assert_allclose(q.irradiance.sum(axis=0), 4 * np.pi, rtol=SUM_RTOL)
    twin = EnvironmentMap(env.partition, env.radiance.astype(np.float64))
    assert twin.radiance.dtype == np.float64
    assert np.array_equal(q.irradiance, quadrature(twin, "box").irradiance)
    assert np.array_equal(env.power, twin.power)
    assert env.radiance_hash == twin.radiance_hash  # hashed as float64: lights.json files still match


@pytest.mark.parametrize("shape", [(64, 32), (37, 11), (512, 256)])
def test_latlong_tables_equal_the_per_cell_formulas(shape):
    p = LatLong(*shape)
    cells = np.arange(p.size)
    assert np.array_equal(p.directions, p.directions_of(cells))
    assert np.array_equal(p.directions, Partition.directions.func(p))
    assert np.array_equal(p.solid_angles, p.solid_angles_of(cells))
    np.testing.assert_allclose(p.solid_angles.sum(), 4 * np.pi, rtol=SUM_RTOL)


def test_region_kernels_on_the_fly_equal_the_arrays(hdri_dir):
    from domega.selection._stats import cell_geometry, cell_irradiance, lobe_moments, region_spread, region_stats
    from domega.selection.regions import split_map

    env = load_environment(hdri_dir / "sky.exr", warn=False)
    p, count = env.partition, 64
    labels = np.ascontiguousarray(split_map(env, count), dtype=np.int64)
    sa = np.ascontiguousarray(p.solid_angles)
    e = np.ascontiguousarray(env.radiance * sa[:, None])
    lum = np.maximum(e @ np.array([0.2126, 0.7152, 0.0722]), 0.0)
    arrays = (cell_geometry(p.directions), cell_irradiance(e))
    fly = (cell_geometry(partition=p), cell_irradiance(env.radiance, sa))
    a = region_stats(labels, *arrays, lum, sa, count)
    b = region_stats(labels, *fly, lum, sa, count)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    axis = np.ascontiguousarray(a[3] / np.linalg.norm(a[3], axis=1)[:, None])
    for x, y in zip(region_spread(labels, arrays[0], lum, sa, a[5], axis, count),
                    region_spread(labels, fly[0], lum, sa, a[5], axis, count)):
        assert np.array_equal(x, y)
    for x, y in zip(lobe_moments(labels, *arrays, lum, sa, a[5], a[2], axis, count, 4.0),
                    lobe_moments(labels, *fly, lum, sa, a[5], a[2], axis, count, 4.0)):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("negative", ["absorb", "keep", "clamp"])
def test_info_one_read_table_equals_the_two_read_table(hdri_dir, negative):
    from domega.cli.info import load_with_policies, policy_table

    path = hdri_dir / "sky.exr"  # 11 negative pixels
    with pytest.warns(Warning) if negative != "keep" else _nothing():
        env, table = load_with_policies(str(path), "auto", negative, "error")
    assert json.dumps(table) == json.dumps(policy_table(str(path), "auto", "error"))
    old = load_environment(path, negative=negative, warn=False)
    assert np.array_equal(env.radiance, old.radiance) and env.report == old.report


def test_absorb_on_float32_keeps_the_float64_sums(hdri_dir):
    from domega.environment.policies import apply_negative

    keep = load_environment(hdri_dir / "sky.exr", negative="keep", warn=False)
    sa = keep.partition.solid_angles
    r64, _ = apply_negative(keep.radiance.astype(np.float64), sa, "absorb", "sky", warn=False,
                            partition=keep.partition)
    r32, _ = apply_negative(keep.radiance, sa, "absorb", "sky", warn=False, partition=keep.partition)
    assert r32.dtype == np.float32 and (r32 >= 0).all()
    want = (r64 * sa[:, None]).sum(axis=0)
    # What is left is the float32 rounding of the smallest changed cell (R^Delta 1.2e-3 of a total
    # of 8 on sky.exr: 6e-8 x 1.5e-4 = 1e-11 relative); without the carry it was 1e-8.
    np.testing.assert_allclose((r32 * sa[:, None]).sum(axis=0), want, rtol=ABSORB_SUM_RTOL)
    # every value is the float64 absorption's to float32 rounding (and a carried rounding error)
    np.testing.assert_allclose(r32, r64, rtol=2e-6, atol=0)


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_blocked_luminance_has_numpy_bits(hdri_dir):
    from domega.environment.envmap import LUMINANCE_WEIGHTS, luminance

    env = load_environment(hdri_dir / "sky.exr", negative="keep", warn=False)  # signed values
    sa = env.partition.solid_angles
    r64 = env.radiance.astype(np.float64)
    want = np.maximum((r64 * sa[:, None]) @ LUMINANCE_WEIGHTS, 0.0)
    assert np.array_equal(luminance(env.radiance, sa, positive=True).view(np.int64), want.view(np.int64))
    assert np.array_equal(luminance(env.radiance).view(np.int64), (r64 @ LUMINANCE_WEIGHTS).view(np.int64))
