"""The compiled set-up (issue 13, item 1) against slow, obviously-correct NumPy twins.

* ``kd_nodes`` (the tile order of the reference and the median light tree): a recursive twin that
  sorts every node by (coordinate, index) and cuts it as the docstring says, node for node;
* ``absorb``: a brute-force twin that ranks every positive cell by (squared chord, index) for each
  negative cell, bit for bit, on lat-long (the windowed search), cubemap and HEALPix maps;
* the nearest-neighbour search: against a full sort of the distances.
"""

from __future__ import annotations

import numpy as np
import pytest

from domega.environment.kd import drop_positive, kd_nodes, nearest_positive, positive_counts, search_tree
from domega.environment.policies import apply_negative
from domega.sphere import Cubemap, HEALPix, LatLong


def _kd_twin(d: np.ndarray, tile: int) -> tuple[np.ndarray, list]:
    """(order, [(start, end, left, right)] per node) of the k-d split, by sorting."""
    order = np.arange(len(d))
    nodes = [[0, len(d), -1, -1]]
    stack = [0]
    while stack:
        node = stack.pop()
        lo, hi = nodes[node][:2]
        if hi - lo <= tile:
            continue
        idx = order[lo:hi]
        pts = d[idx]
        ext = pts.max(axis=0) - pts.min(axis=0)
        ax = int(np.argmax(ext))  # the first axis on a tie
        mid = lo + (-(-(hi - lo) // tile) // 2) * tile
        first = np.lexsort((idx, pts[:, ax]))  # by coordinate, then index
        part = idx[first]
        order[lo:mid] = np.sort(part[:mid - lo])  # the order inside a part is not pinned: compare sets
        order[mid:hi] = np.sort(part[mid - lo:])
        a = len(nodes)
        nodes += [[lo, mid, -1, -1], [mid, hi, -1, -1]]
        nodes[node][2:] = [a, a + 1]
        stack += [a + 1, a]
    return order, nodes


def _sets(order, start, end, n):
    return [frozenset(order[start[i]:end[i]].tolist()) for i in range(n)]


@pytest.mark.parametrize("part", [LatLong(64, 32), Cubemap(9), HEALPix(8)], ids=lambda p: p.spec)
@pytest.mark.parametrize("tile", [1, 64])
def test_kd_split_is_its_sorting_twin(part, tile):
    d = part.directions
    order, start, end, left, right, n = kd_nodes(d, tile, False)
    t_order, t_nodes = _kd_twin(d, tile)
    assert n == len(t_nodes)
    assert np.array_equal(left[:n], [x[2] for x in t_nodes]) and np.array_equal(right[:n], [x[3] for x in t_nodes])
    assert np.array_equal(start[:n], [x[0] for x in t_nodes]) and np.array_equal(end[:n], [x[1] for x in t_nodes])
    # Every node holds the same points (lat-long rows tie on y: the index decides, the same in both).
    assert _sets(order, start, end, n) == _sets(t_order, np.array([x[0] for x in t_nodes]),
                                                np.array([x[1] for x in t_nodes]), n)


def test_kd_split_does_not_depend_on_the_arrival_order():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    order, start, end, _, _, n = kd_nodes(d, 64, False)
    perm = rng.permutation(len(d))
    order2, start2, end2, _, _, n2 = kd_nodes(d[perm], 64, False)
    assert n == n2
    a = _sets(order, start, end, n)
    b = [frozenset(perm[list(s)].tolist()) for s in _sets(order2, start2, end2, n)]
    # Ties by index differ once the indices are permuted; without ties (random points) the sets agree.
    assert a == b


def test_nearest_positive_neighbours_match_a_full_sort():
    # The best-first search takes the positive points in the order of a full sort by (squared
    # chord, index), exact ties included, and stops at the first prefix whose weights reach the need;
    # the positive counts it prunes by stay true when points drop out.
    rng = np.random.default_rng(4)
    d = rng.normal(size=(5000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[100:200] = d[7]  # exact ties: decided by index
    weight = rng.uniform(-1, 1, size=len(d))
    tree = search_tree(d)
    count, parent, leaf_of = positive_counts(*tree[:5], weight)
    assert count[0] == (weight > 0).sum()
    for step, i in enumerate((0, 7, 150, 4999)):
        dist = ((d - d[i]) ** 2).sum(axis=1)
        pos = np.flatnonzero(weight > 0)
        want = pos[np.lexsort((pos, dist[pos]))]
        cum = np.cumsum(weight[want])
        for need in (1e-9, 0.5, 8.0, 150.0, 1e9):
            m = min(int(np.searchsorted(cum, need)) + 1, len(want))  # the first prefix reaching it
            n, avail, *_, idx, d2 = nearest_positive(d, *tree, count, weight, *d[i], need, np.empty(2),
                                                     np.empty(2, dtype=np.int64), np.empty(1, dtype=np.int64),
                                                     np.empty(1))
            assert n == m and np.array_equal(idx[:n], want[:m])
            assert np.array_equal(d2[:n], dist[want[:m]])
            assert avail == cum[m - 1]  # summed in the same order
        # points drop out (as drained cells do): the counts follow, and the search skips them
        for p in want[:40 * (step + 1):3]:
            if weight[p] > 0:
                weight[p] = 0.0
                drop_positive(count, parent, leaf_of, p)
        assert count[0] == (weight > 0).sum()


def _absorb_twin(irradiance: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Every negative cell (most negative first, ties by index) pays out of its nearest positive
    cells, ranked by (squared chord, index), the smallest set that can pay, each the same fraction."""
    e = np.array(irradiance, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    for c in range(3):
        col = e[:, c]
        neg = np.flatnonzero(col < 0.0)
        for i in neg[np.lexsort((neg, col[neg]))]:
            deficit = -col[i]
            d2 = ((d - d[i]) ** 2).sum(axis=1)
            pos = np.flatnonzero(col > 0.0)
            pos = pos[np.lexsort((pos, d2[pos]))]
            avail = np.cumsum(col[pos])
            m = min(int(np.searchsorted(avail, deficit)), len(pos) - 1)
            take = min(1.0, deficit / avail[m])
            col[pos[:m + 1]] *= 1.0 - take
            col[i] = 0.0
    return e


@pytest.mark.parametrize("part", [LatLong(96, 48), LatLong(512, 256), Cubemap(16), HEALPix(16)], ids=lambda p: p.spec)
def test_absorb_is_its_brute_force_twin(part):
    rng = np.random.default_rng(9)
    # Ringing around a few bright spots, blocks of equal values (upsampled pixels tie in distance).
    rad = rng.uniform(0.0, 1.0, size=(part.size, 3))
    for s in range(4):
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        ang = np.arccos(np.clip(part.directions @ c, -1, 1))
        rad[ang < 0.05] += 50.0
        ring = (ang >= 0.05) & (ang < 0.09)
        rad[ring] -= rng.uniform(0.5, 4.0, size=3)
    sa = part.solid_angles
    irr = rad * sa[:, None]
    want = _absorb_twin(irr, part.directions)
    want_rad = np.where(want == irr, rad, want / sa[:, None])
    got, rep = apply_negative(rad, sa, "absorb", "twin", warn=False, partition=part)
    assert np.array_equal(got, want_rad)
    got2, _ = apply_negative(rad, sa, "absorb", "twin", warn=False, directions=part.directions)  # every cell searched
    assert np.array_equal(got2, want_rad)


def test_absorb_window_grows_when_a_neighbourhood_is_wide():
    # One deep negative cell among faint positives: it must reach far past the first window (2 deg).
    part = LatLong(256, 128)
    rad = np.full((part.size, 3), 1e-3)
    rad[64 * 256 + 100] = -0.5  # pays out of about 2.4% of the sphere: a cap of about 18 degrees
    sa = part.solid_angles
    irr = rad * sa[:, None]
    want = _absorb_twin(irr, part.directions)
    got, rep = apply_negative(rad, sa, "absorb", "wide", warn=False, partition=part)
    assert np.array_equal(got, np.where(want == irr, rad, want / sa[:, None]))
    assert rep["absorb_max_angle_deg"] > 8.0


def test_a_reading_that_does_not_fit_is_refused_with_the_memory_it_needs(monkeypatch):
    import domega.limits as limits
    from domega.environment import EnvironmentMap, quadrature, read
    from domega.errors import DomegaError

    part = LatLong(256, 128)
    env = EnvironmentMap(part, np.ones((part.size, 3)))
    monkeypatch.setattr(limits, "available_memory", lambda: 1 << 20)  # 1 MiB free
    points = 4 * 256 * 127  # 2x2 sub-cells of the bilinear node patches
    need = f"{points * limits.READING_BYTES_PER_POINT / 2**20:.3g} MiB"  # 11.9 MiB
    q = quadrature(env, "bilinear")  # streamed by the reference: nothing per sub-cell, never refused (CONV-STREAM)
    with pytest.raises(DomegaError, match=f"{points:,} points and needs about {need}.*--model box"):
        q.irradiance  # its arrays, which other estimators need
    with pytest.raises(DomegaError, match="needs about .*--model box"):
        read(env, "bilinear")
    with pytest.raises(DomegaError, match=f"{4 * part.size:,} points"):
        quadrature(env, "box", 2)
    assert quadrature(env, "box").size == part.size  # the map's own cells are never refused
    monkeypatch.setattr(limits, "available_memory", lambda: None)  # unknown: no refusal
    assert quadrature(env, "bilinear").size == points
