"""Ctrl-C: ``render``, ``lights`` and ``compare`` stop with exit status 130 and one line.

Each command runs as a fresh process (``python -m domega``) in a session of its own; once it has
started working (its temporary output file exists, or compare has finished a map), SIGINT goes
to its whole process group, as a terminal's Ctrl-C does. Then: exit status 130, stderr exactly
``domega: interrupted``, no partial output, no temporary file, an existing output unchanged, and
every cache entry whole. An interrupted ``compare`` resumes: run again with the same arguments it
reuses the maps it finished and its rows are those of an uninterrupted run. Sizes are small and
timeouts generous, for a loaded 2-core machine.
"""

from __future__ import annotations

import ast
import glob
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_compare import DASK_ESTIMATORS

from domega.environment.io import write_exr
from domega.files import TEMP_PREFIX

REPO_ROOT = Path(__file__).resolve().parents[1]
#: how long a command may take to reach its work, and to stop after Ctrl-C (a loaded machine)
START_TIMEOUT, STOP_TIMEOUT = 300.0, 120.0
INTERRUPTED = "domega: interrupted"


def _sky(h: int, w: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = 0.2 + rng.random((h, w, 3))
    img[h // 4, w // 3] = 500.0
    return img


def _sigint_default() -> None:
    """In the child before it starts: SIGINT as a terminal's process has it. A harness started in the
    background by a non-interactive shell (`nohup ... &`) ignores SIGINT, its children inherit that,
    and Python then keeps it ignored: the command would rightly not stop, and the test would test the
    harness, not domega."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupt(argv: list, ready, env: dict | None = None, delay: float = 0.5):
    """Start ``python -m domega argv``, wait until ``ready()`` (or fail if it ends first), send
    SIGINT to its process group after ``delay`` s; (exit status, stdout, stderr)."""
    p = subprocess.Popen([sys.executable, "-m", "domega", *map(str, argv)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=REPO_ROOT, start_new_session=True,
                         env={**os.environ, **(env or {})}, preexec_fn=_sigint_default)
    try:
        t0 = time.monotonic()
        while not ready():
            if p.poll() is not None:
                out, err = p.communicate()
                pytest.fail(f"the command ended ({p.returncode}) before it could be interrupted: {err}")
            if time.monotonic() - t0 > START_TIMEOUT:
                pytest.fail("the command did not start working in time")
            time.sleep(0.05)
        time.sleep(delay)
        if p.poll() is not None:
            pytest.fail(f"the command finished ({p.returncode}) before the interrupt: make its work larger")
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=STOP_TIMEOUT)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return p.returncode, out, err


def temporaries(folder: Path) -> list[str]:
    return sorted(str(p) for p in Path(folder).rglob(f"{TEMP_PREFIX}*"))


def assert_interrupted(code: int, err: str) -> None:
    assert code == 130, err
    assert err.strip().splitlines() == [INTERRUPTED], err


def assert_kernel_cache_whole(cache: Path) -> None:
    """Every generated kernel in the cache is whole Python source, with no temporary file beside it."""
    for path in (cache / "kernels").glob("*.py"):
        ast.parse(path.read_text())
    assert temporaries(cache) == [] and not glob.glob(str(cache / "kernels" / "tmp*"))


@pytest.fixture(scope="module")
def big_map(tmp_path_factory) -> Path:
    """A 1024x512 map: enough cells that a render or a light set takes seconds."""
    return write_exr(tmp_path_factory.mktemp("maps") / "big.exr", _sky(512, 1024, 1))


def test_ctrl_c_during_render(big_map, tmp_path):
    cache = tmp_path / "cache"  # cold: the interrupt may land in the kernel's compilation
    out = tmp_path / "out"
    out.mkdir()
    (out / "r.exr").write_bytes(b"the old render")
    code, stdout, err = interrupt(
        ["render", big_map, "--brdf", "ggx:alpha=0.3", "--res", "192", "-o", out / "r.exr", "--png", out / "r.png"],
        lambda: bool(temporaries(out)), env={"DOMEGA_CACHE": str(cache)}, delay=1.0)
    assert_interrupted(code, err)
    assert stdout == ""
    assert (out / "r.exr").read_bytes() == b"the old render" and not (out / "r.png").exists()
    assert temporaries(out) == []
    assert_kernel_cache_whole(cache)
    # the next run with that cache is correct
    p = subprocess.run([sys.executable, "-m", "domega", "render", big_map, "--brdf", "ggx:alpha=0.3", "--res", "4",
                        "-o", out / "r.exr"], capture_output=True, text=True, cwd=REPO_ROOT, timeout=START_TIMEOUT,
                       env={**os.environ, "DOMEGA_CACHE": str(cache)})
    assert p.returncode == 0, p.stderr
    assert_kernel_cache_whole(cache)


def test_ctrl_c_during_lights(big_map, tmp_path):
    out = tmp_path / "out"
    # Interrupted while it works (loading, the tree, k-means: seconds), not when its temporaries
    # appear: those are written in the last tenth of a second, so an interrupt 0.3 s later raced the
    # end of the process (a SIGINT during interpreter finalization kills it with -2, not 130).
    code, stdout, err = interrupt(
        ["lights", big_map, "--method", "kmeans", "--count", "256", "-o", out / "l.json", "--gltf", out / "l.gltf"],
        lambda: True, delay=1.5)
    assert_interrupted(code, err)
    assert sorted(p.name for p in out.iterdir()) == []  # nothing written, no temporary file


COMPARE = ["--brdf", "lambert:albedo=0.5", "ggx:alpha=0.3", "--methods", "grid", "median_cut", "--counts", "4,16",
           "--res", "8", "--quiet"]


@pytest.fixture(scope="module")
def compare_maps(tmp_path_factory) -> list[str]:
    d = tmp_path_factory.mktemp("cmaps")
    # five: with one estimator of each family a map takes a fraction of a second, and the interrupt
    # must land before the last one is done
    return [str(write_exr(d / f"m{i}.exr", _sky(32, 64, 10 + i))) for i in range(5)]


def _assert_folder_after_interrupt(out: Path) -> None:
    assert not (out / "results.json").exists() and not (out / "results.csv").exists()
    assert temporaries(out) == []
    for ref in (out / "cache").glob("ref_*.npy"):
        assert np.load(ref).shape == (52, 3)  # whole: the 52 pixels of an 8x8 sphere, RGB
    for part in (out / "partial").glob("*.json"):
        assert json.loads(part.read_text())["rows"]


@pytest.mark.parametrize("estimators", [pytest.param(DASK_ESTIMATORS, id="one-per-family"),
                                        pytest.param(None, id="all", marks=pytest.mark.slow)])
def test_ctrl_c_during_compare_resumes_to_the_uninterrupted_rows(compare_maps, tmp_path, estimators):
    from test_compare import _assert_same_rows

    from domega.analysis.compare import SweepSpec, run_sweep
    from domega.estimator.registry import DEFAULT_ESTIMATORS

    out = tmp_path / "cmp"
    argv = ["compare", *compare_maps, *COMPARE, "--scheduler", "sync", "-o", out,
            *(["--estimators", *estimators] if estimators else [])]
    code, stdout, err = interrupt(argv, lambda: bool(glob.glob(str(out / "partial" / "*.json"))), delay=0.0)
    assert_interrupted(code, err)
    _assert_folder_after_interrupt(out)
    finished = len(list((out / "partial").glob("*.json")))
    assert 1 <= finished < len(compare_maps)

    p = subprocess.run([sys.executable, "-m", "domega", *map(str, argv)], capture_output=True, text=True,
                       cwd=REPO_ROOT, timeout=START_TIMEOUT)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    data = json.loads((out / "results.json").read_text())
    assert len(data["meta"]["resumed_maps"]) == finished
    assert not (out / "partial").exists() and temporaries(out) == []

    spec = SweepSpec(maps=tuple(compare_maps), brdfs=("lambert:albedo=0.5", "ggx:alpha=0.3"),
                     methods=("grid", "median_cut"), estimators=estimators or DEFAULT_ESTIMATORS, counts=(4, 16), res=8)
    whole = run_sweep(spec, tmp_path / "whole", scheduler="sync", progress=False)
    _assert_same_rows(data["rows"], whole)
    for name in os.listdir(tmp_path / "whole" / "images"):  # the report's images too
        with np.load(tmp_path / "whole" / "images" / name) as a, np.load(out / "images" / name) as b:
            assert a.files == b.files
            for k in a.files:
                np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-15)


def test_ctrl_c_during_compare_on_dask_workers(compare_maps, tmp_path):
    out = tmp_path / "cmp"
    argv = ["compare", *compare_maps, *COMPARE, "--scheduler", "local", "-o", out]
    code, stdout, err = interrupt(argv, lambda: bool(glob.glob(str(out / "partial" / "*.json"))), delay=0.0)
    assert_interrupted(code, err)  # no worker traceback, no Dask log line
    _assert_folder_after_interrupt(out)


def test_a_rerun_with_other_arguments_ignores_the_unfinished_rows(compare_maps, tmp_path):
    from domega.analysis import folder
    from domega.analysis.compare import SweepSpec, _map_key, run_sweep

    spec = SweepSpec(maps=tuple(compare_maps[:1]), brdfs=("lambert:albedo=0.5",), methods=("grid",),
                     estimators=("eq16-dirac",), counts=(4,), res=4)
    out = tmp_path / "cmp"
    fake = [{"map": "m0", "rel_l2": -1.0}]
    other = SweepSpec(**{**spec.__dict__, "counts": (8,)})
    folder.write_partial(out, _map_key(other, compare_maps[0]), fake)  # left by a run with other counts
    rows = run_sweep(spec, out, scheduler="sync", progress=False)
    assert all(r["rel_l2"] >= 0 for r in rows) and not (out / "partial").exists()
    folder.write_partial(out, _map_key(spec, compare_maps[0]), fake)  # left by this very run
    assert run_sweep(spec, out, scheduler="sync", progress=False) == fake


def test_an_interrupt_inside_an_import_is_an_interrupt(monkeypatch, capsys):
    # Ctrl-C while an extension module initialises reaches Python as that import's error, caused
    # by the KeyboardInterrupt (seen with scipy.spatial under load): 130 and one line, no traceback.
    import domega.cli as cli_module

    def interrupted_import(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    import domega.cli.info

    monkeypatch.setattr(domega.cli.info, "cmd_info", interrupted_import)  # read when the parser is built
    assert cli_module.main(["info", "x.exr"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == [INTERRUPTED]
