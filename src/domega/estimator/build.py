"""The one kernel generator: a kernel template instantiated for one BRDF (:func:`generate`).

A template is a Python file under :mod:`domega.estimator.templates` (``reference.py``,
``cut.py``, ``local_frame.py``), real, linted code that imports the names the generator supplies
(the BRDF ``brdf``, and for the cut ``brdf_interval``, ``_NEEDS_RW``, ``_NEEDS_NH``) from
:mod:`domega.estimator.templates._placeholders`. The generated module is a header naming the
lobes and the digests of the sources its machine code depends on, the BRDF's ``brdf`` function
(:meth:`domega.brdf.BRDF.source`), any extra generated source (the cut's enclosure), and the
template's source with that placeholder import removed through the AST. It is written to the
kernel cache under a name that hashes the whole text (:func:`load_generated`); Numba's
``cache=True`` then stores the compiled machine code next to it, so a BRDF compiles once per
machine, not once per process. The cache folder is ``$DOMEGA_CACHE/kernels`` (default
``~/.cache/domega/kernels``).

Precision. ``kernels(brdf)`` evaluates F_r in float64. ``kernels(brdf, "float32")`` evaluates it
in float32, twice the SIMD width, from the *same* lobe sources: Numba types a Python float
literal as float64, which would silently promote every expression back to float64, so the lobe
modules are rewritten (:func:`single_precision`) with every float literal and ``math`` constant
cast to ``numpy.float32``, and the generated BRDF imports the rewritten copies. The template is
not rewritten: a tile's 64 terms are summed in the evaluation precision (so float32 keeps its
twice the lanes per vector) and the tile sums in float64, in both precisions.

Square roots. The float64 reference kernels are bound by the divider, where vsqrtpd runs (two
roots and a division per GGX pair), not by the FMA units. For them (``kernels(brdf)``,
``vector_sqrt``) the lobe modules are rewritten the same way (:func:`vector_sqrt_source`): every
``math.sqrt`` call becomes :func:`domega.brdf.lobes.sqrt_nr`, Newton's iteration from a bit-level
guess on the FMA units, within a few units in the last place. Scalar kernels (MIS, the cut) keep
the hardware root, which is faster there; float32 keeps vsqrtps (cheaper than the steps).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import io
import math
import os
import sys
from pathlib import Path

import numpy as np

from ..brdf import BRDF
from ..errors import DomegaError
from ..files import write_text

#: the folder of the kernel templates
TEMPLATES = Path(__file__).with_name("templates")
#: the module a template imports its placeholders from (the import the generator drops)
PLACEHOLDERS = "domega.estimator.templates._placeholders"
_loaded: dict[str, object] = {}


_fallback: list[Path] = []  # this process's temporary kernel folder, once $DOMEGA_CACHE failed


def cache_dir() -> Path:
    """``$DOMEGA_CACHE/kernels`` (default ``~/.cache/domega/kernels``), created if missing; if it
    cannot be (a file in the way, a read-only disk), a temporary folder of this process's, with one
    warning: kernels then compile again in every process, nothing fails."""
    if _fallback:
        return _fallback[0]
    root = Path(os.environ.get("DOMEGA_CACHE", Path.home() / ".cache" / "domega"))
    d = root / "kernels"
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return _use_fallback(d, e)
    return d


def _use_fallback(d: Path, e: Exception) -> Path:
    import atexit
    import shutil
    import tempfile
    import warnings

    from ..errors import DomegaWarning

    tmp = Path(tempfile.mkdtemp(prefix="domega-kernels-"))
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    _fallback.append(tmp)
    why = getattr(e, "strerror", None) or str(e)
    warnings.warn(DomegaWarning(f"the kernel cache {d} cannot be written ({why}): kernels compile in a temporary "
                                f"folder for this process only; set DOMEGA_CACHE to a writable folder"), stacklevel=3)
    return tmp


def lobe_sources(brdf: BRDF) -> dict[str, tuple[str, str | None, set[str]]]:
    """Source, package and imports of every module the lobes' code comes from.

    The lobe modules, ``domega.brdf.lobes``, and, transitively, every module they import (by
    ``from ... import`` or ``import``, relative imports resolved) that lies in one of their
    top-level packages: a user's lobe and the helpers it imports from its own package. Maps module name ->
    (source text, package, names of the modules of this set it imports).
    """
    roots = {"domega.brdf.lobes"} | {lobe.module for lobe in brdf.lobes}
    tops = {name.split(".")[0] for name in roots}
    found: dict[str, tuple[str, str | None, set[str]]] = {}
    todo = sorted(roots)
    while todo:
        name = todo.pop()
        if name in found:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.origin or not os.path.exists(spec.origin):
            if name in roots:
                raise DomegaError(f"cannot build a kernel: the lobe module {name!r} has no source file")
            continue
        text = Path(spec.origin).read_text()
        imported = set()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom):
                imported.add(_absolute(node, spec.parent))
            elif isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
        imported = {m for m in imported if m.split(".")[0] in tops and m != name}
        found[name] = (text, spec.parent, imported)
        todo.extend(sorted(imported - set(found)))
    for name, (text, package, imported) in found.items():
        imported &= set(found)  # keep the modules that have sources
    return found


def lobe_digest(brdf: BRDF) -> str:
    """Hash of the source of every module the lobes' code comes from (:func:`lobe_sources`).

    Numba's cache does not follow inlined callees into other files, so the generated module's
    name must change whenever a lobe's source, or a helper it imports, does, or stale machine
    code would be reused.
    """
    h = hashlib.sha256()
    for name, (text, _, _) in sorted(lobe_sources(brdf).items()):
        h.update(name.encode() + b"\0" + text.encode())
    return h.hexdigest()[:16]


PRECISIONS = ("float64", "float32")
_F32 = "_np_f32"  # the name the rewritten modules import numpy under
_CONSTANTS = {"math": {"pi", "e", "tau", "inf"}, "np": {"pi", "e", "inf"}, "numpy": {"pi", "e", "inf"}}


class _Float32Literals(ast.NodeTransformer):
    """Cast float literals and math constants to numpy.float32; retarget imports of rewritten modules."""

    def __init__(self, renamed: dict[str, str], package: str | None):
        self.renamed = renamed
        self.package = package

    @staticmethod
    def _cast(node: ast.expr) -> ast.expr:
        return ast.Call(ast.Attribute(ast.Name(_F32, ast.Load()), "float32", ast.Load()), [node], [])

    def visit_Constant(self, node: ast.Constant):
        if isinstance(node.value, float):
            v = node.value
            tiny, big = float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max)
            if 0.0 < abs(v) < tiny:  # a guard such as 1e-300 would flush to 0 in float32
                v = math.copysign(tiny, v)
            elif math.isfinite(v) and abs(v) > big:  # ... and 1e300 would overflow to inf
                v = math.copysign(big, v)
            return ast.copy_location(self._cast(ast.Constant(v)), node)
        return node

    def visit_Attribute(self, node: ast.Attribute):
        if isinstance(node.value, ast.Name) and node.attr in _CONSTANTS.get(node.value.id, ()):
            return ast.copy_location(self._cast(node), node)
        return self.generic_visit(node)

    def visit_ImportFrom(self, node: ast.ImportFrom):
        # The copy is a top-level module: relative imports are made absolute first.
        module = _absolute(node, self.package)
        node.module, node.level = self.renamed.get(module, module), 0
        return node


def _absolute(node: ast.ImportFrom, package: str | None) -> str:
    if not node.level:
        return node.module or ""
    if not package:
        raise DomegaError(f"cannot build a float32 kernel: relative import 'from {'.' * node.level}"
                          f"{node.module or ''}' outside a package")
    return importlib.util.resolve_name("." * node.level + (node.module or ""), package)


def single_precision(source: str, renamed: dict[str, str] | None = None, package: str | None = None) -> str:
    """``source`` with every float literal and ``math.pi``-style constant cast to float32.

    Integer literals are left alone (they index parameter arrays): a lobe written with float
    literals (``1.0 - x``, not ``1 - x``, the contract in :mod:`domega.brdf.lobes`) then computes
    in the precision of its arguments; :func:`kernels` checks that it does. ``renamed`` maps
    module names to the names of their rewritten copies, for imports; ``package`` resolves
    relative imports.
    """
    tree = _Float32Literals(renamed or {}, package).visit(ast.parse(source))
    return _with_import(tree, ast.Import([ast.alias("numpy", _F32)]))


def _with_import(tree: ast.Module, node: ast.stmt) -> str:
    """The source of ``tree`` with the import ``node`` put after its docstring and any
    ``__future__`` import (which must come first)."""
    body = tree.body
    at = 0
    while at < len(body) and (
        (isinstance(body[at], ast.Expr) and isinstance(body[at].value, ast.Constant))
        or (isinstance(body[at], ast.ImportFrom) and body[at].module == "__future__")
    ):
        at += 1
    body.insert(at, node)
    return ast.unparse(ast.fix_missing_locations(tree)) + "\n"


_SQRT_NR = "_sqrt_nr"  # the name the rewritten modules import lobes.sqrt_nr under


class _VectorSqrt(ast.NodeTransformer):
    """``math.sqrt(x)`` -> ``sqrt_nr(x)``; imports of rewritten modules retargeted to their copies."""

    def __init__(self, renamed: dict[str, str], package: str | None):
        self.renamed = renamed
        self.package = package

    def visit_Call(self, node: ast.Call):
        self.generic_visit(node)
        f = node.func
        if isinstance(f, ast.Attribute) and f.attr == "sqrt" and isinstance(f.value, ast.Name) \
                and f.value.id == "math":
            node.func = ast.copy_location(ast.Name(_SQRT_NR, ast.Load()), f)
        return node

    def visit_ImportFrom(self, node: ast.ImportFrom):
        module = _absolute(node, self.package)
        node.module, node.level = self.renamed.get(module, module), 0
        return node


def vector_sqrt_source(source: str, renamed: dict[str, str] | None = None, package: str | None = None) -> str:
    """``source`` with every ``math.sqrt(...)`` call replaced by :func:`domega.brdf.lobes.sqrt_nr`.

    (The lobes write ``math.sqrt``; the vectorized float64 kernels want the root off the divider,
    module docstring.) ``renamed`` and ``package`` as for :func:`single_precision`.
    """
    tree = _VectorSqrt(renamed or {}, package).visit(ast.parse(source))
    # the original lobes.sqrt_nr (never a rewritten copy, whose float32 branch calls math.sqrt)
    return _with_import(tree, ast.ImportFrom("domega.brdf.lobes", [ast.alias("sqrt_nr", _SQRT_NR)], 0))


def _vector_sqrt_modules(brdf: BRDF) -> dict[str, str]:
    """Rewrite (and import) the lobes' modules with :func:`vector_sqrt_source`; original -> copy."""
    return _rewritten_modules(brdf, vector_sqrt_source, "vsqrt")


def _single_precision_modules(brdf: BRDF) -> dict[str, str]:
    """Rewrite (and import) the lobes' modules in float32; returns original -> rewritten name.

    Every module of :func:`lobe_sources` is rewritten after the modules it imports from, so its
    ``from ... import`` lines can be retargeted to their float32 copies.
    """
    return _rewritten_modules(brdf, single_precision, "f32")


def _rewritten_modules(brdf: BRDF, rewrite, tag: str) -> dict[str, str]:
    what = "float32" if tag == "f32" else "vectorized"
    sources = lobe_sources(brdf)
    renamed: dict[str, str] = {}
    while len(renamed) < len(sources):
        ready = sorted(n for n in sources if n not in renamed and sources[n][2] <= set(renamed))
        if not ready:
            raise DomegaError(f"cannot build a {what} kernel: the lobes' modules import each other in a cycle: "
                              + ", ".join(sorted(set(sources) - set(renamed))))
        for name in ready:
            text, package, _ = sources[name]
            try:
                renamed[name] = load_generated(rewrite(text, renamed, package), tag).__name__
            except ImportError as exc:
                raise DomegaError(f"cannot build a {what} kernel: the {what} copy of {name!r} fails to import: {exc}")
    return renamed


def _check_single_precision(module, brdf: BRDF) -> None:
    """Raise if a lobe of the float32 kernel module computes in float64 (it would be silently slow)."""
    from numba import types

    want = types.UniTuple(types.float32, 3)
    args = (types.Array(types.float32, 1, "C"), types.float32, types.float32, types.float32)
    for i, lobe in enumerate(brdf.lobes):
        f = getattr(module, f"_lobe{i}")
        f.compile(args)
        got = f.overloads[args].signature.return_type
        if got != want:
            raise DomegaError(
                f"lobe {lobe.spec!r} ({lobe.module}.{lobe.function}) returns {got} for float32 inputs, not float32: "
                "write its float constants as float literals (1.0 - x, not 1 - x), keep float64 values "
                "(such as math.sqrt(2.0) at module level) out of it, and take helpers by 'from module import "
                "name' from its own package (only those are rewritten to float32); its float64 kernel is unaffected")


def kernels(brdf: BRDF, precision: str = "float64"):
    """The module of compiled kernels for ``brdf`` (built and imported on first use).

    ``precision`` is the type F_r is evaluated in (``"float64"`` or ``"float32"``); sums are
    accumulated in float64 across tiles either way. The kernels are those of
    :mod:`domega.estimator.templates.reference`, vectorized: in float64 their square roots are
    :func:`domega.brdf.lobes.sqrt_nr` (``vector_sqrt``, module docstring).
    """
    return generate(brdf, "reference", precision=precision, vector_sqrt=True)


def generate(brdf: BRDF, template: str | os.PathLike, *, precision: str = "float64",
             extra_sources: tuple[str, ...] = (), tag: str | None = None, vector_sqrt: bool = False):
    """The kernel module built from ``template`` for ``brdf`` (generated and imported on first use).

    ``template`` is the name of a file of :data:`TEMPLATES` (``"reference"``, ``"cut"``,
    ``"local_frame"``) or the path of a template file. ``precision`` is the type the BRDF is
    evaluated in (the float32 BRDF is checked to compute in float32). ``extra_sources`` are
    further generated sources placed between the BRDF and the template (the cut's
    ``brdf_interval``), each carrying its own import lines. ``tag`` names the cache file and the
    module (default: the template's name). ``vector_sqrt``: the lobes' float64 square roots by
    :func:`domega.brdf.lobes.sqrt_nr` (for vectorized kernels; module docstring). See
    :func:`generated_source`.
    """
    path = template_path(template)
    emitted = brdf.source()
    key = (emitted, str(path), precision, tuple(extra_sources), bool(vector_sqrt), tag,
           tuple((type(lobe).__module__, type(lobe).__qualname__, _origin(lobe.module)) for lobe in brdf.lobes))
    hit = _GENERATED.get(key)
    if hit is not None and _stamp(hit[0]) == hit[1]:
        return hit[2]
    files = _source_files(brdf, path, extra_sources)
    stamp = _stamp(files)
    source = generated_source(brdf, path, precision=precision, extra_sources=extra_sources,
                              vector_sqrt=vector_sqrt)
    module = load_generated(source, tag or path.stem)
    if precision == "float32" and not getattr(module, "CHECKED_FLOAT32", False):
        _check_single_precision(module, brdf)
        module.CHECKED_FLOAT32 = True
    if stamp is not None:
        _GENERATED[key] = (files, stamp, module)
    return module


#: generate()'s modules in this process, by their inputs, each with the stamp (path, size, BLAKE2 of the bytes) of
#: every file its source is made from: regenerating the source costs 0.15 CPU-s a call (the lobes'
#: rewriting and the digests), paid on every estimator call before; a file changed since is a miss
_GENERATED: dict = {}


def _origin(module: str) -> str | None:
    spec = importlib.util.find_spec(module)
    return spec.origin if spec is not None else None


def _stamp(files) -> tuple | None:
    out = []
    for f in files:
        try:
            st = os.stat(f)
        except OSError:
            return None
        try:
            with open(f, "rb") as fh:
                digest = hashlib.blake2b(fh.read(), digest_size=16).digest()
        except OSError:
            return None
        out.append((str(f), st.st_size, digest))  # the content, not the mtime: an edit inside its granularity
    return tuple(out)


def _source_files(brdf: BRDF, path: Path, extra_sources) -> list:
    """Every file :func:`generated_source` reads for these inputs: the template, the lobes' modules
    (:func:`lobe_sources`) and the helpers it hashes (:func:`helper_modules`)."""
    files = [path] + [importlib.util.find_spec(name).origin for name in sorted(lobe_sources(brdf))]
    emitted = brdf.source()
    body, _ = strip_placeholders(path.read_text(), str(path))
    tops = {"domega"} | {lobe.module.split(".")[0] for lobe in brdf.lobes} | _imported_tops(emitted)
    return files + [str(f) for f in helper_modules([emitted, body, *extra_sources], tops).values()]


def template_path(template: str | os.PathLike) -> Path:
    """The file of a template given by name (a file of :data:`TEMPLATES`) or by path."""
    path = TEMPLATES / f"{template}.py" if isinstance(template, str) else Path(template)
    if not path.is_file():
        raise DomegaError(f"no kernel template {str(template)!r} (no file {path})")
    return path


def generated_source(brdf: BRDF, template: str | os.PathLike, *, precision: str = "float64",
                     extra_sources: tuple[str, ...] = (), vector_sqrt: bool = False) -> str:
    """The text of the module :func:`generate` builds; its hash is the module's cache key.

    The header names the lobes, not their parameters (which the kernels read from an array), so
    BRDFs of one lobe structure share one compiled module. It carries the digest of the lobes'
    sources (:func:`lobe_digest`) and of the helper modules the template and the extra sources
    import (:func:`helper_digest`): Numba's cache does not follow inlined callees into other
    files, so the text, and with it the key, changes whenever any of them does. The template
    itself is in the text.
    """
    if precision not in PRECISIONS:
        raise DomegaError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    path = template_path(template)
    body, needed = strip_placeholders(path.read_text(), str(path))
    head = brdf.source()
    if precision == "float32":
        head = single_precision(head, _single_precision_modules(brdf))
    elif vector_sqrt:
        head = vector_sqrt_source(head, _vector_sqrt_modules(brdf))
    parts = [head, *extra_sources]
    missing = sorted(set(needed) - set().union(*(_defined_names(part) for part in parts)))
    if missing:
        raise DomegaError(f"kernel template {path}: no generated source defines its placeholder(s) "
                          f"{', '.join(missing)} (pass their source in extra_sources)")
    lobes = "+".join(type(lobe).__name__ for lobe in brdf.lobes)
    # Helpers are hashed wherever the inlined code may come from: the lobes' packages, domega,
    # and the packages that a lobe's own emitted source imports from (a user's ``emit``).
    emitted = brdf.source()
    tops = {"domega"} | {lobe.module.split(".")[0] for lobe in brdf.lobes} | _imported_tops(emitted)
    header = (f"# generated by domega.estimator.build from the template {path.name} for the lobes {lobes} "
              f"in {precision}{', vector square roots' if vector_sqrt and precision == 'float64' else ''}\n"
              f"# lobe sources: {lobe_digest(brdf)}\n"
              f"# template helpers: {helper_digest([emitted, body, *extra_sources], tops)}\n")
    return header + "\n\n".join(parts) + "\n\n" + body


def strip_placeholders(text: str, filename: str = "<template>") -> tuple[str, list[str]]:
    """``text`` without its import of :data:`PLACEHOLDERS`, and the names that import brought in.

    The import is found in the syntax tree, in any form (``from ... import (a, b)`` over several
    lines, ``from ._placeholders import ...`` in a template of the package, several such
    imports); the lines of the statement are removed (the statement alone where it shares a line
    with another), and a name imported under an alias is bound to the generated name instead
    (``f = brdf``). Raises a DomegaError if there is none, or if it is not a module-level
    ``from ... import name``.
    """
    tree = ast.parse(text, filename)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and _placeholder_module(node):
            if node not in tree.body:
                raise DomegaError(f"kernel template {filename}, line {node.lineno}: import the placeholders "
                                  "at module level")
            if any(alias.name == "*" for alias in node.names):
                raise DomegaError(f"kernel template {filename}, line {node.lineno}: import the placeholders "
                                  "by name, not with '*'")
            found.append(node)
        elif isinstance(node, (ast.Import, ast.ImportFrom)) and _imports_placeholder_module(node):
            raise DomegaError(f"kernel template {filename}, line {node.lineno}: import the placeholders by name "
                              f"(from {PLACEHOLDERS} import brdf), not their module")
    if not found:
        raise DomegaError(f"kernel template {filename}: no import of its placeholders (from {PLACEHOLDERS} "
                          "import brdf, ...); the generator defines those names ahead of the template")
    lines = io.StringIO(text, newline="").readlines()  # the line ends ast counts (not str.splitlines')
    needed = []
    for node in sorted(found, key=lambda n: (n.lineno, n.col_offset), reverse=True):
        needed += [alias.name for alias in node.names]
        binds = [f"{alias.asname} = {alias.name}" for alias in node.names if alias.asname not in (None, alias.name)]
        first, last = lines[node.lineno - 1].encode(), lines[node.end_lineno - 1].encode()
        before, after = first[:node.col_offset].decode(), last[node.end_col_offset:].decode()
        if not before.strip() and (not after.strip() or after.lstrip().startswith("#")):
            new = [b + "\n" for b in binds]  # the statement has its lines to itself
        else:  # it shares a line with another statement (';'): replace the statement alone
            new = [before + ("; ".join(binds) or "pass") + after]
        lines[node.lineno - 1:node.end_lineno] = new
    return "".join(lines), sorted(set(needed))


def _placeholder_module(node: ast.ImportFrom) -> bool:
    return (node.level == 0 and node.module == PLACEHOLDERS) or (node.level == 1 and node.module == "_placeholders")


def _imports_placeholder_module(node: ast.Import | ast.ImportFrom) -> bool:
    """``import ..._placeholders`` or ``from ...templates import _placeholders``."""
    package, _, leaf = PLACEHOLDERS.rpartition(".")
    if isinstance(node, ast.Import):
        return any(alias.name == PLACEHOLDERS for alias in node.names)
    from_package = (node.level == 0 and node.module == package) or (node.level == 1 and not node.module)
    return from_package and any(alias.name == leaf for alias in node.names)


def _defined_names(source: str) -> set[str]:
    """Names bound at the top level of ``source`` (functions, classes, assignments, imports)."""
    names = set()
    for node in ast.parse(source).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))  # a, b = ...
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((alias.asname or alias.name).split(".")[0] for alias in node.names)
    return names


#: packages whose code the kernels call but which are not inlined from source: not hashed
_COMPILED = {"numba", "numpy", "llvmlite"}


def _imported_tops(source: str) -> set[str]:
    """Top-level packages that ``source`` imports from, less the standard library and Numba/NumPy."""
    tops = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            tops.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            tops.update(alias.name.split(".")[0] for alias in node.names)
    return {t for t in tops if t not in sys.stdlib_module_names and t not in _COMPILED}


def helper_modules(sources: list[str], tops: set[str]) -> dict[str, Path]:
    """Name -> file of every module that ``sources`` import from the packages ``tops``, and,
    transitively, every module of those packages that these import (relative imports resolved;
    a package's ``__init__`` is hashed but not followed: it only re-exports).

    A template's helpers (the cut's ``cap_range``, MIS's ``alias_prefetch`` and the intrinsics it
    calls) are inlined into the generated kernels like the lobes, and they may come from a module
    the template reaches only through another one, so every such file is part of the kernel's
    identity. The placeholder module is not.
    """
    def imports(source: str, package: str | None) -> set[str]:
        names = set()
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.ImportFrom):
                if node.level and not package:
                    continue
                module = _absolute(node, package)
                names.add(module)
                names.update(f"{module}.{alias.name}" for alias in node.names)  # submodules
            elif isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
        return {n for n in names if n.split(".")[0] in tops and n != PLACEHOLDERS}

    todo = sorted(set().union(*(imports(source, None) for source in sources)) if sources else set())
    found: dict[str, Path] = {}
    seen = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, AttributeError, ValueError):  # a name imported from a module, not a module
            continue
        if spec is None or not spec.origin or not os.path.exists(spec.origin):
            continue
        found[name] = Path(spec.origin)
        if spec.submodule_search_locations is None:  # a module: follow it (a package's __init__ only re-exports)
            todo.extend(sorted(imports(found[name].read_text(), spec.parent) - seen))
    return dict(sorted(found.items()))


def helper_digest(sources: list[str], tops: set[str]) -> str:
    """Hash of the source of every module of :func:`helper_modules`."""
    h = hashlib.sha256()
    for name, path in helper_modules(sources, tops).items():
        h.update(name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]


def load_generated(source: str, tag: str):
    """Write generated kernel source to the cache under its hash (atomically) and import it once.

    The one place generated modules are written and imported: the file is
    ``cache_dir()/<tag>_<key>.py``, the module ``domega_<tag>_<key>``, ``key`` a hash of ``source``.
    """
    key = hashlib.sha256(source.encode()).hexdigest()[:16]
    if key in _loaded:
        return _loaded[key]
    path = cache_dir() / f"{tag}_{key}.py"
    if not path.exists() or path.read_text() != source:
        try:
            write_text(path, source)  # whole or not at all, no temporary file left on Ctrl-C
        except (OSError, DomegaError) as e:  # a folder that exists but refuses the file
            path = _use_fallback(path.parent, e) / path.name
            write_text(path, source)
    name = f"domega_{tag}_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    _loaded[key] = module
    return module
