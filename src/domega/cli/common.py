"""What the ``domega`` commands share: the environment-map arguments, output checks, JSON files."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import DomegaError


def add_env_args(p: argparse.ArgumentParser) -> None:
    """ENV and the flags that say how to read it: --layout, --negative, --nonfinite, --yaw."""
    p.add_argument("env", metavar="ENV", help="environment map (EXR, HDR, PFM); a path with {face} for six face files")
    add_map_flags(p)


def add_map_flags(p: argparse.ArgumentParser) -> None:
    """The flags that say how to read a map: --layout, --negative, --nonfinite, --yaw (every command
    that loads maps takes all of them)."""
    from ..environment.layout import LAYOUTS
    from ..environment.policies import NEGATIVE_POLICIES, NONFINITE_POLICIES

    p.add_argument("--layout", choices=LAYOUTS, default="auto", help="image layout (default: detected from the aspect ratio)")
    p.add_argument("--negative", choices=NEGATIVE_POLICIES, default="absorb",
                   help="negative pixels: absorb into positive neighbours (default, power-preserving), clamp, keep or error")
    p.add_argument("--nonfinite", choices=NONFINITE_POLICIES, default="error", help="what to do with NaN/Inf pixels (default: error)")
    p.add_argument("--yaw", type=float, default=0.0, help="turn the environment about +Y by this many degrees")


def load_env(args):
    """The map named by the arguments of :func:`add_env_args`."""
    from ..api import load_environment

    return load_environment(args.env, layout=args.layout, negative=args.negative, nonfinite=args.nonfinite,
                            yaw=args.yaw)


#: said in the help of every output flag
MAKES_FOLDERS = "missing folders are created"


def check_output(path: str, suffixes: tuple[str, ...], flag: str):
    """An :class:`~domega.files.OutputFile` for ``path``, checked before any work: a DomegaError
    naming ``flag`` if it has the wrong suffix or cannot be written (:func:`domega.files.prepare_output`
    creates its temporary file next to it; the CLI removes it on any exit)."""
    from ..files import prepare_output

    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise DomegaError(f"{flag} {path}: the file name must end in {' or '.join(suffixes)}")
    return prepare_output(path, flag)  # the text as given: a trailing / is refused


def write_json(path, obj) -> None:
    import json

    from ..files import write_text

    write_text(path, json.dumps(obj, indent=1))
