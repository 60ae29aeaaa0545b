"""Environment maps on partitions: R^Delta, conversion between partitions, rotation, readings.

Oracles: a constant map has power 4 pi L (seed Eq. 4 with Eq. 12); conversion conserves
sum R^Delta; a one-hot map stays a one-hot patch; symmetries of the partitions (yaw by 90 and
360 degrees) are exact permutations; and the bilinear reading against an independent integration
of Mitsuba 3's bilinear model.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

from domega.environment import EnvironmentMap, quadrature
from domega.environment.io import load_environment
from domega.environment.resample import resample
from domega.errors import DomegaError
from domega.sphere import Cubemap, HEALPix, LatLong, rotation_yaw

#: bound on the relative change of power after conversion; only float64 summation rounding remains (~1e-15)
POWER_RTOL = 1e-6
#: a permutation of cells read back through sub-cell sums: sum of s^2 exact sub-cell solid angles ~ 1e-15
PERMUTATION_RTOL = 1e-12
#: closed forms and exact quadratures evaluated in float64 over <= 1e5 terms
EXACT_RTOL = 1e-12

FOUR_PI = 4.0 * np.pi

PARTITIONS = [LatLong(64, 32), Cubemap(8), HEALPix(4)]


def random_env(part, seed: int, **kw) -> EnvironmentMap:
    """Radiance uniform in [0, 1) per cell and channel."""
    return EnvironmentMap(part, np.random.default_rng(seed).random((part.size, 3)), **kw)


def cell_radius(part, cell: int) -> float:
    """Largest angle from a cell's centre to its boundary (radians)."""
    b = part.boundary(cell, samples_per_edge=16)
    return float(np.arccos(np.clip(b @ part.directions[cell], -1, 1)).max())


# ---- the seed's quantities ------------------------------------------------------------------------

@pytest.mark.parametrize("part", [LatLong(1, 1), LatLong(3, 2), Cubemap(1), Cubemap(5), HEALPix(1), HEALPix(8)],
                         ids=lambda p: p.spec)
def test_constant_map_has_power_four_pi_L(part):
    level = np.array([0.5, 1.0, 2.0])
    env = EnvironmentMap(part, np.tile(level, (part.size, 1)))
    np.testing.assert_allclose(env.power, FOUR_PI * level, rtol=EXACT_RTOL)
    assert env.luminance_power == pytest.approx(FOUR_PI * level @ [0.2126, 0.7152, 0.0722], rel=EXACT_RTOL)


def test_irradiance_is_radiance_times_solid_angle_and_read_only():
    env = random_env(LatLong(8, 4), seed=1)
    # seed Eq. 12: R^Delta_k = R_k Delta omega_k
    np.testing.assert_array_equal(env.irradiance, env.radiance * env.partition.solid_angles[:, None])
    for a in (env.radiance, env.irradiance, env.to_world, env.directions):
        with pytest.raises(ValueError):
            a.flat[0] = 1.0


def test_environment_rejects_bad_shapes_and_non_rotations():
    part = LatLong(4, 2)
    with pytest.raises(ValueError, match="shape"):
        EnvironmentMap(part, np.zeros((part.size, 2)))
    with pytest.raises(ValueError, match="does not match"):
        EnvironmentMap.from_image(part, np.zeros((4, 4, 3)))
    with pytest.raises(DomegaError, match="rotation"):
        EnvironmentMap(part, np.zeros((part.size, 3)), to_world=np.diag([1.0, 1.0, -1.0]))


# ---- conversion between partitions -----------------------------------------------------------------

@pytest.mark.parametrize("src", PARTITIONS, ids=lambda p: p.spec)
@pytest.mark.parametrize("target", [LatLong(32, 16), LatLong(9, 5), Cubemap(4), Cubemap(16), HEALPix(2), HEALPix(16)],
                         ids=lambda p: p.spec)
def test_conversion_conserves_power(src, target):
    env = random_env(src, seed=2)
    out = resample(env, target)
    assert out.partition == target
    np.testing.assert_allclose(out.power, env.power, rtol=POWER_RTOL)
    assert np.all(out.radiance >= 0.0)


def test_conversion_chain_conserves_power_with_rotation():
    env = random_env(LatLong(48, 24), seed=3).rotated(rotation_yaw(37.0))
    out = env
    for target in (Cubemap(12), HEALPix(8), LatLong(40, 20), Cubemap(5)):
        out = resample(out, target)
        np.testing.assert_allclose(out.power, env.power, rtol=POWER_RTOL)
    np.testing.assert_array_equal(out.to_world, np.eye(3))


@pytest.mark.parametrize("name", ["sky", "studio"])
@pytest.mark.parametrize("target", [Cubemap(64), HEALPix(32), LatLong(64, 32)], ids=lambda p: p.spec)
def test_conversion_of_a_shared_map_conserves_power(hdri_dir, name, target):
    env = load_environment(hdri_dir / f"{name}.exr", negative="keep", warn=False)  # signed values: a harder sum
    out = resample(env, target)
    np.testing.assert_allclose(out.power, env.power, rtol=POWER_RTOL)


@pytest.mark.parametrize("src", PARTITIONS, ids=lambda p: p.spec)
@pytest.mark.parametrize("target", [LatLong(16, 8), Cubemap(4), Cubemap(32), HEALPix(2), HEALPix(16)],
                         ids=lambda p: p.spec)
def test_one_hot_map_stays_one_hot_in_power(src, target):
    """A single lit cell lands, with all its power, only on target cells that can overlap it."""
    rng = np.random.default_rng(4)
    for cell in (0, src.size - 1, int(rng.integers(src.size))):
        radiance = np.zeros((src.size, 3))
        radiance[cell] = [1.0, 2.0, 3.0]
        env = EnvironmentMap(src, radiance)
        out = resample(env, target)
        np.testing.assert_allclose(out.power, env.power, rtol=POWER_RTOL)
        lit = np.nonzero(out.radiance[:, 0] > 0.0)[0]
        assert lit.size >= 1
        # Every lit target cell is within reach: centre distance <= sum of the two cells' radii.
        reach = cell_radius(src, cell) + max(cell_radius(target, int(k)) for k in lit)
        angle = np.arccos(np.clip(target.directions[lit] @ src.directions[cell], -1, 1))
        assert np.all(angle <= reach * (1 + 1e-9)), (cell, np.degrees(angle.max()), np.degrees(reach))
        # The colour is carried unchanged: the lit cells hold multiples of the source's (1, 2, 3).
        np.testing.assert_allclose(out.radiance[lit] / out.radiance[lit, :1], np.tile([1.0, 2.0, 3.0], (lit.size, 1)),
                                   rtol=EXACT_RTOL)


@pytest.mark.parametrize("part", PARTITIONS, ids=lambda p: p.spec)
@pytest.mark.parametrize("factor", [1, 2, 4])
def test_conversion_to_the_same_partition_is_the_identity(part, factor):
    env = random_env(part, seed=5)
    out = resample(env, part, factor=factor)
    np.testing.assert_allclose(out.radiance, env.radiance, rtol=PERMUTATION_RTOL)


# ---- rotation ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("part", PARTITIONS + [LatLong(7, 5), Cubemap(3)], ids=lambda p: p.spec)
def test_rotation_by_360_degrees_is_the_identity(part):
    env = random_env(part, seed=6)
    out = resample(env.rotated(rotation_yaw(360.0)), part)
    np.testing.assert_allclose(out.radiance, env.radiance, rtol=PERMUTATION_RTOL)


@pytest.mark.parametrize("part", PARTITIONS, ids=lambda p: p.spec)
@pytest.mark.parametrize("degrees", [90.0, -90.0, 180.0])
def test_quarter_turns_are_exact_permutations(part, degrees):
    """Yaw by multiples of 90 degrees maps cells onto cells in all three partitions."""
    env = random_env(part, seed=7)
    rot = rotation_yaw(degrees)
    out = resample(env.rotated(rot), part)
    moved = part.locate(part.directions @ rot.T)  # where each cell's centre goes
    np.testing.assert_allclose(out.radiance[moved], env.radiance, rtol=PERMUTATION_RTOL)


def test_yaw_turns_plus_z_towards_plus_x():
    """rotation_yaw(90) carries +Z to +X: in a lat-long map, u = 0.5 moves to u = 0.25 (CONV-LATLONG)."""
    np.testing.assert_allclose(rotation_yaw(90.0) @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-15)
    part = LatLong(64, 32)
    env = random_env(part, seed=8)
    out = resample(env.rotated(rotation_yaw(90.0)), part)
    np.testing.assert_allclose(out.image, np.roll(env.image, -16, axis=1), rtol=PERMUTATION_RTOL)


@pytest.mark.parametrize("part", PARTITIONS, ids=lambda p: p.spec)
def test_rotated_map_locates_rotated_directions(part):
    rng = np.random.default_rng(9)
    d = rng.standard_normal((20_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    rot = q * np.sign(np.linalg.det(q))
    env = random_env(part, seed=10)
    turned = env.rotated(rot)
    np.testing.assert_array_equal(turned.locate(d @ rot.T), env.locate(d))
    np.testing.assert_allclose(turned.directions, env.directions @ rot.T, atol=1e-15)
    k, direction, _ = turned.brightest()
    np.testing.assert_allclose(direction, rot @ env.brightest()[1], atol=1e-15)
    # Converting the turned map equals converting with the rotation given explicitly.
    np.testing.assert_array_equal(resample(turned, Cubemap(6)).radiance, resample(env, Cubemap(6), rotation=rot).radiance)


# ---- the two readings ----------------------------------------------------------------------------------

def mitsuba_bilinear_power(image: np.ndarray, nodes_theta: int = 12) -> np.ndarray:
    """Sum over the sphere of Mitsuba 3's bilinear model of a lat-long image (H, W, C), integrated numerically.

    Pixel (i, j) is the node u_i = (i + 1/2)/W, theta_j = j pi/(H - 1); radiance is bilinear in
    (u, theta) between nodes and periodic in u. Gauss-Legendre on every patch between node lines:
    3 points in u (the model is linear there), ``nodes_theta`` in theta (for L sin(theta)).
    """
    h, w = image.shape[:2]

    def model(u, theta):
        t = u * w - 0.5
        i0 = np.floor(t).astype(int)
        fu = t - i0
        s = theta * (h - 1) / np.pi
        j0 = np.minimum(np.floor(s).astype(int), h - 2)
        ft = s - j0
        i1 = (i0 + 1) % w
        i0 %= w
        top = (1 - fu)[..., None] * image[j0, i0] + fu[..., None] * image[j0, i1]
        bottom = (1 - fu)[..., None] * image[j0 + 1, i0] + fu[..., None] * image[j0 + 1, i1]
        return (1 - ft)[..., None] * top + ft[..., None] * bottom

    def nodes(breaks, n):
        x, wt = leggauss(n)
        a, b = breaks[:-1, None], breaks[1:, None]
        return (0.5 * (b - a) * x + 0.5 * (a + b)).ravel(), (0.5 * (b - a) * wt).ravel()

    u, wu = nodes(np.concatenate([[0.0], (np.arange(w) + 0.5) / w, [1.0]]), 3)
    theta, wt = nodes(np.linspace(0.0, np.pi, h), nodes_theta)
    values = model(u[None, :], theta[:, None])  # (T, U, C)
    # d omega = sin(theta) dtheta dphi, dphi = 2 pi du
    return 2.0 * np.pi * np.einsum("t,u,tuc->c", wt * np.sin(theta), wu, values)


@pytest.mark.parametrize("w, h", [(3, 2), (5, 4), (16, 8), (33, 17)])
@pytest.mark.parametrize("subdivisions", [2, 4])
def test_bilinear_power_matches_mitsuba_model(w, h, subdivisions):
    image = np.random.default_rng(13).random((h, w, 3))
    env = EnvironmentMap.from_image(LatLong(w, h), image)
    q = quadrature(env, "bilinear", subdivisions=subdivisions)
    assert q.model == "bilinear" and q.source == f"latlong:{w}x{h}"
    np.testing.assert_allclose(q.power, mitsuba_bilinear_power(image), rtol=EXACT_RTOL)
    np.testing.assert_allclose(np.linalg.norm(q.directions, axis=1), 1.0, atol=1e-15)


@pytest.mark.parametrize("node", [(0, 0), (0, 5), (7, 5), (7, 0), (5, 3)])
def test_bilinear_weight_of_each_node_matches_mitsuba_model(node):
    """Power is linear in the pixels: a one-hot node (top row, bottom row, both wrap columns) checks each weight."""
    w, h = 8, 6
    image = np.zeros((h, w, 3))
    image[node[1], node[0]] = [1.0, 0.5, 0.25]
    env = EnvironmentMap.from_image(LatLong(w, h), image)
    np.testing.assert_allclose(quadrature(env, "bilinear").power, mitsuba_bilinear_power(image), rtol=EXACT_RTOL)


@pytest.mark.parametrize("w, h", [(1, 2), (3, 2), (64, 32)])
@pytest.mark.parametrize("model, subdivisions", [("box", 1), ("box", 3), ("bilinear", 2), ("bilinear", 6)])
def test_constant_map_gives_four_pi_L_under_both_readings(w, h, model, subdivisions):
    level = np.array([0.25, 1.0, 3.0])
    env = EnvironmentMap.from_image(LatLong(w, h), np.broadcast_to(level, (h, w, 3)))
    q = quadrature(env, model, subdivisions=subdivisions)
    assert q.model == model
    np.testing.assert_allclose(q.power, FOUR_PI * level, rtol=EXACT_RTOL)


@pytest.mark.parametrize("part", PARTITIONS, ids=lambda p: p.spec)
def test_box_sub_cells_carry_the_cell_power(part):
    env = random_env(part, seed=14).rotated(rotation_yaw(20.0))
    q = quadrature(env, "box", subdivisions=2)
    assert q.size == 4 * part.size
    np.testing.assert_allclose(q.power, env.power, rtol=EXACT_RTOL)
    # Each sub-cell point lies in the cell whose radiance it carries.
    owner = env.locate(q.directions)
    sub_sa = q.irradiance[:, 0] / env.radiance[owner, 0]
    np.testing.assert_allclose(np.bincount(owner, weights=sub_sa, minlength=part.size), part.solid_angles, rtol=EXACT_RTOL)


def test_reading_errors_name_the_problem():
    env = random_env(Cubemap(2), seed=15)
    with pytest.raises(DomegaError, match="model box"):
        quadrature(env, "bilinear")
    with pytest.raises(DomegaError, match="unknown reading"):
        quadrature(env, "trilinear")
    with pytest.raises(DomegaError, match="even"):
        quadrature(random_env(LatLong(4, 2), seed=16), "bilinear", subdivisions=3)
    with pytest.raises(DomegaError, match="2 pixels high"):
        quadrature(random_env(LatLong(4, 1), seed=17), "bilinear")
