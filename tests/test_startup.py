"""Start-up: what each command imports (issue 13, item 3), checked on ``sys.modules`` of a fresh
process, not by timing (bench/bench_scale.py times it).

* ``domega --version`` and ``--help`` import neither NumPy nor Numba: the parser adds the
  arguments of the command named only, the others are stubs with their help line
  (``domega.cli.COMMANDS``), and the stubs say what the full parser says;
* ``info``, ``lights`` and ``render`` (box reading, the reference) import none of Dask,
  Matplotlib and SciPy, which they do not use: nothing of them beyond what Numba itself loads to run
  a compiled function (with SciPy installed it imports ``scipy`` for a version check and
  ``scipy.linalg.cython_blas`` for its BLAS check).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
#: libraries a command imports only when it uses them
HEAVY = ("dask", "matplotlib", "scipy")

_PROBE = """
import json, sys
from domega.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as e:  # --version and --help end in argparse's exit
    code = e.code
print("MODULES=" + json.dumps(sorted(sys.modules)))
raise SystemExit(code)
"""


def _modules(*argv: str, cwd: Path) -> tuple[int, set[str], str]:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}
    p = subprocess.run([sys.executable, "-c", _PROBE, *map(str, argv)], capture_output=True, text=True,
                       timeout=600, env=env, cwd=cwd)
    line = [x for x in p.stdout.splitlines() if x.startswith("MODULES=")]
    return p.returncode, set(json.loads(line[-1][len("MODULES="):])) if line else set(), p.stderr


#: what Numba itself imports to run a compiled function on arrays (its BLAS check loads scipy.linalg)
_NUMBA_PROBE = """
import json, sys
import numpy as np
from numba import njit
njit(lambda a: a.sum())(np.ones(3))
print(json.dumps(sorted(sys.modules)))
"""


def _heavy(mods: set[str], allowed: set[str]) -> list[str]:
    return sorted(m for m in mods - allowed if m.split(".")[0] in HEAVY)


def test_stub_commands_say_what_the_full_parser_says():
    from domega.cli import COMMANDS, build_parser

    full = build_parser()._subparsers._group_actions[0]
    helps = {a.dest: a.help for a in full._choices_actions}
    assert [(n, t) for n, _, t in COMMANDS] == [(n, helps[n]) for n in full.choices]
    for name, _, _ in COMMANDS:  # a parser for one command knows that command's arguments as the full one does
        one = build_parser(name)._subparsers._group_actions[0].choices[name]
        assert one.format_help() == full.choices[name].format_help()
    lazy = build_parser(None)
    assert lazy.format_help() == build_parser().format_help()


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_version_and_help_import_no_numerics(flag, tmp_path):
    code, mods, err = _modules(flag, cwd=tmp_path)
    assert code == 0, err
    tops = {m.split(".")[0] for m in mods}
    assert "domega" in tops and not tops & {"numpy", "numba", *HEAVY}, sorted(tops & {"numpy", "numba", *HEAVY})


def test_map_commands_import_no_dask_matplotlib_or_scipy(tmp_path):
    from domega.environment.io import write_exr

    # A small lat-long map with one negative pixel, so that `absorb` runs too.
    rng = np.random.default_rng(5)
    img = rng.uniform(0.1, 2.0, size=(32, 64, 3)).astype(np.float32)
    img[10, 20] = [-0.05, -0.02, -0.01]
    env = tmp_path / "map.exr"
    write_exr(env, img)
    runs = {
        "info": ("info", env, "--json"),
        "lights": ("lights", env, "--method", "median_cut", "--count", "8", "-o", tmp_path / "l.json"),
        "render": ("render", env, "--brdf", "lambert:albedo=0.5", "--res", "8", "-o", tmp_path / "r.exr"),
    }
    env_ = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    numba_only = subprocess.run([sys.executable, "-c", _NUMBA_PROBE], capture_output=True, text=True, timeout=300,
                                env=env_, check=True)
    allowed = set(json.loads(numba_only.stdout))
    for name, argv in runs.items():
        code, mods, err = _modules(*argv, cwd=tmp_path)
        assert code == 0, f"{name}: {err}"
        assert "numpy" in mods and "domega.environment.io" in mods  # the probe saw the command's imports
        assert not _heavy(mods, allowed), f"domega {name} imported {_heavy(mods, allowed)}"
