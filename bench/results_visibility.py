"""How wrong is each shortcut when the object shadows itself? Writes a section of docs/RESULTS.md
(between the ``visibility-results`` markers).

For every shared map: Spot on a ground plane (the default framing, a pinhole fitting its bounding
sphere), each BRDF, rendered by the reference with visibility (``eq7-weighted``, one shadow ray
per map cell) and by each fast path with visibility (``domega.estimator.visibility``), on the box
reading. Errors are rel L2 = ||approx - ref|| / ||ref|| over the shading points and RGB, and the
energy ratio (luminance), as in the rest of RESULTS.md. A second table shows how V over a cell
converges with ``--visibility-samples`` s (m x m strata per cell) against a fine setting.

Usage: ``python bench/results_visibility.py [--res 24] [--lights 256] [--maps all]``;
``--add-cut`` computes only the light-tree ``cut`` with visibility (and its reference) for the rows
already in RESULTS.md and adds or replaces its column there, leaving the other columns as they are.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import replace_section  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
DOC = ROOT / "docs" / "RESULTS.md"
BEGIN, END = "<!-- visibility-results -->", "<!-- /visibility-results -->"
BRDFS = ("lambert:albedo=0.8", "ggx:alpha=0.2")


CUT_LABEL = "cut (tol 0.2), 1 ray per final-cut element"
CUT_NOTE = ("`cut`: the light-tree cut with visibility, Lightcuts-style (CONV-CUT, CONV-VISIBILITY): the cut of the "
            "unshadowed sum (its bound assumes V <= 1), one shadow ray per element of each point's final cut, toward a "
            "node's energy centroid (its representative's V stands for the node's) or, for a bucket's cells, toward "
            "each cell.")


def add_cut(res, pts, surf, tracer) -> None:
    """The cut column for the rows of the table in RESULTS.md (module docstring)."""
    from domega.analysis.metrics import energy_ratio, relative_l2
    from domega.brdf import parse_brdf
    from domega.environment.io import load_environment
    from domega.estimator.visibility import shade_surfaces
    from domega.scene import GROUND, OBJECT

    doc = DOC.read_text()
    a, b = doc.index(BEGIN), doc.index(END)
    lines = doc[a:b].split("\n")
    if f"{res}x{res} pixels" not in doc[a:b]:
        raise SystemExit(f"the table in {DOC} is not at --res {res}: rerun it whole")
    head = next(i for i, x in enumerate(lines) if x.startswith("| map | BRDF |"))
    cols = [c.strip() for c in lines[head].strip("|").split("|")]
    at = cols.index(CUT_LABEL) if CUT_LABEL in cols else None
    t0, c0 = time.time(), os.times()
    errs = {}
    i = head + 2
    while i < len(lines) and lines[i].startswith("| "):
        cells = [c.strip() for c in lines[i].strip().strip("|").split("|")]
        m, spec = cells[0], cells[1].strip("`")
        env = load_environment(DATA / "hdri" / f"{m}.exr", warn=False)
        brdf = parse_brdf(spec)
        brdfs = {OBJECT: brdf, GROUND: brdf}
        ref, _, _ = shade_surfaces("eq7-weighted", env, brdfs, pts, surf, tracer, progress=False)
        approx, _, _ = shade_surfaces("cut", env, brdfs, pts, surf, tracer, progress=False)
        errs[i] = (relative_l2(approx, ref), energy_ratio(approx, ref))
        cell = f"{100 * errs[i][0]:.2f}% / {errs[i][1]:.3f}"
        print(m, spec, cell, flush=True)
        if at is None:
            cells.append(cell)
        else:
            cells[at] = cell
        lines[i] = "| " + cells[0] + " | " + " | ".join(cells[1:]) + " |"
        i += 1
    if at is None:
        lines[head] += f" {CUT_LABEL} |"
        lines[head + 1] += "---:|"
    c1 = os.times()
    cpu = (c1.user - c0.user) + (c1.system - c0.system)
    med = 100 * float(np.median([e for e, _ in errs.values()]))
    stamp = (f"Column `{CUT_LABEL}` added by `python bench/results_visibility.py --res {res} --add-cut` "
             f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; {time.time() - t0:.0f} s wall, {cpu:.0f} CPU-s "
             f"for the {len(errs)} references and cuts, load average {os.getloadavg()[0]:.1f}; median rel L2 "
             f"{med:.2f}%).")
    for j, x in enumerate(lines):
        if x.startswith("`python bench/results_visibility.py"):
            for old in ("The light-tree `cut` with visibility is not built yet (it waits for the new cut kernel; "
                        "`domega.estimator.visibility.cut_visible` is the hook).", CUT_NOTE):
                x = x.replace(old, "").rstrip()
            lines[j] = x + " " + CUT_NOTE
        if x.startswith("Column `cut"):
            lines[j] = stamp
            stamp = None
    if stamp is not None:
        lines.insert(i, "")
        lines.insert(i + 1, stamp)
    DOC.write_text(doc[:a] + "\n".join(lines) + doc[b:])
    print(f"wrote {DOC}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=24)
    ap.add_argument("--lights", type=int, default=256)
    ap.add_argument("--maps", default="all")
    ap.add_argument("--convergence-res", type=int, default=16)
    ap.add_argument("--fine", type=int, default=25, help="the fine --visibility-samples setting of the convergence table")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--add-cut", action="store_true", help="add the cut column to the table in RESULTS.md only")
    ap.add_argument("--from-log", default=None, help="take the main table's rows from the printed lines of an earlier "
                    "run and compute the convergence table only")
    args = ap.parse_args()

    from domega.analysis.metrics import energy_ratio, relative_l2
    from domega.selection import build_lights
    from domega.environment import read
    from domega.environment.io import load_environment
    from domega.estimator.reference import reference
    from domega.estimator.visibility import shade_surfaces
    from domega.brdf import parse_brdf
    from domega.scene import GROUND, OBJECT, Scene, load_mesh
    from domega.shading.scene import default_camera, scene_points

    maps = sorted(p.stem for p in (DATA / "hdri").glob("*.exr")) if args.maps == "all" else args.maps.split(",")
    mesh = load_mesh(DATA / "meshes" / "spot.obj")
    scene = Scene(mesh, None, True)
    scene = Scene(mesh, default_camera(scene, "persp"), True)
    tracer = scene.tracer()
    sp = scene_points(scene, args.res, "persp", tracer=tracer)
    pts, surf = sp.points, sp.surface
    t0, c0 = time.time(), os.times()
    L = args.lights
    paths = [("unshadowed reference (V = 1)", None, None, 1),
             (f"eq16-dirac, fibonacci {L} (voronoi), 1 ray per light", "fib", "eq16-dirac", 1),
             (f"eq16-dirac, median_cut {L}, 1 ray per light", "mc", "eq16-dirac", 1),
             (f"eq18-box-point, median_cut {L}, 1 ray per light", "mc", "eq18-box-point", 1),
             (f"eq18-box-point, median_cut {L}, 16 rays per light (soft)", "mc", "eq18-box-point", 16),
             (CUT_LABEL, None, "cut", 1)]
    if args.add_cut:
        return add_cut(args.res, pts, surf, tracer)
    rows = []
    if args.from_log:
        for line in Path(args.from_log).read_text().splitlines():
            parts = line.split()
            if len(parts) in (1 + len(paths), 2 + len(paths)) and all("%/" in x for x in parts[2:]):
                errs = [(float(x.split("%/")[0]) / 100, float(x.split("%/")[1])) for x in parts[2:]]
                errs += [(float("nan"), float("nan"))] * (len(paths) - len(errs))  # a log from before the cut
                rows.append((parts[0], parts[1], errs))
        maps = sorted({r[0] for r in rows})
    for m in ([] if args.from_log else maps):
        env = load_environment(DATA / "hdri" / f"{m}.exr", warn=False)
        sets = {"fib": build_lights(env, "fibonacci", L, 0, weights="voronoi"), "mc": build_lights(env, "median_cut", L, 0)}
        for spec in BRDFS:
            brdf = parse_brdf(spec)
            brdfs = {OBJECT: brdf, GROUND: brdf}
            ref, _, _ = shade_surfaces("eq7-weighted", env, brdfs, pts, surf, tracer, progress=False)
            errs = []
            for label, key, name, s in paths:
                if name is None:
                    approx = reference(read(env).quadrature, brdf, pts, progress=False).radiance
                elif name == "cut":
                    approx, _, _ = shade_surfaces(name, env, brdfs, pts, surf, tracer, progress=False)
                else:
                    approx, _, _ = shade_surfaces(name, env, brdfs, pts, surf, tracer, sets[key], samples=s,
                                                  progress=False)
                errs.append((relative_l2(approx, ref), energy_ratio(approx, ref)))
            rows.append((m, spec, errs))
            print(m, spec, " ".join(f"{100 * e:.2f}%/{r:.3f}" for e, r in errs), flush=True)
    # Convergence of V over a cell in s, on one map.
    conv_map = "city" if "city" in maps else maps[0]
    env = load_environment(DATA / "hdri" / f"{conv_map}.exr", warn=False)
    csp = scene_points(scene, args.convergence_res, "persp", tracer=tracer)
    brdf = parse_brdf(BRDFS[0])
    brdfs = {OBJECT: brdf, GROUND: brdf}
    conv = {}
    for s in sorted({1, 4, 9, args.fine}):
        ts = time.time()
        img, _, parts = shade_surfaces("eq7-weighted", env, brdfs, csp.points, csp.surface, tracer, samples=s,
                                       progress=False)
        conv[s] = (img, time.time() - ts, sum(p.shadow_rays for p in parts))
        print("convergence", s, conv[s][1:], flush=True)
    c1 = os.times()
    cpu = (c1.user - c0.user) + (c1.system - c0.system)
    lines = [BEGIN, "", "## Shadows: every fast path against the reference with visibility (issue 15)", "",
             f"`python bench/results_visibility.py --res {args.res} --lights {L} --convergence-res "
             f"{args.convergence_res} --fine {args.fine}` "
             f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
             + (f"main table from an earlier run's log ({len(rows)} rows, about 30 min wall at load ~20), convergence " if args.from_log else "")
             + f"{time.time() - t0:.0f} s wall, {cpu:.0f} CPU-s, "
             f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores). Spot (`../shared/data/meshes/spot.obj`) on "
             f"a ground plane, default framing, {args.res}x{args.res} pixels ({pts.size} shading points on the mesh and "
             "the ground), each map's full 512x256 file on the box reading (negatives absorbed). Reference: "
             "`eq7-weighted` with one shadow ray per map cell. Each cell: rel L2 / energy ratio against it. "
             + CUT_NOTE, "",
             "| map | BRDF | " + " | ".join(p[0] for p in paths) + " |",
             "|---|---|" + "---:|" * len(paths)]
    for m, spec, errs in rows:
        lines.append(f"| {m} | `{spec}` | " + " | ".join(f"{100 * e:.2f}% / {r:.3f}" for e, r in errs) + " |")
    med = np.nanmedian(np.array([[e for e, _ in errs] for _, _, errs in rows]), axis=0)
    lines += ["", "Median rel L2 over the maps and BRDFs: " + "; ".join(f"{p[0]}: {100 * v:.2f}%" for p, v in zip(paths, med)) + ".",
              "", f"### V over a cell: convergence in `--visibility-samples` ({conv_map}, `{BRDFS[0]}`, "
              f"{args.convergence_res}x{args.convergence_res}, {csp.points.size} points)", "",
              f"rel L2 against s = {args.fine} (the m x m sub-cell centres of each cell, CONV-VISIBILITY):", "",
              "| s | rel L2 vs fine | shadow rays | seconds |", "|---:|---:|---:|---:|"]
    fine = conv[args.fine][0]
    for s in sorted({1, 4, 9, args.fine}):
        img, sec, rays = conv[s]
        lines.append(f"| {s} | {100 * relative_l2(img, fine):.4f}% | {rays:.3g} | {sec:.1f} |")
    lines += ["", END]
    if args.no_write:
        print("\n".join(lines))
        return
    replace_section(BEGIN, END, "\n".join(lines[1:-1]), DOC)  # lines open and close with the markers
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
