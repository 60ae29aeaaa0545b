"""Shared fixtures: the real maps in ``../shared/data/hdri/`` and a CLI runner.

The shared maps live next to the repository, never inside it (``shared/data/hdri/README.md``).
Tests that need them take the ``hdri_map`` (one test per map) or ``hdri_dir`` fixture and are
skipped, with the reason, when the folder is absent.

Scheduling under ``-n 2`` (the README's ``python -m pytest -n 2 tests``). xdist's default ``load``
deals tests out in chunks, so one file's tests run on both workers: each worker then builds the
file's module-scoped set-up and compiles the file's kernel specialisations (on a cold kernel cache
both at once). Here ``load`` becomes ``loadgroup`` and every test is grouped by its file, so a file
runs on one worker; xdist starts the files with the most tests first. The files in ``SPREAD``
(independent tests of many seconds each, nothing shared) stay ungrouped: they are dealt out test
by test after the grouped files and fill the end of the run. ``--dist`` given on the command line
(other than ``load``) is kept.

Two refinements, both through public options and hooks (``--no-loadscope-reorder``, this file's
``pytest_collection_modifyitems``): the files in :data:`SHARED` that compile the same heavy kernel
specialisations form one group, so two workers do not compile those kernels at once on a cold cache
(neither finds the other's cache entry until it is written; other files can still share a
specialisation, and ``bench/bench_suite.py --compiles`` lists which); and the groups are dealt out costliest
first (:data:`COSTLIEST`, a cold run's seconds per file, ``bench/bench_suite.py``), then the rest by
their number of tests (xdist's own order), so no long group starts last and leaves one worker idle.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numba
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
HDRI_DIR = REPO_ROOT.parent / "shared" / "data" / "hdri"


def shared_maps() -> list[Path]:
    """The EXR files of the shared map folder, sorted; empty if the folder is absent."""
    return sorted(HDRI_DIR.glob("*.exr")) if HDRI_DIR.is_dir() else []


#: files whose tests go to the workers one by one (see the module docstring)
SPREAD = frozenset()

#: files sharing heavy kernel specialisations -> their one group (module docstring). From a cold
#: run's compile log (``bench/bench_suite.py --compiles``, 2026-12-15): test_cut and test_cut_grid
#: share 123 CPU-s of specialisations (the cut's GGX kernels on the block and grid trees, the tile pass
#: of a float64 map), test_cut and test_readings_estimators 49 (GGX's cut on a float64 grid tree),
#: test_generator and test_lights_cli 51; as separate groups the biggest two files started together
#: on the two workers and compiled the same kernels at once.
SHARED: dict[str, str] = {"test_cut.py": "cut", "test_cut_grid.py": "cut", "test_readings_estimators.py": "cut",
                          "test_generator.py": "generator", "test_lights_cli.py": "generator"}

#: groups of a cold ``-n 2`` run, costliest first (module docstring): the sums of the tests'
#: durations per file in the cold run of 2026-12-15 (docs/BENCHMARKS.md, "Test suite time",
#: session 9), 1461 s for the cut group down to 132 s for test_api, of 8200 s in all; the rest follow
#: by their number of tests. (test_interrupts comes late on purpose: its compare subprocess
#: compiles the cut's GGX kernel that test_cut compiles, and at the start both ran at once.)
COSTLIEST: tuple[str, ...] = ("cut", "test_setup_cache.py", "test_kernels.py", "generator", "test_cut_block.py",
                              "test_reference.py", "test_registry.py", "test_user_lobe.py", "test_scene.py",
                              "test_reference_bilinear_stream.py", "test_cut_visibility.py", "test_compare.py",
                              "test_mis.py", "test_api.py")


class _TellWorkers:
    """xdist's hook (registered only where xdist is loaded): each worker parses only ``-n 2``, so
    it is told that the controller groups the tests."""

    @staticmethod
    def pytest_configure_node(node):
        node.workerinput["domega_loadgroup"] = node.config.option.dist == "loadgroup"


def pytest_configure(config):
    if getattr(config.option, "dist", "no") == "load" and getattr(config.option, "numprocesses", None):
        config.option.dist = "loadgroup"  # the controller's scheduler
        config.option.loadscopereorder = False  # deal the groups in the order the workers collect them
        config.pluginmanager.register(_TellWorkers())
    if getattr(config, "workerinput", {}).get("domega_loadgroup"):
        config.option.loadgroup = True  # a worker: send the tests' groups


def pytest_collection_modifyitems(config, items):
    if not getattr(config.option, "loadgroup", False):
        return
    for item in items:
        if item.path.name not in SPREAD and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(SHARED.get(item.path.name, item.path.name)))
    items[:] = dealing_order(items)


def _group(item) -> str | None:
    m = item.get_closest_marker("xdist_group")
    return (m.args[0] if m.args else m.kwargs.get("name")) if m is not None else None


def dealing_order(items: list) -> list:
    """``items`` with each group's tests together, the groups of :data:`COSTLIEST` first in its
    order, then the others by their number of tests (most first; ungrouped tests last), each
    group's tests in their collected order (a stable sort: module set-ups run once)."""
    count: dict = {}
    first: dict = {}
    for i, item in enumerate(items):
        g = _group(item)
        count[g] = count.get(g, 0) + 1
        first.setdefault(g, i)
    rank = {g: i for i, g in enumerate(COSTLIEST)}

    def key(item):
        g = _group(item)
        if g is None:
            return (2, 0, 0)
        return (0, rank[g], 0) if g in rank else (1, -count[g], first[g])

    return sorted(items, key=key)


def pytest_generate_tests(metafunc):
    # One test per shared map; a single skipped case when there are none.
    if "hdri_map" in metafunc.fixturenames:
        maps = shared_maps()
        if maps:
            metafunc.parametrize("hdri_map", maps, ids=[p.stem for p in maps])
        else:
            metafunc.parametrize("hdri_map", [pytest.param(None, marks=pytest.mark.skip(
                reason=f"no shared maps in {HDRI_DIR}"))])


@pytest.fixture
def hdri_dir() -> Path:
    """The shared map folder; skips the test when it is absent."""
    if not shared_maps():
        pytest.skip(f"no shared maps in {HDRI_DIR}")
    return HDRI_DIR


@dataclass(frozen=True)
class CliResult:
    """Exit status and the two output streams of one ``domega`` run."""

    code: int
    out: str
    err: str


@pytest.fixture
def cli(capsys):
    """Run ``domega.cli.main(argv)`` in this process and capture what it prints."""
    from domega.cli import main

    def run(*argv: str) -> CliResult:
        capsys.readouterr()
        code = main([str(a) for a in argv])
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


@pytest.fixture(scope="session")
def cli_subprocess():
    """Run ``python -m domega ...`` as a user would: a fresh process, real stderr."""

    def run(*argv: str, timeout: float = 120.0) -> CliResult:
        env = {**os.environ, "PYTHONWARNINGS": "default"}
        p = subprocess.run([sys.executable, "-m", "domega", *[str(a) for a in argv]], capture_output=True,
                           text=True, timeout=timeout, env=env, cwd=REPO_ROOT)
        return CliResult(p.returncode, p.stdout, p.stderr)

    return run


@pytest.fixture
def numba_threads():
    """Skip without two Numba threads; restore Numba's thread count after the test."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs at least 2 Numba threads")
    before = numba.get_num_threads()
    yield
    numba.set_num_threads(before)
