"""Partitions of the sphere: exact solid angles, cell lookup and cell boundaries.

Oracles: the seed's Eq. 4 (the weights tile the sphere, sum Delta omega = 4 pi), an independent
numerical integration of every kind of cell, ``locate`` of each centre, and random directions
checked against each cell's bounds written out here from the conventions (docs/conventions.md).
"""

from __future__ import annotations

import healpy as hp
import numpy as np
import pytest
from matplotlib.path import Path as PolygonPath
from numpy.polynomial.legendre import leggauss
from scipy.integrate import quad

from domega.sphere import Cubemap, HEALPix, LatLong, direction_from_angles, parse_partition

#: bound on |sum Delta omega / 4 pi - 1|; pairwise summation of K <= 8.4M terms of ~1e-16 error stays far below it
SUM_RTOL = 1e-12
#: bound per cell against numerical integration; Gauss-Legendre and adaptive quadrature here reach ~1e-15
CELL_RTOL = 1e-10
#: slack on analytic cell bounds: directions are normalised and projected in float64 (a few ulp)
BOUND_ATOL = 1e-12

FOUR_PI = 4.0 * np.pi

# Faces as CONV-CUBE states them: forward F, image-up U, image-right R (looking out of the cube).
CUBE_FACES = {
    0: ((1, 0, 0), (0, 1, 0), (0, 0, 1)),     # +X: right is +Z
    1: ((-1, 0, 0), (0, 1, 0), (0, 0, -1)),   # -X: right is -Z
    2: ((0, 1, 0), (0, 0, 1), (1, 0, 0)),     # +Y: up is +Z, right is +X
    3: ((0, -1, 0), (0, 0, -1), (1, 0, 0)),   # -Y: up is -Z, right is +X
    4: ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),    # +Z: right is -X
    5: ((0, 0, -1), (0, 1, 0), (1, 0, 0)),    # -Z: right is +X
}

SUM_PARTITIONS = [
    LatLong(1, 1), LatLong(2, 1), LatLong(3, 2), LatLong(7, 5), LatLong(512, 256), LatLong(4096, 2048),
    Cubemap(1), Cubemap(2), Cubemap(3), Cubemap(17), Cubemap(256), Cubemap(1024),
    HEALPix(1), HEALPix(2), HEALPix(64), HEALPix(512),
]


def random_directions(n: int, seed: int) -> np.ndarray:
    """n directions uniform on the sphere (normalised Gaussians)."""
    g = np.random.default_rng(seed).standard_normal((n, 3))
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def gauss_legendre(a: float, b: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the n-point Gauss-Legendre rule on [a, b]."""
    x, w = leggauss(n)
    return 0.5 * (b - a) * x + 0.5 * (b + a), 0.5 * (b - a) * w


# ---- seed Eq. 4: the weights tile the sphere ---------------------------------------------------

@pytest.mark.parametrize("part", SUM_PARTITIONS, ids=lambda p: p.spec)
def test_solid_angles_sum_to_four_pi(part):
    w = part.solid_angles
    assert w.shape == (part.size,)
    assert np.all(w > 0.0)
    assert abs(w.sum() - FOUR_PI) <= SUM_RTOL * FOUR_PI


@pytest.mark.parametrize("part", [LatLong(5, 3), Cubemap(4), HEALPix(2)], ids=lambda p: p.spec)
def test_cached_arrays_are_read_only(part):
    for a in (part.solid_angles, part.directions):
        with pytest.raises(ValueError):
            a[0] = 0.0


# ---- each cell against an independent integration -----------------------------------------------

@pytest.mark.parametrize("w, h", [(1, 1), (3, 2), (7, 5), (64, 32), (4096, 2048)])
def test_latlong_cell_solid_angle_by_quadrature(w, h):
    part = LatLong(w, h)
    rng = np.random.default_rng(11)
    rows = np.unique(np.concatenate([[0, 1, h // 2, h - 2, h - 1], rng.integers(0, h, 8)]).clip(0, h - 1))
    cols = rng.integers(0, w, rows.size)
    cells = rows * w + cols
    got = part.solid_angles_of(cells)
    for j, k, g in zip(rows, cells, got):
        # Integrate sin(theta) dtheta dphi over theta in [j pi/H, (j+1) pi/H], a 2 pi / W slice of phi.
        t, wt = gauss_legendre(j * np.pi / h, (j + 1) * np.pi / h, 16)
        p, wp = gauss_legendre(0.0, 2.0 * np.pi / w, 4)
        want = np.sum(wt * np.sin(t)) * np.sum(wp)
        assert abs(g - want) <= CELL_RTOL * want, (k, g, want)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 64, 1024])
def test_cubemap_texel_solid_angle_by_quadrature(n):
    part = Cubemap(n)
    rng = np.random.default_rng(12)
    edge = [0, n // 2, n - 1]
    rc = {(r, c) for r in edge for c in edge} | {tuple(v) for v in rng.integers(0, n, (6, 2))}
    for face in range(6):
        for r, c in sorted(rc):
            # Integrate the face's area element (1 + x^2 + y^2)^(-3/2) over the texel (CONV-CUBE bounds).
            x, wx = gauss_legendre(-1.0 + 2.0 * c / n, -1.0 + 2.0 * (c + 1) / n, 24)
            y, wy = gauss_legendre(1.0 - 2.0 * (r + 1) / n, 1.0 - 2.0 * r / n, 24)
            want = wx @ (1.0 + x[:, None] ** 2 + y[None, :] ** 2) ** -1.5 @ wy
            got = part.solid_angles_of(np.array([face * n * n + r * n + c]))[0]
            assert abs(got - want) <= CELL_RTOL * want, (face, r, c, got, want)


def _healpix_ring_length(part: HEALPix, cell: int, z: float, phi_c: float, grid: int = 1 << 14) -> float:
    """Length in phi of the ring cos(theta) = z inside ``cell``, found with ``part.locate`` only."""
    theta = np.arccos(z)

    def inside(t):
        return part.locate(direction_from_angles(theta, phi_c + np.asarray(t))) == cell

    # Find the pixel's phi-interval on a grid about its centre, then its two ends by bisection.
    t = np.linspace(-np.pi, np.pi, grid, endpoint=False)
    idx = np.nonzero(inside(t))[0]
    assert idx.size and np.all(np.diff(idx) == 1), f"ring z={z} meets pixel {cell} in {idx.size} grid points"
    step = 2.0 * np.pi / grid

    def end(a, b):  # a inside, b outside
        for _ in range(60):
            m = 0.5 * (a + b)
            a, b = (m, b) if inside(m) else (a, m)
        return 0.5 * (a + b)

    return end(t[idx[-1]], t[idx[-1]] + step) - end(t[idx[0]], t[idx[0]] - step)


@pytest.mark.parametrize("nside, cells", [(1, list(range(12))), (2, [0, 1, 3, 5, 16, 20, 30, 47])])
def test_healpix_pixel_solid_angle_by_integration(nside, cells):
    """Integrate each pixel's ring length in phi over z = cos(theta): d omega = dz dphi.

    The pixel is whatever ``HEALPix.locate`` assigns to it, so this checks lookup and equal area
    together. The ring length is smooth between the z of the pixel's corners and the polar-cap
    boundary |z| = 2/3, so those are the quadrature's breakpoints; bisection finds the ends of
    each ring to ~1e-16, and the result agrees with 4 pi / K to ~1e-15: 1e-10 holds with room.
    """
    part = HEALPix(nside)
    want = FOUR_PI / part.size
    for cell in cells:
        corners_z = hp.boundaries(nside, cell, step=1, nest=True)[2]
        lo, hi = corners_z.min(), corners_z.max()
        breaks = np.unique(np.clip(np.concatenate([corners_z, [-2 / 3, 2 / 3]]), lo, hi))
        _, phi_c = hp.pix2ang(nside, cell, nest=True)
        got = sum(quad(lambda z: _healpix_ring_length(part, cell, z, phi_c), a, b, epsabs=0.0, epsrel=1e-13,
                       limit=100)[0] for a, b in zip(breaks[:-1], breaks[1:]))
        assert abs(got - want) <= CELL_RTOL * want, (cell, got, want)


# ---- locate --------------------------------------------------------------------------------------

@pytest.mark.parametrize("part", [
    LatLong(1, 1), LatLong(2, 1), LatLong(3, 2), LatLong(7, 5), LatLong(2048, 1024),
    Cubemap(1), Cubemap(2), Cubemap(3), Cubemap(512),
    HEALPix(1), HEALPix(2), HEALPix(256),
], ids=lambda p: p.spec)
def test_locate_of_every_centre_is_its_cell(part):
    k = part.locate(part.directions)
    assert k.dtype == np.int64
    np.testing.assert_array_equal(k, np.arange(part.size))
    np.testing.assert_allclose(np.linalg.norm(part.directions, axis=1), 1.0, rtol=0, atol=1e-15)


@pytest.mark.parametrize("w, h", [(1, 1), (3, 2), (7, 5), (512, 256)])
def test_latlong_locate_within_cell_bounds(w, h):
    d = random_directions(100_000, seed=21)
    j, i = np.divmod(LatLong(w, h).locate(d), w)
    # CONV-LATLONG: theta from +Y, phi = atan2(x, -z) in [0, 2 pi).
    theta = np.arccos(np.clip(d[:, 1], -1, 1))
    phi = np.mod(np.arctan2(d[:, 0], -d[:, 2]), 2 * np.pi)
    assert np.all(theta >= j * np.pi / h - BOUND_ATOL) and np.all(theta <= (j + 1) * np.pi / h + BOUND_ATOL)
    assert np.all(phi >= i * 2 * np.pi / w - BOUND_ATOL) and np.all(phi <= (i + 1) * 2 * np.pi / w + BOUND_ATOL)


@pytest.mark.parametrize("n", [1, 2, 5, 64])
def test_cubemap_locate_within_texel(n):
    """A texel is a spherical quadrilateral bounded by great circles: d is on the inner side of all four."""
    d = random_directions(50_000, seed=22)
    face, rem = np.divmod(Cubemap(n).locate(d), n * n)
    row, col = np.divmod(rem, n)
    f, u, r = (np.array([CUBE_FACES[k][a] for k in range(6)], dtype=float)[face] for a in range(3))
    x0, x1 = -1 + 2 * col / n, -1 + 2 * (col + 1) / n
    y0, y1 = 1 - 2 * (row + 1) / n, 1 - 2 * row / n
    # Corners clockwise in (R, U), i.e. counter-clockwise seen from outside along F, since R x U = -F.
    corners = [f + x[:, None] * r + y[:, None] * u for x, y in ((x0, y0), (x0, y1), (x1, y1), (x1, y0))]
    for a, b in zip(corners, corners[1:] + corners[:1]):
        side = np.einsum("ij,ij->i", np.cross(a, b), d) / np.linalg.norm(np.cross(a, b), axis=1)
        assert np.all(side >= -BOUND_ATOL)


@pytest.mark.parametrize("nside", [1, 2, 16, 512])
def test_healpix_locate_uses_our_theta_phi(nside):
    """HEALPix's (theta, phi) are our polar angle from +Y and our lat-long azimuth (CONV-HEALPIX)."""
    d = random_directions(100_000, seed=23)
    theta = np.arccos(np.clip(d[:, 1], -1, 1))
    phi = np.mod(np.arctan2(d[:, 0], -d[:, 2]), 2 * np.pi)
    np.testing.assert_array_equal(HEALPix(nside).locate(d), hp.ang2pix(nside, theta, phi, nest=True))


def _inside_boundary(part, cell: int, d: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(inside, decided) for directions d against ``part.boundary(cell)``, in the gnomonic plane at the cell centre.

    Points within ``margin`` of the polygon are undecided: the polygon only samples curved edges.
    """
    c = part.directions[cell]
    e1 = np.cross(c, [0.3, 0.5, 0.7])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(c, e1)

    def plane(v):
        return np.stack([v @ e1, v @ e2], axis=-1) / (v @ c)[:, None]

    poly = plane(part.boundary(cell, samples_per_edge=64))
    poly = poly[np.r_[True, np.any(np.diff(poly, axis=0) != 0, axis=1)]]  # drop repeats (a pole)
    pts = plane(d)
    inside = PolygonPath(poly).contains_points(pts)
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.clip(np.einsum("pij,ij->pi", pts[:, None] - a[None], ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    dist = np.linalg.norm(pts[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)
    return inside, dist > margin


@pytest.mark.parametrize("part", [LatLong(12, 6), LatLong(40, 20), Cubemap(1), Cubemap(5), HEALPix(1), HEALPix(4)],
                         ids=lambda p: p.spec)
def test_random_directions_inside_boundary_of_located_cell(part):
    d = random_directions(4000, seed=24)
    cells = part.locate(d)
    decided_total = 0
    for cell in np.unique(cells):
        sel = d[cells == cell]
        inside, decided = _inside_boundary(part, int(cell), sel, margin=1e-3 * np.sqrt(part.solid_angles[cell]))
        assert np.all(inside[decided]), f"cell {cell}: {np.sum(~inside & decided)} directions outside its boundary"
        decided_total += decided.sum()
    assert decided_total >= 0.95 * len(d)


@pytest.mark.parametrize("part", [LatLong(12, 6), Cubemap(3), HEALPix(2)], ids=lambda p: p.spec)
def test_boundary_is_closed_and_unit(part):
    for cell in range(part.size):
        b = part.boundary(cell)
        np.testing.assert_allclose(b[0], b[-1], atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-14)


# ---- refinement and specs ------------------------------------------------------------------------

@pytest.mark.parametrize("part, factor", [(LatLong(7, 5), 3), (Cubemap(3), 4), (HEALPix(2), 4)], ids=str)
def test_refinement_splits_each_cell_exactly(part, factor):
    fine = part.refined(factor)
    parent = part.coarse_index(np.arange(fine.size), factor)
    # Every fine cell lies inside its parent, and the children's solid angles add up to the parent's.
    np.testing.assert_array_equal(part.locate(fine.directions), parent)
    np.testing.assert_array_equal(np.bincount(parent, minlength=part.size), np.full(part.size, factor ** 2))
    summed = np.bincount(parent, weights=fine.solid_angles, minlength=part.size)
    np.testing.assert_allclose(summed, part.solid_angles, rtol=CELL_RTOL)


@pytest.mark.parametrize("spec", ["latlong:512x256", "cubemap:128", "healpix:64"])
def test_parse_partition_round_trip(spec):
    assert parse_partition(spec).spec == spec


@pytest.mark.parametrize("spec", ["latlong:512", "cubemap:0", "healpix:3", "octa:4", "cubemap"])
def test_parse_partition_rejects_bad_specs(spec):
    from domega.errors import DomegaError

    with pytest.raises(DomegaError, match="partition"):
        parse_partition(spec)
