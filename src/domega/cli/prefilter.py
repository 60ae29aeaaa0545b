"""``domega prefilter``: the engine bake of one or many maps (KTX2, DDS, EXR, glTF, ibl.json).

The flags are a contract (issue 14, item 1): ``ENV... -o DIR --size --mips --format
--roughness-map --brdf --model --subdivisions --layout --negative --nonfinite --yaw --sun
--sh-order --sh-window --lut --tol --scheduler``. Every check of the arguments happens here,
before a map is read; the work is :func:`domega.analysis.prefilter_maps.run_prefilter`.
"""

from __future__ import annotations

import math

from ..errors import DomegaError
from .common import MAKES_FOLDERS, add_map_flags

#: face sizes --size accepts: powers of two in this range
SIZE_RANGE = (4, 8192)
ROUGHNESS_MAPS = ("linear", "filament", "unity")
BRDFS = ("ggx",)
#: SH orders --sh-order accepts
SH_ORDERS = (0, 1, 2, 3, 4)
#: --lut sizes
LUT_RANGE = (8, 1024)


def default_mips(size: int) -> int:
    """Mips from ``size`` down to 4 x 4 (the default of --mips)."""
    return int(math.log2(size)) - 1


def check_args(args) -> None:
    """A DomegaError naming the flag for every value outside what the bake accepts."""
    from ..environment.io import check_yaw

    lo, hi = SIZE_RANGE
    if not (lo <= args.size <= hi and args.size & (args.size - 1) == 0):
        raise DomegaError(f"--size {args.size}: the face size of mip 0 must be a power of two from {lo} to {hi} "
                          f"(e.g. --size 256)")
    most = int(math.log2(args.size)) + 1
    if args.mips is None:
        args.mips = default_mips(args.size)
    elif not 1 <= args.mips <= most:
        raise DomegaError(f"--mips {args.mips}: a {args.size}x{args.size} face has 1 to {most} mips "
                          f"(log2({args.size}) + 1, down to 1x1); the default, {default_mips(args.size)}, "
                          f"goes down to 4x4")
    if args.sh_order not in SH_ORDERS:
        raise DomegaError(f"--sh-order {args.sh_order}: SH orders 0 to 4 are baked (2 gives the 9 coefficients "
                          f"engines use)")
    if args.sh_window is not None and not (math.isfinite(args.sh_window) and args.sh_window >= 0.0):
        raise DomegaError(f"--sh-window {args.sh_window}: the window must be a finite number >= 0")
    if not LUT_RANGE[0] <= args.lut <= LUT_RANGE[1]:
        raise DomegaError(f"--lut {args.lut}: the DFG LUT size must be from {LUT_RANGE[0]} to {LUT_RANGE[1]} "
                          f"(e.g. --lut 128)")
    if not (math.isfinite(args.tol) and 0.0 < args.tol < 1.0):
        raise DomegaError(f"--tol {args.tol}: the relative bound per texel must be between 0 and 1 (e.g. 0.005)")
    if args.subdivisions is not None and args.subdivisions < 1:
        raise DomegaError(f"--subdivisions {args.subdivisions}: must be >= 1")
    args.yaw = check_yaw(args.yaw)


def cmd_prefilter(args) -> int:
    from ..analysis.prefilter_maps import PrefilterSpec, run_prefilter

    check_args(args)
    spec = PrefilterSpec(size=args.size, mips=args.mips, pixel_format=args.format, roughness_map=args.roughness_map,
                         brdf=args.brdf, model=args.model, subdivisions=args.subdivisions, layout=args.layout,
                         negative=args.negative, nonfinite=args.nonfinite, yaw=args.yaw, sun=args.sun,
                         sh_order=args.sh_order, sh_window=args.sh_window, lut=args.lut, tol=args.tol)
    done = run_prefilter(args.env, spec, args.out, scheduler=args.scheduler, progress=not args.quiet)
    for r in done:
        if r["resumed"]:
            print(f"{r['folder']}: already baked by an earlier run with these arguments ({r['map']})")
        else:
            sun = ", sun cut out" if r["sun"] else ""
            print(f"{r['folder']}: {r['files']} files from {r['map']} in {r['seconds']:.1f} s{sun}")
    return 0


def add_commands(sub) -> None:
    from ..environment.readings import MODELS

    p = sub.add_parser("prefilter", help="bake maps for a real-time engine: split-sum specular mips, SH and "
                                         "irradiance, DFG LUT (KTX2, DDS, EXR, glTF, ibl.json)")
    p.add_argument("env", metavar="ENV", nargs="+",
                   help="environment maps (EXR, HDR, PFM; a path with {face} for six face files)")
    p.add_argument("-o", "--out", required=True, metavar="DIR",
                   help=f"output folder ({MAKES_FOLDERS}); several maps go into DIR/<map name>/; a run stopped by "
                        "Ctrl-C resumes when started again")
    p.add_argument("--size", type=int, default=256, help="face size of mip 0, a power of two (default 256)")
    p.add_argument("--mips", type=int, default=None,
                   help="number of mips, roughness 0 to 1 (default: down to 4x4; at most log2(size) + 1, down to 1x1)")
    p.add_argument("--format", choices=("rgba16f", "rgba32f"), default="rgba16f",
                   help="texel format of the KTX2, DDS and EXR files (default rgba16f; a texel above 65504 needs "
                        "rgba32f or --sun auto)")
    p.add_argument("--roughness-map", choices=ROUGHNESS_MAPS, default="linear",
                   help="roughness of mip k: linear k/(mips-1) (glTF EXT_lights_image_based, default), filament, unity "
                        "(docs/conventions.md)")
    p.add_argument("--brdf", choices=BRDFS, default="ggx", help="the lobe prefiltered (GGX, alpha = roughness^2)")
    p.add_argument("--model", choices=MODELS, default="box", help="reading of the map's pixels (default box, as in render)")
    p.add_argument("--subdivisions", type=int, default=None,
                   help="sub-cells per cell edge of the reading (box: default 1; bilinear: even, default 2)")
    add_map_flags(p)
    p.add_argument("--sun", choices=("none", "auto"), default="none",
                   help="auto: cut the dominant compact source out into a directional light (glTF KHR_lights_punctual "
                        "and lights.json) and prefilter the rest; none: prefilter the whole map (default)")
    p.add_argument("--sh-order", type=int, default=2, help="SH order of the irradiance, 0 to 4 (default 2: 9 coefficients)")
    p.add_argument("--sh-window", type=float, default=None, help="window the SH against ringing (Sloan); default none")
    p.add_argument("--lut", type=int, default=128, help="size of the DFG LUT (default 128)")
    p.add_argument("--tol", type=float, default=0.005, help="relative bound on each texel's error (default 0.005)")
    p.add_argument("--scheduler", default="local",
                   help="'local' (Dask local processes, default), 'sync' (this process) or a Dask scheduler address")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_prefilter)
