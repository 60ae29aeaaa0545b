"""DDS files of a bake, read back by a parser of Microsoft's DDS specification (tests/ibl_readers.py).
The pip OpenImageIO refuses DXGI format 10 ("Unsupported DXGI format: 10"), so no library reads them."""

from __future__ import annotations

import numpy as np
import pytest

from domega.engine.formats.dds import dds_bytes
from ibl_readers import read_dds, synthetic_bake

HALF_RTOL = 2.0 ** -11  # round to nearest half float: half of its 2^-10 spacing


@pytest.mark.parametrize("fmt, dxgi, rtol", [("rgba16f", 10, HALF_RTOL), ("rgba32f", 2, 0.0)])
def test_cube_with_all_mips(fmt, dxgi, rtol):
    bake = synthetic_bake(size=16, mips=5)
    d = read_dds(dds_bytes(bake.specular, fmt, cube=True))
    assert (d["dxgi"], d["width"], d["height"], d["mips"], d["cube"], d["alpha_mode"]) == (dxgi, 16, 16, 5, True, 3)
    for f in range(6):
        for k in range(5):
            np.testing.assert_allclose(d["faces"][f][k][..., :3], bake.specular[k][f], rtol=rtol, atol=0)
            assert np.all(d["faces"][f][k][..., 3] == 1.0)


def test_single_level_irradiance_cube():
    bake = synthetic_bake(irr=8)
    d = read_dds(dds_bytes([bake.irradiance], "rgba32f"))
    assert d["mips"] == 1 and d["cube"]
    np.testing.assert_array_equal(np.stack([d["faces"][f][0][..., :3] for f in range(6)]), bake.irradiance)

