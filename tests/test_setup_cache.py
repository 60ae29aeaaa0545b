"""The set-up cache (domega.environment.cache): the reference's tiling and the cut's light tree on disk.

A second process reuses an entry; a corrupted, truncated, garbage, wrong-version or wrong-key file is
rebuilt and overwritten, with results bitwise equal to a cold build; the key follows the map's yaw,
negative policy and reading; ``domega cache info|clear``; repeated cuts in one process build one tree.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, Quadrature, read
from domega.environment import quadrature as _quadrature
from domega.environment import cache as setup_cache
from domega.environment import tiling as grid_tilings
from domega.environment.io import load_environment, write_exr
from domega.estimator import reference as ref
from domega.estimator import grid_tree as gt
from domega.estimator.cut import cut
from domega.selection import tree as tr
from domega.shading import orthographic_sphere
from domega.sphere import LatLong

NAMES = ("order", "start", "end", "left", "right", "power", "power_abs", "centroid", "axis", "cos_beta", "sin_beta",
         "beta", "directions", "irradiance")


def quadrature(env: EnvironmentMap, model: str = "box") -> Quadrature:
    """The reading's quadrature held as arrays: the reference tiles it (k-d, cached on disk); a
    lat-long map's own box quadrature is streamed by the reference with no tiling (CONV-STREAM)."""
    return _quadrature(env, model).as_arrays()


def image(seed: int = 3, w: int = 64, h: int = 32) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.gamma(0.5, 1.0, size=(h, w, 3))
    img[3, 5] = 400.0  # a sun
    return img


def env_of(seed: int = 3) -> EnvironmentMap:
    return EnvironmentMap.from_image(LatLong(64, 32), image(seed))


@pytest.fixture
def disk(tmp_path, monkeypatch):
    """A fresh cache root, the disk used at every size, and counters of the builders' calls."""
    monkeypatch.setenv("DOMEGA_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(setup_cache, "SMALL", 0)
    calls = {"tree": 0, "tiling": 0}
    light_tree, block_tree, tile_order = tr.light_tree, tr.block_tree, ref.tile_order

    def counted_tree(*a, **k):
        calls["tree"] += 1
        return light_tree(*a, **k)

    def counted_block_tree(*a, **k):  # the cut's tree without a budget
        calls["tree"] += 1
        return block_tree(*a, **k)

    def counted_order(*a, **k):
        calls["tiling"] += 1
        return tile_order(*a, **k)

    monkeypatch.setattr(tr, "light_tree", counted_tree)
    monkeypatch.setattr(tr, "block_tree", counted_block_tree)
    monkeypatch.setattr(ref, "tile_order", counted_order)
    grid_build = gt.build

    def counted_grid_build(*a, **k):  # the cut's tree of a lat-long map under the box reading (issue 13)
        calls["tree"] += 1
        return grid_build(*a, **k)

    monkeypatch.setattr(gt, "build", counted_grid_build)
    tr._by_digest.clear()
    yield calls
    tr._by_digest.clear()


def new_process(quad: Quadrature) -> Quadrature:
    """What a second process sees: the same content in new objects, no in-process memo."""
    tr._by_digest.clear()
    return Quadrature(quad.directions.copy(), quad.irradiance.copy(), quad.model, quad.source)


def same_tree(a, b) -> None:
    for n in NAMES:
        x, y = getattr(a, n), getattr(b, n)
        assert x.dtype == y.dtype and np.array_equal(x, y), n
    assert (a.split, a.model, a.source) == (b.split, b.model, b.source)
    assert np.array_equal(a.packed, b.packed)


def same_tiling(a, b) -> None:
    for x, y in zip(a, b):
        assert x.dtype == y.dtype and np.array_equal(x, y)


def entry(kind: str):
    files = sorted(setup_cache.setup_dir().glob(f"{kind}-*"))
    assert len(files) == 1, files
    return files[0]


def test_a_second_process_reuses_the_entries(disk):
    quad = quadrature(env_of())
    tree, tiling = tr.quadrature_tree(quad), ref._tiling(quad, ref.TILE)
    assert disk == {"tree": 1, "tiling": 1}
    entry("tree"), entry("tiling")
    q2 = new_process(quad)
    same_tree(tr.quadrature_tree(q2), tree)
    same_tiling(ref._tiling(q2, ref.TILE), tiling)
    assert disk == {"tree": 1, "tiling": 1}  # both read from the disk


def test_repeated_cuts_in_one_process_build_one_tree(disk, monkeypatch):
    monkeypatch.setattr(setup_cache, "SMALL", 10**9)  # in-process sharing, with no disk at all
    env = env_of()
    brdf, points = parse_brdf("ggx:alpha=0.3"), orthographic_sphere(6)
    a = cut(env, brdf, points)
    b = cut(env, parse_brdf("lambert"), points, tol=0.05)
    quad = read(env).quadrature
    cut(quad, brdf, points)
    cut(quad, brdf, points, budget=5)
    cut(quad, brdf, points, budget=7)
    assert disk["tree"] == 2  # one block tree for the cuts without a budget, one full tree for those with one
    assert np.array_equal(a.radiance, cut(env, brdf, points).radiance) and b.cells == quad.size
    assert not setup_cache.setup_dir().exists()


def _break(path, how: str, other) -> None:
    data = path.read_bytes()
    if how == "flipped":
        b = bytearray(data)
        b[len(b) // 2] ^= 0x40
        path.write_bytes(bytes(b))
    elif how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        path.write_bytes(b"not a cache entry")
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "wrong-key":
        path.write_bytes(other.read_bytes())
    elif how == "checksum":  # a valid layout whose first array's bytes do not match the checksum
        lead = len(setup_cache.MAGIC) + 8
        n = int.from_bytes(data[len(setup_cache.MAGIC):lead], "little")
        spec = json.loads(data[lead:lead + n])["arrays"]
        b = bytearray(data)
        b[-(-(lead + n) // 64) * 64 + spec[sorted(spec)[0]][2]] ^= 0x01
        path.write_bytes(bytes(b))
    elif how == "extended":
        path.write_bytes(data + b"\0" * 64)
    elif how == "header":  # the header's JSON broken
        path.write_bytes(data.replace(b'"format"', b'"f\x00rmat"', 1))


@pytest.mark.parametrize("how", ["flipped", "truncated", "garbage", "empty", "wrong-key", "checksum", "extended",
                                 "header", "wrong-version"])
def test_a_bad_entry_is_rebuilt_and_overwritten(disk, how):
    env = env_of()
    brdf, points = parse_brdf("ggx:alpha=0.2"), orthographic_sphere(8)
    cold_ref = ref.reference(quadrature(env), brdf, points).radiance  # built cold, entries written
    cold_cut = cut(quadrature(env), brdf, points, tol=0.05)
    cold_tree = tr.quadrature_tree(quadrature(env))
    other = quadrature(env_of(seed=9))  # another map's entries, for "wrong-key"
    tr.quadrature_tree(other), ref._tiling(other, ref.TILE)
    files = {}
    quad = quadrature(env)
    for kind in ("tree", "tiling"):
        mine = setup_cache.path_of(kind, setup_cache.key(kind, quad, **(
            {"split": "median", "margin": tr.CONE_MARGIN, "code": setup_cache.code_digest(tr.__file__)}
            if kind == "tree"
            else {"tile": ref.TILE, "rule": "kd-widest-or-storage", "code": setup_cache.code_digest(ref.__file__),
                  "grid": setup_cache.code_digest(grid_tilings.__file__)})))  # the grid tilings' source too
        assert mine.exists()
        theirs = next(p for p in setup_cache.setup_dir().glob(f"{kind}-*") if p != mine)
        files[kind] = mine
        if how == "wrong-version":  # the same entry, written by another domega
            version = setup_cache._version
            setup_cache._version = lambda: "0.0.0-other"
            try:
                setup_cache.store(kind, mine.name[len(kind) + 1:-len(setup_cache.SUFFIX)], _arrays(kind, quad))
            finally:
                setup_cache._version = version
        else:
            _break(mine, how, theirs)
        assert setup_cache.load(kind, mine.name[len(kind) + 1:-len(setup_cache.SUFFIX)], _names(kind)) is None
    built = dict(disk)
    q2 = new_process(quad)
    same_tree(tr.quadrature_tree(q2), cold_tree)
    assert np.array_equal(ref.reference(q2, brdf, points).radiance, cold_ref)
    assert np.array_equal(cut(q2, brdf, points, tol=0.05).radiance, cold_cut.radiance)
    assert np.array_equal(cut(q2, brdf, points, tol=0.05).bound, cold_cut.bound)
    assert disk["tree"] == built["tree"] + 1 and disk["tiling"] == built["tiling"] + 1
    for kind, path in files.items():  # overwritten with a good entry
        assert setup_cache.load(kind, path.name[len(kind) + 1:-len(setup_cache.SUFFIX)], _names(kind)) is not None


def _names(kind):
    return tr._STORED if kind == "tree" else ("order", "axis", "sin")


def _arrays(kind, quad):
    return tr._tree_arrays(tr._build_tree(quad, "median")) if kind == "tree" else ref._build_tiling(quad, ref.TILE)


def test_results_are_the_same_with_and_without_the_cache(disk, monkeypatch):
    env = env_of(5)
    # the BRDF of test_cut_block's bound (its cut kernel on the block tree is compiled there: any BRDF
    # shows the cache changes nothing, and a lobe structure of its own cost 56 CPU-s cold)
    brdf, points = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"), orthographic_sphere(8)
    monkeypatch.setattr(setup_cache, "SMALL", 10**9)
    plain = (ref.reference(quadrature(env), brdf, points).radiance, cut(quadrature(env), brdf, points).radiance)
    monkeypatch.setattr(setup_cache, "SMALL", 0)
    for _ in range(2):  # written, then read
        q = new_process(quadrature(env))
        assert np.array_equal(ref.reference(q, brdf, points).radiance, plain[0])
        assert np.array_equal(cut(q, brdf, points).radiance, plain[1])
    assert disk["tree"] == 2 and disk["tiling"] == 2  # the uncached run and the first cached one


def test_the_key_follows_yaw_policy_and_reading(tmp_path, disk):
    img = image()
    img[10, 10] = -2.0  # a negative pixel: absorb and clamp differ
    path = tmp_path / "m.exr"
    write_exr(path, img)

    def k(**kw):
        model = kw.pop("model", "box")
        return setup_cache.key("tree", quadrature(load_environment(path, warn=False, **kw), model), split="median")

    keys = [k(), k(yaw=30.0), k(negative="clamp"), k(model="bilinear"), k(negative="keep")]
    assert len(set(keys)) == len(keys)
    assert k() == keys[0]  # and the same map, read again, the same key
    q = quadrature(load_environment(path, warn=False))
    assert setup_cache.key("tree", q, split="median") != setup_cache.key("tree", q, split="midpoint")
    assert setup_cache.key("tree", q, split="median") != setup_cache.key("tiling", q, split="median")


def test_an_unwritable_cache_only_means_no_reuse(tmp_path, disk, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("DOMEGA_CACHE", str(blocker))
    env = env_of()
    brdf, points = parse_brdf("ggx:alpha=0.3"), orthographic_sphere(6)
    a = cut(quadrature(env), brdf, points).radiance
    b = ref.reference(quadrature(env), brdf, points).radiance
    assert np.array_equal(cut(new_process(quadrature(env)), brdf, points).radiance, a)
    assert np.array_equal(ref.reference(quadrature(env), brdf, points).radiance, b)
    assert disk["tree"] == 2


CHILD = """
import sys, numpy as np
from domega.environment import cache as setup_cache
from domega.environment.io import load_environment
from domega.estimator import reference as ref
from domega.selection import tree as tr
from domega.brdf import parse_brdf
from domega.estimator.cut import cut
from domega.environment import quadrature
from domega.shading import orthographic_sphere
setup_cache.SMALL = 0
def refuse(*a, **k):
    raise SystemExit("built, not read: " + sys.argv[2])
if sys.argv[2] == "read":
    tr.light_tree = refuse
    tr.block_tree = refuse
    ref.tile_order = refuse
quad = quadrature(load_environment(sys.argv[1], warn=False)).as_arrays()  # the k-d tiled path
brdf, points = parse_brdf("ggx:alpha=0.2"), orthographic_sphere(8)
r = ref.reference(quad, brdf, points).radiance
c = cut(quad, brdf, points, tol=0.05).radiance
print(r.tobytes().hex()[:64], np.asarray(r).sum().hex(), np.asarray(c).sum().hex(), r.tobytes() == r.tobytes())
np.save(sys.argv[3], np.concatenate([r, c]))
"""


def test_a_real_second_process_reads_the_file(tmp_path):
    path = tmp_path / "m.exr"
    write_exr(path, image())
    env = {**os.environ, "DOMEGA_CACHE": str(tmp_path / "cache")}
    outs = []
    # A first process compiles the kernels (a freshly compiled kernel and its cached machine code may
    # differ in the last bit, whatever the set-up cache does); the entries it wrote are removed.
    for i, mode in enumerate(("write", "write", "read")):
        if i == 1:
            shutil.rmtree(tmp_path / "cache" / "setup")
            outs.clear()
        out = tmp_path / f"r{i}.npy"
        p = subprocess.run([sys.executable, "-c", CHILD, str(path), mode, str(out)], capture_output=True, text=True,
                           env=env, timeout=300)
        assert p.returncode == 0, p.stderr
        outs.append(np.load(out))
    assert np.array_equal(outs[0], outs[1])
    assert len(list((tmp_path / "cache" / "setup").glob("*"))) == 2


def test_cache_info_and_clear(tmp_path, monkeypatch, cli, disk):
    monkeypatch.setenv("DOMEGA_CACHE", str(tmp_path / "c"))
    r = cli("cache", "info")
    assert r.code == 0 and "total" in r.out and "(empty)" in r.out
    r = cli("cache", "clear")  # nothing there: fine
    assert r.code == 0, r.err
    quad = quadrature(env_of())
    tr.quadrature_tree(quad), ref._tiling(quad, ref.TILE)
    (tmp_path / "c" / "kernels").mkdir(parents=True)
    (tmp_path / "c" / "kernels" / "k.py").write_text("x = 1\n")
    r = cli("cache", "info", "--json")
    info = json.loads(r.out)
    assert r.code == 0 and info["kinds"]["tree"]["entries"] == 1 and info["kinds"]["tiling"]["entries"] == 1
    assert info["kinds"]["kernels"]["entries"] == 1 and info["entries"] == 3
    assert info["bytes"] == sum(p.stat().st_size for p in (tmp_path / "c").rglob("*") if p.is_file())
    r = cli("cache", "info")
    assert r.code == 0 and "tree" in r.out and "tiling" in r.out and "kernels" in r.out
    r = cli("cache", "clear", "--setup")
    assert r.code == 0 and "cleared 2 files" in r.out
    assert not (tmp_path / "c" / "setup").exists() and (tmp_path / "c" / "kernels" / "k.py").exists()
    r = cli("cache", "clear", "--kernels")
    assert r.code == 0 and not (tmp_path / "c" / "kernels").exists()
    tr.quadrature_tree(new_process(quad))
    r = cli("cache", "clear", "--all")
    assert r.code == 0 and "cleared 1 files" in r.out and not any((tmp_path / "c").rglob("*"))
    assert json.loads(cli("cache", "info", "--json").out)["entries"] == 0
