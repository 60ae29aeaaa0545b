"""``domega lights``: reduce a map to L lights and write them (lights.json, glTF, Mitsuba)."""

from __future__ import annotations

import warnings

from ..errors import DomegaWarning
from .common import MAKES_FOLDERS, add_env_args, check_output, load_env, write_json


def cmd_lights(args) -> int:
    from ..api import build_lights
    from ..selection import LIGHT_METHODS
    from ..limits import check_lights

    check_lights(args.count)  # before the map is loaded
    from ..limits import prefer_small_pages

    prefer_small_pages()  # one read, no reuse: huge pages cost more than they save here
    out = check_output(args.output, (".json",), "-o")
    gltf = check_output(args.gltf, (".gltf",), "--gltf") if args.gltf else None
    mts = check_output(args.mitsuba, (".json",), "--mitsuba") if args.mitsuba else None
    env = load_env(args)
    lights = build_lights(env, args.method, args.count, seed=args.seed, weights=args.weights, model=args.model,
                          subdivisions=args.subdivisions, progress=True)
    lights.save(out)
    tot, ref = lights.total_power, lights.env_power  # the power of the reading it was built on
    entry = LIGHT_METHODS.get(lights.method)
    kind = entry.kind if entry is not None else lights.selection.kind
    # A map without power (warned at load) gives zero-power lights: no fraction of nothing to print.
    kept = f"power {tot.sum() / ref.sum():.9f} of the map's" if ref.sum() > 0 else "power 0 (the map has none)"
    print(f"wrote {out}: {lights.count} lights by {lights.method} ({kind}"
          f"{', ' + lights.weights + ' weights' if kind == 'dirac' else ''}); {kept}")
    weak = lights.weak_power_warning()
    if weak:
        warnings.warn(weak, DomegaWarning, stacklevel=2)
    if gltf:
        write_json(gltf, lights.to_gltf())
        print(f"wrote {gltf}")
    if mts:
        write_json(mts, lights.to_mitsuba())
        print(f"wrote {mts}")
    return 0


def add_commands(sub) -> None:
    from ..environment.readings import MODELS
    from ..selection import METHODS

    p = sub.add_parser("lights", help="reduce a map to L lights (Dirac or box) and write lights.json")
    add_env_args(p)
    # No argparse choices: an unknown method is a DomegaError, one line like every user error.
    p.add_argument("--method", required=True, metavar="METHOD", help=f"light-set builder: {', '.join(METHODS)}")
    p.add_argument("--count", required=True, type=int, help="number of lights L (exactly this many)")
    p.add_argument("--seed", type=int, default=0, help="seed for the random builders (default 0)")
    # No argparse choices (one error line, as for --method); the registry checks the value.
    p.add_argument("--weights", default=None, metavar="transpose|voronoi",
                   help="what a Dirac light's power is: transpose (default; its own cell's R^Delta, seed Eq. 16 "
                        "with S+ = S^T: about L/K of the map's power, for measuring that loss) or voronoi (the "
                        "R^Delta of its Voronoi region on the sphere: the whole map's power, for export). "
                        "Box methods carry their regions' power and take neither")
    p.add_argument("--model", choices=MODELS, default="box",
                   help="build on the map under this reading: the set's cells are the reading's points, and "
                        "`domega render --model` with the same reading uses it as it is (default box, the map's cells; "
                        "such a set is read through any reading by its cells)")
    p.add_argument("--subdivisions", type=int, default=None,
                   help="sub-cells per cell edge of the reading (box: default 1; bilinear: even, default 2)")
    p.add_argument("-o", "--output", required=True, help=f"output lights.json ({MAKES_FOLDERS})")
    p.add_argument("--gltf", default=None, help=f"also write glTF KHR_lights_punctual directional lights ({MAKES_FOLDERS})")
    p.add_argument("--mitsuba", default=None, help=f"also write a Mitsuba 3 scene dict of directional emitters (JSON; {MAKES_FOLDERS})")
    p.set_defaults(func=cmd_lights)
