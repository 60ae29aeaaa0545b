"""``domega info``: describe an environment map."""

from __future__ import annotations

import json

import numpy as np

from ..errors import DomegaError
from .common import add_env_args


def _fraction(value):
    return None if value is None else float(value)  # None: the signed total is not positive


def info_dict(env) -> dict:
    """The ``domega info --json`` object for a loaded map."""
    from ..environment.envmap import LUMINANCE_WEIGHTS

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
        "negative_power_fraction": _fraction(env.report.get("negative_power_fraction", 0.0)),
        "nonfinite_pixels": int(env.report.get("nonfinite_pixels", 0)),
        "max_radiance": float(env.radiance.max()),
        "max_luminance": lum,
        "brightest_cell": k,
        "brightest_direction": [float(v) for v in direction],
    }


def _power(radiance, solid_angles):
    from ..environment.envmap import _power as power

    return power(np.ascontiguousarray(radiance), np.ascontiguousarray(solid_angles, dtype=np.float64))


def policy_table(path: str, layout: str, nonfinite: str) -> dict:
    """Power of a map under each negative-value policy, with the absorb statistics (reads the file;
    ``domega info`` computes the same table from its one read, :func:`load_with_policies`)."""
    from ..environment.io import load_environment
    from ..environment.policies import apply_negative

    raw = load_environment(path, layout=layout, negative="keep", nonfinite=nonfinite, warn=False)
    out = {}
    for policy in ("keep", "clamp", "absorb"):
        rad, rep = apply_negative(raw.radiance, raw.partition.solid_angles, policy, path, warn=False,
                                  partition=raw.partition)
        power = _power(rad, raw.partition.solid_angles)
        entry = {"power": [float(v) for v in power], "negative_values_left": int((rad < 0).sum())}
        entry.update({k: v for k, v in rep.items() if k.startswith("absorb_")})
        out[policy] = entry
    return out


def load_with_policies(path: str, layout: str = "auto", negative: str = "absorb", nonfinite: str = "error",
                       yaw: float = 0.0, table: bool | None = None):
    """(the map as ``load_environment`` gives it, the per-policy table of :func:`policy_table` or
    None) from one read of the file: keep's and clamp's powers are summed from the pixels as read
    (clamp's as max(R, 0), the bits of clamping first), then the chosen policy runs in place, and
    absorb's entry is that result when the policy is absorb (else absorb runs on one float32 copy).
    ``table``: compute it (None: when the map has negative pixels or the policy is keep, as
    ``domega info`` shows it). An absorb that fails inside the table gives ``{"error": message}``."""
    from ..environment.io import check_yaw, finish_environment, read_cells
    from ..environment.policies import apply_negative, cell_power, negative_statistics, negative_values

    yaw = check_yaw(yaw)
    raw = read_cells(path, layout, nonfinite)
    r, part = raw.radiance, raw.partition
    # One pass: the negative values' statistics (handed to the policy), and keep's and clamp's
    # powers and negative count (the bits of _power, _power_clamped and count_nonzero(r < 0)).
    stats = raw.statistics if raw.statistics is not None else negative_statistics(r, None, part)
    if table is None:
        table = negative == "keep" or stats[0] > 0
    if not table:
        rad, rep = apply_negative(r, None, negative, path, warn=True, partition=part, inplace=True, statistics=stats)
        return finish_environment(raw, negative, True, yaw, applied=(rad, rep), statistics=stats), None
    out = {"keep": {"power": [float(v) for v in stats.power], "negative_values_left": stats.negative_values},
           "clamp": {"power": [float(v) for v in stats.power_clamped], "negative_values_left": 0}}
    if negative == "absorb":
        rad, rep = apply_negative(r, None, "absorb", path, warn=True, partition=part, inplace=True, statistics=stats)
        applied = (rad, rep)
    else:
        if negative == "error":
            apply_negative(r, None, "error", path, statistics=stats)  # raises when there are negative pixels
        try:
            rad, rep = apply_negative(r, None, "absorb", path, warn=False, partition=part, statistics=stats)  # a copy
        except DomegaError as e:
            out = {"error": str(e)}
        applied = None
    env = finish_environment(raw, negative, True, yaw, applied=applied, statistics=stats)
    if "error" not in out:
        # absorb's power: the map's own when it is the map (summed once, by finish_environment)
        power = env.power if applied is not None else cell_power(rad, None, part)
        entry = {"power": [float(v) for v in power], "negative_values_left": negative_values(rad)}
        entry.update({k: v for k, v in rep.items() if k.startswith("absorb_")})
        out["absorb"] = entry
        del rad
    return env, out


def cmd_info(args) -> int:
    from ..environment.policies import percent_of_power
    from ..limits import prefer_small_pages

    prefer_small_pages()  # one read, no reuse: huge pages cost more than they save here

    # One read: the per-policy table comes from the same pixels as the map (no second load).
    env, table = load_with_policies(args.env, args.layout, args.negative, args.nonfinite, args.yaw)
    d = info_dict(env)
    if table is not None:
        d["policies"] = table  # {"error": ...} when absorb cannot run (a channel whose total is negative)
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"{d['file']}: {d['layout']} {d['width']}x{d['height']}, {d['partition']}, K = {d['cells']} cells")
    print(f"  sum of solid angles  {d['solid_angle_sum']:.15f} sr (4 pi = {4 * np.pi:.15f})")
    print(f"  power (box, sum R dw) R {d['power'][0]:.6g}  G {d['power'][1]:.6g}  B {d['power'][2]:.6g}  W m^-2")
    print(f"  negative pixels      {d['negative_pixels']} (policy {d['negative_policy']}, "
          f"{percent_of_power(d['negative_power_fraction'])})")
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
            change = f"{100 * (p_.sum() / keep.sum() - 1):+.3g}%" if keep.sum() > 0 else "n/a (keep's total <= 0)"
            print(f"    {name:7s} {np.round(p_, 5).tolist()}  {change}{extra}")
    elif "error" in pol:
        print(f"  policies: {pol['error']}")
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("info", help="describe an environment map: size, solid angles, power, bad pixels")
    add_env_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_info)
