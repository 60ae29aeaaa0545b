"""The public Python API (docs/api.md): its examples run, it is what the CLI writes, it is cheap to import."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import domega
from domega.environment.io import read_image, save_environment
from domega.environment.procedural import sky

API_DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", API_DOC.read_text(), flags=re.S)


def test_every_api_function_has_an_example():
    text = "\n".join(EXAMPLES)
    for name in domega.API:
        assert f"domega.{name}(" in text, name


@pytest.mark.parametrize("source", EXAMPLES, ids=[f"example{i}" for i in range(len(EXAMPLES))])
def test_api_example_runs(source, tmp_path, monkeypatch):
    """Each example of docs/api.md runs as it stands in an empty folder, and its assertions hold."""
    monkeypatch.chdir(tmp_path)
    exec(compile(source, str(API_DOC), "exec"), {"__name__": "__api_example__"})


def test_api_functions_have_numpydoc_docstrings():
    for name in domega.API:
        doc = getattr(domega, name).__doc__ or ""
        assert "Parameters\n    ----------" in doc and "Returns\n    -------" in doc, name


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_thing"):
        domega.no_such_thing  # noqa: B018


def _imported_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_import_domega_is_cheap():
    """`import domega` (and `domega --version`) must not pay for Numba, SciPy or NumPy."""
    heavy = {"numba", "scipy", "numpy", "matplotlib", "OpenImageIO"}
    assert not heavy & _imported_after("import domega")


def test_registries_are_cheap_to_import():
    """The estimator registry is read by `domega --help`: its import pulls in no numerics."""
    assert not {"numba", "scipy", "matplotlib", "numpy"} & _imported_after("import domega.estimator.registry")


@pytest.fixture(scope="module")
def small_map(tmp_path_factory) -> Path:
    return save_environment(tmp_path_factory.mktemp("api") / "sky.exr", sky(64, 32))


@pytest.mark.parametrize("extra", [
    [],
    ["--camera", "persp", "--model", "bilinear", "--yaw", "30"],
    ["--precision", "float32", "--subdivisions", "2"],
    ["--estimator", "mis-balance", "--count", "8", "--seed", "3"],
    ["--estimator", "sg-extent", "--samples", "8", "LIGHTS"],
    ["--estimator", "sec4-filter-lighting-cheap", "--samples", "2", "LIGHTS"],
], ids=["reference", "persp-bilinear-yaw", "float32", "mis", "sg-extent", "cheap-filter"])
def test_render_equals_the_cli_exr(cli, small_map, tmp_path, extra):
    """domega.render(...) is what `domega render` writes for the same arguments (one home)."""
    lights = None
    if "LIGHTS" in extra:
        lights = tmp_path / "lights.json"
        assert cli("lights", small_map, "--method", "median_cut", "--count", "8", "-o", lights).code == 0
        extra = [a for a in extra if a != "LIGHTS"] + ["--lights", str(lights)]
    out = tmp_path / "out.exr"
    r = cli("render", small_map, "--brdf", "ggx:alpha=0.3", "--res", "12", *extra, "-o", out)
    assert r.code == 0, r.err

    flags = dict(zip(extra[::2], extra[1::2]))
    env = domega.load_environment(small_map, yaw=float(flags.get("--yaw", 0.0)))
    kw = {"camera": flags.get("--camera", "ortho"), "model": flags.get("--model", "box"),
          "precision": flags.get("--precision", "float64"), "estimator": flags.get("--estimator"),
          "lights": flags.get("--lights"), "seed": int(flags["--seed"]) if "--seed" in flags else None}
    for name in ("subdivisions", "count", "samples"):
        if f"--{name}" in flags:
            kw[name] = int(flags[f"--{name}"])
    result = domega.render(env, "ggx:alpha=0.3", res=12, **kw)
    assert result.image.shape == (12, 12, 3)
    np.testing.assert_array_equal(read_image(out), result.image.astype(np.float32))


def test_render_is_the_reference_sum_of_the_reading_at_the_sphere_points(small_map):
    # Independent of the CLI (which calls render): the image holds, at the sphere's pixels, the
    # reference sum R^Delta F_r^T of the quadrature of the requested reading, and 0 off the sphere.
    from domega.environment import quadrature
    from domega.estimator.reference import reference
    from domega.shading import shading_points

    env = domega.load_environment(small_map, yaw=30.0)
    brdf = domega.parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")
    for model in ("box", "bilinear"):
        image = domega.render(env, brdf, res=10, model=model).image
        points = shading_points("ortho", 10)
        pixels = points.pixels
        expected = reference(quadrature(env, model), brdf, points).radiance
        flat = image.reshape(-1, 3)
        np.testing.assert_allclose(flat[pixels], expected, rtol=1e-12, atol=0.0)
        off = np.setdiff1d(np.arange(100), pixels)
        assert off.size and np.all(flat[off] == 0.0)
