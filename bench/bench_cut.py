"""Benchmark of the joint lighting-and-BRDF cut on every shared map.

For each map of ``../shared/data/hdri/`` (512x256 lat-long, K = 131072 cells, negative pixels
absorbed, the default policy) and each BRDF (GGX alpha = 0.1, 0.2, 0.5 without Fresnel, and
Lambert), on an orthographic sphere of ``--res`` pixels, against the reference sum over all K
cells in the same run:

* the relative L2 error over every pixel and channel (``analysis.metrics.relative_l2``) and the
  largest per-pixel luminance error (``max_relative``, floored at 1% of the mean luminance);
* the nodes evaluated per shading point as a fraction of K, mean and max, the share of points
  that spent their whole budget, and the mean bound / estimate (luminance);
* wall times of the cut and of the reference, each the median of ``--repeats`` runs; the tree
  build time per map.

The main configuration is ``tol = TOL`` with a hard budget of 1% of K per point. For GGX
alpha = 0.1 a sweep shows the tolerance alone (no budget) and budgets of 0.25-1% of K; a scaling
block runs ``sky.exr`` box-upsampled (each pixel repeated f x f) to 1024x512 and 2048x1024 (the same lighting on up to 16x
the cells) at a fixed node budget, where the reference grows with K and the cut does not.
Writes the ``cut`` section of ``docs/BENCHMARKS.md``. The 1-minute load average is read before and after every timed block
(this 2-core machine is shared; a block run under load is slower by up to the load factor).

    python bench/bench_cut.py [--res 48] [--repeats 3] [--quick] [--no-write]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_details, write_section  # noqa: E402

from domega.analysis.metrics import max_relative, relative_l2  # noqa: E402
from domega.brdf import parse_brdf  # noqa: E402
from domega.environment import LUMINANCE_WEIGHTS, quadrature  # noqa: E402
from domega.environment.io import load_environment  # noqa: E402
from domega.estimator.cut import cut  # noqa: E402
from domega.estimator.reference import reference  # noqa: E402
from domega.selection.tree import quadrature_tree  # noqa: E402
from domega.shading import orthographic_sphere  # noqa: E402

HDRI = Path(__file__).resolve().parents[2] / "shared" / "data" / "hdri"
BRDFS = ("ggx:alpha=0.1", "ggx:alpha=0.2", "ggx:alpha=0.5", "lambert:albedo=0.8")
#: the main configuration: refine until the bound is 10% of the estimate, at most 1% of K nodes
TOL = 0.1
BUDGET_FRACTION = 0.01
SWEEP = (0.05, 0.1, 0.2, 0.4, 0.8)
BUDGET_SWEEP = (0.0025, 0.005, 0.01)
SCALING = ((512, 256), (1024, 512), (2048, 1024))
TARGET_ERROR = 0.01


def timed(f, repeats: int):
    """(result of the last run, median seconds, loads before and after)."""
    loads, secs, out = [os.getloadavg()[0]], [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = f()
        secs.append(time.perf_counter() - t)
    loads.append(os.getloadavg()[0])
    return out, statistics.median(secs), loads


def row_metrics(est, ref) -> dict:
    lum = np.abs(est.radiance @ LUMINANCE_WEIGHTS)
    rel_bound = np.where(lum > 0, (est.bound @ LUMINANCE_WEIGHTS) / np.maximum(lum, 1e-300), 0.0)
    return {
        "l2": relative_l2(est.radiance, ref),
        "px": max_relative(est.radiance, ref),
        "mean": float(est.evaluated_fraction.mean()),
        "max": float(est.evaluated_fraction.max()),
        "capped": float(np.mean(est.evaluated + 2 > est.budget)),
        "bound": float(rel_bound.mean()),
        "holds": bool(np.all(np.abs(est.radiance - ref) <= est.bound + 1e-9 * (np.abs(ref) + est.bound))),
    }


def scaling(points, brdf, repeats: int, loads: list) -> list[str]:
    """The sky map box-upsampled (same content, finer cells): reference vs cut at a fixed budget."""
    from domega.environment import EnvironmentMap
    from domega.sphere import LatLong

    base = load_environment(HDRI / "sky.exr", warn=False)
    img = base.image
    budget = int(BUDGET_FRACTION * base.partition.size)
    out = ["", f"Scaling in K: `sky.exr` box-upsampled to finer lat-long grids (the same lighting on more cells), "
           f"`{brdf.spec}`, tol = {TOL}, the budget fixed at {budget} nodes per point.", "",
           "| grid | K | tree build s | reference s | cut s | rel. L2 error | evaluated mean (% of K) |",
           "|---|---|---|---|---|---|---|"]
    for w, h in SCALING:
        f = w // img.shape[1]  # every pixel split into f x f pixels of the same radiance: the same box map
        env = EnvironmentMap.from_image(LatLong(w, h), np.repeat(np.repeat(img, f, axis=0), f, axis=1))
        quad = quadrature(env)
        tree, t_build, ld0 = timed(lambda: quadrature_tree(quad), 1)
        ref, t_ref, ld1 = timed(lambda: reference(quad, brdf, points).radiance, repeats)
        est, t_cut, ld2 = timed(lambda: cut(tree, brdf, points, tol=TOL, budget=budget), repeats)
        loads += ld0 + ld1 + ld2
        out.append(f"| {w}x{h} | {quad.size} | {t_build:.2f} | {t_ref:.2f} | {t_cut:.2f} | "
                   f"{100 * relative_l2(est.radiance, ref):.3f}% | {100 * est.evaluated_fraction.mean():.4f} |")
        print(out[-1], flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=48, help="orthographic sphere resolution")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="three maps, one repeat")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    maps = sorted(HDRI.glob("*.exr"))
    if not maps:
        sys.exit(f"no maps in {HDRI}")
    if args.quick:
        maps, args.repeats = maps[:3], 1
    points = orthographic_sphere(args.res)
    brdfs = [parse_brdf(s) for s in BRDFS]
    mach = machine_details()

    # Warm up: compile every kernel outside the timed blocks.
    warm = load_environment(maps[0], warn=False)
    wq = quadrature(warm)
    wt = quadrature_tree(wq)
    for b in brdfs:
        reference(wq, b, orthographic_sphere(4))
        cut(wt, b, orthographic_sphere(4))

    rows, sweep, loads, builds = [], [], [], []
    for path in maps:
        env = load_environment(path, warn=False)
        quad = quadrature(env)
        tree, t_build, ld = timed(lambda: quadrature_tree(quad), args.repeats)
        builds.append(t_build)
        loads += ld
        budget = int(BUDGET_FRACTION * quad.size)
        for spec, brdf in zip(BRDFS, brdfs):
            ref, t_ref, ld1 = timed(lambda: reference(quad, brdf, points).radiance, args.repeats)
            est, t_cut, ld2 = timed(lambda: cut(tree, brdf, points, tol=TOL, budget=budget), args.repeats)
            loads += ld1 + ld2
            rows.append({"map": path.stem, "brdf": spec, "t_ref": t_ref, "t_cut": t_cut, **row_metrics(est, ref)})
            print(rows[-1], flush=True)
            if spec == BRDFS[0]:
                configs = [(tol, None) for tol in SWEEP] + [(TOL, int(f * quad.size)) for f in BUDGET_SWEEP]
                for tol, cap in configs:
                    t = time.perf_counter()
                    e = cut(tree, brdf, points, tol=tol, budget=cap)
                    ratio = (time.perf_counter() - t) / t_ref
                    sweep.append({"map": path.stem, "tol": tol, "budget": cap, "ratio": ratio, **row_metrics(e, ref)})

    k = quad.size
    budget = int(BUDGET_FRACTION * k)
    lines = [
        f"Orthographic sphere {args.res}x{args.res} (P = {points.size} shading points); {len(maps)} shared maps, "
        f"512x256 lat-long (K = {k}), box reading, negative pixels absorbed. Main configuration: tol = {TOL} "
        f"(refine until the bound is {TOL:.0%} of the estimate, luminance) and a budget of {budget} nodes "
        f"({BUDGET_FRACTION:.0%} of K) per shading point; median tree (`split='median'`). Times are the median "
        f"of {args.repeats} runs; the reference is the full sum over K in the same run. 'evaluated' counts "
        "nodes visited (one BRDF evaluation at the centroid and one enclosure each); 'capped' is the share of "
        "points that spent the whole budget; 'bound/est' is the mean of the reported bound over the estimate.",
        "",
        "| map | BRDF | rel. L2 error | max pixel error | evaluated mean / max (% of K) | capped | bound/est "
        "| cut s | reference s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['map']} | `{r['brdf']}` | {100 * r['l2']:.3f}% | {100 * r['px']:.2f}% | "
                     f"{100 * r['mean']:.3f} / {100 * r['max']:.3f} | {100 * r['capped']:.0f}% | {r['bound']:.3f} "
                     f"| {r['t_cut']:.2f} | {r['t_ref']:.2f} |")
    lines += ["", "Worst map per BRDF (main configuration):", "",
              "| BRDF | worst rel. L2 error (map) | median over maps | max evaluated (% of K) | target met |",
              "|---|---|---|---|---|"]
    for spec in BRDFS:
        rs = [r for r in rows if r["brdf"] == spec]
        worst = max(rs, key=lambda r: r["l2"])
        ok = worst["l2"] <= TARGET_ERROR and max(r["max"] for r in rs) <= BUDGET_FRACTION
        lines.append(f"| `{spec}` | {100 * worst['l2']:.3f}% ({worst['map']}) | "
                     f"{100 * statistics.median(r['l2'] for r in rs):.3f}% | "
                     f"{100 * max(r['max'] for r in rs):.3f} | {'yes' if ok else 'no'} |")
    lines += ["", f"Sweep for `{BRDFS[0]}` over all maps: the tolerance alone (no budget), then tol = {TOL} under "
              "budgets of 0.25%, 0.5% and 1% of K. 'cut / reference' is the median ratio of wall times (one run "
              "each, same load).", "",
              "| tol | budget | worst rel. L2 error (map) | median rel. L2 | mean evaluated (% of K, mean over maps) "
              "| max evaluated (% of K, worst map) | cut / reference time | bound held |",
              "|---|---|---|---|---|---|---|---|"]
    for tol, frac in [(t, None) for t in SWEEP] + [(TOL, f) for f in BUDGET_SWEEP]:
        cap = None if frac is None else int(frac * k)
        ss = [s for s in sweep if s["tol"] == tol and s["budget"] == cap]
        worst = max(ss, key=lambda s: s["l2"])
        lines.append(f"| {tol} | {'none' if cap is None else f'{cap} ({frac:.2%})'} | "
                     f"{100 * worst['l2']:.3f}% ({worst['map']}) | {100 * statistics.median(s['l2'] for s in ss):.3f}% | "
                     f"{100 * statistics.mean(s['mean'] for s in ss):.3f} | {100 * max(s['max'] for s in ss):.3f} | "
                     f"{statistics.median(s['ratio'] for s in ss):.2f} | "
                     f"{'all points' if all(s['holds'] for s in ss) else 'NO'} |")
    lines += scaling(points, brdfs[0], args.repeats, loads)
    held = all(r["holds"] for r in rows) and all(s["holds"] for s in sweep)
    ggx = [r for r in rows if r["brdf"].startswith("ggx")]
    ratio = statistics.median(r["t_cut"] / r["t_ref"] for r in rows)
    ns_visit = statistics.median(1e9 * r["t_cut"] / (r["mean"] * k * points.size) for r in rows)
    ns_pair = statistics.median(1e9 * r["t_ref"] / (k * points.size) for r in rows)
    met = all(r["l2"] <= TARGET_ERROR and r["max"] <= BUDGET_FRACTION for r in rows if r["brdf"].startswith("ggx"))
    lines += [
        "",
        f"- Target: <= 1% relative error on every shared map for GGX alpha >= 0.1 at <= 1% of K per "
        f"shading point: {'met' if met else 'NOT met'} by the main configuration (table above).",
        f"- The bound held (|cut - reference| <= bound per channel) on every shading point of every run: "
        f"{'yes' if held else 'NO'}.",
        f"- Worst single pixel over all GGX runs: {100 * max(r['px'] for r in ggx):.2f}% (luminance, floored "
        "at 1% of the mean).",
        f"- The bound is conservative: its mean over the estimate is {min(r['bound'] for r in rows):.2f}-"
        f"{max(r['bound'] for r in rows):.2f} where the measured error is {100 * min(r['l2'] for r in rows):.2f}-"
        f"{100 * max(r['l2'] for r in rows):.2f}%. It is first order in the cone's angle, while a point light at "
        "the energy centroid errs at second order (the first-order term cancels), so tol = 0.1 on the bound is "
        "far below 10% real error and most points stop on the budget.",
        f"- Time: at K = {k} the cut at 1% of K takes {ratio:.2f}x the wall time of the full reference sum (median "
        f"over the table): a node visit (a BRDF evaluation, an enclosure with a dozen square roots, a heap "
        f"operation) costs {ns_visit:.0f} ns against {ns_pair:.2f} ns per (point, cell) pair of the reference, "
        "which is vectorized and horizon-culled. The reference grows with K and the cut with the budget: see "
        "the scaling table.",
        f"- Tree build: median {statistics.median(builds):.2f} s per map (K = {k}, 2K - 1 nodes).",
        f"- Load average during the timed blocks: median {statistics.median(loads):.1f}, max {max(loads):.1f} "
        f"on {os.cpu_count()} cores" + (" (other sessions' tests ran alongside; absolute times are inflated by up "
                                       "to that factor over the core count, cut and reference alike)."
                                       if max(loads) > (os.cpu_count() or 1) else "."),
    ]
    print("\n".join(lines))
    if not args.no_write:
        write_section("cut", "Joint lighting-and-BRDF cut", lines, mach)


if __name__ == "__main__":
    main()
