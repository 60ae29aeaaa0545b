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
                 subdivisions: int | None = None, progress: bool | None = None):
    """(image (res, res, 3), Estimate) of the reference sum for a sphere under ``env``."""
    from .brdf import parse_brdf
    from .environment import quadrature
    from .estimator.reference import reference

    brdf = parse_brdf(brdf_spec)
    points = shading_points(camera, res)
    quad = quadrature(env, model, subdivisions)
    est = reference(quad, brdf, points, progress=progress)
    return est.image(points), est


def cmd_render(args) -> int:
    from .brdf import parse_brdf
    from .environment.io import write_exr, write_png

    out = _check_output(args.output, (".exr",), "-o")
    png = _check_output(args.png, (".png",), "--png") if args.png else None
    parse_brdf(args.brdf)  # fail on a bad spec before loading anything
    if args.lights or args.estimator not in (None, "reference"):
        raise DomegaError("--lights/--estimator need the selection estimators, which this build does not have yet")
    env = args._load(args)
    img, est = render_image(env, args.brdf, args.res, args.camera, args.model, args.subdivisions)
    write_exr(out, img)
    print(f"wrote {out}  ({est.estimator}, model {est.model}, {est.pairs / max(est.seconds, 1e-9) / 1e9:.2f}e9 pairs/s)")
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


def add_commands(sub, add_env_args) -> None:
    from .environment.readings import MODELS

    p = sub.add_parser("render", help="render a sphere under an environment with the exact reference sum")
    add_env_args(p)
    p.add_argument("--brdf", required=True, help="BRDF spec, e.g. lambert:albedo=0.8 or ggx:alpha=0.1,f0=0.04")
    p.add_argument("--res", type=int, default=256, help="image width and height in pixels (default 256)")
    p.add_argument("--camera", choices=("ortho", "persp"), default="ortho")
    p.add_argument("--model", choices=MODELS, default="box", help="reading of the map's pixels (default box)")
    p.add_argument("--subdivisions", type=int, default=None, help="sub-cells per cell edge for the quadrature")
    p.add_argument("--lights", default=None, help="a lights.json from `domega lights`")
    p.add_argument("--estimator", default=None, help="estimator to use with --lights")
    p.add_argument("-o", "--output", required=True, help="output EXR")
    p.add_argument("--png", default=None, help="also write a tone-mapped PNG")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="render spheres under domega's built-in sky for three BRDFs")
    p.add_argument("-o", "--output", default="demo-out", help="output folder (default demo-out)")
    p.add_argument("--res", type=int, default=256, help="image size (default 256)")
    p.set_defaults(func=cmd_demo)
