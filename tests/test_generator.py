"""The one kernel generator (``domega.estimator.build.generate``), its templates and the slab runner.

* the placeholder import of a template is found and removed through the syntax tree, in any form
  (split over lines, aliased, relative, beside another statement on one line); a template without
  one, or one the generated sources do not satisfy, is refused with a message naming the template;
* the cache key (the generated text) follows the template's text and the helper modules it
  imports, so an edited template or helper never reuses stale machine code, while BRDFs of one
  lobe structure keep sharing one module;
* the placeholders fail loudly if a template is used without the generator, and the package
  never imports a template as a module;
* the templates are real files of the package, and no Numba kernel is kept in a string literal;
* ``run_slabs`` covers every point once and gives bitwise the same results on 1 and 2 threads.
"""

from __future__ import annotations

import ast
import importlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
from numba import njit

from domega.brdf import parse_brdf
from domega.errors import DomegaError
from domega.estimator import build
from domega.estimator.build import (PLACEHOLDERS, TEMPLATES, generate, generated_source, helper_digest,
                                    helper_modules, kernels, strip_placeholders)
from domega.estimator.parallel import run_slabs, slabs
from domega.estimator.templates import _placeholders

SRC = Path(build.__file__).resolve().parents[1]  # src/domega

#: a template of one kernel, evaluate(p, ci, co, cio, out), with its placeholder import in the slot
TEMPLATE = '''\
"""A test template."""

import numpy as np
from numba import njit

{imports}


@njit(cache=True, error_model="numpy")
def evaluate_one(p, ci, co, cio, out):
    for i in range(ci.shape[0]):
        r, g, b = {name}(p, ci[i], co[i], cio[i])
        out[i, 0] = r
        out[i, 1] = g
        out[i, 2] = b
    return np.sum(out)
'''


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A kernel cache of the test's own (generated modules are written under tmp_path)."""
    monkeypatch.setenv("DOMEGA_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache" / "kernels"


def write_template(path: Path, imports: str, name: str = "brdf") -> Path:
    path.write_text(TEMPLATE.format(imports=imports, name=name))
    return path


def dot_products(seed: int, count: int = 50):
    rng = np.random.default_rng(seed)
    ci, co = rng.uniform(-0.2, 1.0, count), rng.uniform(0.05, 1.0, count)
    return ci, co, rng.uniform(-1.0, 1.0, count)


# ---- placeholder removal -----------------------------------------------------------------------


@pytest.mark.parametrize("imports, name", [
    (f"from {PLACEHOLDERS} import brdf", "brdf"),
    (f"from {PLACEHOLDERS} import (\n    brdf,\n)  # the BRDF", "brdf"),
    (f"from {PLACEHOLDERS} import \\\n    brdf as f_r", "f_r"),
    (f"from {PLACEHOLDERS} import brdf as brdf", "brdf"),
    (f"import math; from {PLACEHOLDERS} import brdf as f_r; import cmath", "f_r"),
], ids=["one-line", "split-over-lines", "alias-continued", "alias-same-name", "beside-statements"])
def test_a_template_assembles_whatever_the_form_of_its_placeholder_import(cache, tmp_path, imports, name):
    # Every form assembles into a module whose kernel calls the generated BRDF: the same numbers
    # as the reference template's evaluate, to the last bit (one BRDF, one evaluation per input).
    brdf = parse_brdf("lambert:albedo=0.3/0.5/0.7+ggx:alpha=0.25,f0=0.04")
    path = write_template(tmp_path / "one.py", imports, name)
    body, needed = strip_placeholders(path.read_text(), str(path))
    assert needed == ["brdf"]
    assert PLACEHOLDERS not in body and "_placeholders" not in body
    assert ast.parse(body)  # still valid Python
    module = generate(brdf, path)
    ci, co, cio = dot_products(1)
    got, want = np.zeros((ci.size, 3)), np.zeros((ci.size, 3))
    module.evaluate_one(brdf.params(), ci, co, cio, got)
    # generate()'s defaults, as for the template above: kernels(brdf) also rewrites the lobes' square
    # roots (vector_sqrt, equal to within an ulp or so), so it is not the bitwise twin here.
    generate(brdf, "reference").evaluate(brdf.params(), ci, co, cio, want)
    np.testing.assert_array_equal(got, want)
    assert np.count_nonzero(want) > ci.size  # not trivially zero


def test_a_relative_placeholder_import_and_several_of_them_are_removed():
    text = ("from ._placeholders import brdf\nx = 1\n"
            f"from {PLACEHOLDERS} import (_NEEDS_NH,\n    brdf_interval as bi)\ny = 2\n")
    body, needed = strip_placeholders(text)
    assert needed == ["_NEEDS_NH", "brdf", "brdf_interval"]
    assert body == "x = 1\nbi = brdf_interval\ny = 2\n"


@pytest.mark.parametrize("text, message", [
    ("from numba import njit\nbrdf = None  # replaced by the generated BRDF\n", "no import of its placeholders"),
    (f"def f():\n    from {PLACEHOLDERS} import brdf\n", "at module level"),
    (f"from {PLACEHOLDERS} import *\n", "by name"),
    (f"import {PLACEHOLDERS}\n", "not their module"),
    ("from domega.estimator.templates import _placeholders\n", "not their module"),
], ids=["none", "nested", "star", "module", "module-from-package"])
def test_a_template_without_a_proper_placeholder_import_is_refused(text, message):
    with pytest.raises(DomegaError, match=message) as info:
        strip_placeholders(text, "my_template.py")
    assert "my_template.py" in str(info.value)


def test_placeholders_may_be_defined_in_any_top_level_binding():
    from domega.estimator.build import _defined_names

    text = "import a.b\nfrom c import d as e\nx, (y, *z) = 1, (2, 3)\nw: int = 4\ndef f(): pass\nclass K: pass\n"
    assert _defined_names(text) == {"a", "e", "x", "y", "z", "w", "f", "K"}


def test_a_placeholder_no_generated_source_defines_is_refused(cache, tmp_path):
    path = tmp_path / "needs_interval.py"
    path.write_text(f"from {PLACEHOLDERS} import brdf, brdf_interval\n\nKERNELS = (brdf, brdf_interval)\n")
    with pytest.raises(DomegaError, match=r"needs_interval\.py.*brdf_interval"):
        generate(parse_brdf("lambert:albedo=0.5"), path)
    with pytest.raises(DomegaError, match="no kernel template 'nonesuch'"):
        generate(parse_brdf("lambert:albedo=0.5"), "nonesuch")


# ---- the cache key ------------------------------------------------------------------------------


def test_the_cache_key_follows_the_template_text(cache, tmp_path):
    brdf = parse_brdf("lambert:albedo=0.5")
    path = write_template(tmp_path / "edited.py", f"from {PLACEHOLDERS} import brdf")
    first = generate(brdf, path)
    path.write_text(path.read_text().replace("return np.sum(out)", "return np.sum(out) + 0.0"))
    second = generate(brdf, path)
    assert Path(first.__file__) != Path(second.__file__)
    assert {p.name for p in cache.glob("edited_*.py")} == {Path(first.__file__).name, Path(second.__file__).name}
    # A comment is text too: it changes the key (a recompile, never a stale module).
    before = generated_source(brdf, path)
    path.write_text(path.read_text() + "# a comment\n")
    assert generated_source(brdf, path) != before


def test_the_cache_key_follows_the_helpers_a_template_imports(tmp_path, monkeypatch):
    # A template's helper is inlined into its kernels like a lobe: editing it must change the key.
    # Helpers reached through another module count too: the cut's template imports the intrinsics
    # directly, MIS's reaches them through environment.sampling.
    body, _ = strip_placeholders((TEMPLATES / "cut.py").read_text())
    assert {"domega.estimator.cut", "domega.intrinsics"} <= set(helper_modules([body], {"domega"}))
    assert "domega.estimator.cut" in helper_modules([body, "from domega.estimator import cut\n"], {"domega"})
    mis, _ = strip_placeholders((TEMPLATES / "mis.py").read_text())
    assert {"domega.environment.sampling", "domega.intrinsics"} <= set(helper_modules([mis], {"domega"}))
    pkg = tmp_path / "domega_test_gen_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text("from .deep import k\n\n\ndef scale():\n    return 2.0 * k()\n")
    (pkg / "deep.py").write_text("def k():\n    return 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    text = "import numpy as np\nfrom domega_test_gen_pkg.helper import scale\n"
    assert set(helper_modules([text], {"domega", "domega_test_gen_pkg"})) == {"domega_test_gen_pkg.helper",
                                                                              "domega_test_gen_pkg.deep"}
    before = helper_digest([text], {"domega_test_gen_pkg"})
    (pkg / "helper.py").write_text("from .deep import k\n\n\ndef scale():\n    return 3.0 * k()\n")
    changed = helper_digest([text], {"domega_test_gen_pkg"})
    assert changed != before
    (pkg / "deep.py").write_text("def k():\n    return 2.0\n")  # reached only through helper.py
    assert helper_digest([text], {"domega_test_gen_pkg"}) != changed
    # ... and the digest is in the generated text, so in the key.
    path = write_template(tmp_path / "helped.py", f"from domega.estimator.cut import cap_range\n"
                                                   f"from {PLACEHOLDERS} import brdf\nHELPER = cap_range")
    body, _ = strip_placeholders(path.read_text())
    brdf = parse_brdf("lambert:albedo=0.5")
    source = generated_source(brdf, path)
    assert f"# template helpers: {helper_digest([brdf.source(), body], {'domega'})}\n" in source
    assert helper_digest([body], {"domega"}) != helper_digest([], {"domega"})


USER_EMIT = '''\
from dataclasses import dataclass

import numpy as np

from domega.brdf import Lobe


@dataclass(frozen=True)
class Emitted(Lobe):
    """A lobe whose own ``emit`` calls a helper of another top-level module."""

    def params(self):
        return np.array([1.0])

    @property
    def spec(self):
        return "emitted"

    def emit(self, name, offset):
        imports = ["from domega_test_emit_helpers import shape"]
        src = (f"def {name}(p, ci, co, cio):\\n"
               f"    s = shape(ci) * p[{offset}] if (ci > 0.0 and co > 0.0) else 0.0\\n"
               "    return s, s, s\\n")
        return imports, src
'''


def test_the_cache_key_follows_what_a_lobes_own_emit_imports(cache, tmp_path, monkeypatch):
    # A user lobe may write its own ``emit`` that imports from a module outside its package: that
    # module is inlined into the kernel too, so editing it must change the key (else Numba would
    # reuse stale machine code).
    from domega.brdf import BRDF

    (tmp_path / "domega_test_emit_lobe.py").write_text(USER_EMIT)
    helper = tmp_path / "domega_test_emit_helpers.py"
    helper.write_text("from numba import njit\n\n\n@njit(inline='always')\ndef shape(c):\n    return c\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    user = importlib.import_module("domega_test_emit_lobe")  # the file written above

    brdf = BRDF((user.Emitted(),))
    before = generated_source(brdf, "reference")
    helper.write_text("from numba import njit\n\n\n@njit(inline='always')\ndef shape(c):\n    return c * c\n")
    assert generated_source(brdf, "reference") != before


def test_the_header_names_the_lobe_structure_not_the_parameters(cache):
    # BRDFs of one lobe structure share one compiled module: parameters are read from an array.
    a = parse_brdf("lambert:albedo=0.2+ggx:alpha=0.1,f0=0.04")
    b = parse_brdf("lambert:albedo=0.9/0.1/0.3+ggx:alpha=0.6,f0=0.9")
    for template in ("reference", "local_frame"):
        assert generated_source(a, template) == generated_source(b, template)
    assert generated_source(a, "reference") != generated_source(parse_brdf("lambert:albedo=0.2"), "reference")
    head = generated_source(a, "reference", precision="float32").splitlines()[:3]
    assert head[0].startswith("# generated by domega.estimator.build from the template reference.py")
    assert "Lambert+GGX in float32" in head[0] and head[1].startswith("# lobe sources: ")
    assert head[2].startswith("# template helpers: ")
    assert kernels(a) is kernels(b)


# ---- placeholders and templates -----------------------------------------------------------------


def test_the_placeholders_raise_if_used():
    with pytest.raises(_placeholders.UnassembledTemplate, match="placeholder of a kernel template"):
        _placeholders.brdf(np.zeros(3), 0.5, 0.5, 0.5)
    with pytest.raises(_placeholders.UnassembledTemplate, match="brdf_interval"):
        _placeholders.brdf_interval(np.zeros(3), np.zeros(1), 0.5, 0, 1, 0, 1, 0, 1, 0, 1)
    for flag in (_placeholders._NEEDS_RW, _placeholders._NEEDS_NH):
        with pytest.raises(_placeholders.UnassembledTemplate):
            bool(flag)


def test_a_template_imported_directly_fails_loudly():
    from domega.estimator.templates import reference as template

    with pytest.raises(Exception, match="brdf"):
        template.evaluate(np.zeros(3), np.zeros(2), np.ones(2), np.zeros(2), np.zeros((2, 3)))


def test_the_package_reads_the_templates_as_text_and_never_imports_them():
    code = textwrap.dedent('''
        import sys
        import numpy as np
        from domega.brdf import parse_brdf
        from domega.estimator import cut, local_frame, reference
        from domega.estimator.build import kernels
        kernels(parse_brdf("lambert:albedo=0.5"))
        local_frame._local_kernels(parse_brdf("lambert:albedo=0.5"))
        cut._cut_kernels(parse_brdf("lambert:albedo=0.5"))
        print(sorted(m for m in sys.modules if m.startswith("domega.estimator.templates")))
    ''')
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC.parent), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_templates_are_files_of_the_package():
    from setuptools import find_packages

    assert TEMPLATES.parent == SRC / "estimator"
    assert {p.name for p in TEMPLATES.glob("*.py")} >= {"__init__.py", "_placeholders.py", "reference.py",
                                                        "cut.py", "local_frame.py"}
    assert "domega.estimator.templates" in find_packages(str(SRC.parent))
    for path in TEMPLATES.glob("*.py"):
        if not path.name.startswith("_"):
            strip_placeholders(path.read_text(), str(path))  # each has its placeholder import


def test_the_templates_are_pyflakes_clean():
    api = pytest.importorskip("pyflakes.api")
    from pyflakes.reporter import Reporter

    import io

    out = io.StringIO()
    warnings = sum(api.checkPath(str(path), Reporter(out, out)) for path in sorted(TEMPLATES.glob("*.py")))
    assert warnings == 0, out.getvalue()


def kernels_in_strings(text: str, filename: str) -> list[str]:
    """Where a string constant of ``text`` holds a Numba kernel: a def decorated with njit or jit."""
    found = []
    for node in ast.walk(ast.parse(text, filename)):
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str) and "jit" in node.value):
            continue
        try:
            inner = ast.parse(textwrap.dedent(node.value))
        except SyntaxError:
            continue
        for fn in ast.walk(inner):
            if isinstance(fn, ast.FunctionDef) and any("jit" in ast.unparse(d) for d in fn.decorator_list):
                found.append(f"{filename}:{node.lineno} ({fn.name})")
    return found


def test_no_numba_kernel_is_kept_in_a_string_literal():
    # The detector finds the old form (a kernel in a string) ...
    old = 'X = 1\n_KERNEL = """\nfrom numba import njit\n\n@njit(cache=True)\ndef k(a):\n    return a\n"""\n'
    assert kernels_in_strings(old, "old.py") == ["old.py:2 (k)"]
    # ... and the package has none: kernels live in modules and templates, which are files.
    found = [hit for path in sorted(SRC.rglob("*.py")) for hit in kernels_in_strings(path.read_text(), str(path))]
    assert not found, found


# ---- the slab runner ----------------------------------------------------------------------------


@njit(nogil=True, cache=True, error_model="numpy")
def _fill(x, out, visits):
    """A GIL-free kernel of a slab: a float sum per point, in a fixed order."""
    for s in range(x.shape[0]):
        acc = 0.0
        for j in range(1, 200):
            acc += np.sin(x[s] * j) / j
        out[s] = acc
        visits[s] += 1


def test_slabs_are_fixed_and_cover_every_point_once():
    assert slabs(0, 4) == []
    assert slabs(10, 4) == [slice(0, 4), slice(4, 8), slice(8, 10)]
    with pytest.raises(ValueError):
        slabs(10, 0)


def test_run_slabs_results_are_bitwise_independent_of_the_thread_count():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs at least 2 Numba threads")
    x = np.random.default_rng(5).uniform(-3.0, 3.0, 1001)  # not a multiple of the slab
    results = {}
    threads = numba.get_num_threads()
    try:
        for n in (1, 2):
            numba.set_num_threads(n)
            out, visits = np.zeros_like(x), np.zeros(x.size, dtype=np.int64)
            run_slabs(lambda sl: _fill(x[sl], out[sl], visits[sl]), x.size, 16)
            np.testing.assert_array_equal(visits, 1)
            results[n] = out
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(results[1], results[2])


def test_run_slabs_raises_what_a_slab_raises():
    def fail(sl):
        if sl.start == 32:
            raise DomegaError("slab 32")

    with pytest.raises(DomegaError, match="slab 32"):
        run_slabs(fail, 100, 16)


def test_the_estimators_on_the_runner_are_bitwise_independent_of_the_thread_count():
    # Both users of run_slabs: the cut (slabs of 64 points) and the exact BRDF aggregation (16).
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs at least 2 Numba threads")
    from test_reference import random_points

    from domega.environment import EnvironmentMap, quadrature
    from domega.estimator.cut import cut
    from domega.estimator.local_frame import brdf_aggregate
    from domega.sphere import LatLong

    env = EnvironmentMap(LatLong(32, 16), np.random.default_rng(21).random((512, 3)))
    brdf = parse_brdf("lambert:albedo=0.4+ggx:alpha=0.3,f0=0.04")
    points = random_points(seed=22, count=150)
    results = {}
    threads = numba.get_num_threads()
    try:
        for n in (1, 2):
            numba.set_num_threads(n)
            results[n] = (cut(quadrature(env, "box"), brdf, points, tol=0.05).radiance,
                          brdf_aggregate(env, brdf, points, count=8, exact=True).radiance)
    finally:
        numba.set_num_threads(threads)
    for one, two in zip(results[1], results[2]):
        assert np.count_nonzero(one) > 0
        np.testing.assert_array_equal(one, two)


def test_an_unusable_kernel_cache_falls_back_to_a_temporary_folder(tmp_path):
    """$DOMEGA_CACHE that cannot hold the kernels (a file in the way) costs a compile, not a crash:
    one warning naming it, the right result, nothing left behind."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = ("import numpy as np, domega.estimator.build as b\n"
            "from domega.brdf import parse_brdf\n"
            "from domega.environment import quadrature\n"
            "from domega.environment.procedural import sky\n"
            "from domega.estimator.reference import reference\n"
            "from domega.shading import orthographic_sphere\n"
            "r = reference(quadrature(sky(16, 8)), parse_brdf('ggx:alpha=0.3'), orthographic_sphere(4)).radiance\n"
            "assert np.isfinite(r).all() and r.max() > 0\n"
            "print(b._fallback[0])\n")
    p = subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True, text=True,
                       env={**os.environ, "DOMEGA_CACHE": str(blocker)}, timeout=600)
    assert p.returncode == 0, p.stderr
    assert f"the kernel cache {blocker / 'kernels'} cannot be written" in p.stderr
    assert not Path(p.stdout.strip()).exists()  # the temporary folder went with the process
    assert blocker.read_text() == "not a folder"


def test_the_generate_memo_never_returns_a_module_whose_sources_changed(cache, tmp_path, monkeypatch):
    # generate() keeps its modules per process; a helper edited to the same size with its mtime set back
    # (a coarse file-system clock, a checkout, touch -r) must still give the new module: the memo's stamp
    # is the files' content (found in review: an (mtime, size) stamp returned the stale one).
    from domega.brdf import BRDF
    from domega.estimator.build import generate

    (tmp_path / "domega_test_memo_lobe.py").write_text(USER_EMIT.replace("domega_test_emit_helpers",
                                                                         "domega_test_memo_helpers"))
    helper = tmp_path / "domega_test_memo_helpers.py"
    helper.write_text("from numba import njit\n\n\n@njit(inline='always')\ndef shape(c):\n    return 2.0 * c\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    user = importlib.import_module("domega_test_memo_lobe")
    brdf = BRDF((user.Emitted(),))
    first = generate(brdf, "reference")
    assert generate(brdf, "reference") is first  # unchanged sources: the memo's module
    st = helper.stat()
    helper.write_text("from numba import njit\n\n\n@njit(inline='always')\ndef shape(c):\n    return 3.0 * c\n")
    os.utime(helper, ns=(st.st_atime_ns, st.st_mtime_ns))
    second = generate(brdf, "reference")
    assert second is not first
    assert second.__name__ != first.__name__  # regenerated: its key follows the edited helper
