"""BRDF objects: the lobe interface, sums of lobes, and the CLI spec strings.

A :class:`Lobe` is one term of F_r. It declares what it can do, each a capability that an
estimator may need:

=============  ==========================================================================
capability     what the lobe defines
=============  ==========================================================================
evaluation     ``function`` and ``module``: a Numba function ``f(p, o, ci, co, cio)`` (the
               contract of :mod:`domega.brdf.lobes`), or ``emit``; every estimator needs it
sampling       ``sample``, ``pdf_sa`` and ``weight``: an importance sampler in the local
               frame of n and its density per steradian (:mod:`domega.brdf.sampling`); the
               ``mis-*`` estimators need it
enclosure      ``interval``: an enclosure of the lobe over a cone of directions, in Numba;
               the light-tree ``cut`` needs it
=============  ==========================================================================

plus its parameters (``params``, a flat float64 vector) and its ``spec``. A lobe class that
sets ``spec_name`` and ``spec_keys`` and defines ``from_spec`` is registered with
:func:`register_lobe`, and :func:`parse_brdf` then reads it in spec strings. The built-in
lobes live one family per module (:mod:`.lambert`, :mod:`.phong`, :mod:`.ggx`), each with
all of its capabilities. A :class:`BRDF` is a sum of lobes; kernels are generated for it from
the lobes' emitted sources (:meth:`BRDF.source`, :meth:`BRDF.interval_source`), so a user adds
a lobe by writing one module, without touching estimator code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DomegaError

#: capability -> what a lobe class defines to have it (for the error that names a missing one)
CAPABILITIES = {
    "evaluation": "function and module (a Numba function f(p, o, ci, co, cio)), or emit",
    "sampling": "sample, pdf_sa and weight",
    "enclosure": "interval",
}
#: why a reflectance above 1 is warned about (a lobe's range checks)
ENERGY_ABOVE_ONE = "the lobe reflects more energy than it receives (legal, but not a physical material)"
#: capability -> the Lobe attributes that provide it (all of them, or for evaluation either)
_PROVIDERS = {"evaluation": ("function", "emit"), "sampling": ("sample", "pdf_sa", "weight"),
              "enclosure": ("interval",)}


def as_rgb(value, name: str) -> tuple[float, float, float]:
    """An RGB triple of finite floats from one number or three; ``name`` for the error."""
    try:
        v = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,))
    except (TypeError, ValueError):
        raise DomegaError(f"{name} must be one number or three (r/g/b), got {value!r}") from None
    if not np.all(np.isfinite(v)):
        raise DomegaError(f"{name} must be finite, got {value}")
    return tuple(float(x) for x in v)


def as_scalar(value, name: str) -> float:
    """A finite float from one number; ``name`` for the error."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DomegaError(f"{name} takes one number, got {value!r}") from None
    if not np.isfinite(v):
        raise DomegaError(f"{name} must be finite, got {value}")
    return v


def check_range(rgb, name: str, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
                warn_above: float | None = None, why: str = "") -> None:
    """Raise if a channel of ``rgb`` is outside [lo, hi] ((lo, hi] with ``open_lo``); warn
    (DomegaWarning) if one is above ``warn_above``, legal but suspicious (``why`` says why)."""
    import warnings

    from ..errors import DomegaWarning

    values = np.atleast_1d(np.asarray(rgb, dtype=np.float64))
    shown = format_rgb(tuple(values)) if values.size == 3 else f"{values[0]:g}"
    below = (values <= lo) if (lo is not None and open_lo) else (values < lo) if lo is not None else False
    if np.any(below) or (hi is not None and np.any(values > hi)):
        if hi is None:
            allowed = f"{'>' if open_lo else '>='} {lo:g}"
        else:
            allowed = f"in {'(' if open_lo else '['}{lo:g}, {hi:g}]"
        raise DomegaError(f"{name} must be {allowed}, got {shown}")
    if warn_above is not None and np.any(values > warn_above):
        warnings.warn(f"{name} = {shown} is above {warn_above:g}: {why}", DomegaWarning, stacklevel=4)


def format_rgb(rgb) -> str:
    """An RGB triple as in spec strings: one number when the channels agree, else r/g/b."""
    return f"{rgb[0]:g}" if rgb[0] == rgb[1] == rgb[2] else "/".join(f"{v:g}" for v in rgb)


@dataclass(frozen=True)
class Enclosure:
    """A lobe's enclosure over a cone, as code for the generated ``brdf_interval``.

    ``expr`` is a Numba expression in the arguments of ``brdf_interval`` (``p, pb, co, ci_lo,
    ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi``) giving (lo_r, lo_g, lo_b, hi_r, hi_g,
    hi_b); ``imports`` the ``from ... import`` lines it needs; ``bound`` the extra parameters it
    reads from ``pb`` (at the offset it was given); ``needs`` the geometry ranges it reads
    beyond ci and cio: "rw" (r.w_i, r the mirror of w_o) and/or "nh" (n.h). The cut computes
    only the ranges some lobe needs; the others hold [-1, 1] (rw) and [0, 1] (nh).
    """

    imports: tuple = ()
    expr: str = ""
    bound: tuple = ()
    needs: frozenset = frozenset()


class Lobe:
    """One term of F_r, with the capabilities of the module docstring.

    A subclass sets ``function`` (and ``module``) and implements ``params`` and ``spec``; it
    adds ``sample``/``pdf_sa``/``weight`` and ``interval`` where it has them. A capability
    counts only where it is declared at or below the class that declares the evaluation, so a
    subclass with a new ``function`` does not inherit its base's sampler or enclosure.
    """

    #: the Numba lobe function ``f(p, o, ci, co, cio) -> (r, g, b)`` and the module holding it
    function: str = ""
    module: str = "domega.brdf.lobes"
    #: the parser's registration (:func:`register_lobe`): the lobe's name in spec strings, its
    #: keys, the keys whose values are words rather than numbers, its part of the grammar
    spec_name: str = ""
    spec_keys: tuple = ()
    spec_words: tuple = ()
    spec_grammar: str = ""

    def params(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def spec(self) -> str:
        raise NotImplementedError

    @classmethod
    def from_spec(cls, kw: dict, spec: str) -> "Lobe":
        """The lobe from the parsed ``key=value`` pairs of its part of the spec string ``spec``."""
        raise DomegaError(f"the lobe {cls.__name__} has no spec parser; define {cls.__name__}.from_spec")

    # ---- capabilities ----------------------------------------------------------------------

    def emit(self, name: str, offset: int) -> tuple[list[str], str]:
        """(imports, source) of a Numba function ``name(p, ci, co, cio)`` for this lobe."""
        if not self.function:
            raise self.lacks("evaluation")
        imports = [f"from {self.module} import {self.function}"]
        src = f"def {name}(p, ci, co, cio):\n    return {self.function}(p, {offset}, ci, co, cio)\n"
        return imports, src

    def sample(self, w_o_local: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
        """Directions w_i (..., 3) in the local frame of n (= +z), drawn by (u1, u2) in [0, 1).

        Called through :func:`domega.brdf.sampling.sample`, with float64 arrays: w_o (..., 3)
        above the horizon, u1 and u2 broadcast to the shape of the result.
        """
        raise self.lacks("sampling")

    def pdf_sa(self, w_o_local: np.ndarray, w_i_local: np.ndarray) -> np.ndarray:
        """Density per steradian (...) with which ``sample`` draws w_i given w_o (local frame)."""
        raise self.lacks("sampling")

    def weight(self) -> float:
        """A direction-independent albedo estimate (RGB average): the lobe's mixture weight."""
        raise self.lacks("sampling")

    def interval(self, offset: int, bound_offset: int) -> Enclosure:
        """The lobe's enclosure, its parameters at ``p[offset:]`` and its bound ones at ``pb[bound_offset:]``."""
        raise self.lacks("enclosure")

    def provides(self, capability: str) -> bool:
        """Whether this lobe declares ``capability`` (a key of CAPABILITIES)."""
        cls = type(self)
        names = _PROVIDERS[capability]
        if capability == "evaluation":
            return bool(self.function) or _owner(cls, "emit") is not Lobe
        evaluation = min((_owner(cls, "function"), _owner(cls, "emit")), key=cls.__mro__.index)
        owners = [_owner(cls, n) for n in names]
        return all(o is not Lobe and issubclass(o, evaluation) for o in owners)

    def lacks(self, capability: str) -> DomegaError:
        """The error for a missing ``capability``: it names the lobe and what to define."""
        cls = type(self).__name__
        return DomegaError(f"no {capability} of the lobe {_spec_of(self)!r} ({cls}); "
                           f"{cls} must define {CAPABILITIES[capability]} (see domega.brdf.model.Lobe)")


def _owner(cls: type, name: str) -> type:
    """The class of ``cls``'s MRO that defines attribute ``name``."""
    return next(c for c in cls.__mro__ if name in c.__dict__)


def _spec_of(lobe) -> str:
    try:
        return lobe.spec
    except Exception:  # a user lobe without a spec still gets a readable error
        return type(lobe).__name__


@dataclass(frozen=True)
class BRDF:
    """A sum of lobes, F_r = sum_i lobe_i (cosine folded in)."""

    lobes: tuple = field(default_factory=tuple)

    def __post_init__(self):
        from ..limits import check_lobes

        lobes = tuple(self.lobes)
        if not lobes:
            raise DomegaError("a BRDF needs at least one lobe")
        check_lobes(len(lobes))
        for lobe in lobes:
            if not isinstance(lobe, Lobe):
                raise DomegaError(f"a BRDF is a sum of Lobe objects (domega.brdf.model.Lobe), got {lobe!r}")
        object.__setattr__(self, "lobes", lobes)

    @property
    def spec(self) -> str:
        return "+".join(lobe.spec for lobe in self.lobes)

    def params(self) -> np.ndarray:
        return np.concatenate([lobe.params() for lobe in self.lobes]).astype(np.float64)

    def require(self, capability: str, estimator: str) -> None:
        """Raise, before any work, if a lobe lacks the ``capability`` that ``estimator`` needs."""
        for lobe in self.lobes:
            if not lobe.provides(capability):
                raise DomegaError(f"estimator {estimator} needs the {capability} of every lobe: "
                                  f"{lobe.lacks(capability)}")

    def source(self) -> str:
        """Numba source defining ``brdf(p, ci, co, cio) -> (r, g, b)`` for this sum of lobes."""
        imports, bodies, offset = [], [], 0
        for i, lobe in enumerate(self.lobes):
            imp, src = lobe.emit(f"_lobe{i}", offset)
            imports += imp
            bodies.append("@njit(inline='always', cache=True, error_model='numpy')\n" + src)
            offset += len(lobe.params())
        terms = [f"    r{i}, g{i}, b{i} = _lobe{i}(p, ci, co, cio)" for i in range(len(self.lobes))]
        tot = lambda c: " + ".join(f"{c}{i}" for i in range(len(self.lobes)))  # noqa: E731
        brdf = (
            "@njit(inline='always', cache=True, error_model='numpy')\n"
            "def brdf(p, ci, co, cio):\n" + "\n".join(terms) +
            f"\n    return {tot('r')}, {tot('g')}, {tot('b')}\n"
        )
        header = "from numba import njit\n" + "\n".join(sorted(set(imports))) + "\n\n"
        return header + "\n\n".join(bodies) + "\n\n" + brdf

    def interval_source(self) -> tuple[str, list[float]]:
        """Numba source of ``brdf_interval`` for this sum of lobes, and its bound parameters.

        ``brdf_interval(p, pb, co, ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi)``
        returns (lo rgb, hi rgb), the sum of the lobes' enclosures (:meth:`Lobe.interval`); the
        source also defines the constants ``_NEEDS_RW`` and ``_NEEDS_NH`` (whether a lobe reads
        those ranges) and carries its own imports, as :meth:`source` does.
        """
        args = "p, pb, co, ci_lo, ci_hi, cio_lo, cio_hi, rw_lo, rw_hi, nh_lo, nh_hi"
        imports, bodies, bound, needs, offset = [], [], [], set(), 0
        for i, lobe in enumerate(self.lobes):
            enc = lobe.interval(offset, len(bound))
            imports += enc.imports
            bound += [float(v) for v in enc.bound]
            needs |= set(enc.needs)
            bodies.append(f"@njit(inline='always', cache=True, error_model='numpy')\n"
                          f"def _ilobe{i}({args}):\n    return {enc.expr}\n")
            offset += len(lobe.params())
        n = len(self.lobes)
        # Which enclosures of the geometry the lobes read: compile-time constants of the kernel.
        flags = f"_NEEDS_RW = {'rw' in needs}\n_NEEDS_NH = {'nh' in needs}\n\n"
        lines = [f"    t{i} = _ilobe{i}({args})" for i in range(n)]
        tot = ", ".join(" + ".join(f"t{i}[{c}]" for i in range(n)) for c in range(6))
        header = "from numba import njit\n" + "\n".join(sorted(set(imports))) + "\n\n"
        src = header + flags + "\n\n".join(bodies) + (
            "\n\n@njit(inline='always', cache=True, error_model='numpy')\n"
            f"def brdf_interval({args}):\n" + "\n".join(lines) + f"\n    return {tot}\n")
        return src, bound

    def bound_params(self) -> np.ndarray:
        """The extra parameters the enclosures read (``pb``), in lobe order (never empty)."""
        pb = self.interval_source()[1]
        return np.array(pb if pb else [0.0], dtype=np.float64)

    def __add__(self, other: "BRDF") -> "BRDF":
        return BRDF(self.lobes + other.lobes)


# ---- spec strings ------------------------------------------------------------------------

#: spec name -> registered Lobe class, in registration order (the grammar's order)
LOBES: dict[str, type] = {}


def register_lobe(cls: type) -> type:
    """Make ``parse_brdf`` read the lobe class ``cls`` (a decorator).

    ``cls`` sets ``spec_name``, ``spec_keys`` (and ``spec_words``, ``spec_grammar``) and defines
    ``from_spec``. A name taken by another class is an error.
    """
    name = cls.spec_name
    if not (isinstance(name, str) and name.isidentifier()):
        raise DomegaError(f"register_lobe: {cls.__name__}.spec_name must be a name, got {name!r}")
    old = LOBES.get(name)
    if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
        raise DomegaError(f"register_lobe: the lobe name {name!r} is taken by {old.__module__}.{old.__qualname__}")
    LOBES[name] = cls
    return cls


def grammar() -> str:
    """What spec strings accept, from the registered lobes."""
    forms = " | ".join(cls.spec_grammar or f"{name}:[key=value,...]" for name, cls in LOBES.items())
    return (f"{forms}; RGB values as one number or r/g/b; lobes joined by '+', "
            "e.g. lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")


def _value(text: str, key: str, spec: str):
    try:
        parts = [float(v) for v in text.split("/")]
    except ValueError:
        raise DomegaError(f"bad value {key}={text!r} in BRDF {spec!r}; accepted: {grammar()}") from None
    if len(parts) not in (1, 3):
        raise DomegaError(f"{key} takes one number or r/g/b in BRDF {spec!r}")
    if not all(np.isfinite(parts)):  # float() reads 'nan', 'inf' and '1e999'
        raise DomegaError(f"{key}={text!r} in BRDF {spec!r} is not a finite number")
    return parts[0] if len(parts) == 1 else tuple(parts)


def parse_lobe(text: str, spec: str) -> Lobe:
    """One lobe of the spec string ``spec`` from its part ``text`` (``name:key=value,...``)."""
    kind, _, args = text.strip().partition(":")
    cls = LOBES.get(kind)
    if cls is None:
        raise DomegaError(f"unknown BRDF lobe {kind!r} in {spec!r}; accepted: {grammar()}")
    kw = {}
    for item in filter(None, args.split(",")):
        key, eq, val = item.partition("=")
        key = key.strip()
        if not eq or key not in cls.spec_keys:
            raise DomegaError(f"bad parameter {item!r} for {kind} in BRDF {spec!r}; "
                              f"{kind} takes {', '.join(sorted(cls.spec_keys))}")
        if key in kw:
            raise DomegaError(f"{kind} has {key} twice in BRDF {spec!r}; give each key once")
        kw[key] = val.strip() if key in cls.spec_words else _value(val.strip(), key, spec)
    try:
        return cls.from_spec(kw, spec)
    except TypeError as e:
        raise DomegaError(f"bad BRDF {spec!r}: {e}") from None


def parse_brdf(spec: str) -> BRDF:
    """A BRDF from a CLI spec string; the error lists what is accepted."""
    from ..limits import check_lobes

    if not isinstance(spec, str):
        raise DomegaError(f"a BRDF spec is a string, got {type(spec).__name__}; accepted: {grammar()}")
    if not spec or not spec.strip():
        raise DomegaError(f"empty BRDF spec; accepted: {grammar()}")
    parts = spec.split("+")
    check_lobes(len(parts))  # at once, before any lobe is parsed or compiled
    return BRDF(tuple(parse_lobe(t, spec) for t in parts))
