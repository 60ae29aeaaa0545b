"""domega: image-based lighting that keeps its d(omega).

Implements Ben-Artzi (2005), "Approximating the Reflection Integral as a Summation: Where did the
d omega_i go?": the reflection sum R diag(Delta omega) F_r^T over exact partitions of the sphere,
its reduction to a few lights by selection matrices, and measurements of what each shortcut loses.

The public API (docs/api.md): :func:`load_environment`, :func:`parse_brdf`, :func:`render`,
:func:`build_lights`, :func:`estimate`, :func:`compare`. They live in :mod:`domega.api` and are
resolved on first use, so ``import domega`` imports no NumPy kernels, Numba or SciPy.
"""

__version__ = "0.1.0"

#: the names resolved lazily from :mod:`domega.api`
API = ("load_environment", "parse_brdf", "render", "build_lights", "estimate", "compare")
__all__ = ["__version__", *API]


def __getattr__(name: str):
    if name in API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'domega' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(API))
