"""The ``absorb`` negative-value policy: local, power-preserving, nothing negative left."""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, quadrature
from domega.environment.absorb import absorb_negative
from domega.environment.io import load_environment
from domega.environment.policies import apply_negative
from domega.environment.resample import resample
from domega.errors import DomegaError
from domega.estimator.reference import reference
from domega.shading import orthographic_sphere
from domega.sphere import Cubemap, HEALPix, LatLong

# Absorbing only moves energy between cells; the per-channel sum is kept to rounding (1e-9 allowed).
POWER_RTOL = 1e-9


def test_every_shared_map_keeps_its_power_and_loses_its_negatives(hdri_map):
    keep = load_environment(hdri_map, negative="keep")
    absorbed = load_environment(hdri_map, negative="absorb", warn=False)
    assert (absorbed.radiance >= 0).all()
    np.testing.assert_allclose(absorbed.power, keep.power, rtol=POWER_RTOL)
    # Only cells near negatives change: at most a couple of pixels away (0.703 deg per pixel).
    assert absorbed.report["absorb_max_angle_deg"] < 1.5 or keep.report["negative_pixels"] == 0


def _ringing(part, centre, disk_deg=3.0, ring_deg=(3.0, 4.5), disk=50.0, ring=-4.0):
    d = part.directions
    ang = np.degrees(np.arccos(np.clip(d @ centre, -1, 1)))
    rad = np.full((part.size, 3), 0.2)
    rad[ang < disk_deg] = disk
    rad[(ang >= ring_deg[0]) & (ang < ring_deg[1])] = ring
    return rad


@pytest.mark.parametrize("part", [LatLong(256, 128), Cubemap(48), HEALPix(32)], ids=lambda p: p.spec)
def test_synthetic_ringing_is_absorbed_locally_on_every_partition(part):
    centre = np.array([0.3, 0.8, -0.52])
    centre /= np.linalg.norm(centre)
    rad = _ringing(part, centre)
    sa = part.solid_angles
    signed = (rad * sa[:, None]).sum(axis=0)  # the known signed sum
    out, rep = apply_negative(rad, sa, "absorb", "synthetic", warn=False, directions=part.directions)
    assert (out >= 0).all()
    np.testing.assert_allclose((out * sa[:, None]).sum(axis=0), signed, rtol=POWER_RTOL)
    # The ring is 1.5 deg wide next to a disk that can pay: energy moves a few cells at most.
    cell_deg = np.degrees(np.sqrt(sa.max()))
    assert rep["absorb_max_angle_deg"] <= 4 * cell_deg
    changed = np.any(out != rad, axis=1)
    ang = np.degrees(np.arccos(np.clip(part.directions @ centre, -1, 1)))
    assert ang[changed].max() < 4.5 + 4 * cell_deg  # nothing far from the ring was touched
    # The power moved equals the ring's negative energy.
    neg = -(np.minimum(rad, 0) * sa[:, None]).sum(axis=0)
    np.testing.assert_allclose(rep["absorb_relocated_fraction_rgb"], neg / signed, rtol=1e-12)


def test_absorbed_sky_renders_like_the_signed_map_and_clamping_does_not(hdri_dir):
    path = hdri_dir / "sky.exr"
    brdf = parse_brdf("lambert:albedo=0.8")
    pts = orthographic_sphere(24)
    renders = {}
    for policy in ("keep", "clamp", "absorb"):
        env = load_environment(path, negative=policy, warn=False)
        renders[policy] = reference(quadrature(env), brdf, pts).radiance
    keep = renders["keep"]
    rel = {p: float(np.sqrt(np.mean(((r - keep) / keep) ** 2))) for p, r in renders.items()}
    # Measured: clamp is ~16% RMS off the signed render, absorb well under 1%: absorbing must stay local.
    assert rel["clamp"] > 0.05
    assert rel["absorb"] < 0.01
    assert rel["absorb"] < rel["clamp"] / 20


def test_negative_total_power_fails_clearly():
    part = LatLong(16, 8)
    rad = np.ones((part.size, 3))
    rad[:, 2] = -1.0
    with pytest.raises(DomegaError, match="channel B"):
        absorb_negative(rad * part.solid_angles[:, None], part.directions, "bad.exr")


def test_absorb_is_deterministic_and_conversion_keeps_it_non_negative(hdri_dir):
    a = load_environment(hdri_dir / "park.exr", warn=False)
    b = load_environment(hdri_dir / "park.exr", warn=False)
    assert np.array_equal(a.radiance, b.radiance)
    c = resample(a, Cubemap(64))
    assert (c.radiance >= 0).all()
    np.testing.assert_allclose(c.power, a.power, rtol=1e-6)


def test_absorb_on_a_map_with_nothing_negative_changes_nothing():
    part = LatLong(32, 16)
    rad = np.random.default_rng(3).random((part.size, 3))
    out, rep = apply_negative(rad, part.solid_angles, "absorb", "x", warn=False, directions=part.directions)
    assert np.array_equal(out, rad) and rep["negative_pixels"] == 0
    assert isinstance(EnvironmentMap(part, out), EnvironmentMap)


def _window_twin(cells, w, h, radius):
    """Every cell within angle ``radius`` of each cell, marked cell by cell (the rule of
    ``absorb._mark_window``, written plainly): the rows within reach, and in each the run of columns."""
    mask = np.zeros(w * h, dtype=bool)
    dt, dp, s2 = np.pi / h, 2 * np.pi / w, np.sin(0.5 * radius)
    rows = int(np.ceil(radius / dt)) + 1
    for cell in cells:
        j, i = cell // w, cell % w
        for jj in range(max(0, j - rows), min(h, j + rows + 1)):
            ss = np.sqrt(np.sin((j + 0.5) * dt) * np.sin((jj + 0.5) * dt))
            half = w if ss <= s2 else int(np.ceil(2 * np.arcsin(s2 / ss) / dp)) + 1
            if 2 * half + 1 >= w:
                mask[jj * w:(jj + 1) * w] = True
            else:
                mask[jj * w + (i + np.arange(-half, half + 1)) % w] = True
    return mask


def test_the_search_window_marks_the_union_of_every_cells_window():
    # The row-by-row union (difference arrays) marks exactly the cells the per-cell rule marks:
    # random grids, radii up to whole rows, cells at the seam (column 0 and W-1) and the poles.
    from domega.environment.absorb import _mark_window

    rng = np.random.default_rng(1)
    for trial in range(30):
        w, h, radius = int(rng.integers(8, 300)), int(rng.integers(4, 150)), float(rng.uniform(0.01, 1.5))
        cells = rng.integers(0, w * h, size=int(rng.integers(0, 30)))
        if trial % 5 == 0:
            cells = np.concatenate([cells, [0, w - 1, w * h - 1, w * (h // 2)]])
        cells = np.unique(cells).astype(np.int64)
        mask = np.zeros(w * h, dtype=np.bool_)
        _mark_window(cells, w, h, radius, mask)
        assert np.array_equal(mask, _window_twin(cells, w, h, radius)), (w, h, radius)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_the_statistics_pass_lists_the_negatives_exactly_sized(dtype, monkeypatch):
    """negative_statistics against NumPy (the listing is each channel's cells with R^Delta < 0, in
    order). The listing is sized from the pass's per-block counts, so a map of 200,000 cells with 3
    negatives holds 3 entries (before session 9: a buffer that started at 1024 a channel and doubled);
    above the cap (LISTED_NEGATIVES) nothing is listed and absorb finds them itself."""
    from domega.environment import policies
    from domega.environment.policies import negative_statistics

    rng = np.random.default_rng(11)
    k = 200_000
    r = rng.uniform(0.1, 2.0, (k, 3)).astype(dtype)
    many = rng.choice(k, 5 * 1024 + 7, replace=False)
    r[many, 0] = -r[many, 0]
    r[[5, 70_000, 199_999], 1] = -0.5
    sa = rng.uniform(1e-6, 1e-4, k)
    stats = negative_statistics(r, sa)
    e = r.astype(np.float64) * sa[:, None]
    for c in range(3):
        assert np.array_equal(stats.negatives[c], np.flatnonzero(e[:, c] < 0.0))
    assert stats.cells == int((r < 0).any(axis=1).sum())
    np.testing.assert_allclose(stats.signed, e.sum(axis=0), rtol=1e-12)
    np.testing.assert_allclose(stats.removed, -np.where(r < 0, e, 0.0).sum(axis=0), rtol=1e-12)

    few = np.abs(r)
    few[[5, 70_000, 199_999], 1] = -0.5
    assert [len(n) for n in negative_statistics(few, sa).negatives] == [0, 3, 0]
    monkeypatch.setattr(policies, "LISTED_NEGATIVES", 3 * 1024)  # the cap: channel 0 has more
    capped = negative_statistics(r, sa)
    assert capped.negatives is None and capped.cells == stats.cells
