"""Selection matrices and light-set builders (seed Sec. 3, Eqs. 13-20).

Oracles: the seed's stated properties of S_delta (Sec. 3.1: 0/1 entries, one 1 per column, at
most one per row, S S^T the identity with zeros on its diagonal) and of S_box (Sec. 3.2: one 1
per row, S_box S_delta^T the identity with rows moved off the diagonal, Eq. 20); the
Moore-Penrose pseudo-inverse computed by NumPy's SVD; energy conservation of box builders
(sum power = sum R^Delta) on every partition; exact light counts from 1 to 4096 and a clear
error beyond; seed condition 1 (Sec. 2): weights can be dropped only on an equal-area partition;
and per-light attributes recomputed here from their definitions, region by region.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap
from domega.environment.procedural import sky
from domega.environment.resample import resample
from domega.errors import DomegaError
from domega.selection import BOX_METHODS, DIRAC_METHODS, METHODS, PSEUDO_INVERSES, Selection, build_lights
from domega.selection.lightset import dirac_lights
from domega.sphere import Cubemap, HEALPix, LatLong, rotation_yaw

FOUR_PI = 4.0 * np.pi

#: energy-conservation bound for box builders; by construction sums of <= 8192 positive float64 terms (~1e-15)
ENERGY_RTOL = 1e-9
#: identities between sparse matrices, sums of <= a few hundred float64 terms
EXACT_RTOL = 1e-12
#: angles recomputed here by another formula (chord vs arctan2), rounding ~1e-16 rad per cell
ANGLE_ATOL = 1e-12

#: builders that draw random numbers, and those that must not depend on the seed
RANDOM_METHODS = ("stratified", "importance", "kmeans")
SEEDLESS_METHODS = tuple(m for m in METHODS if m not in RANDOM_METHODS)
#: box builders that conserve sum R^Delta by construction (the unweighted one deliberately does not)
CONSERVING = ("median_cut", "variance", "kmeans", "equal_area")
#: Dirac builders that place their L points in L distinct cells
DISTINCT_DIRAC = ("grid", "stratified", "fibonacci")


def lum(x: np.ndarray) -> np.ndarray:
    return np.asarray(x) @ LUMINANCE_WEIGHTS


def lamp_env(part, seed: int, to_world=None) -> EnvironmentMap:
    """A coloured, log-normal map with three small very bright cells: energy is far from uniform."""
    rng = np.random.default_rng(seed)
    radiance = np.exp(rng.normal(0.0, 1.0, (part.size, 3)))
    radiance[rng.choice(part.size, min(3, part.size), replace=False)] *= 500.0
    kw = {} if to_world is None else {"to_world": to_world}
    return EnvironmentMap(part, radiance, **kw)


_SKIES: dict[str, EnvironmentMap] = {}


def sky_env(part) -> EnvironmentMap:
    """domega's procedural sky (sun, sky gradient, ground) resampled onto ``part``; cached."""
    if part.spec not in _SKIES:
        _SKIES[part.spec] = resample(sky(256, 128), part)
    return _SKIES[part.spec]


#: every partition kind; the turned lat-long map is not its own (u, v) grid, so builders bin its cells
SMALL_PARTITIONS = {
    "latlong": lambda: lamp_env(LatLong(64, 32), 1),
    "latlong-turned": lambda: lamp_env(LatLong(64, 32), 2, to_world=rotation_yaw(33.0)),
    "cubemap": lambda: lamp_env(Cubemap(16), 3),
    "healpix": lambda: lamp_env(HEALPix(16), 4),
}


@pytest.fixture(scope="module")
def big_env() -> EnvironmentMap:
    """K = 8192 >= 2 x 4096, so every count of the sweep below fits."""
    return sky_env(LatLong(128, 64))


def region_sums(labels: np.ndarray, values: np.ndarray, count: int) -> np.ndarray:
    """Sum of per-cell values over each region, by explicit accumulation."""
    out = np.zeros((count,) + values.shape[1:])
    np.add.at(out, labels, values)
    return out


# ---- exact counts ---------------------------------------------------------------------------------

#: exact light counts from 1 to 4096; the slowest builders (variance, k-means: ~1 s each at 4096) get a shorter one
COUNTS = (1, 2, 3, 5, 7, 16, 31, 64, 100, 257, 1000, 2048, 4095, 4096)
SHORT_COUNTS = (1, 2, 3, 7, 31, 257, 4096)


def check_light_set(ls, env, method: str, count: int) -> None:
    """Exactly ``count`` lights, and a selection matrix that says so."""
    k = env.partition.size
    assert ls.count == count and ls.selection.count == count
    assert ls.directions.shape == (count, 3) and ls.power.shape == (count, 3)
    assert ls.solid_angle.shape == (count,) and ls.spread.shape == (count,)
    assert ls.selection.matrix.shape == (k, count)
    assert ls.method == method and ls.partition == env.partition.spec
    if method in BOX_METHODS:
        assert ls.selection.kind == "box"
        np.testing.assert_array_equal(np.unique(ls.selection.labels), np.arange(count))
    else:
        assert ls.selection.kind == "dirac"
    if method in DISTINCT_DIRAC:
        assert len(np.unique(ls.selection.cells)) == count


@pytest.mark.parametrize("method", [m for m in METHODS if m != "equal_area"])
def test_exact_count_from_1_to_4096(big_env, method):
    counts = SHORT_COUNTS if method in ("variance", "kmeans") else COUNTS
    for count in counts:
        check_light_set(build_lights(big_env, method, count, seed=0), big_env, method, count)


def test_equal_area_exact_count_or_a_clear_error(big_env):
    # Equal-area regions of 4 pi / L get smaller than a lat-long cell near the poles: they may
    # hold no cell centre. Then the builder must say so, never return fewer regions.
    k = big_env.partition.size
    failed = []
    for count in COUNTS:
        try:
            ls = build_lights(big_env, "equal_area", count)
        except DomegaError as e:
            assert count > k // 8, f"equal_area failed at {count} <= K/8 = {k // 8}: {e}"
            assert re.fullmatch(rf"equal_area: \d+ of the {count} equal-area regions hold no cell centre of "
                                rf"latlong:128x64; ask for at most about \d+ lights or use a finer map", str(e)), str(e)
            failed.append(count)
        else:
            check_light_set(ls, big_env, "equal_area", count)
    assert failed, "the sweep was meant to reach counts where equal-area regions are empty"


@pytest.mark.parametrize("method", METHODS)
def test_count_beyond_k_zero_negative_or_not_integer_is_a_clear_error(method):
    env = lamp_env(LatLong(16, 8), 5)
    with pytest.raises(DomegaError, match=r"--count 129 is more than the map's 128 cells \(latlong:16x8\)"):
        build_lights(env, method, 129)
    for bad in (0, -4, 2.0, "8"):
        with pytest.raises(DomegaError, match="--count must be a positive integer"):
            build_lights(env, method, bad)


def test_unknown_method_names_the_choices():
    with pytest.raises(DomegaError, match=r"unknown --method 'median-cut'; use one of grid, .*median_cut"):
        build_lights(lamp_env(LatLong(8, 4), 1), "median-cut", 4)


@pytest.mark.parametrize("kind", SMALL_PARTITIONS)
@pytest.mark.parametrize("method", METHODS)
def test_every_builder_on_every_partition(kind, method):
    env = SMALL_PARTITIONS[kind]()
    for count in (1, 7, 64, env.partition.size // 8):
        check_light_set(build_lights(env, method, count, seed=1), env, method, count)


@pytest.mark.parametrize("part", [LatLong(16, 8), Cubemap(8), HEALPix(8)], ids=lambda p: p.spec)
@pytest.mark.parametrize("method", METHODS)
def test_count_k_is_exact_or_a_clear_error(part, method):
    # Splitting builders cut a (u, v) grid of bins; on a cube map or HEALPix several cell centres
    # share a bin, so K regions may be out of reach: the error must say so and what to do.
    env = lamp_env(part, 6)
    k = part.size
    try:
        ls = build_lights(env, method, k, seed=0)
    except DomegaError as e:
        assert method in ("median_cut", "median_cut_unweighted", "variance", "equal_area"), str(e)
        assert not isinstance(part, LatLong) or method == "equal_area", f"lat-long is its own grid: {e}"
        assert f"{k}" in str(e) and ("ask for fewer lights" in str(e) or "ask for at most" in str(e)), str(e)
    else:
        check_light_set(ls, env, method, k)


def test_a_two_cell_map():
    env = lamp_env(LatLong(2, 1), 1)
    for method in METHODS:
        for count in (1, 2):
            check_light_set(build_lights(env, method, count), env, method, count)
        with pytest.raises(DomegaError, match="more than the map's 2 cells"):
            build_lights(env, method, 3)


# ---- energy ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", SMALL_PARTITIONS)
@pytest.mark.parametrize("method", CONSERVING)
def test_box_builders_conserve_energy(kind, method):
    env = SMALL_PARTITIONS[kind]()
    for count in (1, 37, 200):
        ls = build_lights(env, method, count, seed=2)
        np.testing.assert_allclose(ls.total_power, env.power, rtol=ENERGY_RTOL)
        np.testing.assert_allclose(ls.env_power, env.power, rtol=EXACT_RTOL)
        assert ls.solid_angle.sum() == pytest.approx(FOUR_PI, rel=EXACT_RTOL)


def test_unweighted_median_cut_loses_the_weights_on_latlong():
    # seed Eq. 3: radiance times the arbitrary 4 pi / K in place of R Delta omega. On a lat-long
    # map the bright sky near the zenith is over-weighted and the equator under-weighted.
    env = sky_env(LatLong(64, 32))
    ls = build_lights(env, "median_cut_unweighted", 16)
    ratio = lum(ls.total_power) / env.luminance_power
    assert abs(ratio - 1.0) > 0.05, ratio  # measured: 0.882 (12% of the power is lost)
    np.testing.assert_allclose(ls.total_power, env.radiance.sum(axis=0) * FOUR_PI / env.partition.size, rtol=EXACT_RTOL)
    weighted = build_lights(env, "median_cut", 16)
    assert not np.array_equal(ls.selection.labels, weighted.selection.labels)


def test_unweighted_median_cut_is_exact_on_an_equal_area_partition():
    # seed Sec. 2, condition 1: with every Delta omega_k = 4 pi / K, dropping the weights is exact.
    env = sky_env(HEALPix(16))
    np.testing.assert_array_equal(env.partition.solid_angles, FOUR_PI / env.partition.size)
    ls = build_lights(env, "median_cut_unweighted", 16)
    weighted = build_lights(env, "median_cut", 16)
    np.testing.assert_allclose(ls.total_power, env.power, rtol=EXACT_RTOL)
    np.testing.assert_allclose(ls.power, weighted.power, rtol=EXACT_RTOL)
    np.testing.assert_array_equal(ls.selection.labels, weighted.selection.labels)


def test_importance_weights_conserve_luminance_power():
    # w_l = 1 / (L p_k) with p_k = lum(R^Delta_k) / sum lum: each light carries sum lum / L.
    env = lamp_env(Cubemap(16), 7)
    for count in (1, 5, 64, 1000):
        ls = build_lights(env, "importance", count, seed=3)
        np.testing.assert_allclose(lum(ls.power), env.luminance_power / count, rtol=EXACT_RTOL)


# ---- determinism ----------------------------------------------------------------------------------

def _key(ls) -> np.ndarray:
    sel = ls.selection
    return sel.cells if sel.kind == "dirac" else sel.labels


@pytest.mark.parametrize("method", RANDOM_METHODS)
def test_random_builders_repeat_for_a_seed_and_differ_between_seeds(method):
    env = lamp_env(HEALPix(8), 8)
    a, b, c = (build_lights(env, method, 48, seed=s) for s in (11, 11, 12))
    np.testing.assert_array_equal(_key(a), _key(b))
    np.testing.assert_array_equal(a.power, b.power)
    np.testing.assert_array_equal(a.directions, b.directions)
    assert not np.array_equal(_key(a), _key(c))


@pytest.mark.parametrize("method", SEEDLESS_METHODS)
def test_deterministic_builders_ignore_the_seed(method):
    env = lamp_env(HEALPix(8), 8)
    a, b = (build_lights(env, method, 48, seed=s) for s in (11, 12))
    np.testing.assert_array_equal(_key(a), _key(b))
    np.testing.assert_array_equal(a.power, b.power)


# ---- S S^+ for Dirac selections (seed Sec. 3.1) ------------------------------------------------------

@pytest.mark.parametrize("kind", ["latlong", "cubemap", "healpix"])
@pytest.mark.parametrize("method", DISTINCT_DIRAC)
def test_dirac_selection_has_the_seeds_properties(kind, method):
    env = SMALL_PARTITIONS[kind]()
    k, count = env.partition.size, 37
    ls = build_lights(env, method, count, seed=4)
    sel = ls.selection
    s = sel.matrix.tocsc()
    assert s.shape == (k, count)
    assert set(np.unique(s.data)) == {1.0}  # property 1: only 1's (and 0's)
    np.testing.assert_array_equal(np.diff(s.indptr), 1)  # property 4: one 1 per column
    assert np.bincount(s.indices, minlength=k).max() == 1  # property 3: at most one 1 per row
    assert (sel.pinv() != s.T).nnz == 0  # the pseudo-inverse is the transpose
    p = sel.projector()
    assert (p != s @ s.T).nnz == 0
    d = p.diagonal()
    assert set(np.unique(d)) == {0.0, 1.0} and d.sum() == count  # property 5: I_K with K - L zeros
    assert p.count_nonzero() == count  # nothing off the diagonal
    np.testing.assert_array_equal(np.flatnonzero(d), np.sort(sel.cells))
    np.testing.assert_array_equal(sel.diagonal(), d)
    # The lights are the reduced lighting R^Delta S (seed Eq. 16).
    np.testing.assert_array_equal(ls.power, s.T @ env.irradiance)


@pytest.mark.parametrize("method", DISTINCT_DIRAC)
def test_dirac_diagnostics_count_the_ignored_energy(method):
    env = lamp_env(LatLong(64, 32), 9)
    ls = build_lights(env, method, 100, seed=5)
    e = lum(env.irradiance)
    diag = ls.selection.diagnostics(e, env.partition.solid_angles)
    kept = e[ls.selection.cells].sum() / e.sum()
    assert diag["kind"] == "dirac" and diag["pinv"] == "transpose"
    assert diag["diagonal_zeros"] == env.partition.size - 100
    assert diag["diagonal_zero_fraction"] == pytest.approx(1.0 - 100 / env.partition.size, rel=EXACT_RTOL)
    assert diag["power_on_zero_diagonal"] == pytest.approx(1.0 - kept, rel=EXACT_RTOL)
    assert diag["diagonal_deficit"] == pytest.approx(1.0 - kept, rel=EXACT_RTOL)
    assert diag["energy_kept"] == pytest.approx(kept, rel=EXACT_RTOL)
    assert diag["off_diagonal_mass"] == 0.0


def test_importance_selection_is_a_weighted_dirac_selection():
    env = lamp_env(LatLong(32, 16), 10)
    ls = build_lights(env, "importance", 50, seed=6)
    sel = ls.selection
    s = sel.matrix.toarray()
    np.testing.assert_array_equal(np.count_nonzero(s, axis=0), 1)  # one entry per column, at the sampled cell
    np.testing.assert_array_equal(np.argmax(s != 0, axis=0), sel.cells)
    np.testing.assert_allclose(s[sel.cells, np.arange(50)], sel.weights, rtol=0)
    np.testing.assert_array_equal(sel.pinv().toarray(), (s != 0).T.astype(float))  # S_delta^T
    np.testing.assert_allclose(ls.power, s.T @ env.irradiance, rtol=EXACT_RTOL)


def test_dirac_set_of_every_cell_is_the_identity():
    env = lamp_env(HEALPix(4), 11)
    k = env.partition.size
    ls = dirac_lights(np.random.default_rng(0).permutation(k), env, "all-cells")
    np.testing.assert_array_equal(ls.selection.projector().toarray(), np.eye(k))
    diag = ls.selection.diagnostics(lum(env.irradiance), env.partition.solid_angles)
    assert diag["diagonal_zeros"] == 0 and diag["energy_kept"] == pytest.approx(1.0, rel=EXACT_RTOL)


# ---- S S^+ for box selections (seed Sec. 3.2, Sec. 4) -------------------------------------------------

def pinv_by_definition(ls, env, kind: str) -> np.ndarray:
    """S^+ (L x K) written from the pseudo-inverses' definitions, not from ``member_weights``."""
    labels = ls.selection.labels
    k, count = env.partition.size, ls.count
    if kind == "count":
        w = np.ones(k)
    elif kind == "solid_angle":
        w = env.partition.solid_angles.copy()
    else:
        w = np.maximum(lum(env.irradiance), 0.0)
    out = np.zeros((count, k))
    for region in range(count):
        members = np.flatnonzero(labels == region)
        total = w[members].sum()
        out[region, members] = w[members] / total if total > 0 else 1.0 / len(members)
    return out


@pytest.mark.parametrize("part", [LatLong(16, 8), Cubemap(4), HEALPix(4)], ids=lambda p: p.spec)
@pytest.mark.parametrize("method", CONSERVING + ("median_cut_unweighted",))
def test_box_selection_and_its_three_pseudo_inverses(part, method):
    env = lamp_env(part, 12)
    count = 12
    ls = build_lights(env, method, count, seed=7)
    sel = ls.selection
    s = sel.matrix.toarray()
    assert set(np.unique(s)) == {0.0, 1.0}  # property 1
    np.testing.assert_array_equal(s.sum(axis=1), 1.0)  # property 3: exactly one 1 per row
    assert s.sum(axis=0).min() >= 1  # property 4: one or more 1's per column
    sa, e = env.partition.solid_angles, lum(env.irradiance)
    # The count average is the Moore-Penrose pseudo-inverse (S^T S)^-1 S^T.
    np.testing.assert_allclose(sel.pinv("count", sa, e).toarray(), np.linalg.pinv(s), rtol=0, atol=EXACT_RTOL)
    for kind in PSEUDO_INVERSES:
        sp = sel.pinv(kind, sa, e).toarray()
        np.testing.assert_allclose(sp, pinv_by_definition(ls, env, kind), rtol=EXACT_RTOL, atol=0)
        np.testing.assert_allclose(sp @ s, np.eye(count), rtol=0, atol=EXACT_RTOL)  # S^+ S = I_L
        p = sel.projector(kind, sa, e).toarray()
        np.testing.assert_allclose(p, s @ sp, rtol=0, atol=EXACT_RTOL)
        np.testing.assert_allclose(p @ p, p, rtol=0, atol=EXACT_RTOL)  # S S^+ is a projector
        np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=EXACT_RTOL)  # rows keep the energy
    if method != "median_cut_unweighted":
        np.testing.assert_allclose(ls.power, s.T @ env.irradiance, rtol=EXACT_RTOL)  # R^Delta S


def test_lighting_pseudo_inverse_reproduces_grey_lighting():
    # R^Delta S S^+_lighting = R^Delta when R^Delta is grey: the filter weights are R^Delta itself.
    part = LatLong(32, 16)
    rng = np.random.default_rng(13)
    env = EnvironmentMap(part, np.repeat(np.exp(rng.normal(0, 1.5, (part.size, 1))), 3, axis=1))
    ls = build_lights(env, "variance", 20)
    p = ls.selection.projector("lighting", part.solid_angles, lum(env.irradiance))
    np.testing.assert_allclose(p.T @ env.irradiance, env.irradiance, rtol=EXACT_RTOL)


@pytest.mark.parametrize("method", CONSERVING)
def test_box_with_dirac_brdf_moves_rows_off_the_diagonal(method):
    # seed Eq. 18 / 20: S_box S_delta^T has exactly one 1 per row, in the column of its region's
    # representative cell, so the diagonal holds a 1 only at the L representatives.
    env = lamp_env(Cubemap(8), 14)
    k, count = env.partition.size, 24
    ls = build_lights(env, method, count, seed=8)
    sel = ls.selection
    rep = sel.representative
    np.testing.assert_array_equal(sel.labels[rep], np.arange(count))  # each representative lies in its region
    p = sel.projector(pinv=None).toarray()
    np.testing.assert_array_equal(p, sel.matrix.toarray() @ sel.delta().toarray().T)
    assert set(np.unique(p)) == {0.0, 1.0}
    np.testing.assert_array_equal(p.sum(axis=1), 1.0)
    np.testing.assert_array_equal(np.argmax(p, axis=1), rep[sel.labels])
    np.testing.assert_array_equal(np.flatnonzero(np.diag(p)), np.sort(rep))
    e = lum(env.irradiance)
    diag = sel.diagnostics(e, env.partition.solid_angles, pinv=None)
    assert diag["diagonal_zeros"] == k - count
    assert diag["power_on_zero_diagonal"] == pytest.approx(1.0 - e[rep].sum() / e.sum(), rel=EXACT_RTOL)
    assert diag["off_diagonal_mass"] == pytest.approx(1.0 - e[rep].sum() / e.sum(), rel=EXACT_RTOL)
    assert diag["energy_kept"] == pytest.approx(1.0, rel=EXACT_RTOL)


def test_box_count_diagnostics_are_one_over_region_size():
    env = lamp_env(HEALPix(4), 15)
    ls = build_lights(env, "kmeans", 10, seed=9)
    sel = ls.selection
    sizes = np.bincount(sel.labels)
    np.testing.assert_allclose(sel.diagonal("count"), 1.0 / sizes[sel.labels], rtol=EXACT_RTOL)
    e = lum(env.irradiance)
    diag = sel.diagnostics(e, env.partition.solid_angles, pinv="count")
    deficit = (e * (1.0 - 1.0 / sizes[sel.labels])).sum() / e.sum()
    assert diag["power_on_zero_diagonal"] == 0.0 and diag["diagonal_zeros"] == 0
    assert diag["diagonal_deficit"] == pytest.approx(deficit, rel=EXACT_RTOL)
    assert diag["off_diagonal_mass"] == pytest.approx(deficit, rel=EXACT_RTOL)
    assert diag["energy_kept"] == pytest.approx(1.0, rel=EXACT_RTOL)


# ---- per-light attributes ---------------------------------------------------------------------------

@pytest.mark.parametrize("kind", SMALL_PARTITIONS)
@pytest.mark.parametrize("method", CONSERVING)
def test_box_light_attributes_from_their_definitions(kind, method):
    env = SMALL_PARTITIONS[kind]()
    count = 40
    ls = build_lights(env, method, count, seed=10)
    labels = ls.selection.labels
    d = env.directions
    w = np.maximum(lum(env.irradiance), 0.0)
    centroid = region_sums(labels, w[:, None] * d, count)
    centroid /= np.linalg.norm(centroid, axis=1, keepdims=True)
    np.testing.assert_allclose(ls.directions, centroid, rtol=0, atol=EXACT_RTOL)  # energy centroid
    np.testing.assert_allclose(np.linalg.norm(ls.directions, axis=1), 1.0, rtol=EXACT_RTOL)
    np.testing.assert_allclose(ls.power, region_sums(labels, env.irradiance, count), rtol=EXACT_RTOL)
    np.testing.assert_allclose(ls.solid_angle, region_sums(labels, env.partition.solid_angles, count), rtol=EXACT_RTOL)
    # spread: energy-weighted RMS of the angle 2 asin(|d - c| / 2) (the chord form, no arccos)
    ang = 2.0 * np.arcsin(np.clip(np.linalg.norm(d - centroid[labels], axis=1) / 2.0, 0.0, 1.0))
    spread = np.sqrt(region_sums(labels, w * ang ** 2, count) / region_sums(labels, w, count))
    np.testing.assert_allclose(ls.spread, spread, rtol=1e-9, atol=ANGLE_ATOL)
    assert np.all(ls.spread >= 0.0)
    # sharpness: the vMF concentration fitted by moments, rbar (3 - rbar^2) / (1 - rbar^2)
    # (a single cell is a point: infinitely sharp)
    rbar = np.linalg.norm(region_sums(labels, w[:, None] * d, count), axis=1) / region_sums(labels, w, count)
    single = np.bincount(labels, minlength=count) == 1
    assert np.all(np.isinf(ls.sharpness[single]))
    r = rbar[~single]
    np.testing.assert_allclose(ls.sharpness[~single], r * (3.0 - r ** 2) / (1.0 - r ** 2), rtol=1e-9)


@pytest.mark.parametrize("method", ("median_cut", "variance", "kmeans"))
def test_single_cell_regions_have_zero_spread_and_their_cells_direction(method):
    env = lamp_env(LatLong(16, 8), 16)
    ls = build_lights(env, method, env.partition.size)
    order = np.argsort(ls.selection.representative)
    np.testing.assert_array_equal(ls.selection.representative[order], np.arange(env.partition.size))
    np.testing.assert_array_less(ls.spread, ANGLE_ATOL)
    assert np.all(np.isinf(ls.sharpness))  # a single cell is a point
    np.testing.assert_allclose(ls.directions[order], env.directions, rtol=0, atol=EXACT_RTOL)
    np.testing.assert_array_equal(ls.power[order], env.irradiance)


@pytest.mark.parametrize("method", DIRAC_METHODS)
def test_dirac_light_attributes_are_those_of_the_sampled_cell(method):
    env = lamp_env(Cubemap(8), 17)
    ls = build_lights(env, method, 30, seed=11)
    cells = ls.selection.cells
    w = np.ones(30) if ls.selection.weights is None else ls.selection.weights
    np.testing.assert_array_equal(ls.directions, env.directions[cells])
    np.testing.assert_allclose(ls.power, env.irradiance[cells] * w[:, None], rtol=EXACT_RTOL)
    np.testing.assert_array_equal(ls.solid_angle, env.partition.solid_angles[cells])
    np.testing.assert_array_equal(ls.spread, 0.0)


def test_a_one_hot_map_gives_one_light_with_all_the_power():
    part = HEALPix(8)
    radiance = np.zeros((part.size, 3))
    hot = 123
    radiance[hot] = [3.0, 2.0, 1.0]
    env = EnvironmentMap(part, radiance)
    for method in CONSERVING:
        ls = build_lights(env, method, 16, seed=0)
        lit = np.flatnonzero(ls.power.sum(axis=1) > 0)
        assert len(lit) == 1, method
        np.testing.assert_allclose(ls.power[lit[0]], env.irradiance[hot], rtol=EXACT_RTOL)
        np.testing.assert_allclose(ls.directions[lit[0]], env.directions[hot], rtol=0, atol=EXACT_RTOL)
        assert ls.spread[lit[0]] < ANGLE_ATOL
        assert ls.selection.representative[lit[0]] == hot
        assert np.all(np.isfinite(ls.directions))
        np.testing.assert_allclose(np.linalg.norm(ls.directions, axis=1), 1.0, rtol=EXACT_RTOL)


def test_a_black_map_gives_finite_lights_and_importance_refuses_it():
    env = EnvironmentMap(Cubemap(8), np.zeros((Cubemap(8).size, 3)))
    for method in METHODS:
        if method == "importance":
            with pytest.raises(DomegaError, match="needs a map with positive power"):
                build_lights(env, method, 8)
            continue
        ls = build_lights(env, method, 8)
        assert ls.count == 8 and np.all(ls.power == 0.0)
        np.testing.assert_allclose(np.linalg.norm(ls.directions, axis=1), 1.0, rtol=EXACT_RTOL)
        if ls.selection.kind == "box":
            assert ls.solid_angle.sum() == pytest.approx(FOUR_PI, rel=EXACT_RTOL)


def test_selection_kinds_are_classes_with_the_recorded_kind():
    """A Dirac and a box selection are two classes of one base; ``kind`` (what lights.json and the
    reports record) stays 'dirac' / 'box', and each answers None for the other kind's arrays."""
    from domega.selection.matrix import BoxSelection, DiracSelection

    dirac = DiracSelection(5, 2, cells=np.array([1, 3]))
    box = BoxSelection(5, 2, labels=np.array([0, 0, 1, 1, 1]), representative=np.array([0, 4]))
    assert isinstance(dirac, Selection) and isinstance(box, Selection)
    assert (dirac.kind, box.kind) == ("dirac", "box")
    assert dirac.labels is None and dirac.representative is None
    assert box.cells is None and box.weights is None
    assert dirac.diagnostics(np.ones(5), np.ones(5))["pinv"] == "transpose"
    assert box.diagnostics(np.ones(5), np.ones(5))["pinv"] == "count"
    np.testing.assert_array_equal(box.projector(None).toarray(), box.matrix.toarray() @ box.delta().toarray().T)


@pytest.mark.parametrize("part", [LatLong(32, 16), HEALPix(8)], ids=lambda p: p.spec)
def test_split_regions_needs_cells_and_weights_not_a_map(part):
    """Any per-cell weight (here a one-channel density, as brdf-aggregate's BRDF mass) is split
    by its measure weights * Delta omega; a map's RGB radiance splits as its builders do."""
    from domega.selection.regions import split_map, split_regions

    grid = part.uv_grid(np.eye(3))
    density = 1.0 + np.maximum(part.directions[:, 1], 0.0) ** 4
    labels = split_regions(part.directions, part.solid_angles, density, 16, grid=grid, spec=part.spec)
    assert labels.shape == (part.size,) and np.unique(labels).size == 16
    grey = np.repeat(density[:, None], 3, axis=1)
    env = EnvironmentMap(part, grey)
    np.testing.assert_array_equal(split_map(env, 16), split_regions(env.directions, part.solid_angles, grey, 16,
                                                                  grid=grid, spec=part.spec))
