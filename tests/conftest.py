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


class _TellWorkers:
    """xdist's hook (registered only where xdist is loaded): each worker parses only ``-n 2``, so
    it is told that the controller groups the tests."""

    @staticmethod
    def pytest_configure_node(node):
        node.workerinput["domega_loadgroup"] = node.config.option.dist == "loadgroup"


def pytest_configure(config):
    if getattr(config.option, "dist", "no") == "load" and getattr(config.option, "numprocesses", None):
        config.option.dist = "loadgroup"  # the controller's scheduler
        config.pluginmanager.register(_TellWorkers())
    if getattr(config, "workerinput", {}).get("domega_loadgroup"):
        config.option.loadgroup = True  # a worker: send the tests' groups


def pytest_collection_modifyitems(config, items):
    if not getattr(config.option, "loadgroup", False):
        return
    for item in items:
        if item.path.name not in SPREAD and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.path.name))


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
