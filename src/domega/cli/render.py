"""CLI commands that render: ``domega render`` and ``domega demo``."""

from __future__ import annotations

from pathlib import Path

from .common import MAKES_FOLDERS, add_env_args, check_output, load_env

DEMO_BRDFS = ("lambert:albedo=0.8", "ggx:alpha=0.3", "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04")


def cmd_render(args) -> int:
    from ..api import check_render_counts, parse_brdf, render, resolve_estimator
    from ..environment.io import check_exposure, write_exr, write_exr_channels, write_png
    from ..errors import DomegaError
    from ..shading import shading_points

    out = check_output(args.output, (".exr",), "-o")
    png = check_output(args.png, (".png",), "--png") if args.png else None
    brdf = parse_brdf(args.brdf)  # fail on a bad spec, estimator, size or count before loading anything
    resolve_estimator(args.estimator, bool(args.lights), args.precision, model=args.model,
                      subdivisions=args.subdivisions, count=args.count, samples=args.samples, tol=args.tol,
                      seed=args.seed, spp=args.spp)
    check_render_counts(args.res, args.count, args.samples, args.subdivisions)
    camera = args.camera or ("persp" if args.mesh else "ortho")
    shading_points(camera, args.res)
    check_exposure(args.exposure)
    scene = _scene(args, camera)  # reads and checks the mesh before the map
    ground_brdf = parse_brdf(args.ground_brdf) if args.ground_brdf else None
    if ground_brdf is not None and not args.ground:
        raise DomegaError("--ground-brdf needs --ground (there is no ground to shade)")
    from ..limits import prefer_small_pages

    # As info and lights: first touches of the map and of the per-cell arrays (a cube map's or HEALPix
    # map's float64 directions, the bilinear sub-cells for the cut) stall in huge-page compaction;
    # measured 2.8 -> 0.69 CPU-s for a 600^2 cube map's arrays, the 4K load 1.87 -> 0.74, the sums
    # unchanged (the cut within 8%); docs/BENCHMARKS.md, "Grid tilings".
    prefer_small_pages()
    env = load_env(args)
    r = render(env, brdf, res=args.res, camera=camera, model=args.model, estimator=args.estimator,
               lights=args.lights or None, precision=args.precision, subdivisions=args.subdivisions,
               count=args.count, samples=args.samples, seed=args.seed, scene=scene, spp=args.spp,
               visibility_samples=args.visibility_samples, ground_brdf=ground_brdf, tol=args.tol)
    img, est = r.image, r.estimate
    if scene is not None:  # a scene's EXR carries its AOVs; the default sphere's stays RGB
        write_exr_channels(out, {"R": img[..., 0], "G": img[..., 1], "B": img[..., 2],
                                 "normal.X": r.aovs["normal"][..., 0], "normal.Y": r.aovs["normal"][..., 1],
                                 "normal.Z": r.aovs["normal"][..., 2], "depth": r.aovs["depth"],
                                 "visibility": r.aovs["visibility"], "mask": r.aovs["mask"]})
    else:
        write_exr(out, img)
    rays = getattr(est, "shadow_rays", 0)
    print(f"wrote {out}  ({est.estimator}, model {est.model}, F_r in {est.precision}, "
          f"{est.pairs / max(est.seconds, 1e-9) / 1e9:.2f}e9 pairs/s"
          + (f", {rays:.3g} shadow rays, {rays / max(est.seconds, 1e-9) / 1e6:.2f}e6 rays/s" if rays else "") + ")")
    if png:
        write_png(png, img, args.exposure)
        print(f"wrote {png}")
    return 0


def _scene(args, camera: str):
    """The Scene of ``--mesh``, ``--ground`` and the camera flags (None: the default sphere)."""
    from ..scene import Scene, load_mesh, parse_vector
    from ..shading.scene import default_camera

    mesh = load_mesh(args.mesh) if args.mesh else None
    given = {k: parse_vector(getattr(args, k), "--" + k.replace("_", "-")) for k in ("look_from", "look_at", "up")
             if getattr(args, k) is not None}
    scene = Scene(mesh, None, True if args.ground else None)
    if given or args.fov is not None:
        scene = Scene(mesh, default_camera(scene, camera, args.fov, given.get("look_from"), given.get("look_at"),
                                           given.get("up")), scene.ground)
    if mesh is None and scene.camera is None and not args.ground and args.spp == 1:
        return None
    return scene


def _demo_stem(spec: str) -> str:
    return "lambert+ggx" if "+" in spec else spec.split(":")[0]


def cmd_demo(args) -> int:
    from ..api import render
    from ..environment.io import save_environment, write_exr, write_png
    from ..environment.procedural import sky
    from ..files import prepare_folder, prepare_output
    from ..limits import check_res

    check_res(args.res)  # before the folder is made
    outdir = prepare_folder(args.output, "-o")
    names = ["sky.exr", "sky.png"] + [f"sphere_{_demo_stem(s)}{x}" for s in DEMO_BRDFS for x in (".exr", ".png")]
    outs = {n: prepare_output(outdir / n, "-o") for n in names + ["demo.png"]}  # every file checked before work
    env = sky()
    paths = [save_environment(outs["sky.exr"], env), write_png(outs["sky.png"], env.image)]
    images = []
    for spec in DEMO_BRDFS:
        r = render(env, spec, res=args.res, progress=True)
        img, est = r.image, r.estimate
        stem = f"sphere_{_demo_stem(spec)}"
        paths += [write_exr(outs[stem + ".exr"], img), write_png(outs[stem + ".png"], img)]
        images.append((spec, img))
        print(f"  {spec:45s} {est.seconds:6.2f} s  mean radiance {est.radiance.mean(axis=0).round(4).tolist()}")
    paths.append(_contact_sheet(outs["demo.png"], env, images))
    for p in paths:
        print(f"wrote {p}")
    return 0


def _contact_sheet(path, env, images) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..environment.io import tonemap
    from ..files import atomic_write

    fig = Figure(figsize=(4 * (len(images) + 1), 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(images) + 1, gridspec_kw={"width_ratios": [2] + [1] * len(images)})
    axes[0].imshow(tonemap(env.image))
    axes[0].set_title("built-in sky (lat-long)")
    for ax, (spec, img) in zip(axes[1:], images):
        ax.imshow(tonemap(img))
        ax.set_title(spec, fontsize=8)
    for ax in axes:
        ax.set_axis_off()
    fig.tight_layout()
    return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))


def add_commands(sub) -> None:
    from ..environment.readings import MODELS
    from ..estimator import registry
    from ..estimator.build import PRECISIONS
    from ..shading import CAMERAS

    p = sub.add_parser("render", help="render a sphere (or a mesh, --mesh) under an environment, by the exact reference sum or an estimator")
    add_env_args(p)
    p.add_argument("--brdf", required=True, help="BRDF spec, e.g. lambert:albedo=0.8 or ggx:alpha=0.1,f0=0.04")
    p.add_argument("--res", type=int, default=256, help="image width and height in pixels (default 256)")
    p.add_argument("--camera", choices=CAMERAS, default=None,
                   help="the default framing's camera (default: ortho for the sphere, persp for --mesh)")
    p.add_argument("--mesh", default=None, metavar="FILE",
                   help="render this mesh (OBJ, PLY, glTF/GLB; its coordinates are world coordinates, +Y up) "
                        "instead of the unit sphere, with its shadows (visibility)")
    p.add_argument("--fov", type=float, default=None, metavar="DEG",
                   help="horizontal field of view of --camera persp in degrees (default 40 for a mesh; the sphere keeps 30)")
    p.add_argument("--look-from", default=None, metavar="X,Y,Z", help="camera position (default: fits the bounding sphere, from +Z)")
    p.add_argument("--look-at", default=None, metavar="X,Y,Z", help="point the camera looks at (default: the bounding sphere's centre)")
    p.add_argument("--up", default=None, metavar="X,Y,Z", help="camera up vector (default 0,1,0)")
    p.add_argument("--ground", action="store_true", help="an infinite ground plane under the object that catches its shadows")
    p.add_argument("--ground-brdf", default=None, metavar="SPEC", help="the ground's BRDF (default: --brdf)")
    p.add_argument("--spp", type=int, default=1, help="camera rays per pixel: 1 through the centre (default), more jittered and averaged")
    p.add_argument("--visibility-samples", type=int, default=1, metavar="S",
                   help="shadow rays per map cell (m x m strata, S a square: 1, 4, 9, ...) or per box light (default 1: the centre ray)")
    p.add_argument("--model", choices=MODELS, default="box", help="reading of the map's pixels, for every estimator: its quadrature, light tree and light set "
                        "are read through it (default box)")
    p.add_argument("--subdivisions", type=int, default=None, help="sub-cells per cell edge of the reading (box: default 1; bilinear: even, default 2)")
    p.add_argument("--precision", choices=PRECISIONS, default="float64",
                   help="type the reference sum evaluates F_r in; float32 is about 1.7x faster, within "
                        "about 3e-6 of float64 (the sums of tiles of 64 cells are added in float64 either way; default float64)")
    p.add_argument("--lights", default=None, help="a lights.json from `domega lights`")
    # No argparse choices: an unknown estimator is a DomegaError, one line like every user error.
    p.add_argument("--estimator", default=None, metavar="ESTIMATOR", help=registry.help_text())
    p.add_argument("--samples", type=int, default=None, help=registry.option_help("samples"))
    p.add_argument("--count", type=int, default=None, help=registry.option_help("count"))
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the randomized estimators (the -cheap filters, brdf-aggregate, MIS) and of the "
                        "--spp jitter (default 0); refused by a deterministic estimator")
    p.add_argument("--tol", type=float, default=None, help=registry.option_help("tol"))
    p.add_argument("-o", "--output", required=True, help=f"output EXR ({MAKES_FOLDERS})")
    p.add_argument("--png", default=None, help=f"also write a tone-mapped PNG ({MAKES_FOLDERS})")
    p.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="render spheres under domega's built-in sky for three BRDFs")
    p.add_argument("-o", "--output", default="demo-out", help=f"output folder (default demo-out; {MAKES_FOLDERS})")
    p.add_argument("--res", type=int, default=256, help="image size (default 256)")
    p.set_defaults(func=cmd_demo)
