"""BRDF objects: lobes with parameters, their sums, and the CLI spec strings.

A :class:`Lobe` is a Python description of one term of F_r: its parameters (a flat float64
vector) and the name of the Numba function (signature ``f(p, o, ci, co, cio)``, see
:mod:`domega.brdf.lobes`) that evaluates it. A :class:`BRDF` is a sum of lobes. Kernels are
generated for a BRDF from these names (:mod:`domega.estimator.build`), so a user adds a BRDF by
writing one Numba function and one ``Lobe`` subclass, without touching estimator code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DomegaError


def _rgb(value, name: str) -> tuple[float, float, float]:
    v = np.broadcast_to(np.asarray(value, dtype=np.float64), (3,))
    if not np.all(np.isfinite(v)):
        raise DomegaError(f"{name} must be finite, got {value}")
    return tuple(float(x) for x in v)


class Lobe:
    """One term of F_r. Subclasses set ``function`` (and ``module``) and implement ``params``.

    The function follows the contract of :mod:`domega.brdf.lobes` (signature, zero below either
    horizon, float constants as float literals so that it also compiles in float32).
    """

    #: the Numba lobe function ``f(p, o, ci, co, cio) -> (r, g, b)`` and the module holding it
    function: str = ""
    module: str = "domega.brdf.lobes"

    def params(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def spec(self) -> str:
        raise NotImplementedError

    def emit(self, name: str, offset: int) -> tuple[list[str], str]:
        """(imports, source) of a Numba function ``name(p, ci, co, cio)`` for this lobe."""
        imports = [f"from {self.module} import {self.function}"]
        src = f"def {name}(p, ci, co, cio):\n    return {self.function}(p, {offset}, ci, co, cio)\n"
        return imports, src


@dataclass(frozen=True)
class Lambert(Lobe):
    albedo: tuple = (0.5, 0.5, 0.5)
    function = "lambert"

    def __post_init__(self):
        object.__setattr__(self, "albedo", _rgb(self.albedo, "lambert albedo"))

    def params(self):
        return np.array(self.albedo)

    @property
    def spec(self):
        return f"lambert:albedo={_fmt(self.albedo)}"


@dataclass(frozen=True)
class Phong(Lobe):
    exponent: float = 32.0
    ks: tuple = (1.0, 1.0, 1.0)
    function = "phong"

    def __post_init__(self):
        object.__setattr__(self, "ks", _rgb(self.ks, "phong ks"))
        if not self.exponent >= 0:
            raise DomegaError(f"phong exponent must be >= 0, got {self.exponent}")

    def params(self):
        return np.array([*self.ks, self.exponent])

    @property
    def spec(self):
        return f"phong:exponent={self.exponent:g},ks={_fmt(self.ks)}"


@dataclass(frozen=True)
class BlinnPhong(Phong):
    function = "blinn_phong"

    @property
    def spec(self):
        return f"blinn:exponent={self.exponent:g},ks={_fmt(self.ks)}"


@dataclass(frozen=True)
class GGX(Lobe):
    """GGX microfacet reflection. ``fresnel`` is 'none', 'schlick' (``f0``) or 'conductor'
    (``eta``, ``k``); ``smith`` is 'separable' (Mitsuba 3) or 'correlated'."""

    alpha: float = 0.3
    fresnel: str = "none"
    f0: tuple = (0.04, 0.04, 0.04)
    eta: tuple = (0.2, 0.9, 1.1)
    k: tuple = (3.9, 2.4, 2.2)
    smith: str = "separable"
    ks: tuple = (1.0, 1.0, 1.0)

    def __post_init__(self):
        if not 0.0 < self.alpha <= 1.0:
            raise DomegaError(f"ggx alpha must be in (0, 1], got {self.alpha}")
        if self.fresnel not in ("none", "schlick", "conductor"):
            raise DomegaError(f"ggx fresnel must be none, schlick or conductor, got {self.fresnel!r}")
        if self.smith not in ("separable", "correlated"):
            raise DomegaError(f"ggx smith must be separable or correlated, got {self.smith!r}")
        for name in ("f0", "eta", "k", "ks"):
            object.__setattr__(self, name, _rgb(getattr(self, name), f"ggx {name}"))

    def params(self):
        fres = {"none": [], "schlick": list(self.f0), "conductor": [*self.eta, *self.k]}[self.fresnel]
        return np.array([self.alpha, *self.ks, *fres])

    def emit(self, name, offset):
        g = {"separable": "ggx_separable", "correlated": "ggx_correlated"}[self.smith]
        f = f"fresnel_{self.fresnel}"
        imports = [f"from domega.brdf.lobes import {g}, {f}, half_cos"]
        o = offset
        src = (
            f"def {name}(p, ci, co, cio):\n"
            f"    s = {g}(p[{o}], ci, co, cio)\n"
            f"    fr, fg, fb = {f}(p, {o + 4}, half_cos(cio))\n"
            f"    return s * p[{o + 1}] * fr, s * p[{o + 2}] * fg, s * p[{o + 3}] * fb\n"
        )
        return imports, src

    @property
    def spec(self):
        s = f"ggx:alpha={self.alpha:g}"
        if self.fresnel == "schlick":
            s += f",f0={_fmt(self.f0)}"
        elif self.fresnel == "conductor":
            s += f",eta={_fmt(self.eta)},k={_fmt(self.k)}"
        if self.smith != "separable":
            s += f",smith={self.smith}"
        if self.ks != (1.0, 1.0, 1.0):
            s += f",ks={_fmt(self.ks)}"
        return s


def _fmt(rgb) -> str:
    return f"{rgb[0]:g}" if rgb[0] == rgb[1] == rgb[2] else "/".join(f"{v:g}" for v in rgb)


@dataclass(frozen=True)
class BRDF:
    """A sum of lobes, F_r = sum_i lobe_i (cosine folded in)."""

    lobes: tuple = field(default_factory=tuple)

    def __post_init__(self):
        if not self.lobes:
            raise DomegaError("a BRDF needs at least one lobe")
        object.__setattr__(self, "lobes", tuple(self.lobes))

    @property
    def spec(self) -> str:
        return "+".join(lobe.spec for lobe in self.lobes)

    def params(self) -> np.ndarray:
        return np.concatenate([lobe.params() for lobe in self.lobes]).astype(np.float64)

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

    def __add__(self, other: "BRDF") -> "BRDF":
        return BRDF(self.lobes + other.lobes)


# ---- spec strings ------------------------------------------------------------------------

_GRAMMAR = (
    "lambert:albedo=A | phong:exponent=N[,ks=S] | blinn:exponent=N[,ks=S] | "
    "ggx:alpha=A[,f0=F | ,eta=E,k=K][,smith=separable|correlated][,ks=S]; "
    "RGB values as one number or r/g/b; lobes joined by '+', e.g. lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"
)

_KEYS = {
    "lambert": {"albedo"},
    "phong": {"exponent", "ks"},
    "blinn": {"exponent", "ks"},
    "ggx": {"alpha", "f0", "eta", "k", "smith", "ks"},
}


def _value(text: str, key: str, spec: str):
    if key == "smith":
        return text
    try:
        parts = [float(v) for v in text.split("/")]
    except ValueError:
        raise DomegaError(f"bad value {key}={text!r} in BRDF {spec!r}; accepted: {_GRAMMAR}") from None
    if len(parts) not in (1, 3):
        raise DomegaError(f"{key} takes one number or r/g/b in BRDF {spec!r}")
    return parts[0] if len(parts) == 1 else tuple(parts)


def parse_lobe(text: str, spec: str) -> Lobe:
    kind, _, args = text.strip().partition(":")
    if kind not in _KEYS:
        raise DomegaError(f"unknown BRDF lobe {kind!r} in {spec!r}; accepted: {_GRAMMAR}")
    kw = {}
    for item in filter(None, args.split(",")):
        key, eq, val = item.partition("=")
        key = key.strip()
        if not eq or key not in _KEYS[kind]:
            raise DomegaError(f"bad parameter {item!r} for {kind} in BRDF {spec!r}; {kind} takes {', '.join(sorted(_KEYS[kind]))}")
        kw[key] = _value(val.strip(), key, spec)
    try:
        if kind == "lambert":
            return Lambert(albedo=kw.get("albedo", 0.5))
        if kind in ("phong", "blinn"):
            if "exponent" not in kw:
                raise DomegaError(f"{kind} needs exponent=N in BRDF {spec!r}")
            cls = Phong if kind == "phong" else BlinnPhong
            return cls(exponent=float(kw["exponent"]), ks=kw.get("ks", 1.0))
        if "alpha" not in kw:
            raise DomegaError(f"ggx needs alpha=A in BRDF {spec!r}")
        if "f0" in kw and ("eta" in kw or "k" in kw):
            raise DomegaError(f"ggx takes f0 (Schlick) or eta,k (conductor), not both, in {spec!r}")
        fresnel = "schlick" if "f0" in kw else "conductor" if ("eta" in kw or "k" in kw) else "none"
        extra = {k: kw[k] for k in ("f0", "eta", "k", "ks") if k in kw}
        return GGX(alpha=float(kw["alpha"]), fresnel=fresnel, smith=kw.get("smith", "separable"), **extra)
    except TypeError as e:
        raise DomegaError(f"bad BRDF {spec!r}: {e}") from None


def parse_brdf(spec: str) -> BRDF:
    """A BRDF from a CLI spec string; the error lists what is accepted."""
    if not spec or not spec.strip():
        raise DomegaError(f"empty BRDF spec; accepted: {_GRAMMAR}")
    return BRDF(tuple(parse_lobe(t, spec) for t in spec.split("+")))
