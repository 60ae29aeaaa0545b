"""Benchmark: CPU time to 1% and to 0.1% relative RMS error, domega against Mitsuba 3 (issue 13, item 8).

Not a test: it times, prints a markdown section and writes it into ``docs/BENCHMARKS.md``
between the ``vs_mitsuba`` markers (``bench/_report.py``).

    python bench/bench_vs_mitsuba.py [--maps sky,studio,city,forest] [--alphas 0.1,0.3] [--res 256]
                                     [--targets 0.01,0.001] [--spp 4,16,64,256,1024] [--tols none]
                                     [--no-pilot] [--footprint] [--no-write]

Develop with ``--res 64`` or ``128`` (seconds per case); the full run is ``--res 256`` (1-3 CPU-minutes a case).

Scene: ``domega.analysis.mitsuba`` (a unit sphere under Mitsuba's orthographic camera from +Z, an
``envmap`` emitter, GGX ``roughconductor`` with F = 1), each map loaded with ``negative='keep'``
as Mitsuba reads it. Error: relative RMS ||estimate - truth|| / ||truth|| over the three channels
and every ``--stride``-th (default 4th) of the pixels whose whole square lies inside radius
``INTERIOR`` (a regular subsample: the RMS over ~10^4 pixels is known to a percent of itself, and
the truth costs a quarter).

Truth: Mitsuba's own model, the bilinear reading of the map (CONV-BILINEAR), integrated exactly
per sub-cell by domega's reference (``quadrature(env, 'bilinear')``, 2x2 sub-cells per node
patch) and averaged over each pixel's footprint by a ``FOOTPRINT_ORDER``^2 Gauss-Legendre rule
(Mitsuba's box filter averages its samples over the pixel). The table gives how far the truth
moves with 4x4 sub-cells and a 3x3 footprint rule, on ``CHECK_PIXELS`` compared pixels.

* Mitsuba 3 ``direct`` (one emitter and one BSDF sample per sample, power heuristic),
  ``multijitter`` sampler, the LLVM back end on every core: one render per spp of ``--spp``
  (Dr.Jit's compilation excluded by an untimed render at that spp first, up to ``WARM_SPP``;
  above it the compiled kernels are reused), stopping once the
  smallest target is met. Its time to a target is the CPU time of the first render that meets it;
  where none of the spp does, the spp and time are extrapolated from the last two renders
  (error ~ spp^slope fitted through them, time linear in spp) and marked "extrap.".
* domega, on the same bilinear reading, shading every pixel centre once (``eq7-weighted`` or
  ``cut``), each render giving two paths: the centres as they are (at 256^2 their error is the
  footprint's, 0.15% on studio at GGX 0.1), and the box rule (``domega.analysis.footprint.box_average``,
  CONV-BOXRULE: the pixel-box average from the centres and their four neighbours, fourth order like
  the truth's 2x2 rule, at a quarter of its points). The paths: the reference; per target, ``cut``
  at the tolerance its bound's pilot picks for it (``cut_to_target``: tol = 30 x target, checked
  against the exact reference at 256 points drawn by squared bound and tightened until the estimated
  error is at most 0.7 x the target; every round and pilot is in the path's time); per target, the
  sparse film (``sparse_film``: the even-row, even-column pixels shaded, the rest interpolated where
  their fourth differences estimate the error under ``SPARSE_SHARE`` x the target, shaded otherwise)
  under the box rule, shaded by that pilot's cut (its pilot on the first, even-even, call) and by the
  reference; per target, the two-level sparse film under the RMS rule (CONV-SPARSE: every 4th pixel of
  every 4th row shaded first, the interpolation's estimated RMS error held to ``SPARSE_SHARE2`` x the
  target), shaded by the cut (``cut_film``: the pilot on the coarsest samples, the later levels'
  tol loosened where it allows and checked by a second pilot over every shaded point) and by the
  float32 reference (``--no-sparse``: no sparse rows). Each sparse row's note gives the film against the
  full film (the reference at every centre: the interpolation's error, plus the cut's where it shaded)
  beside the film's own estimate of its interpolation error; with
  ``--footprint`` the reference over the truth's 2x2 footprint; with ``--tols`` the cut at fixed
  tolerances, for the record only. The reference's tiling and the cut's tree are cached on disk
  (issue 13, item 2), so their cost is given apart, as is the compilation (or cache load) of the float64 and
  float32 reference kernels. domega's time to a target is that of the
  fastest candidate whose measured error is at or below it: the reference over every centre counts
  for every target, a path whose tolerance or threshold was chosen for a target only for that
  target, the fixed tolerances never (choosing among them would need the truth).

Mitsuba renders the whole film (res^2 pixels, the background included); domega shades every pixel
whose square lies on the sphere (radius 1), a superset of the compared ones, so both produce the
image. Times are CPU-seconds (user + sys of this process, every thread) beside wall seconds; the
machine is shared, so the 1-minute load average is recorded per case.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine_details, write_section  # noqa: E402

from domega.analysis.footprint import box_average, cut_film, cut_to_target, sparse_film  # noqa: E402
from domega.analysis.mitsuba import (footprint_points, interior_pixels, load_mitsuba, render_domega,  # noqa: E402
                                     sphere_scene, _ggx)
from domega.environment import quadrature  # noqa: E402
from domega.environment.io import load_environment  # noqa: E402
from domega.estimator.cut import cut, cut_tree  # noqa: E402
from domega.estimator.reference import reference  # noqa: E402
from domega.shading import ShadingPoints  # noqa: E402

HDRI_DIR = ROOT.parent / "shared" / "data" / "hdri"
#: compare pixels whose whole square lies within this radius of the sphere's centre on the film
INTERIOR = 0.9
#: Gauss-Legendre order per pixel edge of the truth's footprint average
FOOTPRINT_ORDER = 2
#: the truth's check: CHECK_PIXELS compared pixels spread over the sphere, finer sub-cells and rule
CHECK_PIXELS = 96
CHECK_SUB = 4
CHECK_ORDER = 3
#: the sparse film's threshold over the target (its interpolation error estimate per pixel, relative to
#: the image's RMS)
SPARSE_SHARE = 0.25
#: the two-level sparse film's threshold over the target, under the RMS rule: the interpolation's
#: estimated RMS error at most this fraction of the target (the cut's pilot accepts SAFETY = 0.7 of
#: it; the two add in quadrature to 0.99)
SPARSE_SHARE2 = 0.7
#: Dr.Jit's kernels are compiled by an untimed render at each spp up to this; above it they are
#: reused (the kernel does not depend on the sample count)
WARM_SPP = 256


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def timed(fn):
    """(result, CPU-seconds, wall seconds) of fn()."""
    c0, t0 = cpu_seconds(), time.perf_counter()
    out = fn()
    return out, cpu_seconds() - c0, time.perf_counter() - t0


def rel_rms(est: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(est - truth) / np.linalg.norm(truth))


# ---- Mitsuba: increasing spp until the targets are met -----------------------------------------

def mitsuba_runs(mi, path, material, res, pixels, truth, spps, target_min):
    runs = []
    for spp in spps:
        scene = sphere_scene(mi, path, material, res, spp, sampler="multijitter")
        if spp <= WARM_SPP:
            mi.render(scene, seed=0, spp=spp)  # untimed: Dr.Jit compiles its kernels for this size
        img, cpu, wall = timed(lambda: np.asarray(mi.render(scene, seed=1, spp=spp), dtype=np.float64))
        err = rel_rms(img.reshape(res * res, -1)[pixels, :3], truth)
        runs.append({"spp": spp, "cpu": cpu, "wall": wall, "error": err})
        print(f"  mitsuba spp {spp}: error {err:.2e}, {cpu:.2f} CPU-s, {wall:.2f} s", flush=True)
        if err <= target_min:
            break
    return runs


def mitsuba_to(runs, target):
    """(spp, CPU-s, extrapolated?) to reach ``target``: the first run that does, else extrapolated."""
    for r in runs:
        if r["error"] <= target:
            return r["spp"], r["cpu"], False
    if len(runs) < 2:
        return math.nan, math.nan, True
    a, b = runs[-2], runs[-1]
    slope = math.log(b["error"] / a["error"]) / math.log(b["spp"] / a["spp"])
    slope = min(slope, -0.5) if slope < 0 else -0.5  # never faster than the runs showed, at most MC's -1/2
    spp = b["spp"] * (target / b["error"]) ** (1.0 / slope)
    return spp, b["cpu"] * spp / b["spp"], True


# ---- one case -----------------------------------------------------------------------------------

_MAPS: dict = {}
#: the cases whose truth was checked (``--check first``: only the first)
CHECKED: list = []


def map_setup(name):
    """The map, its bilinear reading and the reading's cut tree, once per map (shared by the alphas)."""
    if name not in _MAPS:
        env = load_environment(HDRI_DIR / f"{name}.exr", negative="keep", warn=False)
        quad, q_cpu, _ = timed(lambda: quadrature(env, "bilinear"))
        _MAPS[name] = {"env": env, "quad": quad, "quad_cpu": q_cpu, "fine": None, "tree": None}
    return _MAPS[name]


def run_case(name, alpha, args, mi):
    path = HDRI_DIR / f"{name}.exr"
    material = _ggx(alpha)
    brdf = material.brdf()
    m = map_setup(name)
    env, quad = m["env"], m["quad"]
    load0 = os.getloadavg()[0]
    interior = interior_pixels(args.res, INTERIOR)
    pixels = interior[::args.stride]  # the compared pixels: a regular subsample of the interior
    shaded = interior_pixels(args.res, 1.0)  # every pixel whose square lies on the sphere
    at = np.searchsorted(shaded, pixels)  # the compared pixels among the shaded ones
    print(f"{name}, ggx {alpha}: {len(pixels)} compared of {len(shaded)} shaded pixels, {quad.size} points",
          flush=True)
    # The reference's tiling of the reading (cached on disk by the set-up cache, issue 13 item 2)
    # and the kernel's compilation are paid here, untimed but reported.
    _, tile_cpu, _ = timed(lambda: [reference(quad, brdf, footprint_points(args.res, shaded[:8], 1)[0],
                                              progress=False, precision=prec) for prec in ("float64", "float32")])

    truth = render_domega(quad, brdf, args.res, pixels, FOOTPRINT_ORDER)
    shift = math.nan
    if args.check == "all" or (args.check == "first" and not CHECKED):
        CHECKED.append(name)
        pick = np.linspace(0, len(pixels) - 1, min(CHECK_PIXELS, len(pixels))).astype(int)
        if m["fine"] is None:
            m["fine"] = quadrature(env, "bilinear", CHECK_SUB)
        finer = render_domega(m["fine"], brdf, args.res, pixels[pick], CHECK_ORDER)
        shift = rel_rms(truth[pick], finer)

    paths = []

    def add(path, cpu, wall, img, targets=None, candidate=True, **extra):
        paths.append({"path": path, "cpu": cpu, "wall": wall, "error": rel_rms(img[at], truth),
                      "targets": targets, "candidate": candidate, **extra})

    def centres_and_box(what, rad, cpu, wall, **kw):
        """Two paths from one render at the pixel centres: the centres as they are, and the box rule."""
        add(f"{what}, pixel centres", cpu, wall, rad, **kw)
        box, b_cpu, b_wall = timed(lambda: box_average(rad, args.res, shaded))
        add(f"{what}, box rule", cpu + b_cpu, wall + b_wall, box, **kw)

    centres, _ = footprint_points(args.res, shaded, 1)
    rad, cpu, wall = timed(lambda: reference(quad, brdf, centres, progress=False).radiance)
    centres_and_box("reference", rad, cpu, wall)
    full = rad  # the full film: every centre by the reference (the sparse films' interpolation is measured on it)
    if args.footprint:
        pts, w = footprint_points(args.res, shaded, FOOTPRINT_ORDER)
        rad, cpu, wall = timed(lambda: reference(quad, brdf, pts, progress=False).radiance)
        img = np.einsum("psc,s->pc", rad.reshape(len(shaded), w.size, 3), w)
        add(f"reference, {FOOTPRINT_ORDER}x{FOOTPRINT_ORDER} footprint (the truth's rule)", cpu, wall, img)
    if args.pilot or args.tols:
        if m["tree"] is None:  # the tree `cut` itself builds without a budget: the block tree (CONV-CUT)
            m["tree"], m["tree_cpu"], _ = timed(lambda: cut_tree(quad))
        cut(m["tree"], brdf, footprint_points(args.res, shaded[:8], 1)[0], tol=0.1)  # warm the kernel
    if args.pilot and args.centre_cut:
        for t in args.targets:
            tc, cpu, wall = timed(lambda: cut_to_target(quad, brdf, centres, t, tree=m["tree"]))
            tried = "; ".join(f"tol {tol:g}: est. {err:.1e}" + ("" if ok else ", rejected") for tol, err, ok in tc.rounds)
            what = (f"cut, tol {tc.tol:g} by its bound's pilot for {t:g}" if tc.tol > 0
                    else f"reference (the pilot for {t:g} accepted no tol)")
            centres_and_box(what, tc.radiance, cpu, wall, targets=[t],
                            pilot=f"{len(tc.rounds)} round(s) of the cut, {tc.pilot} pilot points each: {tried}")
    if args.sparse:  # per target: shade only where interpolating the centres would miss (sparse_film)
        for t in args.targets:
            thr = SPARSE_SHARE * t
            for kind in (("cut", "reference") if args.pilot else ("reference",)):
                state = {}

                def shade(idx, kind=kind, state=state, t=t):
                    sub = ShadingPoints(centres.normals[idx], centres.view[idx])
                    if kind == "reference":
                        return reference(quad, brdf, sub, progress=False).radiance
                    if "tol" not in state:  # the first call (the even-even pixels) runs the pilot
                        tc = cut_to_target(quad, brdf, sub, t, tree=m["tree"])
                        state["tol"], state["rounds"] = tc.tol, tc.rounds
                        return tc.radiance
                    if state["tol"] == 0:
                        return reference(quad, brdf, sub, progress=False).radiance
                    return cut(m["tree"], brdf, sub, tol=state["tol"]).radiance

                def render():
                    sf = sparse_film(shade, args.res, shaded, thr)
                    return sf, box_average(sf.values, args.res, shaded)

                (sf, box), cpu, wall = timed(render)
                head = (f"cut, tol {state['tol']:g} by its bound's pilot for {t:g}" if kind == "cut"
                        else f"reference, threshold for {t:g}")
                note = {"film": film_note(sf, full)}
                if kind == "cut":
                    note["pilot"] = "; ".join(f"tol {tol:g}: est. {err:.1e}" + ("" if ok else ", rejected")
                                              for tol, err, ok in state["rounds"])
                add(f"{head}, sparse film ({100 * sf.fraction:.0f}% shaded), box rule", cpu, wall, box, targets=[t],
                    **note)
            # the second level (every 4th pixel first) under the RMS rule: the cut (its later levels'
            # tol loosened where the pilot allows, checked by a second pilot) and the float32 reference
            thr2 = SPARSE_SHARE2 * t
            for kind in (("cut", "reference") if args.pilot else ("reference",)):
                if kind == "cut":
                    def render(t=t):
                        cf = cut_film(quad, brdf, centres, args.res, shaded, t, tree=m["tree"], threshold=thr2)
                        return cf, box_average(cf.film.values, args.res, shaded)
                else:
                    def render():
                        sf = sparse_film(lambda idx: reference(quad, brdf, ShadingPoints(
                            centres.normals[idx], centres.view[idx]), progress=False, precision="float32").radiance,
                            args.res, shaded, thr2, levels=2, rule="rms")
                        return sf, box_average(sf.values, args.res, shaded)
                (out, box), cpu, wall = timed(render)
                sf = out.film if kind == "cut" else out
                film = f"sparse film, 2 levels, rms rule ({100 * sf.fraction:.0f}% shaded), box rule"
                note = {"film": film_note(sf, full)}
                if kind == "cut":
                    head = (f"cut, tol {out.tol:g}" + (f" then {out.later:g}" if out.later != out.tol else "")
                            + f" by its bound's pilots for {t:g}")
                    note["pilot"] = ("; ".join(f"tol {tol:g}: est. {err:.1e}" + ("" if ok else ", rejected")
                                               for tol, err, ok in out.rounds)
                                     + (f"; every shaded point: est. {out.check:.1e}" if np.isfinite(out.check) else "")
                                     + ("; redone unloosened" if out.redone else ""))
                else:
                    head = f"reference (float32), threshold for {t:g}"
                add(f"{head}, {film}", cpu, wall, box, targets=[t], **note)
    for tol in args.tols:  # fixed tolerances, for the record: not candidates (choosing among them needs the truth)
        rad, cpu, wall = timed(lambda: cut(m["tree"], brdf, centres, tol=tol).radiance)
        centres_and_box(f"cut, tol {tol:g} (fixed)", rad, cpu, wall, candidate=False)
    for r in paths:
        print(f"  domega {r['path']}: error {r['error']:.2e}, {r['cpu']:.2f} CPU-s, {r['wall']:.2f} s"
              + (f" ({r['pilot']})" if "pilot" in r else "") + (f" [{r['film']}]" if "film" in r else ""), flush=True)

    runs = mitsuba_runs(mi, path, material, args.res, pixels, truth, args.spp, min(args.targets)) if mi else []
    return {"map": name, "alpha": alpha, "k": env.partition.size, "points": quad.size, "pixels": len(pixels),
            "shaded": len(shaded), "quad_cpu": m["quad_cpu"], "tile_cpu": tile_cpu, "tree_cpu": m.get("tree_cpu"),
            "shift": shift, "paths": paths, "mitsuba": runs, "load": (load0, os.getloadavg()[0])}


def film_note(sf, full) -> str:
    """The sparse film against the full film (every centre by the reference): its relative RMS
    difference (the interpolation's error, plus the cut's where the cut shaded it) and its own
    estimate of the interpolation's, with the pixels shaded per call."""
    rms = float(np.sqrt(np.mean(np.square(sf.values))))
    est = float(np.sqrt(np.mean(np.square(sf.estimate)))) / rms if rms > 0 else 0.0
    return (f"vs the full film {rel_rms(sf.values, full):.1e} (interpolation est. {est:.1e}); shaded per call "
            + "+".join(map(str, sf.counts)))


def fastest(paths, target):
    """The cheapest candidate path for ``target`` whose measured error meets it (a pilot's path counts
    only for the target it was chosen for; the fixed-tol rows never)."""
    ok = [r for r in paths if r["candidate"] and r["error"] <= target
          and (r["targets"] is None or target in r["targets"])]
    return min(ok, key=lambda r: r["cpu"]) if ok else None


# ---- report -------------------------------------------------------------------------------------

def summary(cases, targets) -> list[str]:
    head = "| map | GGX alpha | load | " + " | ".join(
        f"Mitsuba to {t:g} (spp, CPU-s) | domega to {t:g} (path, CPU-s) | Mitsuba / domega" for t in targets) + " |"
    out = [head, "|---|---:|---:|" + "---|---|---:|" * len(targets)]
    for c in cases:
        cells = [c["map"], f"{c['alpha']:g}", f"{c['load'][0]:.1f}-{c['load'][1]:.1f}"]
        for t in targets:
            spp, m_cpu, extrap = mitsuba_to(c["mitsuba"], t) if c["mitsuba"] else (math.nan, math.nan, False)
            best = fastest(c["paths"], t)
            cells.append(f"{spp:.0f}, {m_cpu:.2f}" + (" (extrap.)" if extrap else "") if np.isfinite(m_cpu) else "-")
            cells.append(f"{best['path']}, {best['cpu']:.2f}" if best else "none reaches it")
            cells.append(f"{m_cpu / best['cpu']:.1f}x" if best and np.isfinite(m_cpu) else "-")
        out.append("| " + " | ".join(cells) + " |")
    return out


def detail(c) -> list[str]:
    out = [f"#### {c['map']}, GGX alpha {c['alpha']:g}", "",
           f"Map {c['k']} cells, bilinear reading {c['points']} points ({c['quad_cpu']:.2f} CPU-s); {c['pixels']} "
           f"compared of {c['shaded']} shaded pixels; "
           + (f"truth within {c['shift']:.1e} of {CHECK_SUB}x{CHECK_SUB} sub-cells with a {CHECK_ORDER}x{CHECK_ORDER} "
              "footprint; " if np.isfinite(c["shift"]) else "truth not checked (`--check`); ")
           + f"reference tiling and compilation "
           f"{c['tile_cpu']:.2f} CPU-s"
           + (f", cut tree {c['tree_cpu']:.2f} CPU-s" if c["tree_cpu"] is not None else "")
           + f" (apart: cached on disk); load {c['load'][0]:.1f} before, {c['load'][1]:.1f} after.", "",
           "| renderer | path / spp | CPU-s | wall (s) | rel. RMS error | note |", "|---|---|---:|---:|---:|---|"]
    for r in c["paths"]:
        note = "; ".join(r[k] for k in ("pilot", "film") if k in r) if ("pilot" in r or "film" in r) else (
            "" if r["candidate"] else "not a candidate")
        out.append(f"| domega | {r['path']} | {r['cpu']:.2f} | {r['wall']:.2f} | {r['error']:.2e} | {note} |")
    for r in c["mitsuba"]:
        out.append(f"| Mitsuba direct, multijitter | spp {r['spp']} | {r['cpu']:.2f} | {r['wall']:.2f} | "
                   f"{r['error']:.2e} | |")
    return out + [""]


def run_maps(names, args):
    """Every case of ``names`` x ``args.alphas`` in this process, and Mitsuba's variant (None: not run)."""
    mi = None
    if not args.no_mitsuba:
        try:
            mi = load_mitsuba()
        except ImportError as exc:
            print(f"mitsuba unavailable: {exc}", file=sys.stderr)
    cases = [run_case(name, float(alpha), args, mi) for name in names for alpha in args.alphas.split(",")]
    return cases, (mi.variant() if mi else None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--maps", default="sky,studio,city,forest")
    ap.add_argument("--alphas", default="0.1,0.3")
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--targets", default="0.01,0.001")
    ap.add_argument("--spp", default="4,16,64,256,1024")
    ap.add_argument("--tols", default="none", help="fixed cut bounds to run at the pixel centres, for the record "
                    "(not candidates; 'none': no such rows)")
    ap.add_argument("--no-pilot", dest="pilot", action="store_false",
                    help="no cut rows at the tolerance chosen per target by its bound's pilot "
                    "(domega.analysis.footprint.cut_to_target)")
    ap.add_argument("--no-centre-cut", dest="centre_cut", action="store_false",
                    help="no rows of the cut by its pilot over every centre (the sparse films' cut rows stay)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="run the maps in this many processes, split map by map (each case's times are its own "
                    "process's CPU-seconds)")
    ap.add_argument("--no-sparse", dest="sparse", action="store_false",
                    help="no sparse-film rows (domega.analysis.footprint.sparse_film)")
    ap.add_argument("--footprint", action="store_true",
                    help="also the reference over the truth's 2x2 footprint (4x the centres' cost)")
    ap.add_argument("--stride", type=int, default=4, help="compare every stride-th interior pixel (default 4)")
    ap.add_argument("--check", choices=("first", "all", "none"), default="first",
                    help="check the truth against a finer one on the first case, every case or none")
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    args.targets = [float(t) for t in args.targets.split(",")]
    args.spp = [int(s) for s in args.spp.split(",")]
    args.tols = [float(t) for t in args.tols.split(",") if t.strip() and t.strip() != "none"]
    mach = machine_details()
    names = args.maps.split(",")
    c0, t0 = cpu_seconds(), time.perf_counter()
    if args.jobs > 1:  # the maps split over processes (spawned: each loads Mitsuba and the maps itself)
        import multiprocessing

        groups = [g for g in (names[i::args.jobs] for i in range(args.jobs)) if g]
        with multiprocessing.get_context("spawn").Pool(len(groups)) as pool:
            parts = pool.starmap(run_maps, [(g, args) for g in groups])
        found = {(c["map"], c["alpha"]): c for part in parts for c in part[0]}
        cases = [found[(name, float(alpha))] for name in names for alpha in args.alphas.split(",")]
        variant = next((v for _, v in parts if v), None)
    else:
        cases, variant = run_maps(names, args)
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = (cpu_seconds() + r.ru_utime + r.ru_stime - c0, time.perf_counter() - t0)
    lines = [
        "CPU time to a relative RMS error, Mitsuba 3's `direct` integrator against domega's fastest path "
        "(issue 13, item 8). Written by `python bench/bench_vs_mitsuba.py "
        + " ".join(a for a in (argv if argv is not None else sys.argv[1:]) if a != "--no-write")
        + "`; see its docstring for the set-up. "
        f"{args.res}x{args.res} film; error against domega's bilinear reference (Mitsuba's own model) averaged "
        f"over each pixel; Mitsuba with `multijitter`, spp {', '.join(map(str, args.spp))} "
        f"{'(' + variant + ')' if variant else '(not available: its columns are empty)'}. "
        f"The whole run: {total[0]:.0f} CPU-s, {total[1]:.0f} s wall.",
        "",
        *summary(cases, args.targets),
        "",
        "domega's path at a target is the cheapest candidate whose measured error is at or below it: the "
        "reference over every centre for every target; the cut at the tolerance its bound's pilot chose "
        "(`domega.analysis.footprint.cut_to_target`, its rounds and pilots in its time) and the sparse film "
        "at the threshold for a target (`sparse_film`) only for that target; never a fixed "
        "tolerance. 'box rule': the pixel-box average from the centres (CONV-BOXRULE). The reference's tiling "
        "and `cut`'s tree are excluded (both are cached on disk; their cost is in each case's line below). "
        "Per case:",
        "",
    ]
    for c in cases:
        lines += detail(c)
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section("vs_mitsuba", "Time to 1% and 0.1% against Mitsuba 3 (`bench/bench_vs_mitsuba.py`)", lines,
                      mach)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
