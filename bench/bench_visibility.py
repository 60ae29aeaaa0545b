"""Benchmark of the reflection sum with visibility (issue 15, item 8); writes its section of
docs/BENCHMARKS.md.

1. Spot on a ground plane under a 512x256 map (city), ``--res`` pixels (the issue's case is 256:
   ``--res 256``): the reference with visibility (s = 1), 256 lights (``eq16-dirac`` on a Voronoi
   Fibonacci set, ``eq18-box-point`` on median cut) with one shadow ray per light; CPU and wall
   time, shadow rays per second, rel L2 against the reference; and the light-tree ``cut`` with
   visibility (default tol, one shadow ray per element of each point's final cut).
2. The raw embreex rate on the same rays: one chunk's shadow rays, cast by
   ``EmbreeScene.run(..., query="OCCLUDED")`` directly, against domega's whole visible sum per ray.
3. How the cost grows with the map (512x256, 2K, 4K: the same map upsampled by pixel repetition)
   on a fixed set of points, and with the image (points).
4. Mitsuba 3's time to the same error: pixel-centre renders at growing spp, rel L2 against
   domega's reference, against the error of each fast path.

Usage: ``python bench/bench_visibility.py [--res 64] [--map city] [--scaling-points 48]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_details, write_section  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def cpu_now() -> float:
    t = os.times()
    return t.user + t.system


def timed(f):
    w0, c0 = time.perf_counter(), cpu_now()
    out = f()
    return out, time.perf_counter() - w0, cpu_now() - c0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--map", default="city")
    ap.add_argument("--lights", type=int, default=256)
    ap.add_argument("--scaling-points", type=int, default=48)
    ap.add_argument("--mitsuba-spp", default="4,16,64,256,1024")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()

    import dataclasses

    from domega.analysis.metrics import relative_l2
    from domega.selection import build_lights
    from domega.brdf import parse_brdf
    from domega.environment import EnvironmentMap, read
    from domega.environment.io import load_environment
    from domega.estimator.visibility import _rays, cell_groups, shade_surfaces, visible_reference
    from domega.scene import GROUND, OBJECT, Scene, load_mesh
    from domega.shading.scene import default_camera, scene_points
    from domega.sphere import LatLong

    mach = machine_details()
    path = DATA / "hdri" / f"{args.map}.exr"
    env = load_environment(path, negative="keep", warn=False)
    mesh = load_mesh(DATA / "meshes" / "spot.obj")
    scene = Scene(mesh, None, True)
    scene = Scene(mesh, default_camera(scene, "persp"), True)
    tracer = scene.tracer()
    brdf = parse_brdf("lambert:albedo=0.8")
    brdfs = {OBJECT: brdf, GROUND: brdf}
    sp = scene_points(scene, args.res, "persp", tracer=tracer)
    pts, surf = sp.points, sp.surface
    # Warm the kernels (compile time is reported apart from throughput).
    small = dataclasses.replace(pts, normals=pts.normals[:4], view=pts.view[:4], pixels=None, image_shape=None,
                                positions=pts.positions[:4], geometric_normals=pts.geometric_normals[:4])
    (_, _, _), compile_wall, _ = timed(lambda: shade_surfaces("eq7-weighted", env, brdfs, small, surf[:4], tracer,
                                                              progress=False))
    lines = [f"`python bench/bench_visibility.py --res {args.res} --map {args.map}`. Spot on a ground plane, "
             f"default framing, {args.res}x{args.res} pixels ({pts.size} shading points), map `{args.map}` "
             "512x256 (negatives kept), `lambert:albedo=0.8`, box reading. First call (kernel compile or "
             f"cache load, Numba): {compile_wall:.1f} s wall, not counted below.", "",
             "| path | wall s | CPU s | shadow rays | rays/s (wall) | rel L2 vs reference |", "|---|---:|---:|---:|---:|---:|"]
    (ref, _, parts), w, c = timed(lambda: shade_surfaces("eq7-weighted", env, brdfs, pts, surf, tracer,
                                                         progress=False))
    rays = sum(p.shadow_rays for p in parts)
    lines.append(f"| reference, s = 1 | {w:.1f} | {c:.1f} | {rays:.3g} | {rays / w:.3g} | 0 |")
    results = {}
    sets = {"fibonacci": build_lights(env, "fibonacci", args.lights, 0, weights="voronoi"),
            "median_cut": build_lights(env, "median_cut", args.lights, 0)}
    for method, name in (("fibonacci", "eq16-dirac"), ("median_cut", "eq18-box-point")):
        (img, _, parts), w, c = timed(lambda: shade_surfaces(name, env, brdfs, pts, surf, tracer, sets[method],
                                                             progress=False))
        r = sum(p.shadow_rays for p in parts)
        results[f"{name} {method} {args.lights}"] = relative_l2(img, ref)
        lines.append(f"| {name}, {method} {args.lights}, 1 ray per light | {w:.2f} | {c:.2f} | {r:.3g} | "
                     f"{r / w:.3g} | {100 * relative_l2(img, ref):.2f}% |")
    shade_surfaces("cut", env, brdfs, small, surf[:4], tracer, progress=False)  # compile or load its kernels
    (img, _, parts), w, c = timed(lambda: shade_surfaces("cut", env, brdfs, pts, surf, tracer, progress=False))
    r = sum(p.shadow_rays for p in parts)
    results["cut"] = relative_l2(img, ref)
    lines.append(f"| cut with visibility (tol 0.2), 1 ray per final-cut element | {w:.2f} | {c:.2f} | {r:.3g} | "
                 f"{r / w:.3g} | {100 * relative_l2(img, ref):.2f}% |")

    # 2. Raw embreex on one chunk's rays.
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    r = read(env)
    groups = cell_groups(env, r)
    m = mesh_pts = min(32, pts.size)
    sub = slice(0, mesh_pts)
    origins = tracer.shadow_origins(pts.positions[sub], pts.geometric_normals[sub])
    cos_o = np.einsum("pc,pc->p", pts.normals[sub], pts.view[sub])
    o, d, _, _, _ = _rays(pts.normals[sub], origins, cos_o, groups.axis, groups.reach, groups.ptr, groups.directions,
                          groups.weights)
    raw = rtcore_scene.EmbreeScene()
    TriangleMesh(raw, np.ascontiguousarray(mesh.vertices[mesh.faces], dtype=np.float32))
    _, w_raw, c_raw = timed(lambda: raw.run(o, d, query="OCCLUDED"))
    _, w_tr, c_tr = timed(lambda: tracer.occluded(o, d))
    one = dataclasses.replace(pts, normals=pts.normals[sub], view=pts.view[sub], pixels=None, image_shape=None,
                              positions=pts.positions[sub], geometric_normals=pts.geometric_normals[sub])
    (est, _), w_all, c_all = timed(lambda: visible_reference(r.quadrature, brdf, one, tracer, groups, progress=False))
    lines += ["", f"Ray rates on the same {len(o):.3g} shadow rays ({m} points, one chunk):", "",
              "| what | wall s | CPU s | rays/s (wall) |", "|---|---:|---:|---:|",
              f"| raw embreex `run(query='OCCLUDED')`, mesh only | {w_raw:.2f} | {c_raw:.2f} | {len(o) / w_raw:.3g} |",
              f"| domega `Tracer.occluded` (mesh + analytic ground) | {w_tr:.2f} | {c_tr:.2f} | {len(o) / w_tr:.3g} |",
              f"| domega visible sum (rays built, cast, V block, kernel) | {w_all:.2f} | {c_all:.2f} | "
              f"{est.shadow_rays / w_all:.3g} |"]

    # 3. Scaling with the map and the image.
    k = min(args.scaling_points, pts.size)
    idx = np.linspace(0, pts.size - 1, k).astype(int)
    fixed = dataclasses.replace(pts, normals=pts.normals[idx], view=pts.view[idx], pixels=None, image_shape=None,
                                positions=pts.positions[idx], geometric_normals=pts.geometric_normals[idx])
    lines += ["", f"Cost against the map ({k} fixed points, reference s = 1):", "",
              "| map | cells | wall s | CPU s | shadow rays | rays/s | wall s per point |", "|---|---:|---:|---:|---:|---:|---:|"]
    img = env.image
    for f in (1, 4, 8):
        big = env if f == 1 else EnvironmentMap.from_image(LatLong(512 * f, 256 * f),
                                                           np.repeat(np.repeat(img, f, axis=0), f, axis=1))
        rb = read(big)
        g = cell_groups(big, rb)
        (est, _), w, c = timed(lambda: visible_reference(rb.quadrature, brdf, fixed, tracer, g, progress=False))
        lines.append(f"| {512 * f}x{256 * f} | {big.partition.size} | {w:.1f} | {c:.1f} | {est.shadow_rays:.3g} | "
                     f"{est.shadow_rays / w:.3g} | {w / k:.3f} |")
    lines += ["", "Cost against the image (512x256 map, reference s = 1):", "",
              "| image | points | wall s | CPU s | shadow rays | wall s per point |", "|---|---:|---:|---:|---:|---:|"]
    for res in (16, 32):
        s2 = scene_points(scene, res, "persp", tracer=tracer)
        (_, _, parts), w, c = timed(lambda: shade_surfaces("eq7-weighted", env, brdfs, s2.points, s2.surface, tracer,
                                                           progress=False))
        lines.append(f"| {res}x{res} | {s2.points.size} | {w:.1f} | {c:.1f} | {sum(p.shadow_rays for p in parts):.3g} | "
                     f"{w / s2.points.size:.4f} |")

    # 4. Mitsuba's time to the same error.
    try:
        from domega.analysis.mitsuba import Material, load_mitsuba, render_mitsuba_centres, sphere_scene, write_ply

        mi = load_mitsuba()
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            ply = write_ply(os.path.join(tmp, "m.ply"), mesh)
            ms = sphere_scene(mi, path, Material("lambert:albedo=0.8", {
                "type": "diffuse", "reflectance": {"type": "rgb", "value": [0.8, 0.8, 0.8]}}), args.res, 1,
                mesh_file=ply, camera=scene.camera, ground=scene.plane.height)
            refimg = pts.to_image(ref).reshape(-1, 3)
            lines += ["", f"Mitsuba 3 (`direct`, {mi.variant()}) at the pixel centres, rel L2 against domega's "
                      "reference over the same image:", "", "| spp | wall s | CPU s | rel L2 |", "|---:|---:|---:|---:|"]
            for spp in (int(x) for x in args.mitsuba_spp.split(",")):
                est, w, c = timed(lambda: render_mitsuba_centres(mi, ms, args.res, spp, seed=1))
                lines.append(f"| {spp} | {w:.1f} | {c:.1f} | {100 * relative_l2(est.mean, refimg):.2f}% |")
            lines += ["", "Fast-path errors to match: " + "; ".join(f"{k}: {100 * v:.2f}%" for k, v in results.items())
                      + ". Mitsuba's error falls as 1 / sqrt(spp): from a row with error e_1 at spp_1 it needs about "
                      "spp_1 (e_1 / e)^2 samples for an error e (its wall times at these sizes are mostly its JIT "
                      "compilation)."]
    except ImportError as exc:
        lines += ["", f"Mitsuba not run: {exc}"]
    lines += ["", f"Load average at the end {os.getloadavg()[0]:.2f} (the machine is shared)."]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section("visibility", "Visibility: shadow rays with Embree (issue 15)", lines, mach)


if __name__ == "__main__":
    main()
