"""Tangent frames (``sphere.frame``): orthonormal, right-handed, and the same frames their callers had.

Every frame built in domega comes from ``sphere.frame``; these oracles check each kind on
random and adversarial unit vectors (the poles, the plane z = 0 where Duff's frame switches
branch, the helper axis's switch at |n.y| = 0.9).
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.sphere.frame import (around, complete_frame, duff_frame, from_local, helper_axis_frame, tangent_frame,
                                 to_local)

#: a few float64 roundings in products of unit vectors
ATOL = 1e-14


def unit_vectors() -> np.ndarray:
    d = np.random.default_rng(0).normal(size=(2000, 3))
    edge = np.array([[0, 0, 1], [0, 0, -1], [0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0], [1, 1e-12, 0],
                     [0.6, 0.0, 0.8], [np.sqrt(1 - 0.81), 0.9, 0.0], [0.0, -0.9, np.sqrt(1 - 0.81)]], dtype=float)
    d = np.concatenate([d, edge])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def check_frame(t, b, n):
    for u, v in ((t, t), (b, b)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", u, v), 1.0, atol=ATOL)
    for u, v in ((t, b), (t, n), (b, n)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", u, v), 0.0, atol=ATOL)
    np.testing.assert_allclose(np.cross(t, b), n, atol=ATOL)  # right-handed: t x b = n


@pytest.mark.parametrize("make", [tangent_frame, helper_axis_frame], ids=["duff", "helper-axis"])
def test_frames_are_orthonormal_and_right_handed(make):
    n = unit_vectors()
    t, b = make(n)
    check_frame(t, b, n)


def test_tangent_frame_is_duffs_and_keeps_the_shape():
    n = unit_vectors()
    t, b = tangent_frame(n.reshape(-1, 2, 3)[:7])
    t0, b0 = duff_frame(np.ascontiguousarray(n[:14]))
    assert t.shape == (7, 2, 3)
    assert np.array_equal(t.reshape(-1, 3), t0) and np.array_equal(b.reshape(-1, 3), b0)


def test_complete_frame_of_a_given_tangent():
    n = unit_vectors()
    t, _ = tangent_frame(n)
    c, s = np.cos(0.7), np.sin(0.7)
    t2 = c * t + s * complete_frame(n, t)  # any unit tangent
    check_frame(t2, complete_frame(n, t2), n)


def test_local_coordinates_round_trip_and_around():
    n = unit_vectors()
    t, b = tangent_frame(n)
    v = np.random.default_rng(1).normal(size=n.shape)
    local = to_local(v, t, b, n)
    np.testing.assert_allclose(from_local(local, t, b, n), v, atol=1e-13)
    np.testing.assert_allclose(np.linalg.norm(local, axis=1), np.linalg.norm(v, axis=1), rtol=1e-13)
    cos = np.random.default_rng(2).uniform(-1, 1, len(n))
    phi = np.random.default_rng(3).uniform(0, 2 * np.pi, len(n))
    w = around(n, cos, phi)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 1.0, atol=ATOL)
    np.testing.assert_allclose(np.einsum("ij,ij->i", w, n), cos, atol=ATOL)
    wl = to_local(w, t, b, n)
    sin = np.sqrt(1.0 - cos * cos)
    np.testing.assert_allclose(wl[:, :2], np.stack([sin * np.cos(phi), sin * np.sin(phi)], axis=1), atol=1e-13)
