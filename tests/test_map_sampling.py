"""Sampling an environment map and its cells: seeded draws stay the same numbers, draws stay in their cells.

``environment.sampling.MapSampler`` and ``Partition.sample_in_cells`` are the one home of the
map strategy of ``mis-*`` and of the in-cell draws of ``brdf-aggregate``. A seed is part of a
result's contract (``--seed`` reproduces an estimate), so the draws for a given seed are pinned
here: the values below were computed by the code these functions replaced, and must come back
bit for bit (the same random numbers consumed in the same order, the same arithmetic).
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap
from domega.environment.sampling import MapSampler
from domega.estimator.local_frame import brdf_regions
from domega.sphere import Cubemap, HEALPix, LatLong, rotation_yaw

#: draws [0, 0] and [2, 4] of MapSampler.sample(default_rng(11), (3, 5)) on the map of ``pinned_map``
PINNED = {
    ("latlong", False): [[-0.5555898171557427, 0.822630788416563, 0.12082442229115933],
                         [-0.6529530400597643, 0.7274542987990724, -0.21086149633221732]],
    ("latlong", True): [[-0.10098780743394972, 0.822630788416563, 0.5595355651777888],
                        [-0.6108091163702839, 0.7274542987990724, 0.3126059284749775]],
    ("cubemap", False): [[0.7747494750821806, -0.25855891146906573, -0.5769840033829512],
                         [0.8833079102684809, -0.282308365858005, -0.37425809573569996]],
    ("cubemap", True): [[0.8698803736866628, 0.36150372081385695, -0.3355937951042734],
                        [0.9219897715257807, 0.14727995116879483, -0.358110984452525]],
    ("healpix", False): [[0.7168609794856705, 0.4895609907320906, 0.49642761047735734],
                         [0.8210064743960458, 0.5378286232245842, -0.19154305270649571]],
    ("healpix", True): [[0.7168609794856705, 0.4895609907320906, 0.49642761047735734],
                        [0.7259083205670195, 0.5659500232643889, 0.3908422716373026]],
}
PARTS = [LatLong(16, 8), Cubemap(4), HEALPix(2)]


def pinned_map(part) -> EnvironmentMap:
    rad = np.random.default_rng(7).random((part.size, 3))
    return EnvironmentMap(part, rad, to_world=rotation_yaw(30))


@pytest.mark.parametrize("compensation", [False, True], ids=["plain", "compensated"])
@pytest.mark.parametrize("part", PARTS, ids=lambda p: p.spec)
def test_map_sampler_reproduces_its_pinned_draws(part, compensation):
    sampler = MapSampler.build(pinned_map(part), compensation)
    d = sampler.sample(np.random.default_rng(11), (3, 5))
    assert d.shape == (3, 5, 3)
    want = PINNED[(part.kind, compensation)]
    assert d[0, 0].tolist() == want[0]
    assert d[2, 4].tolist() == want[1]


def test_brdf_regions_reproduce_their_pinned_draws():
    """brdf-aggregate's stratified draws go through ``LatLong.cell_angles``: same numbers as before.

    Re-pinned after the GGX point-and-pair split (CONV-GGXPAIR), which changes F_r by rounding only
    (at most 8.9e-16 relative, measured against the old kernel): the regions come in mirror pairs of
    equal BRDF mass (the sizes' multiset, 1 1 2 2 7 7 ... 112 112, is unchanged), and the order of two
    tied regions follows the last bit, so the labels of some mirror pairs and region 0's draw swapped."""
    r = brdf_regions(parse_brdf("ggx:alpha=0.2"), 0.6, 16, 4, res=16, seed=3, band=0.1)
    assert r.directions.shape == (16, 4, 3)
    assert r.directions[0, 0].tolist() == [-0.9166414810325508, -0.05106163253635604, 0.396435499082983]
    assert r.directions[5, 3].tolist() == [0.2629164364617385, -0.823626526802182, 0.5025080017134407]
    assert r.footprint[2, 1] == 0.009576473788005245
    assert np.bincount(r.labels).tolist() == [11, 11, 1, 1, 2, 112, 2, 77, 14, 32, 7, 14, 112, 32, 7, 77]
    assert sorted(np.bincount(r.labels).tolist()) == [1, 1, 2, 2, 7, 7, 11, 11, 14, 14, 32, 32, 77, 77, 112, 112]


@pytest.mark.parametrize("part", [LatLong(12, 5), Cubemap(3), HEALPix(2)], ids=lambda p: p.spec)
def test_in_cell_draws_land_in_their_cells(part):
    cells = np.arange(part.size).repeat(40).reshape(-1, 8)
    d = part.sample_in_cells(cells, np.random.default_rng(3))
    assert d.shape == cells.shape + (3,)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-14)
    assert np.array_equal(part.locate(d), cells)


def test_latlong_in_cell_draws_are_uniform_in_cos_theta_and_phi():
    """The closed form is the inverse CDF: the uniforms map linearly onto (phi, cos theta) of the cell."""
    part = LatLong(8, 4)
    cells = np.array([0, 9, 31])
    phi, cos = part.cell_angles(cells, np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.5, 1.0]))
    j, i = np.divmod(cells, part.width)
    np.testing.assert_allclose(phi, (i + [0.0, 0.5, 1.0]) * 2.0 * np.pi / part.width, rtol=1e-15)
    c0, c1 = np.cos(j * np.pi / part.height), np.cos((j + 1) * np.pi / part.height)
    np.testing.assert_allclose(cos, [c0[0], 0.5 * (c0[1] + c1[1]), c1[2]], rtol=1e-15, atol=1e-16)


# ---- the jitted draws of the MIS kernel -----------------------------------------------------------

def test_alias_table_reproduces_its_probabilities():
    """P(k) from the table, sum of kept mass and aliased mass over K, equals p_k; zero cells stay zero."""
    from domega.environment.sampling import alias_table

    rng = np.random.default_rng(2)
    p = rng.random(1000) ** 4
    p[[3, 500, 999]] = 0.0
    p /= p.sum()
    prob, alias = alias_table(p)
    got = prob.copy()
    np.add.at(got, alias, 1.0 - prob)
    np.testing.assert_allclose(got / p.size, p, rtol=1e-10, atol=1e-16)
    assert np.all(prob[[3, 500, 999]] == 0.0) and not np.isin([3, 500, 999], alias[prob < 1.0]).any()


def test_jitted_latlong_draws_match_the_partition():
    """latlong_point lands in its cell at LatLong.cell_angles' point; latlong_cell is LatLong.locate."""
    from domega.environment.sampling import latlong_cell, latlong_point, row_cos_edges
    from domega.sphere.frame import direction_from_cos_angles

    part = LatLong(24, 12)
    rng = np.random.default_rng(4)
    cells = rng.integers(0, part.size, 300)
    u = rng.random((2, 300))
    got = np.array([latlong_point(int(k), part.width, row_cos_edges(part.height), a, b) for k, a, b in zip(cells, *u)])
    phi, cos = part.cell_angles(cells, u[0], u[1])
    np.testing.assert_allclose(got, direction_from_cos_angles(cos, phi), rtol=0, atol=1e-15)
    assert np.array_equal(part.locate(got), cells)
    d = rng.normal(size=(2000, 3))
    d[:4] = [[0, 1, 0], [0, -1, 0], [0, 0, -1], [1e-300, 0, -1]]  # poles and the u = 0 seam
    want = part.locate(d)
    assert np.array_equal([latlong_cell(x, y, z, part.width, part.height) for x, y, z in d], want)
