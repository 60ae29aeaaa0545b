"""Benchmark: light-set builders and L-light renders.

Not a test: it times, prints a markdown section and writes it into ``docs/BENCHMARKS.md``
between the ``selection`` markers (other sections are left alone).

    python bench/bench_selection.py [--repeats 3] [--no-write] [--skip-reference]

* builders: median cut and variance minimization into 256 lights on a synthesized 4096x2048
  lat-long sky (``environment.procedural.sky``), the median of ``--repeats`` runs; the map's
  cached R^Delta and directions are computed before timing (they belong to the map, not to the
  builder). The time of the region split alone (``selection.regions.split_map``) is given
  too; the rest is the light-set assembly (``selection.lightset.region_lights``).
* scaling: every box builder and importance sampling at 256 lights on three map sizes (K x 4
  each step); a linear builder keeps its ns per cell. k-means runs on smaller maps (its Lloyd
  iterations query all K cells against L centres 20 times).
* render: a 512x512 orthographic sphere (206k shading points) lit by 256 median-cut lights of a
  512x256 sky, with ``eq16-dirac`` and ``sec4-filter-count-cheap`` (4 cells per region), against
  the full reference sum over the map's 131k cells, all in the same run; plus each estimator's
  error against the reference.

The 1-minute load average is recorded before and after every timed block: this 2-core machine
is shared, and a block run under load is slower by up to the load factor.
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
from _report import machine_basics, replace_section  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "BENCHMARKS.md"
BEGIN, END = "<!-- BEGIN selection -->", "<!-- END selection -->"

COUNT = 256
BRDF = "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"
SCALING_SIZES = ((1024, 512), (2048, 1024), (4096, 2048))
KMEANS_SIZES = ((256, 128), (512, 256), (1024, 512))


def machine() -> dict:
    """bench/_report.py's machine details, plus Numba's thread count."""
    import numba

    return {**machine_basics(), "threads": numba.config.NUMBA_NUM_THREADS}


def load() -> float:
    return os.getloadavg()[0]


def timed(fn, repeats: int) -> dict:
    """Median and min wall time of ``repeats`` calls, median process CPU time, and the load around them.

    CPU time (all threads of this process) hardly grows when other processes share the cores, so
    on a busy machine it is the better estimate of the unloaded wall time of single-threaded code.
    """
    before = load()
    times, cpu = [], []
    result = None
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return {"median": statistics.median(times), "min": min(times), "cpu": statistics.median(cpu),
            "runs": len(times), "load": (before, load()), "result": result}


def warm(env):
    """Compute the map's cached arrays (R^Delta, world directions, solid angles) up front."""
    _ = env.irradiance, env.directions, env.partition.solid_angles
    return env


def bench_builders(repeats: int) -> dict:
    from domega.environment.procedural import sky
    from domega.selection import build_lights
    from domega.selection.regions import split_map

    t0 = time.perf_counter()
    env = warm(sky(4096, 2048))
    out = {"map_seconds": time.perf_counter() - t0, "spec": env.partition.spec, "k": env.partition.size, "rows": {}}
    for method, kind in (("median_cut", "median_cut"), ("variance", "variance")):
        whole = timed(lambda: build_lights(env, method, COUNT), repeats)
        split = timed(lambda: split_map(env, COUNT, kind, "solid_angle"), repeats)
        ls = whole.pop("result")
        split.pop("result")
        rel = float(np.max(np.abs(ls.total_power / env.power - 1.0)))
        out["rows"][method] = {"whole": whole, "split": split, "count": ls.count, "power_error": rel}
        print(f"  {method}: {whole['median']:.2f} s (split {split['median']:.2f} s), load {whole['load']}", file=sys.stderr)
    return out


def bench_scaling(repeats: int, largest: dict | None) -> list[dict]:
    from domega.environment.procedural import sky
    from domega.selection import build_lights

    rows = []
    plan = [(size, ("median_cut", "variance", "equal_area", "importance")) for size in SCALING_SIZES]
    plan += [(size, ("kmeans",)) for size in KMEANS_SIZES]
    for (w, h), methods in plan:
        env = warm(sky(w, h))
        for method in methods:
            if largest and (w, h) == (4096, 2048) and method in largest["rows"]:
                t = largest["rows"][method]["whole"]  # measured above on the same map
            else:
                t = timed(lambda: build_lights(env, method, COUNT), repeats)
                t.pop("result")
            rows.append({"method": method, "spec": env.partition.spec, "k": env.partition.size, **t})
            print(f"  {method} {env.partition.spec}: {t['median']:.3f} s", file=sys.stderr)
        env = None  # free the map before the next size
    return rows


def bench_render(repeats: int, skip_reference: bool) -> dict:
    from domega.brdf import parse_brdf
    from domega.environment import quadrature
    from domega.environment.procedural import sky
    from domega.estimator.approximations import estimate
    from domega.estimator.reference import reference
    from domega.selection import build_lights
    from domega.shading import orthographic_sphere

    env = warm(sky(512, 256))
    brdf = parse_brdf(BRDF)
    pts = orthographic_sphere(512)
    lights = build_lights(env, "median_cut", COUNT)
    small = orthographic_sphere(8)
    for name in ("eq16-dirac", "sec4-filter-count-cheap"):  # compile or load the kernels
        estimate(name, env, brdf, small, lights)
    reference(quadrature(env), brdf, small)
    out = {"points": pts.size, "k": env.partition.size, "spec": env.partition.spec, "rows": {}}
    images = {}
    for name in ("eq16-dirac", "sec4-filter-count-cheap"):
        t = timed(lambda: estimate(name, env, brdf, pts, lights), repeats)
        images[name] = t.pop("result").radiance
        out["rows"][name] = t
        print(f"  {name}: {t['median']:.3f} s, load {t['load']}", file=sys.stderr)
    if not skip_reference:
        t = timed(lambda: reference(quadrature(env), brdf, pts, progress=False), 1)
        ref = t.pop("result").radiance
        out["rows"]["reference"] = t
        print(f"  reference: {t['median']:.1f} s, load {t['load']}", file=sys.stderr)
        rms = np.sqrt(np.mean(ref ** 2))
        for name, img in images.items():
            out["rows"][name]["rms_error"] = float(np.sqrt(np.mean((img - ref) ** 2)) / rms)
    return out


def _load(t: dict) -> str:
    return f"{t['load'][0]:.1f} / {t['load'][1]:.1f}"


def render_markdown(info: dict, builders: dict | None, scaling: list | None, rend: dict | None, repeats: int) -> str:
    lines = [
        "## Light selection and L-light renders (`bench/bench_selection.py`)",
        "",
        f"Measured {info['date']} on {info['cpu']}, {info['cores']} cores ({info['threads']} Numba threads), "
        f"{info['ram']} RAM; Python {info['python']}, NumPy {info['numpy']}, Numba {info['numba']}, "
        f"SciPy {info['scipy']}. Times are medians of {repeats} runs unless marked; \"load\" is the 1-minute "
        "load average before / after each block (the machine is shared: under a load of n on 2 cores a "
        "block runs up to n/2 times slower). Re-run with `python bench/bench_selection.py`.",
        "",
    ]
    if builders:
        lines += [
            f"**Builders into {COUNT} lights** on the synthesized {builders['spec']} sky (K = {builders['k']:,}; "
            f"synthesizing it took {builders['map_seconds']:.1f} s, not counted). The issue's target is < 1 s each.",
            "",
            "| builder | wall (s) | min (s) | CPU (s) | region split, wall (s) | light-set assembly, wall (s) | lights | power error (rel.) | load |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for method, r in builders["rows"].items():
            w, s = r["whole"], r["split"]
            lines.append(f"| {method} | {w['median']:.2f} | {w['min']:.2f} | {w['cpu']:.2f} | {s['median']:.2f} | "
                         f"{w['median'] - s['median']:.2f} | {r['count']} | {r['power_error']:.1e} | {_load(w)} |")
        lines.append("")
        verdict = "; ".join(f"{m} {'meets' if r['whole']['cpu'] < 1.0 else 'misses'} it ({r['whole']['cpu']:.1f} s CPU)"
                            for m, r in builders["rows"].items())
        lines += [f"Target < 1 s: {verdict}.", ""]
    if scaling:
        lines += [
            f"**Scaling with K** ({COUNT} lights; ns per cell = time / K; a linear builder keeps it constant):",
            "",
            "| builder | map | K | wall (s) | CPU (s) | ns per cell (CPU) | load |",
            "|---|---|---:|---:|---:|---:|---|",
        ]
        for r in scaling:
            lines.append(f"| {r['method']} | {r['spec']} | {r['k']:,} | {r['median']:.3f} | {r['cpu']:.3f} | "
                         f"{1e9 * r['cpu'] / r['k']:.0f} | {_load(r)} |")
        lines.append("")
        by = {}
        for r in scaling:
            by.setdefault(r["method"], []).append(r)
        growth = []
        for method, rs in by.items():
            rs = sorted(rs, key=lambda r: r["k"])
            slope = np.polyfit(np.log([r["k"] for r in rs]), np.log([r["cpu"] for r in rs]), 1)[0]
            growth.append(f"{method} {slope:.2f}")
        lines += [f"Fitted exponent b of CPU time ~ K^b over the three sizes (1 = linear): {', '.join(growth)}.", ""]
    if rend:
        rows = rend["rows"]
        lines += [
            f"**Rendering** a 512x512 orthographic sphere ({rend['points']:,} shading points), `{BRDF}`, "
            f"{COUNT} median-cut lights of a {rend['spec']} sky (K = {rend['k']:,}); kernels compiled before timing.",
            "",
            "| estimator | terms per point | wall (s) | min (s) | CPU, all threads (s) | RMS error vs reference | load |",
            "|---|---:|---:|---:|---:|---:|---|",
        ]
        terms = {"eq16-dirac": f"{COUNT}", "sec4-filter-count-cheap": f"<= {4 * COUNT}", "reference": f"{rend['k']:,} (culled per tile)"}
        for name, t in rows.items():
            err = f"{100 * t['rms_error']:.2f}%" if "rms_error" in t else ("0" if name == "reference" else "n/a")
            runs = "" if t["runs"] > 1 else " (1 run)"
            lines.append(f"| {name} | {terms[name]} | {t['median']:.3f}{runs} | {t['min']:.3f} | {t['cpu']:.3f} | {err} | {_load(t)} |")
        lines.append("")
        if "reference" in rows:
            ref = rows["reference"]["median"]
            ratios = ", ".join(f"{name} {ref / rows[name]['median']:.0f}x (CPU {rows['reference']['cpu'] / rows[name]['cpu']:.0f}x)"
                               for name in rows if name != "reference")
            lines += [f"Speed-up over the reference in the same run, wall time: {ratios}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per measurement (default 3)")
    ap.add_argument("--skip-reference", action="store_true", help="do not time the full reference render")
    ap.add_argument("--only", choices=("builders", "scaling", "render"), action="append",
                    help="run only these blocks (repeatable)")
    ap.add_argument("--no-write", action="store_true", help=f"print only; do not update {DOC.relative_to(REPO)}")
    args = ap.parse_args(argv)
    blocks = set(args.only or ("builders", "scaling", "render"))

    info = machine()
    print(f"load at start: {load():.2f}", file=sys.stderr)
    builders = bench_builders(args.repeats) if "builders" in blocks else None
    scaling = bench_scaling(args.repeats, builders) if "scaling" in blocks else None
    rend = bench_render(args.repeats, args.skip_reference) if "render" in blocks else None
    text = render_markdown(info, builders, scaling, rend, args.repeats)
    print(text)
    if not args.no_write:
        replace_section(BEGIN, END, text, DOC)
        print(f"updated {DOC}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
