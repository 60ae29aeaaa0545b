"""Benchmark: loading the shared maps, and lat-long 4096x2048 -> cubemap 1024.

Not a test: it times, prints a markdown table and writes it into its own section of
``docs/BENCHMARKS.md`` (between the ``bench_io`` markers; other sections are left alone).

    python bench/bench_io.py [--repeats 5] [--no-write]

* load: ``load_environment`` of each map in ``../shared/data/hdri/`` (read, layout, policies,
  solid angles), the median of ``--repeats`` runs after one warm-up.
* convert: a synthesized lat-long 4096x2048 sky (``environment.procedural.sky``) resampled to
  ``Cubemap(1024)`` with the default sub-cell factor; wall and CPU time of a plain run, then the peak of
  memory allocated during a second run under ``tracemalloc`` (NumPy reports its buffers to it),
  and the process's peak resident set size.
"""

from __future__ import annotations

import argparse
import inspect
import resource
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_basics, replace_section  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
HDRI_DIR = REPO.parent / "shared" / "data" / "hdri"
DOC = REPO / "docs" / "BENCHMARKS.md"
BEGIN, END = "<!-- bench_io:begin -->", "<!-- bench_io:end -->"


def machine() -> dict:
    """bench/_report.py's machine details, plus the I/O libraries and the default negative policy."""
    import healpy
    import OpenImageIO

    from domega.environment.io import load_environment

    return {**machine_basics(), "OpenImageIO": OpenImageIO.__version__, "healpy": healpy.__version__,
            "negative": inspect.signature(load_environment).parameters["negative"].default}


def bench_loads(repeats: int) -> list[tuple[str, str, float, float, float]]:
    """(map, size, median wall seconds, min wall seconds, median CPU seconds) for each shared map."""
    from domega.environment.io import load_environment

    rows = []
    for path in sorted(HDRI_DIR.glob("*.exr")):
        env = load_environment(path, warn=False)  # warm-up (imports, page cache)
        times, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            env = load_environment(path, warn=False)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        w, h = env.partition.width, env.partition.height
        rows.append((path.stem, f"{w}x{h}", statistics.median(times), min(times), statistics.median(cpu)))
    return rows


def bench_convert() -> dict:
    """Lat-long 4096x2048 -> Cubemap(1024): time, factor, power error, peak memory."""
    from domega.environment.procedural import sky
    from domega.environment.resample import resample
    from domega.sphere import Cubemap

    env = sky(4096, 2048)
    target = Cubemap(1024)
    t0, c0 = time.perf_counter(), time.process_time()
    out = resample(env, target)
    seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - c0
    power_error = float(np.max(np.abs(out.power / env.power - 1.0)))
    del out

    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    out = resample(env, target)
    traced_seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    return {
        "source": env.partition.spec,
        "target": target.spec,
        "factor": out.report["resample_factor"],
        "sub_cells": env.partition.size * out.report["resample_factor"] ** 2,
        "seconds": seconds,
        "cpu_seconds": cpu_seconds,
        "traced_seconds": traced_seconds,
        "peak_mib": peak / 2**20,
        "maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "power_error": power_error,
    }


def render(info: dict, loads, conv: dict | None, repeats: int) -> str:
    lines = [
        "## I/O and conversion (`bench/bench_io.py`)",
        "",
        f"Measured {info['date']} on {info['cpu']}, {info['cores']} cores, {info['ram']} RAM; "
        f"Python {info['python']}, NumPy {info['numpy']}, Numba {info['numba']}, SciPy {info['scipy']}, "
        f"OpenImageIO {info['OpenImageIO']}, healpy {info['healpy']}. "
        f"1-minute load average at the start: {info['load']:.2f}; on a busy machine wall times grow, "
        "CPU times (all threads of this process) much less. "
        "Re-run with `python bench/bench_io.py`.",
        "",
    ]
    if loads:
        lines += [
            f"Load (`load_environment`: read the DWAB EXR, apply the default negative policy `{info['negative']}`, "
            "bind to the partition), "
            f"median of {repeats} after a warm-up:",
            "",
            "| map | size | median wall (ms) | min wall (ms) | median CPU (ms) |",
            "|---|---|---:|---:|---:|",
        ]
        lines += [f"| {name} | {size} | {1e3 * med:.1f} | {1e3 * lo:.1f} | {1e3 * c:.1f} |"
                  for name, size, med, lo, c in loads]
        lines.append("")
    else:
        lines += [f"No shared maps in `{HDRI_DIR}`; load times not measured.", ""]
    if conv:
        lines += [
            "Conversion (`resample`, box reading, sub-cells credited whole to the target cell of their centre):",
            "",
            "| source | target | sub-cell factor | sub-cells | wall (s) | CPU (s) | peak traced memory (MiB) "
            "| process peak RSS (MiB) | power error (rel.) |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|",
            f"| {conv['source']} (synthesized sky) | {conv['target']} | {conv['factor']} | {conv['sub_cells']:,} "
            f"| {conv['seconds']:.1f} | {conv['cpu_seconds']:.1f} | {conv['peak_mib']:.0f} | {conv['maxrss_mib']:.0f} "
            f"| {conv['power_error']:.1e} |",
            "",
            f"Peak traced memory is what the conversion allocates on top of the source map (from a second run "
            f"under `tracemalloc`, {conv['traced_seconds']:.1f} s); the process peak RSS includes the 4096x2048 "
            "source map, its solid angles and the synthesis of the sky.",
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed loads per map (default 5)")
    ap.add_argument("--no-convert", action="store_true", help="skip the 4096x2048 -> cubemap 1024 conversion")
    ap.add_argument("--no-write", action="store_true", help=f"print only; do not update {DOC.relative_to(REPO)}")
    args = ap.parse_args(argv)

    info = machine()
    loads = bench_loads(args.repeats) if HDRI_DIR.is_dir() else []
    conv = None if args.no_convert else bench_convert()
    text = render(info, loads, conv, args.repeats)
    print(text)
    if not args.no_write:
        replace_section(BEGIN, END, text, DOC)
        print(f"updated {DOC}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
