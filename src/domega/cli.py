"""The ``domega`` command line. Argument parsing and printing only; the work lives elsewhere.

Every user error (a bad file, a bad argument) ends in one line on stderr, ``domega: error: ...``,
and exit status 2, with no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings

import numpy as np

from .errors import DomegaError, DomegaWarning


def _add_env_args(p: argparse.ArgumentParser) -> None:
    from .environment.layout import LAYOUTS
    from .environment.policies import NEGATIVE_POLICIES, NONFINITE_POLICIES

    p.add_argument("env", metavar="ENV", help="environment map (EXR, HDR, PFM); a path with {face} for six face files")
    p.add_argument("--layout", choices=LAYOUTS, default="auto", help="image layout (default: detected from the aspect ratio)")
    p.add_argument("--negative", choices=NEGATIVE_POLICIES, default="absorb",
                   help="negative pixels: absorb into positive neighbours (default, power-preserving), clamp, keep or error")
    p.add_argument("--nonfinite", choices=NONFINITE_POLICIES, default="error", help="what to do with NaN/Inf pixels (default: error)")
    p.add_argument("--yaw", type=float, default=0.0, help="turn the environment about +Y by this many degrees")


def _load(args):
    from .environment.io import load_environment
    from .sphere import rotation_yaw

    env = load_environment(args.env, layout=args.layout, negative=args.negative, nonfinite=args.nonfinite)
    if args.yaw:
        env = env.rotated(rotation_yaw(args.yaw))
    return env


def info_dict(env) -> dict:
    """The ``domega info --json`` object for a loaded map."""
    from .environment.envmap import LUMINANCE_WEIGHTS

    p = env.partition
    shape = p.image_shape
    height, width = (shape[0], shape[1]) if len(shape) == 2 else (shape[-2], shape[-1])
    k, direction, lum = env.brightest()
    return {
        "file": env.report.get("file", env.name),
        "width": int(width),
        "height": int(height),
        "layout": env.report.get("layout", p.kind),
        "partition": p.spec,
        "cells": int(p.size),
        "solid_angle_sum": float(p.solid_angles.sum()),
        "model": "box",
        "power": [float(v) for v in env.power],
        "luminance_power": float(env.power @ LUMINANCE_WEIGHTS),
        "negative_policy": env.report.get("negative_policy"),
        "negative_pixels": int(env.report.get("negative_pixels", 0)),
        "negative_power_fraction": float(env.report.get("negative_power_fraction", 0.0)),
        "nonfinite_pixels": int(env.report.get("nonfinite_pixels", 0)),
        "max_radiance": float(env.radiance.max()),
        "max_luminance": lum,
        "brightest_cell": k,
        "brightest_direction": [float(v) for v in direction],
    }


def policy_table(path: str, layout: str, nonfinite: str) -> dict:
    """Power of a map under each negative-value policy, with the absorb statistics."""
    from .environment.io import load_environment
    from .environment.policies import apply_negative

    raw = load_environment(path, layout=layout, negative="keep", nonfinite=nonfinite, warn=False)
    out = {}
    for policy in ("keep", "clamp", "absorb"):
        rad, rep = apply_negative(raw.radiance, raw.partition.solid_angles, policy, path, warn=False,
                                  directions=raw.partition.directions)
        power = (rad * raw.partition.solid_angles[:, None]).sum(axis=0)
        entry = {"power": [float(v) for v in power], "negative_values_left": int((rad < 0).sum())}
        entry.update({k: v for k, v in rep.items() if k.startswith("absorb_")})
        out[policy] = entry
    return out


def cmd_info(args) -> int:
    env = _load(args)
    d = info_dict(env)
    if d["negative_pixels"] or args.negative == "keep":
        try:
            d["policies"] = policy_table(args.env, args.layout, args.nonfinite)
        except DomegaError as e:  # e.g. a channel whose total is negative cannot be absorbed
            d["policies"] = {"error": str(e)}
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"{d['file']}: {d['layout']} {d['width']}x{d['height']}, {d['partition']}, K = {d['cells']} cells")
    print(f"  sum of solid angles  {d['solid_angle_sum']:.15f} sr (4 pi = {4 * np.pi:.15f})")
    print(f"  power (box, sum R dw) R {d['power'][0]:.6g}  G {d['power'][1]:.6g}  B {d['power'][2]:.6g}  W m^-2")
    print(f"  negative pixels      {d['negative_pixels']} (policy {d['negative_policy']}, {100 * d['negative_power_fraction']:.3g}% of power)")
    print(f"  non-finite pixels    {d['nonfinite_pixels']}")
    print(f"  max radiance         {d['max_radiance']:.6g}; brightest direction {np.round(d['brightest_direction'], 4).tolist()}")
    pol = d.get("policies", {})
    if "keep" in pol:
        keep = np.array(pol["keep"]["power"])
        print("  power by negative policy (RGB; change vs keep):")
        for name, entry in pol.items():
            p_ = np.array(entry["power"])
            extra = ""
            if name == "absorb":
                extra = (f"  moved {100 * entry['absorb_relocated_fraction']:.3g}% of power, "
                         f"at most {entry['absorb_max_angle_deg']:.3g} deg")
            print(f"    {name:7s} {np.round(p_, 5).tolist()}  {100 * (p_.sum() / keep.sum() - 1):+.3g}%{extra}")
    elif "error" in pol:
        print(f"  policies: {pol['error']}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="domega", description="Image-based lighting that keeps its d(omega).")
    parser.add_argument("--version", action="version", version=f"domega {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="describe an environment map: size, solid angles, power, bad pixels")
    _add_env_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_info)

    from . import cli_render

    cli_render.add_commands(sub, _add_env_args)
    from . import cli_analysis

    cli_analysis.add_commands(sub)
    return parser


def _warning_line(message, category, filename, lineno, file=None, line=None):
    prefix = "domega: warning: " if issubclass(category, DomegaWarning) else f"{category.__name__}: "
    print(prefix + str(message), file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args._load = _load
    if not hasattr(args, "negative"):
        args.negative = "absorb"
    with warnings.catch_warnings():
        warnings.showwarning = _warning_line
        try:
            return int(args.func(args) or 0)
        except DomegaError as e:
            print(f"domega: error: {e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("domega: interrupted", file=sys.stderr)
            return 130
