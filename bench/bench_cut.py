"""Benchmark of the joint lighting-and-BRDF cut against the reference sum, at the default --tol.

Three blocks, every timing beside the reference's in the same run, CPU-seconds (user+sys of this
process, all threads) beside wall seconds and the 1-minute load average:

1. **Every shared map at 512x256** (K = 131072, negative pixels absorbed as the CLI does), GGX
   alpha 0.1 and 0.3 and Lambert, an orthographic sphere of ``--res`` pixels: the relative L2
   error of ``cut`` at the default tolerance (registry.CUT_TOL) over the image, whether the bound
   held at every point, and cut / reference time.
2. **Cost of a node visit**: the same cut with buckets off (``bucket=0``: every evaluation is a
   node visit, a BRDF at the centroid, an enclosure over the cone and the queue work), run on
   one thread: ns per visit and visits/s, against ns per (point, cell) pair of the float64
   reference on one thread, both on the same map and sphere.
3. **Scaling in K**: shared maps box-upsampled (each pixel repeated f x f, the same lighting on
   f^2 more cells) to 2048x1024 (96x96 sphere) and 4096x2048 (``--res4k``), with 512x256 on the
   same sphere; the tree comes from the set-up cache (its build is timed apart, not counted);
   cut and reference time, error, nodes visited and points summed per shading point, and the
   exponent of the cut's per-point time in K from 512x256.

Writes the ``cut`` section of docs/BENCHMARKS.md.

    python bench/bench_cut.py [--res 48] [--res2k 96] [--res4k 48] [--maps2k sky,studio,sunset]
                              [--maps4k sky] [--quick] [--no-write]
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_details, write_section  # noqa: E402

from domega.analysis.metrics import relative_l2  # noqa: E402
from domega.brdf import parse_brdf  # noqa: E402
from domega.environment import EnvironmentMap, quadrature  # noqa: E402
from domega.environment.io import load_environment  # noqa: E402
from domega.estimator.cut import cut, cut_tree  # noqa: E402
from domega.estimator.reference import reference  # noqa: E402
from domega.estimator.registry import CUT_TOL  # noqa: E402
from domega.environment.readings import MapQuadrature  # noqa: E402
from domega.estimator import grid_tree as grid_module  # noqa: E402
from domega.estimator import reference as reference_module  # noqa: E402
from domega.selection import tree as tree_module  # noqa: E402
from domega.selection.tree import BLOCK, block_tree, quadrature_tree  # noqa: E402
from domega.shading import orthographic_sphere  # noqa: E402
from domega.sphere import LatLong  # noqa: E402

HDRI = Path(__file__).resolve().parents[2] / "shared" / "data" / "hdri"
BRDFS = ("ggx:alpha=0.1", "ggx:alpha=0.3", "lambert:albedo=0.8")
TARGET_ERROR = 0.01
#: the issue's ceilings: a node visit at most this many reference pairs, time growing at most K^this
VISIT_CEILING = 50
GROWTH_CEILING = 0.35
#: the issue's floor: at 2048x1024 with a 96x96 sphere the reference takes at least this many times the cut
SPEEDUP_FLOOR = 10
#: rows of the visit and scaling blocks, for the floors' summary
_VISITS: list = []
_SCALING: list = []


def cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def timed(f):
    """(result, wall s, CPU s, load before, load after)."""
    l0, c0, t0 = os.getloadavg()[0], cpu(), time.perf_counter()
    out = f()
    return out, time.perf_counter() - t0, cpu() - c0, l0, os.getloadavg()[0]


def holds(est, ref) -> bool:
    return bool(np.all(np.abs(est.radiance - ref) <= est.bound + 1e-9 * (np.abs(ref) + est.bound)))


def upsampled(path: Path, f: int) -> EnvironmentMap:
    base = load_environment(path, warn=False)
    if f == 1:
        return base
    img = base.image
    up = np.repeat(np.repeat(img, f, axis=0), f, axis=1).reshape(-1, 3)
    up.setflags(write=False)  # kept float32 and in place, as a map read from a file is (one kernel type)
    return EnvironmentMap(LatLong(img.shape[1] * f, img.shape[0] * f), up)


def warm(brdfs):
    env = upsampled(sorted(HDRI.glob("*.exr"))[0], 1)
    q = quadrature(env)
    t = quadrature_tree(q)
    bt = cut_tree(q)
    bq = quadrature_tree(q, block=BLOCK)
    block_tree(q.directions[:1000], q.irradiance[:1000])
    pts = orthographic_sphere(4)
    for b in brdfs:
        reference(q, b, pts)
        cut(t, b, pts)
        cut(t, b, pts, bucket=0)
        cut(bt, b, pts)
        cut(bq, b, pts)


def block_maps(maps, brdfs, res: int, loads: list) -> tuple[list[str], list[dict]]:
    points = orthographic_sphere(res)
    rows = []
    for path in maps:
        env = upsampled(path, 1)
        quad = quadrature(env)
        tree = cut_tree(quad)  # the cut's own: the grid tree (lat-long, box reading)
        for spec, brdf in zip(BRDFS, brdfs):
            ref, tr, cr, *l1 = timed(lambda: reference(quad, brdf, points).radiance)
            est, tc, cc, *l2 = timed(lambda: cut(tree, brdf, points))
            loads += l1 + l2
            rows.append(dict(map=path.stem, brdf=spec, l2=relative_l2(est.radiance, ref), holds=holds(est, ref),
                             t_ref=tr, c_ref=cr, t_cut=tc, c_cut=cc, ev=float(est.evaluated.mean()),
                             leaves=float(est.leaves.mean())))
            print(rows[-1], flush=True)
    return table_maps(rows, quad.size, res, points.size), rows


def table_maps(rows: list, k: int, res: int, p: int) -> list[str]:
    lines = [f"**Every shared map at 512x256** (K = {k}), orthographic sphere {res}x{res} "
             f"(P = {p}), default `--tol` {CUT_TOL:g}, the cut's own tree: the grid tree (leaves the map's "
             f"grid tiles of at most {BLOCK} cells, staged from the map and summed exactly when refined); times are one run "
             "each (wall, 2 threads, and CPU-s = user+sys). 'evaluated' = node visits + points summed "
             "exactly in buckets, per shading point.", "",
             "| map | BRDF | rel. L2 error | bound held | evaluated / pt (of which bucket points) "
             "| cut wall s | cut CPU s | ref wall s | ref CPU s | cut/ref CPU |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['map']} | `{r['brdf']}` | {100 * r['l2']:.3f}% | {'yes' if r['holds'] else 'NO'} | "
                     f"{r['ev']:.0f} ({r['leaves']:.0f}) | {r['t_cut']:.3f} | {r['c_cut']:.3f} | {r['t_ref']:.3f} | "
                     f"{r['c_ref']:.3f} | {r['c_cut'] / r['c_ref']:.2f} |")
    lines += ["", "| BRDF | worst rel. L2 error (map) | median | worst cut/ref CPU (map) | median cut/ref CPU |",
              "|---|---|---|---|---|"]
    for spec in BRDFS:
        rs = [r for r in rows if r["brdf"] == spec]
        w = max(rs, key=lambda r: r["l2"])
        s = max(rs, key=lambda r: r["c_cut"] / r["c_ref"])
        lines.append(f"| `{spec}` | {100 * w['l2']:.3f}% ({w['map']}) | {100 * statistics.median(r['l2'] for r in rs):.3f}% "
                     f"| {s['c_cut'] / s['c_ref']:.2f} ({s['map']}) | "
                     f"{statistics.median(r['c_cut'] / r['c_ref'] for r in rs):.2f} |")
    return lines


def block_visits(maps, brdfs, res: int, loads: list) -> list[str]:
    """One thread: ns per node visit against ns per reference pair, two ways.

    'full tree': the full tree (one point per leaf) with buckets off, every evaluation a visit (as
    last session measured it). 'block tree': the cut's default path (block tree, buckets), its time
    less its bucket points at the cost of a point summed in a bucket (the same kernel summing all K
    points of the root: ``bucket`` = K), per node visit.
    """
    points = orthographic_sphere(res)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    out = []
    try:
        for path in maps:
            quad = quadrature(upsampled(path, 1))
            tree = quadrature_tree(quad)
            btree = quadrature_tree(quad, block=BLOCK)  # the block tree (a lat-long map's cut takes the grid tree)
            for spec, brdf in zip(BRDFS, brdfs):
                _, _, cr, *l1 = timed(lambda: reference(quad, brdf, points))
                est, _, cc, *l2 = timed(lambda: cut(tree, brdf, points, bucket=0))
                allp, _, ca, *l3 = timed(lambda: cut(btree, brdf, points, tol=0.0, bucket=quad.size))
                dflt, _, cd, *l4 = timed(lambda: cut(btree, brdf, points))
                loads += l1 + l2 + l3 + l4
                visits = int(est.evaluated.sum())
                ns_visit = 1e9 * cc / visits
                ns_pair = 1e9 * cr / (quad.size * points.size)
                ns_point = 1e9 * ca / int(allp.leaves.sum())
                bv = int((dflt.evaluated - dflt.leaves).sum())
                ns_block = 1e9 * (cd - ns_point * 1e-9 * int(dflt.leaves.sum())) / bv
                out.append(dict(map=path.stem, brdf=spec, visits=visits / points.size, ns_visit=ns_visit,
                                ns_pair=ns_pair, bvisits=bv / points.size, ns_block=ns_block, ns_point=ns_point))
                print(out[-1], flush=True)
    finally:
        numba.set_num_threads(threads)
    _VISITS.extend(out)
    return table_visits(out)


def table_visits(out: list) -> list[str]:
    lines = ["", f"**Cost of a node visit** (one thread, CPU time; a visit is the BRDF at the centroid, the enclosure "
             f"over the cone and the queue work), same maps and sphere, against the float64 reference's (point, "
             f"cell) pair on one thread in the same run. Ceiling: {VISIT_CEILING}x. 'full tree': one point per "
             f"leaf, buckets off, every evaluation a visit. 'block tree' (the cut's tree on readings other than a "
             f"lat-long map's box reading, whose grid tree is in the section 'Grid tree'): the cut's CPU time "
             f"less its bucket points at 'ns per bucket point' (measured by the same kernel summing the root's "
             f"K points), per visit.", "",
             "| map | BRDF | full tree: visits / pt | ns per visit | block tree: visits / pt | ns per visit | "
             "ns per bucket point | ns per reference pair | ratio full | ratio block |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in out:
        lines.append(f"| {r['map']} | `{r['brdf']}` | {r['visits']:.0f} | {r['ns_visit']:.1f} | "
                     f"{r.get('bvisits', float('nan')):.0f} | {r.get('ns_block', float('nan')):.1f} | "
                     f"{r.get('ns_point', float('nan')):.2f} | {r['ns_pair']:.2f} | {r['ns_visit'] / r['ns_pair']:.0f}x | "
                     f"{r.get('ns_block', float('nan')) / r['ns_pair']:.0f}x |")
    for spec in BRDFS:
        rs = [r["ns_visit"] / r["ns_pair"] for r in out if r["brdf"] == spec]
        bs = [r["ns_block"] / r["ns_pair"] for r in out if r["brdf"] == spec and "ns_block" in r]
        lines.append(f"| all | `{spec}` | | | | | | median ratio | {statistics.median(rs):.0f}x (max {max(rs):.0f}x) | "
                     + (f"{statistics.median(bs):.0f}x (max {max(bs):.0f}x) |" if bs else " |"))
    return lines


def fresh_tree(quad):
    """The cut's tree of ``quad`` built without any cache: the grid tree of a lat-long map under the box
    reading (built from the float32 map, its tiles and cones included), else the block tree."""
    if isinstance(quad, MapQuadrature):
        reference_module._grids.clear()
        grid, tiles, axis, sin = _grid_parts(quad)
        return grid_module.build(quad, (grid_module.readonly(grid[0]),) + grid[1:], tiles, axis, sin)
    return block_tree(quad.directions, quad.irradiance, BLOCK)


def _grid_parts(quad):
    g = reference_module.streamed(quad, grid_module.TILE)
    return g[:9], g[9], g[10], g[11]


def block_scaling(maps2k, maps4k, brdfs, res2k: int, res4k: int, loads: list, maps8k=(), res8k: int = 32,
                  ref8k: bool = True) -> list[str]:
    rows = []
    plan = [(m, f, res2k) for m in maps2k for f in (1, 4)] + [(m, f, res4k) for m in maps4k for f in (1, 8)]
    plan += [(m, f, res8k) for m in maps8k for f in (1, 16)]
    for name, f, res in plan:
        path = HDRI / f"{name}.exr"
        points = orthographic_sphere(res)
        quad = quadrature(upsampled(path, f))
        _, _, cbuild, *l0 = timed(lambda: fresh_tree(quad))  # the cut's tree, built (no cache)
        cut_tree(quad)  # built and stored in the set-up cache if it is not there
        tree_module._trees.clear()  # as a new process: nothing in memory
        tree_module._by_digest.clear()
        grid_module._trees.clear()
        grid_module._by_key.clear()
        tree, tb, cb, *l00 = timed(lambda: cut_tree(quad))  # the cut's tree as a new process gets it
        loads += l0 + l00
        specs = [(spec, brdf) for spec, brdf in zip(BRDFS, brdfs) if not (f >= 8 and spec == BRDFS[1])]  # 4K+: two
        cuts = {}
        for spec, brdf in specs:
            cuts[spec] = timed(lambda: cut(tree, brdf, points))
        tree = None  # the cut's tree and the reference's tiling are not held at once (memory at 4K)
        for spec, brdf in specs:
            if f == 16 and not ref8k:  # the cut's time only (its growth); no reference at 8192x4096
                ref, tr, cr, l1 = None, math.nan, math.nan, []
            else:
                ref, tr, cr, *l1 = timed(lambda: reference(quad, brdf, points).radiance)
            est, tc, cc, *l2 = cuts[spec]
            loads += l1 + l2
            ev, lv = float(est.evaluated.mean()), float(est.leaves.mean())
            rows.append(dict(map=name, w=512 * f, h=256 * f, k=quad.size, res=res, brdf=spec, tb=cb, build=cbuild, t_ref=tr,
                             c_ref=cr, t_cut=tc, c_cut=cc, l2=math.nan if ref is None else relative_l2(est.radiance, ref),
                             holds=None if ref is None else holds(est, ref), visits=ev - lv, leaves=lv,
                             per_pt=cc / points.size))
            print(rows[-1], flush=True)
        tree = quad = None  # free the large map's arrays before the next is read
    _SCALING.extend(rows)
    return table_scaling(rows)


def growth(r: dict, rows: list):
    """The exponent of the cut's per-point CPU time in K against the same map, BRDF and sphere at 512x256."""
    base = next((b for b in rows if b["map"] == r["map"] and b["brdf"] == r["brdf"] and b["res"] == r["res"]
                 and b["w"] == 512), None)
    if base is None or base is r:
        return None
    return math.log(r["per_pt"] / base["per_pt"]) / math.log(r["k"] / base["k"])


def floors(maps: list, visits: list, scaling: list) -> list[str]:
    """One line per floor of issue 13 item 4: met or not, from the rows of this run."""
    out = []
    if visits:
        worst = max(visits, key=lambda r: r["ns_block"] / r["ns_pair"])
        out.append(f"- Node visit <= {VISIT_CEILING}x a float64 reference pair (block tree): "
                   f"worst {worst['ns_block'] / worst['ns_pair']:.0f}x ({worst['map']}, `{worst['brdf']}`): "
                   f"{'met' if worst['ns_block'] / worst['ns_pair'] <= VISIT_CEILING else 'NOT met'}.")
    small = [r for r in maps] + [r for r in scaling if r["w"] == 512]
    if small:
        key = (lambda r: r["c_cut"] / r["c_ref"])
        w = max(small, key=key)
        out.append(f"- Cut never slower than the reference at 512x256 (CPU-s): worst cut/ref {key(w):.2f} "
                   f"({w['map']}, `{w['brdf']}`): {'met' if key(w) <= 1.0 else 'NOT met'}.")
    big = [r for r in scaling if r["w"] == 2048 and r["res"] == 96]
    if big:
        w = min(big, key=lambda r: r["c_ref"] / r["c_cut"])
        out.append(f"- At 2048x1024, 96x96 sphere, the reference >= {SPEEDUP_FLOOR}x the cut (CPU-s): worst "
                   f"{w['c_ref'] / w['c_cut']:.1f}x ({w['map']}, `{w['brdf']}`): "
                   f"{'met' if w['c_ref'] / w['c_cut'] >= SPEEDUP_FLOOR else 'NOT met'}.")
    gs = [(growth(r, scaling), r) for r in scaling]
    gs = [(g, r) for g, r in gs if g is not None]
    if gs:
        g, w = max(gs, key=lambda x: x[0])
        out.append(f"- Cut time per point grows at most like K^{GROWTH_CEILING}: worst K^{g:.2f} ({w['map']} "
                   f"{w['w']}x{w['h']}, `{w['brdf']}`): {'met' if g <= GROWTH_CEILING else 'NOT met'}.")
    return out


def log_rows(path) -> tuple[list, list, list]:
    """(maps, visits, scaling) rows printed by a run of this bench (its stdout)."""
    rows = [eval(line, {"nan": float("nan")}) for line in Path(path).read_text().splitlines() if line.startswith("{")]
    return ([r for r in rows if "ev" in r], [r for r in rows if "ns_visit" in r], [r for r in rows if "w" in r])


def table_before(before: str, visits: list, scaling: list) -> list[str]:
    """The floors' figures of a previous run (``--before LOG``, e.g. the code before a change) beside this run's."""
    _, v0, s0 = log_rows(before)
    lines = ["", f"**Before and after** (`--before`: the rows of an earlier run of this bench, `{Path(before).name}`, "
             "beside this run's; each run's ratios are taken within that run). Visit: ns per node visit on the "
             "block tree over ns per float64 reference pair; speed-up: reference CPU-s over cut CPU-s; growth: "
             "as above.", "",
             "| case | visit ratio before | after | speed-up before | after | growth before | after | "
             "node visits / pt before | after |", "|---|---|---|---|---|---|---|---|---|"]
    for r in visits:
        b = next((x for x in v0 if x["map"] == r["map"] and x["brdf"] == r["brdf"]), None)
        if b is not None and "ns_block" in b and "ns_block" in r:
            lines.append(f"| {r['map']} 512x256 `{r['brdf']}` (visit block) | {b['ns_block'] / b['ns_pair']:.0f}x | "
                         f"{r['ns_block'] / r['ns_pair']:.0f}x | | | | | {b['bvisits']:.0f} | {r['bvisits']:.0f} |")
    for r in scaling:
        b = next((x for x in s0 if all(x[k] == r[k] for k in ("map", "w", "res", "brdf"))), None)
        if b is None:
            continue
        g0, g1 = growth(b, s0), growth(r, scaling)
        fmt = (lambda g: "" if g is None else f"{g:.2f}")
        speed = (lambda x: "" if math.isnan(x["c_ref"]) else f"{x['c_ref'] / x['c_cut']:.1f}x")  # no reference at 8K
        lines.append(f"| {r['map']} {r['w']}x{r['h']} {r['res']}^2 `{r['brdf']}` | | | {speed(b)} | {speed(r)} | "
                     f"{fmt(g0)} | {fmt(g1)} | {b['visits']:.0f} | {r['visits']:.0f} |")
    return lines


def table_scaling(rows: list) -> list[str]:
    lines = ["", "**Scaling in K**: shared maps box-upsampled (each pixel f x f: the same lighting on f^2 more "
             "cells), default `--tol`; the cut's tree is the grid tree (leaves the grid tiles, staged from the map; "
             "CONV-CUT), taken as a new process takes it ('tree CPU s', not counted in the cut's time: built, since "
             "its build costs less than the map's hash that a cache key needs; 'built CPU s': the same build, its "
             "tiles and cones included, alone). 'growth' is the exponent e of the cut's CPU time per shading point, t ~ K^e, against the same "
             f"map at 512x256 on the same sphere (ceiling {GROWTH_CEILING}).", "",
             "| map | size | K | sphere | BRDF | tree CPU s | built CPU s | ref wall / CPU s | cut wall / CPU s | ref/cut CPU | "
             "rel. L2 | bound held | node visits / pt | bucket points / pt | growth |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        g = growth(r, rows)
        g = "" if g is None else f"{g:.2f}"
        lines.append(f"| {r['map']} | {r['w']}x{r['h']} | {r['k']} | {r['res']}^2 | `{r['brdf']}` | {r['tb']:.2f} | "
                     f"{r.get('build', float('nan')):.2f} | "
                     f"{r['t_ref']:.2f} / {r['c_ref']:.2f} | {r['t_cut']:.3f} / {r['c_cut']:.3f} | "
                     f"{r['c_ref'] / r['c_cut']:.1f} | {100 * r['l2']:.3f}% | "
                     f"{'not checked' if r['holds'] is None else 'yes' if r['holds'] else 'NO'} | "
                     f"{r['visits']:.0f} | {r['leaves']:.0f} | {g} |")
    return lines


GROWTH_SIZES = (512, 2048, 4096, 8192)


def growth_child(maps: list[str], sizes: list[int], res: int) -> None:
    """One process, one thread: the cut's CPU us per shading point on each map box-upsampled to each width, its
    tree built first (not timed), GGX alpha 0.1, default tol; prints a JSON row per (map, size)."""
    import json

    brdf = parse_brdf(BRDFS[0])
    points, small = orthographic_sphere(res), orthographic_sphere(4)
    for name in maps:
        for w in sizes:
            quad = quadrature(upsampled(HDRI / f"{name}.exr", w // 512))
            tree = cut_tree(quad)
            cut(tree, brdf, small)
            best = math.inf
            for _ in range(2 if w <= 2048 else 1):
                est, _, cc, l0, l1 = timed(lambda: cut(tree, brdf, points))
                best = min(best, cc)
            print(json.dumps(dict(map=name, w=w, k=quad.size, us=1e6 * best / points.size,
                                  visits=float((est.evaluated - est.leaves).mean()), cells=float(est.leaves.mean()),
                                  load=max(l0, l1))), flush=True)
            quad = tree = est = None


def block_growth(args) -> list[str]:
    """The cut's growth in K, one thread, the same sphere at every size: this code and the code of
    ``--baseline`` (a source folder), each in its own child process, in turn."""
    import json
    import subprocess

    runs = [("this code", None)]
    if args.baseline:
        runs.insert(0, ("before", args.baseline))
    rows = []
    for label, src in runs:
        # "this code" is this checkout's src, whatever the caller's PYTHONPATH or installed domega says
        env = dict(os.environ, NUMBA_NUM_THREADS="1", PYTHONPATH=src or str(Path(__file__).resolve().parents[1] / "src"))
        cmd = [sys.executable, __file__, "--growth-child", "--maps2k", args.maps2k, "--res2k", str(args.res2k),
               "--sizes", args.sizes]
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("{"):
                r = json.loads(line)
                r["code"] = label
                rows.append(r)
                print(r, flush=True)
    lines = ["", f"**Growth in K, one thread** (`--growth`): the cut's CPU us per shading point on sky and sunset "
             f"box-upsampled, {args.res2k}^2 sphere at every size, `{BRDFS[0]}`, default `--tol`, the tree built first "
             f"(not timed; best of 2 at 512 and 2048 wide); each code in its own process, in turn. 'growth' is e in "
             f"t ~ K^e from the same code's 512x256 (ceiling {GROWTH_CEILING}); 'cells' the cells summed exactly per "
             f"point.", "",
             "| code | map | size | us / pt | node visits / pt | cells / pt | growth | load |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        base = next(b for b in rows if b["code"] == r["code"] and b["map"] == r["map"] and b["w"] == 512)
        g = "" if r is base else f"{math.log(r['us'] / base['us']) / math.log(r['k'] / base['k']):.2f}"
        lines.append(f"| {r['code']} | {r['map']} | {r['w']}x{r['w'] // 2} | {r['us']:.1f} | {r['visits']:.0f} | "
                     f"{r['cells']:.0f} | {g} | {r['load']:.1f} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--growth", action="store_true", help="only the growth block (one thread, --res2k sphere at "
                    "every size of --sizes, maps --maps2k), written into its own section")
    ap.add_argument("--growth-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--sizes", default=",".join(map(str, GROWTH_SIZES)), help="map widths of the growth block")
    ap.add_argument("--baseline", default=None, help="growth block: a source folder of the code before (its src)")
    ap.add_argument("--res", type=int, default=48, help="sphere of the 12-map block")
    ap.add_argument("--res2k", type=int, default=96, help="sphere of the 2048x1024 block")
    ap.add_argument("--res4k", type=int, default=48, help="sphere of the 4096x2048 block")
    ap.add_argument("--maps2k", default="sky,studio,sunset")
    ap.add_argument("--maps4k", default="sky", help="comma-separated; empty to skip 4096x2048")
    ap.add_argument("--maps8k", default="", help="comma-separated maps at 8192x4096 (about 4 GB); empty to skip")
    ap.add_argument("--res8k", type=int, default=32, help="sphere of the 8192x4096 block")
    ap.add_argument("--no-ref8k", action="store_true", help="8192x4096: the cut's time only, no reference")
    ap.add_argument("--quick", action="store_true", help="three maps, no scaling block")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--from-log", default=None, help="rebuild the section from the rows a run printed (its stdout), "
                    "for a run cut short; --note says what the log does not (loads, why it stopped)")
    ap.add_argument("--before", default=None, help="the stdout of an earlier run (the code before a change): its "
                    "visit ratio, speed-up and growth beside this run's")
    ap.add_argument("--note", default="", help="a line added under the tables (measured causes, the load)")
    args = ap.parse_args()
    if args.growth_child:
        return growth_child([m for m in args.maps2k.split(",") if m], [int(w) for w in args.sizes.split(",")],
                            args.res2k)
    if args.growth:
        mach = machine_details()
        lines = block_growth(args)
        lines += ([f"- {args.note}"] if args.note else []) + [
            "", "Regenerate: `python bench/bench_cut.py --growth --maps2k sky,sunset --baseline BEFORE/src "
            "--note \"...\"` (about 10 min on 2 cores at load 9)."]
        print("\n".join(lines))
        if not args.no_write:
            write_section("cutgrowth", "The cut's growth in K, one thread (`bench/bench_cut.py --growth`)", lines, mach)
        return
    if args.from_log:
        return from_log(args)
    maps = sorted(HDRI.glob("*.exr"))
    if not maps:
        sys.exit(f"no maps in {HDRI}")
    if args.quick:
        maps = maps[:3]
    brdfs = [parse_brdf(s) for s in BRDFS]
    mach = machine_details()
    loads: list = []
    t0, c0 = time.perf_counter(), cpu()
    warm(brdfs)
    compile_s = time.perf_counter() - t0
    lines, rows = block_maps(maps, brdfs, args.res, loads)
    lines += block_visits(maps[:3] if not args.quick else maps[:1], brdfs, args.res, loads)
    if not args.quick:
        lines += block_scaling([m for m in args.maps2k.split(",") if m], [m for m in args.maps4k.split(",") if m],
                               brdfs, args.res2k, args.res4k, loads, [m for m in args.maps8k.split(",") if m],
                               args.res8k, not args.no_ref8k)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    worst = max(rows, key=lambda r: r["l2"])
    lines += [
        "",
        f"- Default `--tol` {CUT_TOL:g}: worst relative L2 error over the image on the {len(maps)} maps x "
        f"{len(BRDFS)} BRDFs: {100 * worst['l2']:.3f}% ({worst['map']}, `{worst['brdf']}`), target <= "
        f"{100 * TARGET_ERROR:.0f}%: {'met' if worst['l2'] <= TARGET_ERROR else 'NOT met'}. Bound held at every "
        f"point of every run: {'yes' if all(r['holds'] is not False for r in rows + _SCALING) else 'NO'}.",
        *floors(rows, _VISITS, _SCALING),
        *([f"- {args.note}"] if args.note else []),
        *(table_before(args.before, _VISITS, _SCALING) if args.before else []),
        f"- Warm-up (kernel compilation or cache load) {compile_s:.1f} s, not in the timings; whole run "
        f"{time.perf_counter() - t0:.0f} s wall, {cpu() - c0:.0f} CPU-s, peak RSS {peak:.2f} GiB.",
        f"- Load average (1 min) during the timed blocks: median {statistics.median(loads):.1f}, max "
        f"{max(loads):.1f} on {os.cpu_count()} cores (a shared machine; CPU-s are the steadier measure).",
        "",
        "Regenerate: `python bench/bench_cut.py --maps8k sky --no-ref8k --note \"...\"` (about 8 min on 2 cores at "
        "load 6; `--quick` for three maps and no scaling block).",
    ]
    print("\n".join(lines))
    if not args.no_write:
        write_section("cut", "Joint lighting-and-BRDF cut (`bench/bench_cut.py`)", lines, mach)


def from_log(args) -> None:
    maps, visits, scaling = log_rows(args.from_log)
    lines = table_maps(maps, 131072, args.res, orthographic_sphere(args.res).size) + table_visits(visits)
    lines += table_scaling(scaling) if scaling else []
    worst = max(maps, key=lambda r: r["l2"])
    lines += ["", f"- Default `--tol` {CUT_TOL:g}: worst relative L2 error over the image on the "
              f"{len({r['map'] for r in maps})} maps x {len(BRDFS)} BRDFs: {100 * worst['l2']:.3f}% ({worst['map']}, "
              f"`{worst['brdf']}`), target <= {100 * TARGET_ERROR:.0f}%: "
              f"{'met' if worst['l2'] <= TARGET_ERROR else 'NOT met'}. Bound held at every point of every run: "
              f"{'yes' if all(r['holds'] is not False for r in maps + scaling) else 'NO'}."]
    lines += floors(maps, [r for r in visits if "ns_block" in r], scaling)
    lines += [f"- {args.note}"] if args.note else []
    lines += table_before(args.before, visits, scaling) if args.before else []
    lines += ["", "Regenerate: `python bench/bench_cut.py --maps8k sky --no-ref8k [--before OLD.log] --note \"...\"` "
              "(10-15 min on 2 cores at load 9; `--quick` for three maps and no scaling block); `--no-write` and then "
              "`--from-log LOG [--before OLD.log]` rebuild this section from a run's printed rows, as here."]
    print("\n".join(lines))
    if not args.no_write:
        write_section("cut", "Joint lighting-and-BRDF cut (`bench/bench_cut.py`)", lines, machine_details())


if __name__ == "__main__":
    main()
