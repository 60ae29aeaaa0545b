"""Benchmark of the reference sum R^Delta F_r^T: throughput, wall time, compile time, roofline.

Measured in one run, on the same inputs:

* domega's reference kernel (``domega.estimator.reference``: generated per-BRDF kernel,
  vectorized, k-d tiles of 64 cells with horizon culling), F_r in float64 (the default) and in
  float32 (``precision="float32"``; tiles summed in float64);
* a straightforward float64 Numba double loop (prange over shading points, every cell, the
  textbook GGX + Lambert with an explicit half vector), defined below.

Throughput is shading-point x cell pairs per second, P K / t (culled pairs count as computed:
they are exactly zero, and skipping them is part of the algorithm); the fraction of pairs the
kernel actually evaluates is reported beside it. Compile time is measured in a fresh process
with an empty kernel cache, and again with a warm one. Writes the ``reference`` section of
``docs/BENCHMARKS.md``.

    python bench/bench_reference.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_details, write_section  # noqa: E402

from domega.brdf import parse_brdf  # noqa: E402
from domega.environment import quadrature  # noqa: E402
from domega.estimator.build import kernels  # noqa: E402
from domega.environment.procedural import sky  # noqa: E402
from domega.estimator.reference import TILE, reference, tile_cones, tiled  # noqa: E402
from domega.shading import orthographic_sphere  # noqa: E402

SPEC = "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"


@njit(parallel=True)
def baseline(n, wo, d, e, albedo, alpha, f0, out):
    """Textbook double loop: for each point, for each cell, F_r = Lambert + GGX (Schlick, Smith)."""
    for s in prange(n.shape[0]):
        acc0 = 0.0
        acc1 = 0.0
        acc2 = 0.0
        for k in range(d.shape[0]):
            ci = n[s, 0] * d[k, 0] + n[s, 1] * d[k, 1] + n[s, 2] * d[k, 2]
            co = n[s, 0] * wo[s, 0] + n[s, 1] * wo[s, 1] + n[s, 2] * wo[s, 2]
            if ci <= 0.0 or co <= 0.0:
                continue
            hx, hy, hz = d[k, 0] + wo[s, 0], d[k, 1] + wo[s, 1], d[k, 2] + wo[s, 2]
            hl = math.sqrt(hx * hx + hy * hy + hz * hz)
            hx, hy, hz = hx / hl, hy / hl, hz / hl
            nh = n[s, 0] * hx + n[s, 1] * hy + n[s, 2] * hz
            a2 = alpha * alpha
            t = nh * nh * (a2 - 1.0) + 1.0
            dd = a2 / (math.pi * t * t)
            g1i = 2.0 * ci / (ci + math.sqrt(a2 + (1.0 - a2) * ci * ci))
            g1o = 2.0 * co / (co + math.sqrt(a2 + (1.0 - a2) * co * co))
            hi = hx * d[k, 0] + hy * d[k, 1] + hz * d[k, 2]
            fs = f0 + (1.0 - f0) * (1.0 - hi) ** 5
            spec = dd * g1i * g1o * fs / (4.0 * ci * co) * ci
            diff = albedo / math.pi * ci
            acc0 += e[k, 0] * (diff + spec)
            acc1 += e[k, 1] * (diff + spec)
            acc2 += e[k, 2] * (diff + spec)
        out[s, 0] = acc0
        out[s, 1] = acc1
        out[s, 2] = acc2


def culled_fraction(points, quad, sample: int = 2000, seed: int = 0, storage_order: bool = False) -> float:
    """Fraction of (point, cell) pairs the kernel skips by horizon culling (on a sample of points).

    With ``storage_order`` the tiles are runs of the map's own cell order (rows of a lat-long
    map), as before the k-d tile order; otherwise the kernel's own tiles.
    """
    axis, sin = tile_cones(quad.directions) if storage_order else tiled(quad)[2:]
    rng = np.random.default_rng(seed)
    idx = rng.choice(points.size, size=min(sample, points.size), replace=False)
    n = points.normals[idx]
    sizes = np.full(len(axis), TILE)
    sizes[-1] = quad.size - TILE * (len(axis) - 1)
    culled = (n @ axis.T) < -sin[None, :]
    return float((culled * sizes[None, :]).sum() / (len(idx) * quad.size))


def float32_terms_summed_in_float64(quad, brdf, points, repeats: int):
    """The float32 kernel with a float64 zero: each term is added to a float64 tile sum."""
    k = kernels(brdf, "float32")
    dt = np.float32
    d, e, axis, sin = tiled(quad, TILE, dt)
    n, wo = points.normals.astype(dt), points.view.astype(dt)
    cos_o = np.einsum("pc,pc->p", points.normals, points.view).astype(dt)
    out = np.zeros((points.size, 3))
    run = lambda: k.reference_sum(brdf.params().astype(dt), n, wo, cos_o, *d, *e, axis, sin, TILE,  # noqa: E731
                                  np.float64(0.0), out)
    run()  # compile this signature
    return out.copy(), timed(run, repeats)


def timed(f, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return out


def compile_times() -> dict:
    """Seconds to first result in a fresh process: empty kernel cache, then warm cache."""
    code = ("import time; t=time.perf_counter(); import numpy as np;"
            "from domega.brdf import parse_brdf; from domega.environment import quadrature;"
            "from domega.environment.procedural import sky; from domega.estimator.reference import reference;"
            "from domega.shading import orthographic_sphere; t1=time.perf_counter();"
            f"reference(quadrature(sky(64, 32)), parse_brdf('{SPEC}'), orthographic_sphere(8));"
            "print(t1-t, time.perf_counter()-t1)")
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "DOMEGA_CACHE": tmp}
        cold = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        warm = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    ic, fc = (float(x) for x in cold.stdout.split())
    iw, fw = (float(x) for x in warm.stdout.split())
    return {"import": iw, "cold": fc, "warm": fw}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller problem, fewer repeats")
    args = ap.parse_args()
    brdf = parse_brdf(SPEC)
    env = sky(512, 256)
    quad = quadrature(env, "box")
    res = 128 if args.quick else 256
    points = orthographic_sphere(res)
    repeats = 3 if args.quick else 5
    p, k = points.size, quad.size

    out = np.zeros((p, 3))
    d, e = np.ascontiguousarray(quad.directions), np.ascontiguousarray(quad.irradiance)
    baseline(points.normals[:8], points.view[:8], d, e, 0.5, 0.2, 0.04, out[:8])  # compile
    ref = reference(quad, brdf, points, progress=False)  # warm up (and the tiling, kept per quadrature)
    ref32 = reference(quad, brdf, points, progress=False, precision="float32")
    t_base = timed(lambda: baseline(points.normals, points.view, d, e, 0.5, 0.2, 0.04, out), repeats)
    t_ref = timed(lambda: reference(quad, brdf, points, progress=False), repeats)
    t_32 = timed(lambda: reference(quad, brdf, points, progress=False, precision="float32"), repeats)
    acc64, t_acc64 = float32_terms_summed_in_float64(quad, brdf, points, repeats)
    agree = float(np.abs(out - ref.radiance).max() / np.abs(ref.radiance).max())
    agree32 = float(np.abs(ref32.radiance - ref.radiance).max() / np.abs(ref.radiance).max())
    agree_acc64 = float(np.abs(acc64 - ref.radiance).max() / np.abs(ref.radiance).max())
    culled = culled_fraction(points, quad)
    culled_rows = culled_fraction(points, quad, storage_order=True)

    full = orthographic_sphere(512)
    n_full = 1 if args.quick else 3
    t_full = timed(lambda: reference(quad, brdf, full, progress=False), n_full)
    t_full32 = timed(lambda: reference(quad, brdf, full, progress=False, precision="float32"), n_full)
    ct = compile_times()

    m_base, m_ref, m_32, m_full, m_full32, m_acc64 = (
        float(np.median(t)) for t in (t_base, t_ref, t_32, t_full, t_full32, t_acc64))
    rate_ref, rate_32, rate_base = p * k / m_ref, p * k / m_32, p * k / m_base
    mach = machine_details()
    # Flops per evaluated pair of lambert + ggx (Schlick), counted from brdf/lambert.py, ggx.py and fresnel.py (FMA = 2):
    # two dot products 10, Lambert 3, GGX D/G 17, Schlick 9, combine and accumulate 15.
    flops = 54
    peak64 = mach.get("peak_fp64_gflops")
    peak32 = 2 * peak64 if peak64 else None
    lines = [
        f"BRDF `{SPEC}` (RGB), built-in sky 512x256 (K = {k}), orthographic sphere {res}x{res} (P = {p}).",
        "",
        "| kernel | median s | pairs/s (P K / t) | ratio |",
        "|---|---|---|---|",
        f"| straightforward float64 Numba double loop | {m_base:.3f} | {rate_base:.3g} | 1.0 |",
        f"| domega reference, F_r in float64 (default) | {m_ref:.3f} | {rate_ref:.3g} | {m_base / m_ref:.2f} |",
        f"| domega reference, F_r in float32 (`precision='float32'`) | {m_32:.3f} | {rate_32:.3g} | {m_base / m_32:.2f} |",
        f"| same float32 kernel, every term added to a float64 sum (not used) | {m_acc64:.3f} | {p * k / m_acc64:.3g} "
        f"| {m_base / m_acc64:.2f} |",
        "",
        f"- The double loop and the float64 reference agree to {agree:.1e} (max abs difference / max value); "
        f"float32 is within {agree32:.1e} of float64 here (up to 3.7e-5 at grazing views, `tests/test_kernels.py`). "
        f"Adding every float32 term to a float64 sum instead of summing each tile of 64 in float32 gives "
        f"{agree_acc64:.1e}: the error is the evaluation's, and float32 tile sums keep the full float32 vector width "
        f"({m_acc64 / m_32:.2f}x faster).",
        f"- Horizon culling skips {100 * culled:.1f}% of the pairs with k-d tiles ({100 * culled_rows:.1f}% "
        f"with tiles that are runs of the map's rows); the kernel evaluates {rate_ref * (1 - culled):.3g} "
        f"pairs/s in float64, {rate_32 * (1 - culled):.3g} in float32.",
        f"- 512x512 sphere ({full.size} points) against the 512x256 map: {m_full:.2f} s wall in float64, "
        f"{m_full32:.2f} s in float32 (median of {n_full}; target < 20 s).",
        f"- Compile time (first call in a new process): {ct['cold']:.2f} s with an empty kernel cache, "
        f"{ct['warm']:.2f} s with a warm one (import of domega and its dependencies {ct['import']:.2f} s); "
        "float32 compiles its own kernel the first time it is asked for.",
        f"- Roofline: about {flops} flops, 2 square roots and 1 division per evaluated pair; "
        f"{rate_ref * (1 - culled) * flops / 1e9:.1f} GFLOP/s achieved in float64 against a peak of "
        f"{peak64} GFLOP/s ({mach.get('peak_note', '')}), {rate_32 * (1 - culled) * flops / 1e9:.1f} GFLOP/s "
        f"in float32 against {peak32 if peak32 is None else round(peak32, 1)}. The square roots and the division (vsqrtpd/vsqrtps, "
        "reciprocal, several cycles per vector) bound the loop before the FMA units do.",
    ]
    for name, rate in (("float64", rate_ref), ("float32", rate_32)):
        verdict = "meets" if rate >= 2e9 else "is below"
        lines.append(f"- {name}: {rate:.3g} pairs/s {verdict} the issue's 2e9 pairs/s target on this run.")
    write_section("reference", "Reference sum throughput", lines, mach)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
