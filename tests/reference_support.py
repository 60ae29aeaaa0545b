"""Set-ups shared by the reference kernel's test files (test_reference, test_reference_stream,
test_reference_bilinear_stream, test_reference_cube_tiles): a signed float32 map as loaded, the
relative closeness they assert and the bitwise check over thread counts and chunks (with the
``numba_threads`` fixture of conftest.py). (Not a test file: pytest collects nothing here.)"""

from __future__ import annotations

import numba
import numpy as np

from domega.environment import EnvironmentMap
from domega.estimator.reference import reference
from domega.sphere import LatLong, rotation_yaw


def signed_map(w: int, h: int, seed: int, yaw: float = 0.0, to_world=None) -> EnvironmentMap:
    """A float32 map (as loaded from a file) with negative pixels kept, turned by ``yaw`` degrees."""
    rng = np.random.default_rng(seed)
    r = (rng.random((w * h, 3)) - 0.15).astype(np.float32)  # about 15% negative pixels
    r.setflags(write=False)
    env = EnvironmentMap(LatLong(w, h), r, to_world=np.eye(3) if to_world is None else to_world)
    return env.rotated(rotation_yaw(yaw)) if yaw else env


def assert_close(got, want, rtol):
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * np.abs(want).max())


def bitwise_over_threads_and_chunks(quad, brdf, points, chunks=(1, 37, 10_000)) -> np.ndarray:
    """The reference on 1 and 2 Numba threads, twice on 2, and in each of ``chunks`` points at a
    time: all bitwise equal. Returns the radiance (the test takes conftest's ``numba_threads``)."""
    numba.set_num_threads(1)
    one = reference(quad, brdf, points).radiance
    numba.set_num_threads(2)
    two = reference(quad, brdf, points).radiance
    again = reference(quad, brdf, points).radiance
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(two, again)
    for chunk in chunks:
        np.testing.assert_array_equal(reference(quad, brdf, points, chunk=chunk).radiance, two)
    return two
