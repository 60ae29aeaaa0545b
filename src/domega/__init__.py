"""domega: image-based lighting that keeps its d(omega).

Implements Ben-Artzi (2005), "Approximating the Reflection Integral as a Summation: Where did the
d omega_i go?": the reflection sum R diag(Delta omega) F_r^T over exact partitions of the sphere,
its reduction to a few lights by selection matrices, and measurements of what each shortcut loses.

The public API (docs/api.md): :func:`load_environment`, :func:`parse_brdf`, :func:`render`,
:func:`build_lights`, :func:`estimate`, :func:`compare`. They live in :mod:`domega.api` and are
resolved on first use, so ``import domega`` imports no NumPy kernels, Numba or SciPy.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"


class _WideVectors:
    """Numba's CPU features with LLVM's preference for 256-bit vectors turned off, where the CPU has AVX-512.

    LLVM tunes Intel AVX-512 CPUs to prefer 256-bit registers, so Numba's loops use half the
    vector width the machine has (the float32 reference kernel gains 18% on 512-bit ones,
    docs/BENCHMARKS.md, reference section). Numba fixes its code generator's CPU features when
    its first function is compiled, so this one-shot import hook sets ``NUMBA_CPU_FEATURES`` (the
    host's features plus ``-prefer-256-bit``) as Numba is first imported. It does nothing if
    ``NUMBA_CPU_NAME`` or ``NUMBA_CPU_FEATURES`` is set, with ``DOMEGA_VECTOR_BITS=256``, on a
    CPU without AVX-512, or if Numba was imported before domega. The features are part of
    Numba's cache key, so the two widths never share compiled code.

    The setting is process-wide (every Numba library in the process, and child processes, see
    it), so a library import does not make it: the ``domega`` command calls :func:`wide_vectors`
    for its own process, and a program that imports domega opts in with ``DOMEGA_VECTOR_BITS=512``
    or by calling :func:`wide_vectors` before Numba is imported.
    """

    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name == "numba":
            _sys.meta_path.remove(cls)
            cls.configure()
        return None  # the ordinary finders import it

    @staticmethod
    def configure() -> None:
        env = _os.environ
        if env.get("DOMEGA_VECTOR_BITS") == "256" or "NUMBA_CPU_NAME" in env or "NUMBA_CPU_FEATURES" in env:
            return
        try:
            import llvmlite.binding as ll

            ll.initialize_native_target()
            features = ll.get_host_cpu_features()
            if features.get("avx512f"):
                env["NUMBA_CPU_FEATURES"] = features.flatten() + ",-prefer-256-bit"
        except Exception:  # no LLVM host information: Numba's defaults
            pass


def wide_vectors() -> bool:
    """Let Numba use 512-bit vectors where the CPU has AVX-512 (:class:`_WideVectors`); True if the
    hook is in place, False if Numba is already imported (too late: its default width stays)."""
    if "numba" in _sys.modules:
        return False
    if _WideVectors not in _sys.meta_path:
        _sys.meta_path.insert(0, _WideVectors)
    return True


if _os.environ.get("DOMEGA_VECTOR_BITS") == "512":
    wide_vectors()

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
