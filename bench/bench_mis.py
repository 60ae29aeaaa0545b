"""Benchmark: MIS over lighting and BRDF, error against time.

Not a test: it times, prints a markdown section and writes it into ``docs/BENCHMARKS.md``
between the ``mis`` markers (``bench/_report.py``).

    python bench/bench_mis.py [--maps city,studio] [--materials ggx-0.2,diffuse] [--res 64]
                              [--samples 4,16,64,256,1024] [--counts 16,64,256,1024]
                              [--repeats 3] [--no-mitsuba] [--no-write]

Scene: a unit sphere at the origin under Mitsuba's orthographic camera from +Z (domega's
``orthographic_sphere``), lit by a shared map loaded with ``negative='keep'`` (Mitsuba integrates
the signed pixels, so every method sees the same map). Only pixels whose whole square lies inside
radius ``INTERIOR`` are compared, so no pixel is cut by the silhouette. Error is the relative L2
norm ||estimate - truth|| / ||truth|| over those pixels and the three channels.

* domega (pixel centres, box reading): the truth is the integral of the piecewise-constant map
  against F_r, as the reference sum over ``TRUTH_SUB`` x ``TRUTH_SUB`` sub-cells per cell (the
  section gives its distance to the sum over twice as many). Compared against it:
  ``mis-balance``, ``mis-power`` and ``mis-balance-compensated`` (``estimator.mis``) at N
  iterations (one map and one BRDF sample each), median over ``--repeats`` seeds;
  ``eq16-dirac`` with weighted median-cut lights at several counts (time = building the lights +
  the estimate); and the cell-centre reference over all K cells (``eq7-weighted``).
* Mitsuba 3 ``direct`` (power heuristic, one emitter and one BSDF sample per sample per pixel, so
  spp matches N): its expectation is the bilinear reading of the map (Mitsuba's envmap model)
  averaged over each pixel's footprint (box filter), so its truth is domega's reference over
  ``quadrature(env, 'bilinear')`` averaged over a ``FOOTPRINT_ORDER``^2 Gauss-Legendre rule per
  pixel. Mitsuba renders every pixel of the film; its time covers res^2 pixels where domega
  shades only the compared ones (the table gives both counts). Dr.Jit's kernel compilation is
  excluded by an untimed render at each spp first, as Numba's is by a warm-up.

Threads: Mitsuba's LLVM back end uses every core, and so do ``mis_estimate``'s Numba kernel (one
shading point per thread), the reference and the ``eq16-dirac`` sums. Times are wall seconds and
CPU-seconds (user + sys of the process, every thread), medians over the repeats; the ratio table
compares domega's MIS with Mitsuba at equal spp (issue 13, item 6). This machine is shared: the
1-minute load average is recorded around every case, and times are medians.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _report import machine_details, write_section  # noqa: E402

from domega.analysis.mitsuba import (LIBRARY, footprint_points, interior_pixels, load_mitsuba,  # noqa: E402
                                     render_domega, sphere_scene)
from domega.environment import quadrature  # noqa: E402
from domega.environment.io import load_environment  # noqa: E402
from domega.estimator.approximations import estimate  # noqa: E402
from domega.estimator.mis import mis_estimate  # noqa: E402
from domega.estimator.reference import reference  # noqa: E402
from domega.selection import build_lights  # noqa: E402
from domega.shading import ShadingPoints  # noqa: E402

HDRI_DIR = ROOT.parent / "shared" / "data" / "hdri"
#: compare pixels whose whole square lies within this radius of the sphere's centre on the film
INTERIOR = 0.9
#: sub-cells per cell edge of the box truth
TRUTH_SUB = 4
#: the truth's refinement is checked on every CHECK_STRIDE-th compared pixel
CHECK_STRIDE = 8
#: Gauss-Legendre order per pixel edge for the footprint average of Mitsuba's truth
FOOTPRINT_ORDER = 2
#: MIS variants: (heuristic, compensation)
MIS_VARIANTS = (("balance", False), ("power", False), ("balance", True))

#: the BRDFs of the runs, as domega specs and Mitsuba BSDFs (``domega.analysis.mitsuba``)
MATERIALS = {name: LIBRARY[name] for name in ("ggx-0.2", "diffuse")}


# ---- geometry shared by both renderers (``domega.analysis.mitsuba``) ---------------------------

def centre_points(res: int, pixels: np.ndarray) -> ShadingPoints:
    """The sphere's shading points at the pixel centres (a one-node footprint rule)."""
    return footprint_points(res, pixels, 1)[0]


def rel_l2(est: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(est - truth) / np.linalg.norm(truth))


def load_mitsuba_or_none():
    """Mitsuba with ``llvm_ad_rgb`` (LLVM 19 found on disk), else ``scalar_rgb``; None if neither."""
    try:
        return load_mitsuba()
    except ImportError as exc:
        print(f"mitsuba unavailable: {exc}", file=sys.stderr)
        return None


# ---- one case -----------------------------------------------------------------------------------

def cpu_seconds() -> float:
    """User + system CPU seconds of this process, every thread (Numba's and Dr.Jit's) included."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


#: CPU seconds of the last ``median_time`` (median over its calls)
LAST_CPU = [0.0]


def median_time(fn, repeats: int):
    """(median wall seconds, list of results) over ``repeats`` calls fn(r); the median CPU
    seconds (user + sys) of the calls go to LAST_CPU[0]."""
    times, cpus, results = [], [], []
    for r in range(repeats):
        c0 = cpu_seconds()
        t0 = time.perf_counter()
        results.append(fn(r))
        times.append(time.perf_counter() - t0)
        cpus.append(cpu_seconds() - c0)
    LAST_CPU[0] = statistics.median(cpus)
    return statistics.median(times), results


def run_case(name: str, material: str, args, mi) -> dict:
    path = HDRI_DIR / f"{name}.exr"
    spec = MATERIALS[material].domega
    brdf = MATERIALS[material].brdf()
    env = load_environment(path, negative="keep", warn=False)
    pixels = interior_pixels(args.res, INTERIOR)
    pts = centre_points(args.res, pixels)
    load0 = os.getloadavg()[0]
    rows = []

    # Truth of the domega estimators, and how much it moves when refined.
    t0 = time.perf_counter()
    truth = reference(quadrature(env, "box", TRUTH_SUB), brdf, pts, progress=False).radiance
    t_truth = time.perf_counter() - t0
    every = slice(None, None, CHECK_STRIDE)
    sub = ShadingPoints(pts.normals[every], pts.view[every])
    finer = reference(quadrature(env, "box", 2 * TRUTH_SUB), brdf, sub, progress=False).radiance
    truth_shift = rel_l2(truth[every], finer)

    # Warm up the kernels (Numba compiles once per BRDF and machine, then loads from disk).
    mis_estimate(env, brdf, pts, 2, seed=0)
    build_lights(env, "median_cut", 4)

    for heuristic, comp in MIS_VARIANTS:
        for n in args.samples:
            sec, runs = median_time(lambda r: mis_estimate(env, brdf, pts, n, seed=1000 + r, heuristic=heuristic,
                                                           compensation=comp), args.repeats)
            errs = [rel_l2(e.radiance, truth) for e in runs]
            reported = statistics.median(float(np.linalg.norm(e.stderr) / np.linalg.norm(truth)) for e in runs)
            rows.append({"method": runs[0].estimator, "budget": f"N = {n}", "seconds": sec, "cpu": LAST_CPU[0],
                         "error": statistics.median(errs), "reported": reported, "mc": True, "n": n,
                         "variant": (heuristic, comp)})

    for count in args.counts:
        def dirac(_):
            t = time.perf_counter()
            lights = build_lights(env, "median_cut", count)
            t_build = time.perf_counter() - t
            return estimate("eq16-dirac", env, brdf, pts, lights), t_build
        sec, runs = median_time(dirac, args.repeats)
        rows.append({"method": "eq16-dirac, median cut", "budget": f"L = {count}", "seconds": sec, "cpu": LAST_CPU[0],
                     "error": rel_l2(runs[0][0].radiance, truth), "build": statistics.median(r[1] for r in runs),
                     "mc": False})
    sec, runs = median_time(lambda _: reference(quadrature(env), brdf, pts, progress=False), args.repeats)
    rows.append({"method": "eq7-weighted (cell centres)", "budget": f"K = {env.partition.size}", "seconds": sec,
                 "cpu": LAST_CPU[0],
                 "error": rel_l2(runs[0].radiance, truth), "mc": False})

    mrows, truth_bil_s = [], None
    if mi is not None:
        t0 = time.perf_counter()
        truth_bil = render_domega(quadrature(env, "bilinear"), brdf, args.res, pixels, FOOTPRINT_ORDER)
        truth_bil_s = time.perf_counter() - t0
        scene = sphere_scene(mi, path, MATERIALS[material], args.res, 1)
        for n in args.samples:
            mi.render(scene, seed=0, spp=n)  # untimed: Dr.Jit compiles its kernels

            def render(r):
                img = np.asarray(mi.render(scene, seed=1 + r, spp=n), dtype=np.float64)
                return img.reshape(args.res * args.res, -1)[pixels, :3]
            sec, imgs = median_time(render, args.repeats)
            errs = [rel_l2(img, truth_bil) for img in imgs]
            mrows.append({"method": f"Mitsuba {mi.__version__} direct ({mi.variant()})", "budget": f"spp = {n}",
                          "seconds": sec, "cpu": LAST_CPU[0], "error": statistics.median(errs), "mc": True, "n": n})
    return {"map": name, "material": material, "spec": spec, "pixels": len(pixels), "res": args.res,
            "k": env.partition.size, "rows": rows, "mitsuba": mrows, "truth_s": t_truth, "truth_shift": truth_shift,
            "truth_bil_s": truth_bil_s, "load": (load0, os.getloadavg()[0])}


# ---- report -------------------------------------------------------------------------------------

def table(case: dict) -> list[str]:
    out = [f"### {case['map']}, {case['material']} (`{case['spec']}`)", "",
           f"{case['pixels']} compared pixels of a {case['res']}x{case['res']} film; map {case['k']} cells; "
           f"load average {case['load'][0]:.1f} before, {case['load'][1]:.1f} after. Box truth: "
           f"{TRUTH_SUB}x{TRUTH_SUB} sub-cells per cell ({case['truth_s']:.1f} s), within "
           f"{case['truth_shift']:.1e} (rel. L2) of {2 * TRUTH_SUB}x{2 * TRUTH_SUB} "
           f"(on every {CHECK_STRIDE}th pixel).", "",
           "| method | budget | median wall (s) | CPU-s | rel. L2 error | reported stderr (rel.) | error^2 x CPU-s |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for r in case["rows"] + case["mitsuba"]:
        rep = f"{r['reported']:.4f}" if "reported" in r else ""
        fom = f"{r['error'] ** 2 * r['cpu']:.2e}" if r["mc"] else ""
        t = f"{r['seconds']:.3f}" + (f" ({r['build']:.3f} build)" if "build" in r else "")
        err = f"{r['error']:.4f}" if r["error"] >= 1e-3 else f"{r['error']:.1e}"
        out.append(f"| {r['method']} | {r['budget']} | {t} | {r['cpu']:.3f} | {err} | {rep} | {fom} |")
    ratios = mitsuba_ratios(case)
    if ratios:
        out += ["", "domega MIS over Mitsuba at equal spp (issue 13, item 6: each within 1.5x; error against "
                    "each one's own truth, CPU-seconds of the compared pixels for domega and of the whole film "
                    "for Mitsuba):", "",
                "| variant | spp | error ratio | CPU-s ratio | error^2 x CPU-s ratio |", "|---|---:|---:|---:|---:|"]
        for v, n, er, cr in ratios:
            out.append(f"| {v} | {n} | {er:.2f} | {cr:.2f} | {er * er * cr:.2f} |")
    if case["mitsuba"]:
        out += ["", f"Mitsuba rows: against domega's bilinear reading (Mitsuba's envmap model) averaged over "
                    f"each pixel ({FOOTPRINT_ORDER}x{FOOTPRINT_ORDER} Gauss-Legendre, {case['truth_bil_s']:.1f} s); "
                    f"times cover all {case['res'] ** 2} pixels of the film."]
    return out + [""]


def mitsuba_ratios(case: dict) -> list[tuple[str, int, float, float]]:
    """(variant, spp, domega error / Mitsuba error, domega CPU-s / Mitsuba CPU-s) at every spp both ran."""
    mits = {r["n"]: r for r in case["mitsuba"]}
    out = []
    for r in case["rows"]:
        m = mits.get(r.get("n"))
        if m is not None and r["mc"]:
            out.append((r["method"], r["n"], r["error"] / m["error"], r["cpu"] / max(m["cpu"], 1e-9)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--maps", default="city,studio")
    ap.add_argument("--materials", default="ggx-0.2,diffuse")
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--samples", default="4,16,64,256,1024")
    ap.add_argument("--counts", default="16,64,256,1024")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-mitsuba", action="store_true")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    args.samples = [int(s) for s in args.samples.split(",")]
    args.counts = [int(s) for s in args.counts.split(",")]
    for m in args.materials.split(","):
        if m not in MATERIALS:
            ap.error(f"unknown material {m!r}; use {', '.join(MATERIALS)}")
    mach = machine_details()
    mi = None if args.no_mitsuba else load_mitsuba_or_none()
    lines = [
        "Error against time of the MIS estimator (`domega.estimator.mis.mis_estimate`: one map and one BRDF "
        "sample per iteration, balance or power heuristic, optional MIS compensation), the deterministic "
        "estimators, and Mitsuba 3's `direct` integrator on the same sphere and map. Written by "
        "`python bench/bench_mis.py`; see its docstring for the set-up.",
        "",
        f"Medians of {args.repeats} runs (MIS and Mitsuba: different seeds). Maps loaded with `negative='keep'`. "
        "MIS (a Numba kernel), Mitsuba's LLVM back end, the reference and eq16 sums all run on every core. The machine is shared with other jobs: compare rows of one table, not across runs. "
        "`error^2 x CPU-s` is the Monte Carlo work-normalized variance (lower is better).",
        "",
    ]
    if mi is None and not args.no_mitsuba:
        lines += ["Mitsuba could not be loaded on this machine; its rows are missing.", ""]
    for name in args.maps.split(","):
        for material in args.materials.split(","):
            case = run_case(name, material, args, mi)
            text = table(case)
            print("\n".join(text), flush=True)
            lines += text
    if not args.no_write:
        write_section("mis", "Multiple importance sampling over lighting and BRDF (`bench/bench_mis.py`)", lines, mach)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
