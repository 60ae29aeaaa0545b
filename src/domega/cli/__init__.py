"""The ``domega`` command line. Argument parsing and printing only; the work lives elsewhere.

One module per command group: :mod:`.info` (``info``), :mod:`.lights` (``lights``),
:mod:`.render` (``render``, ``demo``), :mod:`.analysis` (``compare``, ``report``),
:mod:`.prefilter` (``prefilter``), :mod:`.cache` (``cache info|clear``); what they
share (the map arguments, output checks) is in :mod:`.common`. Nothing below the CLI imports it.

Every user error (a bad file, a bad argument, an output path that cannot be written) ends in one
line on stderr, ``domega: error: ...``, and exit status 2, with no traceback. Ctrl-C ends in
``domega: interrupted`` and exit status 130, with no partial output and no temporary file left.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from ..errors import DomegaError, DomegaWarning


#: the commands in the order of ``domega --help``: (name, the module of :mod:`domega.cli` that adds it
#: and its arguments, its one-line help, as that module gives it; tests/test_startup.py checks both)
COMMANDS = (
    ("info", "info", "describe an environment map: size, solid angles, power, bad pixels"),
    ("lights", "lights", "reduce a map to L lights (Dirac or box) and write lights.json"),
    ("render", "render", "render a sphere (or a mesh, --mesh) under an environment, by the exact reference sum or an estimator"),
    ("demo", "render", "render spheres under domega's built-in sky for three BRDFs"),
    ("compare", "analysis", "measure every estimator and light set against the reference"),
    ("report", "analysis", "write a self-contained HTML report of a compare folder"),
    ("prefilter", "prefilter", "bake maps for a real-time engine: split-sum specular mips, SH and "
                               "irradiance, DFG LUT (KTX2, DDS, EXR, glTF, ibl.json)"),
    ("cache", "cache", "show or clear the on-disk caches (kernels, map set-up) under $DOMEGA_CACHE"),
)


def command_of(argv: list[str]) -> str | None:
    """The command word of a command line (its first word that is not an option), or None."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def build_parser(command: str | None = "*") -> argparse.ArgumentParser:
    """The ``domega`` parser. Start-up is kept short by importing a command's module only where it
    is needed: ``command`` names the one command whose arguments are added (its module's other
    commands come with it); every other command is a stub with its help line, so ``domega --help``
    and ``--version`` import neither NumPy nor Numba. ``"*"`` (the default) adds them all."""
    import importlib

    from .. import __version__

    parser = argparse.ArgumentParser(prog="domega", description="Image-based lighting that keeps its d(omega).")
    parser.add_argument("--version", action="version", version=f"domega {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    done = set()
    for name, module, text in COMMANDS:  # the order of `domega --help`
        if command == "*" or command == name or any(module == m and command == n for n, m, _ in COMMANDS):
            if module not in done:
                importlib.import_module(f"{__name__}.{module}").add_commands(sub)
                done.add(module)
        else:
            sub.add_parser(name, help=text)
    return parser


def _warning_line(message, category, filename, lineno, file=None, line=None):
    prefix = "domega: warning: " if issubclass(category, DomegaWarning) else f"{category.__name__}: "
    print(prefix + str(message), file=sys.stderr)


def _caused_by_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was raised while handling, or because of, a KeyboardInterrupt."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _on_sigint(signum, frame):
    """Ctrl-C: record it (so that an interrupt swallowed inside a ctypes callback still stops every
    output, :func:`domega.files.note_interrupt`), then raise KeyboardInterrupt as Python does."""
    from ..files import note_interrupt

    note_interrupt()
    raise KeyboardInterrupt


def _quiet_unraisable(unraisable) -> None:
    """sys.unraisablehook: a KeyboardInterrupt that Python drops (raised inside a ctypes callback)
    is already noted by :func:`_on_sigint`, so it prints nothing; anything else as Python prints it."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        return
    sys.__unraisablehook__(unraisable)


def _interrupted() -> int:
    print("domega: interrupted", file=sys.stderr)
    return 130


def main(argv: list[str] | None = None) -> int:
    import signal
    import threading

    from .. import wide_vectors
    from ..files import discard_pending, interrupt_noted, note_interrupt

    wide_vectors()  # this process's Numba kernels use the CPU's full vector width (domega/__init__.py)
    note_interrupt(False)
    previous = None
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is \
            signal.default_int_handler:
        previous = signal.signal(signal.SIGINT, _on_sigint)
        sys.unraisablehook = _quiet_unraisable

    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        parser = build_parser(command_of(argv))
        args = parser.parse_args(argv)
        if not hasattr(args, "negative"):
            args.negative = "absorb"
        with warnings.catch_warnings():
            warnings.showwarning = _warning_line
            code = int(args.func(args) or 0)
        # An interrupt that a callback swallowed: the command finished, but wrote nothing (files.py).
        return _interrupted() if interrupt_noted() else code
    except DomegaError as e:
        print(f"domega: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # the system refused (disk full, I/O error) while writing a file
        where = f"{e.filename}: " if e.filename else ""
        print(f"domega: error: {where}{e.strerror or e}; check the disk and the path", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted()
    except MemoryError:  # where no check before the work could name the size (they do where they can)
        print("domega: error: out of memory; close other programs, or give a smaller map, --res or --count",
              file=sys.stderr)
        return 2
    except Exception as e:
        # Ctrl-C inside an extension module's import surfaces as that import's error, caused by the
        # KeyboardInterrupt (scipy: "ImportError: initialization failed"): still an interrupt.
        if _caused_by_interrupt(e) or interrupt_noted():
            return _interrupted()
        raise
    finally:
        discard_pending()  # no temporary output file outlives the command, whatever ended it
        note_interrupt(False)  # the next command in this process (a program calling main) starts clean
        if previous is not None:  # a program that calls main() gets its own handler back
            signal.signal(signal.SIGINT, previous)
            sys.unraisablehook = sys.__unraisablehook__
