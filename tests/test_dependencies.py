"""Every third-party module that the package, the tests or the benchmarks import is declared.

A clean machine installs only what pyproject.toml names (``pip install -e ".[test]"`` in a fresh
virtual environment, as ``.ci/run`` does); a module that happens to be installed on a developer's
machine but is not declared passes there and fails for every user. This test reads every import
statement (top level and inside functions) under src/, tests/ and bench/ and checks that its
distribution, found from the installed metadata, is declared in ``[project] dependencies`` or an
extra.
"""

from __future__ import annotations

import ast
import importlib.metadata
import re
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("src", "tests", "bench")

#: import name -> distribution, for modules whose distribution is not in the installed metadata
#: map (namespace packages, or a module that is not installed here: its test is skipped there)
KNOWN = {"PIL": "pillow", "OpenImageIO": "openimageio", "OpenEXR": "openexr", "Imath": "openexr",
         "mitsuba": "mitsuba", "drjit": "drjit", "distributed": "dask", "mpl_toolkits": "matplotlib"}


def _canonical(name: str) -> str:
    """PEP 503 normalised distribution name."""
    return re.sub(r"[-_.]+", "-", name).lower()


def declared() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project.get("dependencies", []))
    for extra in project.get("optional-dependencies", {}).values():
        reqs += extra
    return {_canonical(re.split(r"[\s\[<>=!~;]", r, maxsplit=1)[0]) for r in reqs}


def local_modules() -> set[str]:
    """Names importable from the repository itself: the package, test and bench helpers, and the
    modules a test writes itself (a file name ``"name.py"`` spelled in its source)."""
    names = {p.name for p in (ROOT / "src").iterdir() if p.is_dir()}
    for folder in ("tests", "bench"):
        for path in (ROOT / folder).glob("*.py"):
            names.add(path.stem)
            names |= {Path(node.value).stem for node in ast.walk(ast.parse(path.read_text()))
                      if isinstance(node, ast.Constant) and isinstance(node.value, str)
                      and re.fullmatch(r"\w+\.py", node.value)}
    return names


def imported_modules() -> dict[str, str]:
    """Top-level module name -> first file importing it, over every absolute import."""
    found: dict[str, str] = {}
    for folder in SCANNED:
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    found.setdefault(name.split(".")[0], str(path.relative_to(ROOT)))
    return found


def third_party() -> dict[str, str]:
    local = local_modules()
    return {m: f for m, f in imported_modules().items()
            if m not in sys.stdlib_module_names and m not in local and m != "__future__"}


def distributions(module: str) -> set[str]:
    dists = {_canonical(d) for d in importlib.metadata.packages_distributions().get(module, [])}
    if module in KNOWN:
        dists.add(_canonical(KNOWN[module]))
    return dists


def test_scan_finds_the_known_imports():
    # Guard the scanner itself: these are imported today (numba in src, pytest in tests, an
    # import inside a function in tests/test_report_browser.py).
    mods = third_party()
    assert {"numpy", "numba", "pytest", "PIL", "OpenImageIO"} <= set(mods)
    assert "domega" not in mods and "conftest" not in mods and "os" not in mods


@pytest.mark.parametrize("module", sorted(third_party()))
def test_import_is_declared(module):
    dists = distributions(module)
    assert dists, (f"cannot tell which distribution provides {module!r} (imported in "
                   f"{third_party()[module]}): add it to KNOWN in this test")
    assert dists & declared(), (f"{module!r} is imported in {third_party()[module]} but none of its "
                                f"distributions {sorted(dists)} is declared in pyproject.toml")


def test_ci_builds_a_fresh_virtual_environment():
    # A CI run inside the developer's environment hides undeclared dependencies.
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python3 -m venv --clear" in ci
    readme = (ROOT / "README.md").read_text()
    block = readme.split("```")[1]
    test_command = next(line.strip() for line in block.splitlines() if "pytest" in line)
    assert test_command in ci, "the README's test command must be what .ci/run runs"
