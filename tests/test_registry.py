"""The estimator and light-method registries are the one place each name is declared, and the
layers they feed (CLI help, compare, report colours, README) read them; the shared file helpers."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import numpy as np
import pytest

from domega.analysis import folder
from domega.estimator import registry
from domega.estimator.registry import BOX, FAMILIES, LIGHTS, NONE, REGISTRY
from domega.files import atomic_write, write_text
from domega.selection.methods import BOX as BOX_KIND
from domega.selection.methods import DIRAC, LIGHT_METHODS

ROOT = Path(__file__).resolve().parents[1]


def test_estimator_entries_are_consistent():
    for name, e in REGISTRY.items():
        assert e.name == name
        assert e.needs in (NONE, LIGHTS, BOX), name
        assert e.family is None or e.family in FAMILIES, name
        # compare labels a row by its family when there is no light set, by the method otherwise
        assert (e.family is None) == e.needs_lights, name
        assert not e.per_count or e.family is not None, name
        assert e.default_count is None or e.count is not None, name  # a default count means a count
        assert callable(e.run), name


def test_derived_names_keep_their_meaning():
    """The tuples other code imports are what they were before the registry (now derived from it)."""
    from domega.estimator import approximations as approx

    names = approx.ESTIMATORS
    assert names == tuple(REGISTRY)
    # split-sum (issue 14) bakes the map first and covers GGX + Lambert only: compare runs it when asked
    assert approx.DEFAULT_ESTIMATORS == tuple(n for n in names if n not in ("brdf-aggregate-exact", "split-sum"))
    assert approx.NEEDS_BOX == tuple(n for n in names if n.startswith(("eq18", "sec4")))
    assert approx.MONTE_CARLO == tuple(n for n in names if n.startswith("mis-"))
    assert approx.FROM_BRDF == ("brdf-aggregate", "brdf-aggregate-exact")
    assert approx.ADAPTIVE == ("cut",)
    assert approx.NEEDS_LIGHTS == tuple(
        n for n in names if n not in ("eq3-unweighted", "eq7-weighted") + approx.FROM_BRDF + approx.MONTE_CARLO
        + approx.ADAPTIVE + ("split-sum",))
    assert [n for n, e in REGISTRY.items() if e.reference] == ["eq7-weighted"]
    assert [n for n, e in REGISTRY.items() if e.samples_is_count] == ["sg-extent"]


def test_light_methods_registry_builds_what_it_declares():
    from domega.environment.procedural import sky
    from domega.selection import BOX_METHODS, DIRAC_METHODS, METHODS, build_lights

    assert METHODS == DIRAC_METHODS + BOX_METHODS == tuple(LIGHT_METHODS)
    env = sky(32, 16)
    for name, m in LIGHT_METHODS.items():
        assert m.kind in (DIRAC, BOX_KIND)
        ls = build_lights(env, name, 6, seed=1)
        assert ls.count == 6 and ls.method == name and ls.selection.kind == m.kind, name


def test_every_row_label_has_a_fixed_colour():
    """compare's rows are labelled by light method or estimator family; each has its own colour."""
    from domega.report.plots import METHOD_COLOURS

    labels = set(LIGHT_METHODS) | set(FAMILIES)
    assert labels <= set(METHOD_COLOURS)
    assert "light-tree" in METHOD_COLOURS
    assert len({METHOD_COLOURS[k] for k in labels}) == len(labels)


def test_cli_help_lists_every_estimator_and_method():
    from domega.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    render_help = " ".join(sub.choices["render"].format_help().split())
    lights_help = " ".join(sub.choices["lights"].format_help().split())
    for name, e in REGISTRY.items():
        assert name in render_help.replace("- ", "-"), name
        for option in ("count", "samples"):
            if getattr(e, option) is not None:
                assert name in registry.option_help(option)
    for name in LIGHT_METHODS:
        assert name in lights_help, name


def test_readme_tables_are_the_registries():
    """The README's estimator and light-method tables are generated from the registries."""
    import importlib.util

    from domega.selection import methods

    spec = importlib.util.spec_from_file_location("make_tables", ROOT / "docs" / "make_tables.py")
    make_tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_tables)
    readme = (ROOT / "README.md").read_text()
    assert registry.markdown() in readme and methods.markdown() in readme
    assert make_tables.render(readme) == readme, "README.md is stale: run python docs/make_tables.py"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(ROOT / "src").with_suffix("").parts[:-1]) if "src" in path.parts else ""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}
    return out


def test_nothing_below_the_cli_and_the_api_imports_them():
    src = ROOT / "src" / "domega"
    files = [p for p in src.rglob("*.py") if "cli" not in p.relative_to(src).parts]
    files += list((ROOT / "bench").glob("*.py"))
    for path in files:
        if path in (src / "__main__.py", src / "api.py"):
            continue
        top = {"domega.cli"} | ({"domega.api"} if path != src / "__init__.py" else set())  # __init__ resolves the API lazily
        bad = {m for m in _imports(path) if m in top or m.startswith(("domega.cli.", "domega.cli_", "domega.api."))}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_atomic_write_replaces_whole_or_not_at_all(tmp_path):
    target = tmp_path / "sub" / "a.json"
    write_text(target, "old", mode=0o644)
    assert target.read_text() == "old" and (os.stat(target).st_mode & 0o777) == 0o644

    def broken(tmp):
        Path(tmp).write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(target, broken)
    assert target.read_text() == "old"
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.json"]  # no temporary file left
    atomic_write(target, lambda tmp: Path(tmp).write_text("new"))
    assert target.read_text() == "new"


def test_folder_image_keys_round_trip():
    for method, est in (("all-cells", "eq7-weighted"), ("median_cut", "sec4-filter-count-cheap"),
                        ("monte-carlo", "mis-power"), ("light-tree", "cut")):
        assert folder.split_image_key(folder.image_key(method, est)) == (method, est)
    assert folder.pair_name("studio", "lambert:albedo=0.5+ggx:alpha=0.2") == "studio__lambert_albedo_0.5_ggx_alpha_0.2"


def test_compare_builds_each_light_set_once_per_map(tmp_path, monkeypatch):
    """A light set depends on the map, method and count only: one build serves every BRDF."""
    import domega.selection
    from domega.analysis.compare import SweepSpec, run_sweep
    from domega.environment.io import save_environment
    from domega.environment.procedural import sky

    path = save_environment(tmp_path / "sky.exr", sky(32, 16))
    built = []
    real = domega.selection.build_lights

    def counting(env, method, count, seed=0):
        built.append((env.name, method, count))
        return real(env, method, count, seed)

    monkeypatch.setattr(domega.selection, "build_lights", counting)
    spec = SweepSpec(maps=(str(path),), brdfs=("lambert:albedo=0.8", "ggx:alpha=0.3", "phong:exponent=20"),
                     methods=("median_cut", "grid"), estimators=("eq16-dirac", "sec4-filter-count"), counts=(2, 4),
                     res=4)
    rows = run_sweep(spec, tmp_path / "out", scheduler="sync", progress=False)
    assert sorted(built) == sorted({(b[0], b[1], b[2]) for b in built}) and len(built) == 4
    assert len(rows) == 3 * (2 * 2 + 1 * 2)  # per BRDF: both estimators on the box set, eq16 on the Dirac one
    assert np.all([r["map"] == "sky" for r in rows])


@pytest.fixture(scope="module")
def tiny_scene():
    from domega.brdf import parse_brdf
    from domega.environment.procedural import sky
    from domega.selection import build_lights
    from domega.shading import orthographic_sphere

    env = sky(32, 16)
    box = build_lights(env, "median_cut", 8)  # a box set serves both kinds of light-set estimators
    # Lambert + GGX with Schlick: test_cut's and test_mis's BRDF, so every estimator's kernel here is one
    # the suite compiles anyway (bitwise independence of unused inputs holds for any BRDF; a lobe
    # structure of its own cost 54 CPU-s for the cut alone, cold)
    return env, parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"), orthographic_sphere(4), {BOX: box, LIGHTS: box}


@pytest.mark.parametrize("name", list(REGISTRY))
def test_an_entry_without_a_meaning_for_count_or_samples_ignores_them(tiny_scene, name):
    """The registry declares what each estimator reads: an input it declares no meaning for
    (count or samples None) leaves its result unchanged, bit for bit."""
    from domega.estimator.approximations import estimate

    env, brdf, points, lights = tiny_scene
    e = REGISTRY[name]
    ls = lights.get(e.needs)
    base = estimate(name, env, brdf, points, ls, samples=4, seed=0, count=6).radiance
    if e.count is None:
        np.testing.assert_array_equal(estimate(name, env, brdf, points, ls, samples=4, seed=0, count=3).radiance, base)
    if e.samples is None or e.samples_is_count:  # sg-extent's alias is applied by render, not estimate
        np.testing.assert_array_equal(estimate(name, env, brdf, points, ls, samples=2, seed=0, count=6).radiance, base)
