"""CLI commands that render: ``domega render`` and ``domega demo``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import DomegaError

DEMO_BRDFS = ("lambert:albedo=0.8", "ggx:alpha=0.3", "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")


def _check_output(path: str, suffixes: tuple[str, ...], flag: str) -> Path:
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise DomegaError(f"{flag} {path}: the file name must end in {' or '.join(suffixes)}")
    parent = p.parent if str(p.parent) else Path(".")
    if parent.exists() and not os.access(parent, os.W_OK):
        raise DomegaError(f"{flag} {path}: the folder {parent} is not writable")
    if p.is_dir():
        raise DomegaError(f"{flag} {path}: is a directory")
    return p


def shading_points(camera: str, res: int):
    from .shading import orthographic_sphere, perspective_sphere

    if res < 1 or res > 8192:
        raise DomegaError(f"--res must be between 1 and 8192, got {res}")
    if camera == "ortho":
        return orthographic_sphere(res)
    if camera == "persp":
        return perspective_sphere(res)
    raise DomegaError(f"unknown --camera {camera!r}; use ortho or persp")


def render_image(env, brdf_spec: str, res: int = 256, camera: str = "ortho", model: str = "box",
                 subdivisions: int | None = None, progress: bool | None = None, precision: str = "float64"):
    """(image (res, res, 3), Estimate) of the reference sum for a sphere under ``env``."""
    from .brdf import parse_brdf
    from .environment import quadrature
    from .estimator.reference import reference

    brdf = parse_brdf(brdf_spec)
    points = shading_points(camera, res)
    quad = quadrature(env, model, subdivisions)
    est = reference(quad, brdf, points, progress=progress, precision=precision)
    return est.image(points), est


def cmd_render(args) -> int:
    from .brdf import parse_brdf
    from .environment.io import write_exr, write_png

    out = _check_output(args.output, (".exr",), "-o")
    png = _check_output(args.png, (".png",), "--png") if args.png else None
    from .estimator.approximations import ESTIMATORS, NEEDS_LIGHTS, estimate
    from .selection import load_lights

    brdf = parse_brdf(args.brdf)  # fail on a bad spec before loading anything
    name = args.estimator or ("eq16-dirac" if args.lights else "eq7-weighted")
    if name not in ESTIMATORS:
        raise DomegaError(f"unknown --estimator {name!r}; use one of {', '.join(ESTIMATORS)}")
    if args.precision != "float64" and name != "eq7-weighted":
        raise DomegaError(f"--precision {args.precision} applies to the reference sum only "
                          f"(--estimator eq7-weighted), not to --estimator {name}")
    if name in NEEDS_LIGHTS and not args.lights:
        raise DomegaError(f"--estimator {name} needs --lights lights.json (made by `domega lights`)")
    points = shading_points(args.camera, args.res)
    env = args._load(args)
    lights = load_lights(args.lights, env) if args.lights else None
    if name == "eq7-weighted":
        img, est = render_image(env, args.brdf, args.res, args.camera, args.model, args.subdivisions,
                                precision=args.precision)
    else:
        count = args.count
        if name == "sg-extent" and args.samples is not None:
            # --samples set sg-extent's lobe points before --count did: honour it as nodes per lobe.
            if count is not None and count != args.samples:
                raise DomegaError(f"--estimator sg-extent: --samples {args.samples} and --count {args.count} both give "
                                  "the cubature nodes per lobe; give one of them")
            count = args.samples
        samples = 4 if args.samples is None else args.samples
        est = estimate(name, env, brdf, points, lights, samples=samples, seed=args.seed, count=count)
        img = est.image(points)
    write_exr(out, img)
    print(f"wrote {out}  ({est.estimator}, model {est.model}, F_r in {est.precision}, "
          f"{est.pairs / max(est.seconds, 1e-9) / 1e9:.2f}e9 pairs/s)")
    if png:
        write_png(png, img, args.exposure)
        print(f"wrote {png}")
    return 0


def cmd_demo(args) -> int:
    from .environment.io import save_environment, write_png
    from .environment.procedural import sky

    outdir = Path(args.output)
    outdir.mkdir(parents=True, exist_ok=True)
    env = sky()
    paths = [save_environment(outdir / "sky.exr", env), write_png(outdir / "sky.png", env.image)]
    images = []
    for spec in DEMO_BRDFS:
        img, est = render_image(env, spec, args.res, "ortho", "box", progress=True)
        stem = spec.split(":")[0] if "+" not in spec else "lambert+ggx"
        stem = {"lambert": "lambert", "ggx": "ggx"}.get(stem, stem)
        paths += [_write_pair(outdir / f"sphere_{stem}", img)]
        images.append((spec, img))
        print(f"  {spec:45s} {est.seconds:6.2f} s  mean radiance {est.radiance.mean(axis=0).round(4).tolist()}")
    paths.append(_contact_sheet(outdir / "demo.png", env, images))
    for p in paths:
        for q in (p if isinstance(p, tuple) else (p,)):
            print(f"wrote {q}")
    return 0


def _write_pair(stem: Path, img: np.ndarray) -> tuple[Path, Path]:
    from .environment.io import write_exr, write_png

    return write_exr(stem.with_suffix(".exr"), img), write_png(stem.with_suffix(".png"), img)


def _contact_sheet(path: Path, env, images) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .environment.io import tonemap

    fig, axes = plt.subplots(1, len(images) + 1, figsize=(4 * (len(images) + 1), 4.2),
                             gridspec_kw={"width_ratios": [2] + [1] * len(images)})
    axes[0].imshow(tonemap(env.image))
    axes[0].set_title("built-in sky (lat-long)")
    for ax, (spec, img) in zip(axes[1:], images):
        ax.imshow(tonemap(img))
        ax.set_title(spec, fontsize=8)
    for ax in axes:
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def cmd_lights(args) -> int:
    from .selection import build_lights

    out = _check_output(args.output, (".json",), "-o")
    gltf = _check_output(args.gltf, (".gltf",), "--gltf") if args.gltf else None
    mts = _check_output(args.mitsuba, (".json",), "--mitsuba") if args.mitsuba else None
    env = args._load(args)
    lights = build_lights(env, args.method, args.count, args.seed)
    lights.save(out)
    tot, ref = lights.total_power, env.power
    print(f"wrote {out}: {lights.count} lights by {lights.method} ({lights.selection.kind}); "
          f"power {tot.sum() / ref.sum():.9f} of the map's")
    if gltf:
        _write_json(gltf, lights.to_gltf())
        print(f"wrote {gltf}")
    if mts:
        _write_json(mts, lights.to_mitsuba())
        print(f"wrote {mts}")
    return 0


def _write_json(path: Path, obj) -> None:
    import json

    from .environment.io import _atomic_write

    text = json.dumps(obj, indent=1)
    _atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def add_commands(sub, add_env_args) -> None:
    from .selection import METHODS
    from .estimator.build import PRECISIONS

    p = sub.add_parser("lights", help="reduce a map to L lights (Dirac or box) and write lights.json")
    add_env_args(p)
    # No argparse choices: an unknown method is a DomegaError, one line like every user error.
    p.add_argument("--method", required=True, metavar="METHOD", help=f"light-set builder: {', '.join(METHODS)}")
    p.add_argument("--count", required=True, type=int, help="number of lights L (exactly this many)")
    p.add_argument("--seed", type=int, default=0, help="seed for the random builders (default 0)")
    p.add_argument("-o", "--output", required=True, help="output lights.json")
    p.add_argument("--gltf", default=None, help="also write glTF KHR_lights_punctual directional lights")
    p.add_argument("--mitsuba", default=None, help="also write a Mitsuba 3 scene dict of directional emitters (JSON)")
    p.set_defaults(func=cmd_lights)

    from .environment.readings import MODELS

    p = sub.add_parser("render", help="render a sphere under an environment with the exact reference sum")
    add_env_args(p)
    p.add_argument("--brdf", required=True, help="BRDF spec, e.g. lambert:albedo=0.8 or ggx:alpha=0.1,f0=0.04")
    p.add_argument("--res", type=int, default=256, help="image width and height in pixels (default 256)")
    p.add_argument("--camera", choices=("ortho", "persp"), default="ortho")
    p.add_argument("--model", choices=MODELS, default="box", help="reading of the map's pixels (default box)")
    p.add_argument("--subdivisions", type=int, default=None, help="sub-cells per cell edge for the quadrature")
    p.add_argument("--precision", choices=PRECISIONS, default="float64",
                   help="type the reference sum evaluates F_r in; float32 is about 1.7x faster, within "
                        "about 3e-6 of float64 (the sums of tiles of 64 cells are added in float64 either way; default float64)")
    p.add_argument("--lights", default=None, help="a lights.json from `domega lights`")
    p.add_argument("--estimator", default=None,
                   help="eq7-weighted (the reference; default without --lights), eq3-unweighted, eq16-dirac "
                        "(default with --lights), eq18-box-point, sec4-filter-{count,solid-angle,lighting}[-cheap], "
                        "sg-extent, brdf-aggregate[-exact], mis-{balance,power}[-compensated], cut")
    p.add_argument("--samples", type=int, default=None,
                   help="cells per region for the -cheap filters and lookups per region for brdf-aggregate "
                        "(default 4); for sg-extent, the same as --count (cubature nodes per lobe)")
    p.add_argument("--count", type=int, default=None,
                   help="BRDF regions for brdf-aggregate[-exact] (default 64); samples per pixel for mis-* (default 64); "
                        "node budget per pixel for cut (default none); cubature nodes per lobe for sg-extent "
                        "(default 64, approximations.SG_NODES)")
    p.add_argument("--seed", type=int, default=0, help="seed for the -cheap filters")
    p.add_argument("-o", "--output", required=True, help="output EXR")
    p.add_argument("--png", default=None, help="also write a tone-mapped PNG")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="render spheres under domega's built-in sky for three BRDFs")
    p.add_argument("-o", "--output", default="demo-out", help="output folder (default demo-out)")
    p.add_argument("--res", type=int, default=256, help="image size (default 256)")
    p.set_defaults(func=cmd_demo)
