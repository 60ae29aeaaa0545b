"""The package's imports point one way: from the CLI down to the sphere, never back up.

Layers, lowest first: errors, files, progress bars, limits and compiled intrinsics; the sphere and its partitions; environment maps,
BRDFs (independent of each other) and scenes (meshes, cameras, rays); shading points; selection;
estimators; the engine bake; analysis; report; the public API; the CLI. A module may import its
own layer or lower ones. Kernel templates are read as text, never imported, and are left out.

One deliberate exception, checked here so it stays one: the estimator registry names a run
function of a higher layer by a dotted string (``_dotted("module:function")``, imported when it
runs), so that an engine's estimator is one registry entry (``split-sum``).
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "src" / "domega"
LAYERS = {"errors": 0, "files": 0, "progress": 0, "limits": 0, "intrinsics": 0, "sphere": 1, "environment": 2, "brdf": 2, "scene": 2, "shading": 3, "selection": 4,
          "estimator": 5, "engine": 5.5, "analysis": 6, "report": 7, "api": 8, "cli": 9, "__init__": 10, "__main__": 10}
#: pairs of one layer that must not import each other either
INDEPENDENT = {("brdf", "environment"), ("environment", "brdf")}
#: run functions the registry names by dotted path, from a layer above it: (file, module)
DOTTED = {("estimator/registry.py", "domega.engine.split_sum")}


def imports_of(path: Path) -> set[str]:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    package = ".".join(parts[:-1]) if parts[-1] != "__init__" else ".".join(parts[:-1])
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            name = node.module or ""
            found.add(importlib.util.resolve_name("." * node.level + name, package) if node.level else name)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {m for m in found if m == "domega" or m.startswith("domega.")}


def violations() -> list[tuple[str, str]]:
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        if "templates" in path.parts:
            continue
        me = path.relative_to(ROOT).with_suffix("").parts[0]
        for target in imports_of(path):
            if target == "domega":  # the package top: __version__ (its API names resolve lazily)
                continue
            them = target.split(".")[1]
            if LAYERS[them] > LAYERS[me] or (me, them) in INDEPENDENT:
                out.append((str(path.relative_to(ROOT)), target))
    return out


def dotted_references() -> set[tuple[str, str]]:
    """Every ``_dotted("module:function")`` call of the package: (file, module)."""
    out = set()
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "_dotted"
                    and node.args and isinstance(node.args[0], ast.Constant)):
                out.add((path.relative_to(ROOT).as_posix(), node.args[0].value.partition(":")[0]))
    return out


def test_the_dotted_run_functions_are_the_listed_exception():
    found = dotted_references()
    assert found == DOTTED, found
    for file, module in found:  # each names a real module of a layer above its caller
        assert (ROOT.parent / Path(*module.split("."))).with_suffix(".py").exists()
        assert LAYERS[module.split(".")[1]] > LAYERS[file.split("/")[0]]


def test_every_package_has_a_layer():
    tops = {p.stem if p.is_file() else p.name for p in ROOT.iterdir() if p.suffix == ".py" or p.is_dir()}
    assert tops - {"__pycache__"} <= set(LAYERS)


def test_no_import_points_up():
    assert violations() == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    # Guard the checker: a brdf module importing the estimator is reported.
    fake = tmp_path / "domega"
    (fake / "brdf").mkdir(parents=True)
    (fake / "brdf" / "bad.py").write_text("from ..estimator.reference import reference\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", fake)
    assert violations() == [("brdf/bad.py", "domega.estimator.reference")]


def test_help_and_version_import_no_healpy_matplotlib_dask_or_scipy_modules():
    # `domega --help` and `--version` build the whole parser; HEALPix (healpy pulls in astropy and
    # Matplotlib, 0.6 s) and SciPy's sparse and spatial modules are imported on first use only, so
    # they stay quick (Numba itself imports SciPy's top package when it is installed).
    import subprocess
    import sys

    code = ("import sys\nfrom domega.cli import main\n"
            "for argv in (['--help'], ['--version'], ['render', '--help']):\n"
            "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
            "print(sorted(m for m in ('healpy', 'matplotlib', 'dask', 'scipy.sparse', 'scipy.spatial') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"
