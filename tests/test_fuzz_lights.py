"""Mutated lights.json files load into a valid light set or end in a DomegaError naming the file.

Hypothesis mutates valid lights.json files (a Dirac set, a box set with lobes and region labels,
a Voronoi-weighted Dirac set) at two levels: in the JSON tree (a number set to NaN, infinity, a
huge or negative value, a string, null, a boolean, a list or an object; a key dropped or renamed;
a value wrapped in a list or unwrapped from one; a list element dropped or doubled) and in the
bytes (flipped bits, overwritten, inserted or deleted bytes, truncation). Every file is read with
and without its map. It must either raise :class:`DomegaError` whose one-line message names the
file, or give a light set whose values are usable: finite unit directions, finite power and
extents, and, with the map, a selection inside the map's cells. No other exception, and no
warning but a DomegaWarning. Through the CLI, ``domega render --lights`` exits 0 or 2 with no
traceback. The default suite runs a few hundred cases; the ``slow`` test runs 10,000.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from domega.environment.procedural import sky
from domega.environment.resample import resample
from domega.errors import DomegaError, DomegaWarning
from domega.selection import build_lights, load_lights
from domega.sphere import LatLong

#: a mutated file must get its answer well within this (a hang detector, not a timing test)
ANSWER_SECONDS = 120.0
#: the loader's tolerance on |direction| (selection.lightset.DIRECTION_UNIT_ATOL)
UNIT_ATOL = 1e-6
SEEDS = ("dirac", "box", "voronoi")

#: what a JSON value may be replaced with
ODD_VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 10 ** 400, -(10 ** 400), 10 ** 9, -1, 0, -0.0, -1e-9,
              0.5, 2.0, 1e-300, "x", "", "NaN", None, True, False, [], {}, [1, 2, 3], [0.0, 0.0, 0.0],
              {"direction": [0, 0, 1]}]


def _env():
    return resample(sky(64, 32), LatLong(16, 8))


@pytest.fixture(scope="module")
def env():
    return _env()


@pytest.fixture(scope="module")
def seeds(env) -> dict[str, dict]:
    return {"dirac": build_lights(env, "grid", 5).to_dict(),
            "box": build_lights(env, "median_cut", 5).to_dict(),
            "voronoi": build_lights(env, "stratified", 5, seed=2, weights="voronoi").to_dict()}


# ---- mutations ---------------------------------------------------------------------------------

def _nodes(doc, path=()):
    """Every (path, value) in the tree, the root first."""
    yield path, doc
    if isinstance(doc, dict):
        for key, value in doc.items():
            yield from _nodes(value, path + (key,))
    elif isinstance(doc, list):
        for i, value in enumerate(doc):
            yield from _nodes(value, path + (i,))


def _parent(doc, path):
    for key in path[:-1]:
        doc = doc[key]
    return doc


json_ops = st.tuples(st.sampled_from(["set", "scale", "drop", "rename", "wrap", "unwrap", "double"]),
                     st.integers(0, 10 ** 6), st.sampled_from(range(len(ODD_VALUES))),
                     st.sampled_from([10.0, -1.0, 1.001, 0.0, 1e300, -1e-300]))
byte_ops = st.tuples(st.sampled_from(["flip", "set", "insert", "delete", "truncate"]),
                     st.floats(0.0, 1.0, allow_nan=False), st.integers(0, 255))


def mutate_json(doc, ops):
    """The document with each (op, node, value, factor) applied in order (a deep copy)."""
    doc = json.loads(json.dumps(doc))
    for op, which, value, factor in ops:
        nodes = list(_nodes(doc))
        path, node = nodes[which % len(nodes)]
        if op == "scale":
            if not isinstance(node, (int, float)) or isinstance(node, bool):
                continue
            try:
                new = node * factor
            except OverflowError:  # 10^400 * 10.0: no float holds it; keep the huge integer
                new = node * 10

        elif op == "set":
            new = json.loads(json.dumps(ODD_VALUES[value])) if not isinstance(ODD_VALUES[value], float) \
                else ODD_VALUES[value]
        elif op == "wrap":
            new = [node]
        elif op == "unwrap":
            if isinstance(node, list):
                new = node[0] if node else None
            elif isinstance(node, dict):
                new = next(iter(node.values()), None)
            else:
                continue
        else:  # drop, rename, double: the node within its parent
            if not path:
                continue
            parent, key = _parent(doc, path), path[-1]
            if op == "drop":
                del parent[key]
            elif op == "rename" and isinstance(parent, dict):
                parent[key + "_"] = parent.pop(key)
            elif op == "double" and isinstance(parent, list):
                parent.insert(key, json.loads(json.dumps(node)))
            continue
        if path:
            _parent(doc, path)[path[-1]] = new
        else:
            doc = new
    return doc


def mutate_bytes(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op, where, value in ops:
        if not b:
            break
        i = min(int(where * len(b)), len(b) - 1)
        if op == "flip":
            b[i] ^= 1 << (value % 8)
        elif op == "set":
            b[i] = value
        elif op == "insert":
            b[i:i] = bytes([value]) * (1 + value % 8)
        elif op == "delete":
            del b[i:i + 1 + value % 16]
        else:
            del b[i:]
    return bytes(b)


@st.composite
def mutated_files(draw):
    """(seed name, file bytes): JSON-level mutations, byte-level ones, or both."""
    seed = draw(st.sampled_from(SEEDS))
    level = draw(st.sampled_from(["json", "bytes", "both"]))
    j_ops = draw(st.lists(json_ops, min_size=1, max_size=4)) if level != "bytes" else []
    b_ops = draw(st.lists(byte_ops, min_size=1, max_size=4)) if level != "json" else []
    return seed, j_ops, b_ops


def _bytes(seeds, seed, j_ops, b_ops) -> bytes:
    return mutate_bytes(json.dumps(mutate_json(seeds[seed], j_ops)).encode(), b_ops)


# ---- the check -----------------------------------------------------------------------------------

def check_valid(ls, env=None) -> None:
    """A loaded light set that the estimators can use."""
    n = ls.count
    assert n >= 1
    assert ls.directions.shape == (n, 3) and ls.power.shape == (n, 3)
    assert np.isfinite(ls.directions).all() and np.isfinite(ls.power).all()
    assert np.abs(np.linalg.norm(ls.directions, axis=1) - 1.0).max() <= UNIT_ATOL
    for a in (ls.solid_angle, ls.spread):
        assert a.shape == (n,) and np.isfinite(a).all() and (a >= 0).all()
    assert ls.sharpness.shape == (n,) and not np.isnan(ls.sharpness).any() and (ls.sharpness >= 0).all()
    assert ls.env_power.shape == (3,) and np.isfinite(ls.env_power).all()
    assert isinstance(ls.params, dict) and isinstance(ls.method, str) and isinstance(ls.model, str)
    if ls.lobes is not None:
        lb = ls.lobes
        assert np.isfinite(lb.direction).all() and np.isfinite(lb.sigma).all() and np.isfinite(lb.power).all()
        assert ((lb.light >= 0) & (lb.light < n)).all()
    sel = ls.selection
    assert sel.count == n
    if env is not None and sel.size:
        k = env.partition.size
        assert sel.size == k
        if sel.kind == "box":
            assert sel.labels.shape == (k,) and sel.labels.min() >= 0 and sel.labels.max() < n
            assert sel.representative.shape == (n,) and ((sel.representative >= 0) & (sel.representative < k)).all()
            sel.diagnostics(env.irradiance.sum(axis=1), env.partition.solid_angles, None)
        else:
            assert ((sel.cells >= 0) & (sel.cells < k)).all()
        sel.diagnostics(env.irradiance.sum(axis=1), env.partition.solid_angles, "count")


def load_or_refuse(path: Path, env) -> str:
    """'ok' or 'error' for one file, read without and with its map; anything else fails the test."""
    outcome = []
    for with_env in (None, env):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a NumPy RuntimeWarning (overflow, invalid) fails the case
            warnings.simplefilter("ignore", DomegaWarning)  # "built on another map" is legal
            try:
                ls = load_lights(path, with_env)
            except DomegaError as exc:
                msg = str(exc)
                assert msg.startswith(f"{path}: "), f"the error does not name the file: {msg}"
                assert "\n" not in msg.strip(), f"the error is not one line: {msg!r}"
                outcome.append("error")
            else:
                check_valid(ls, with_env)
                outcome.append("ok")
        assert time.perf_counter() - t0 < ANSWER_SECONDS
    return outcome[1]


def _case(seeds, env, tmp_path, seed, j_ops, b_ops) -> str:
    path = tmp_path / "case.json"
    path.write_bytes(_bytes(seeds, seed, j_ops, b_ops))
    return load_or_refuse(path, env)


def test_mutations_change_the_files(seeds):
    # the mutators do something: a scaled direction, a dropped key, a truncated file
    d = mutate_json(seeds["dirac"], [("scale", 4, 0, 10.0)])  # root, lights, light 0, its direction, [0]
    assert d["lights"][0]["direction"][0] == 10.0 * seeds["dirac"]["lights"][0]["direction"][0]
    assert mutate_json(seeds["box"], [("drop", 1, 0, 1.0)]) != seeds["box"]
    data = json.dumps(seeds["box"]).encode()
    assert mutate_bytes(data, [("truncate", 0.5, 0)]) == data[:len(data) // 2]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_seeds_load(tmp_path, seeds, env, seed):
    path = tmp_path / "seed.json"
    path.write_text(json.dumps(seeds[seed]))
    assert load_or_refuse(path, env) == "ok"


def test_mutated_lights_json_load_or_fail_cleanly(seeds, env, tmp_path):
    outcomes = {"ok": 0, "error": 0}

    @settings(max_examples=400, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(case=mutated_files())
    def run(case):
        outcomes[_case(seeds, env, tmp_path, *case)] += 1

    run()
    assert sum(outcomes.values()) >= 400
    assert outcomes["ok"] > 0 and outcomes["error"] > 0, outcomes


def test_render_with_mutated_lights_exits_0_or_2(seeds, env, tmp_path):
    from domega.cli import main
    from domega.environment.io import save_environment

    map_file = save_environment(tmp_path / "m.exr", env)
    out = tmp_path / "o.exr"

    @settings(max_examples=30, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(case=mutated_files())
    def run(case):
        path = tmp_path / "cli.json"
        path.write_bytes(_bytes(seeds, *case))
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["render", str(map_file), "--brdf", "lambert:albedo=0.5", "--res", "4", "--lights", str(path),
                         "-o", str(out)])
        assert code in (0, 2), err.getvalue()
        assert "Traceback" not in err.getvalue()
        if code == 2:
            lines = err.getvalue().strip().splitlines()
            assert lines[-1].startswith("domega: error: ") and str(path) in lines[-1], err.getvalue()

    run()


@pytest.mark.slow
def test_ten_thousand_mutated_lights_json(seeds, env, tmp_path):
    outcomes = {"ok": 0, "error": 0}

    @settings(max_examples=2500, deadline=None, derandomize=False, database=None,
              suppress_health_check=list(HealthCheck))
    @given(case=mutated_files())
    def run(case):
        outcomes[_case(seeds, env, tmp_path, *case)] += 1

    for _ in range(4):  # 4 x 2500 cases: hypothesis caps one run's examples
        run()
    assert sum(outcomes.values()) >= 10_000
    print(f"10k lights.json fuzz: {outcomes}")
