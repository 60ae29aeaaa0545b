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

Old against new kernel, side by side in this run: two worker processes (``--worker BITS``), one
with Numba's default CPU features (LLVM prefers 256-bit vectors on AVX-512 CPUs;
``DOMEGA_VECTOR_BITS=256``) and one with domega's (``-prefer-256-bit``, :mod:`domega`), each
timing the point-by-point kernel (``reference_sum_unblocked``, the kernel before blocking) and
the blocked one (``reference_sum``) in both precisions: on the bench's sphere against the 512x256
map, and per pair against ``sky.exr`` box-upsampled to 512x256 .. 8192x4096 (the same lighting
on finer cells; tiles of 8 x 8 cells of the lat-long grid, since the k-d tiling of the big maps
is another item's) on a fixed subset of the sphere's points. Wall and CPU seconds (user + sys of
the process, all threads) and the 1-minute load average are reported for every timing; the
machine is shared. The roofline takes the vector width from /proc/cpuinfo's flags, the clock from
its "cpu MHz", and measures the square-root and division throughput that bound the loop.

    python bench/bench_reference.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import domega  # noqa: E402  before Numba: domega sets Numba's vector width as Numba is imported
from numba import njit, prange  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_details, write_section  # noqa: E402

from domega.brdf import parse_brdf  # noqa: E402
from domega.environment import quadrature  # noqa: E402
from domega.estimator.build import kernels  # noqa: E402
from domega.environment.procedural import sky  # noqa: E402
from domega.estimator.reference import (TILE, reference, stream_block, streamed, streamed_bilinear,  # noqa: E402
                                       tile_cones, tiled)
from domega.shading import orthographic_sphere  # noqa: E402

SPEC = "lambert:albedo=0.5+ggx:alpha=0.2,f0=0.04"
VERSION = domega.__version__
#: flops per evaluated pair of SPEC (see main)
FLOPS = 54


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


# ---- old against new kernel, vector width, map sizes (worker processes) ---------------------------

HDRI = Path(__file__).resolve().parents[2] / "shared" / "data" / "hdri"
SIZES = ((512, 256), (2048, 1024), (4096, 2048), (8192, 4096))
KERNELS = ("reference_sum_unblocked", "reference_sum")  # before blocking, blocked
STREAM = "stream_sum"  # the lat-long map read in place, its own tiles (CONV-STREAM)


def cpu_vector_bits() -> tuple[int, str]:
    """The widest SIMD registers the CPU has, from /proc/cpuinfo's flags, and the flag that says so."""
    flags = set(re.search(r"^flags\s*:(.*)$", Path("/proc/cpuinfo").read_text(), re.M).group(1).split())
    for bits, flag in ((512, "avx512f"), (256, "avx2"), (256, "avx"), (128, "sse2")):
        if flag in flags:
            return bits, flag
    return 64, "none"


def cpu_ghz() -> float:
    mhz = [float(x) for x in re.findall(r"^cpu MHz\s*:\s*([\d.]+)", Path("/proc/cpuinfo").read_text(), re.M)]
    return max(mhz) / 1000.0 if mhz else float("nan")


def register_counts(dispatcher, *args) -> dict:
    """zmm / ymm / xmm operands in the machine code of a kernel compiled for ``args`` (recompiled
    uncached: Numba keeps no assembly for the code it loads from its cache)."""
    import numba

    options = {k: v for k, v in dispatcher.targetoptions.items() if k not in ("nopython", "cache")}
    fresh = numba.njit(**options)(dispatcher.py_func)
    fresh(*args)
    asm = "\n".join(fresh.inspect_asm().values())
    counts = {r: len(re.findall(rf"%{r}\d", asm)) for r in ("zmm", "ymm", "xmm")}
    # square roots and divisions that run on the divider, in vector form (the inner loop's)
    counts.update({op: len(re.findall(rf"\bv{op}p[sd]\s+%zmm|\bv{op}p[sd]\s+%ymm", asm)) for op in ("sqrt", "div")})
    counts.update(inner_loop(asm))
    return counts


def inner_loop(asm: str) -> dict:
    """The pair loop in the machine code, and the tile unrolled whole where there is one.

    Basic blocks are split at labels and after jumps. The pair loop is the block that jumps back to its
    own label with the most vector multiplications and FMAs: its instructions (``inner``, loop control
    included), those on vector registers (``inner_vector``), its vector square roots and divisions, and
    the pairs one pass takes (``lanes``: the indexed vector loads of the three direction arrays, a third
    of them, times a vector's lanes). Where a straight-line block computes more (a tile of ``TILE_CELLS``
    cells, its loop unrolled whole since its trip count is a constant), ``tile_block`` is its instruction
    count: a whole tile of TILE cells for one point, its set-up and its three sums included."""
    lines = [x.strip() for x in asm.splitlines()]
    blocks, cur, label = [], [], None
    for line in lines:
        m = re.match(r"^(\.LBB\d+_\d+):", line)
        if m:
            blocks.append((label, cur))
            cur, label = [], m.group(1)
            continue
        if not line or line.startswith((".", "#")):
            continue
        cur.append(line)
        if re.match(r"^j\w+\s", line):
            blocks.append((label, cur))
            cur, label = [], None
    blocks.append((label, cur))

    def arith(body):
        return sum(1 for x in body if re.search(r"%[zy]mm", x) and x.startswith(("vfm", "vfnm", "vmul")))

    loops = [body for label, body in blocks if label and body and re.match(rf"^j\w+\s+{re.escape(label)}$", body[-1])]
    if not loops:
        return {}
    body = max(loops, key=arith)
    vec = [x for x in body if re.search(r"%[zy]mm", x)]
    wide = "zmm" if any("%zmm" in x for x in vec) else "ymm"
    double = sum("pd" in x.split()[0] for x in vec) >= sum("ps" in x.split()[0] for x in vec)
    per_vector = (512 if wide == "zmm" else 256) // (64 if double else 32)
    loads = sum(1 for x in vec if re.match(r"vmovup[sd]\s+-?\d*\(%r\w+,%r\w+,[48]\),\s*%[zy]mm", x))
    out = {"inner": len(body), "inner_vector": len(vec), "lanes": per_vector * max(1, loads // 3),
           "inner_sqrt": sum(1 for x in vec if x.startswith(("vsqrtpd", "vsqrtps"))),
           "inner_div": sum(1 for x in vec if x.startswith(("vdivpd", "vdivps"))), "width": wide,
           "vector_lanes": per_vector}
    straight = max((b for _, b in blocks), key=arith)
    if arith(straight) > arith(body):
        out["tile_block"] = len(straight)
    return out


@njit(cache=True, fastmath={"reassoc", "contract", "nsz", "arcp", "nnan", "ninf"}, error_model="numpy")
def _divider(a, out):
    """Two square roots and one division per element, the lobes' (bench SPEC) count per pair."""
    s = a[0] * 0.0
    for j in range(a.shape[0]):
        x = a[j]
        s += math.sqrt(x) + math.sqrt(x + 1.0) / (x + 2.0)
    out[0] = s


def divider_ns(dtype, repeats: int = 5) -> float:
    """CPU ns per element of :func:`_divider` on one core (from cache-resident data)."""
    a = np.linspace(0.5, 2.0, 4096).astype(dtype)
    out = np.zeros(1, dtype)
    _divider(a, out)
    best = math.inf
    for _ in range(repeats):
        c = time.process_time()
        for _ in range(500):
            _divider(a, out)
        best = min(best, (time.process_time() - c) / (500 * a.size))
    return best * 1e9


def upsampled(w: int, h: int):
    """``sky.exr`` box-upsampled to w x h (every pixel repeated), as a box quadrature."""
    from domega.environment import EnvironmentMap
    from domega.environment.io import load_environment
    from domega.sphere import LatLong

    base = load_environment(HDRI / "sky.exr", warn=False)
    img = base.image
    f = w // img.shape[1]
    if f > 1:
        img = np.repeat(np.repeat(img, f, axis=0), f, axis=1)
    return quadrature(EnvironmentMap.from_image(LatLong(w, h), img))


def block_tiles(quad, w: int, h: int, dtype):
    """Tiles of 8 x 8 lat-long cells (rows of the map are its storage order) in ``dtype``, and their cones."""
    order = np.arange(w * h).reshape(h // 8, 8, w // 8, 8).transpose(0, 2, 1, 3).ravel()
    d = [np.ascontiguousarray(quad.directions[order, c], dtype=dtype) for c in range(3)]
    e = [np.ascontiguousarray(quad.irradiance[order, c], dtype=dtype) for c in range(3)]
    axes, sins = [], []
    step = TILE * 65536
    for a in range(0, w * h, step):  # the cones a few tiles at a time (bounded memory)
        ax, sn = tile_cones(np.stack([x[a:a + step] for x in d], axis=1).astype(np.float64))
        axes.append(ax)
        sins.append(sn)
    return d, e, np.concatenate(axes), np.concatenate(sins)


def evaluated_fraction(normals, axis, sin, cells=None) -> float:
    """Fraction of (point, cell) pairs in tiles not culled; ``cells``: the tiles' cell counts (64 each if None)."""
    cells = np.ones(len(axis)) if cells is None else np.asarray(cells, dtype=np.float64)
    kept = 0.0
    for a in range(0, len(axis), 65536):
        kept += float((((normals @ axis[a:a + 65536].T) >= -sin[None, a:a + 65536]) * cells[None, a:a + 65536]).sum())
    return kept / (len(normals) * cells.sum())


def timed_cpu(f, repeats: int) -> dict:
    """Median wall and CPU seconds of ``f`` (CPU: the process, all threads) and the load after."""
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        f()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return {"wall": float(np.median(walls)), "cpu": float(np.median(cpus)), "load": os.getloadavg()[0]}


def worker(quick: bool, sphere_only: bool = False) -> dict:
    """Every timing of one vector width (this process's Numba CPU features), as JSON; ``sphere_only``:
    the bench sphere's rows and the machine code's counts, not the map sizes."""
    import numba

    brdf = parse_brdf(SPEC)
    out = {"features_512": "-prefer-256-bit" in (numba.config.CPU_FEATURES or ""), "threads": numba.get_num_threads()}
    res = 64 if quick else 256
    sphere = orthographic_sphere(res)
    quad = quadrature(sky(512, 256), "box")
    repeats = 1 if quick else 2
    rows = []  # the sphere: 2 repeats; the sizes: 3, 1 from 4096x2048 up
    for prec in ("float64", "float32"):
        k, dt = kernels(brdf, prec), np.dtype(prec)
        d, e, axis, sin = tiled(quad, TILE, dt)
        n, wo = sphere.normals.astype(dt), sphere.view.astype(dt)
        cos_o = np.einsum("pc,pc->p", sphere.normals, sphere.view).astype(dt)
        args = (brdf.params().astype(dt), n, wo, cos_o, *d, *e, axis, sin, TILE, dt.type(0))
        res_ = np.zeros((sphere.size, 3))
        grid = streamed(quad, TILE)  # the map read in place (CONV-STREAM)
        sargs = (*args[:4], *grid, TILE, dt.type(0), stream_block(sphere.size, k.STREAM_BLOCK))
        for name in KERNELS + (STREAM,):
            a = sargs if name == STREAM else args
            getattr(k, name)(*a, res_)  # compile (or load) this signature
            r = timed_cpu(lambda: getattr(k, name)(*a, res_), repeats)
            rows.append({"precision": prec, "kernel": name, "pairs": sphere.size * quad.size, **r})
        c = (dt.type(0.6), dt.type(0.0), dt.type(0.8), dt.type(0.0), dt.type(0.6), dt.type(0.8), dt.type(0.64))
        out[f"registers_{prec}"] = {
            "reference_sum_unblocked": register_counts(k._point_sum, args[0], *c, *d, *e, axis, sin, TILE, dt.type(0)),
            "reference_sum": register_counts(k._block_sum, *args[:4], 0, min(16, sphere.size), *args[4:], res_),
            STREAM: register_counts(k._stream_block, *args[:4], 0, min(k.STREAM_BLOCK, sphere.size), *grid, TILE,
                                    dt.type(0), res_)}
    out["sphere"] = rows
    if sphere_only:
        return out
    out["divider_ns"] = {prec: divider_ns(np.dtype(prec)) for prec in ("float64", "float32")}
    subset = sphere.normals[::8 if quick else 256]
    sub_view = sphere.view[::8 if quick else 256]
    sizes = []
    for w, h in SIZES[:2] if quick else SIZES:
        q = upsampled(w, h)
        for prec in ("float64", "float32"):
            k, dt = kernels(brdf, prec), np.dtype(prec)
            d, e, axis, sin = block_tiles(q, w, h, dt)
            n, wo = subset.astype(dt), sub_view.astype(dt)
            cos_o = np.einsum("pc,pc->p", subset, sub_view).astype(dt)
            args = (brdf.params().astype(dt), n, wo, cos_o, *d, *e, axis, sin, TILE, dt.type(0))
            res_ = np.zeros((len(subset), 3))
            kept = evaluated_fraction(subset, axis, sin)
            grid = streamed(q, TILE)
            sargs = (*args[:4], *grid, TILE, dt.type(0), stream_block(len(subset), k.STREAM_BLOCK))
            for name in KERNELS + (STREAM,):
                a = sargs if name == STREAM else args
                getattr(k, name)(*a, res_)
                r = timed_cpu(lambda: getattr(k, name)(*a, res_), 1 if w >= 4096 or quick else 3)
                sizes.append({"size": f"{w}x{h}", "k": w * h, "precision": prec, "kernel": name,
                              "pairs": len(subset) * w * h, "evaluated": kept if name != STREAM else
                              evaluated_fraction(subset, grid[-2], grid[-1], grid[-3][:, 1] * grid[-3][:, 3]), **r})
            d = e = None  # free the tiles before the next precision
        del q
    out["sizes"] = sizes
    return out


def run_worker(bits: int, quick: bool, src: str | None = None, threads: int | None = None,
               sphere_only: bool = False) -> dict:
    """:func:`worker` in a fresh process at ``bits`` (256: Numba's default features; 512: domega's);
    ``src``: the ``src`` folder of another checkout of domega to time (its own kernel cache, under
    this one's); ``threads``: NUMBA_NUM_THREADS."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME")}
    env["DOMEGA_VECTOR_BITS"] = str(bits)
    if src is not None:
        env["PYTHONPATH"] = str(Path(src).resolve())
        cache = Path(os.environ.get("DOMEGA_CACHE", Path.home() / ".cache" / "domega")) / "before"
        env["DOMEGA_CACHE"] = str(cache)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(threads)
    cmd = [sys.executable, __file__, "--worker"] + (["--quick"] if quick else []) + (
        ["--sphere-only"] if sphere_only else [])
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def before_after(quick: bool, src: str, rounds: int = 2) -> list[str]:
    """Another checkout's kernels (``src``, e.g. main's) against this one's, one Numba thread each, on the
    bench sphere, in alternating worker processes (``rounds`` each, the best CPU time kept); with the
    pair loop's instruction counts from the machine code (:func:`inner_loop`)."""
    import domega as here

    runs = {"before": [], "after": []}
    for _ in range(rounds):
        runs["before"].append(run_worker(512, quick, src=src, threads=1, sphere_only=True))
        runs["after"].append(run_worker(512, quick, src=str(Path(here.__file__).parents[1]), threads=1,
                                        sphere_only=True))
    out = [f"Before (`{src}`) against after (this checkout), one Numba thread (NUMBA_NUM_THREADS=1), {len(runs['after'])} "
           "alternating worker processes each, best CPU time: CPU-seconds per pair count every pair of the bench "
           "sphere against the 512x256 map (culled ones included). Instructions: the pair loop in the machine code "
           "(one basic block, loop control included), per pass of `lanes` pairs.", "",
           "| F_r in | kernel | before pairs/CPU-s | after pairs/CPU-s | after / before | before instr. / vector "
           "| after instr. / vector | after, the tile unrolled, per vector | after sqrt, div / vector | load |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs["after"][0]["sphere"]:
        prec, name = r["precision"], r["kernel"]
        if name == "reference_sum_unblocked":
            continue
        rate = {t: max(x["pairs"] / x["cpu"] for run in runs[t] for x in run["sphere"]
                       if x["precision"] == prec and x["kernel"] == name) for t in runs}
        load = max(x["load"] for t in runs for run in runs[t] for x in run["sphere"])
        ins = {t: runs[t][0][f"registers_{prec}"][name] for t in runs}
        per = {t: ins[t].get("inner", 0) * (8 if prec == "float64" else 16) / max(1, ins[t].get("lanes", 1))
               for t in runs}
        whole = {t: (f"{ins[t]['tile_block'] * (8 if prec == 'float64' else 16) / TILE:.0f}" if "tile_block" in ins[t]
                     else "-") for t in runs}
        label = {"reference_sum": "blocked (k-d tile copies)", STREAM: "streamed (the map in place)"}[name]
        out.append(f"| {prec} | {label} | {rate['before']:.3g} | {rate['after']:.3g} | "
                   f"{rate['after'] / rate['before']:.2f} | {per['before']:.1f} | {per['after']:.1f} | "
                   f"{whole['after']} | {ins['after'].get('inner_sqrt', '?')}, "
                   f"{ins['after'].get('inner_div', '?')} | {load:.2f} |")
    out.append("")
    out.append("What the after kernel does differently (CONV-GGXPAIR, templates/reference.py): GGX's point factor "
               "k(co) = 2 alpha^2 G1(co) / (4 pi co) and the per-channel weights k ks, a = k ks F0 and k ks - a are "
               "the same for all of a point's pairs, so the pair loop pays s = ci q^2 / (u^2 (ci + sqrt(...))), "
               "(1 - h.w_i)^5 and one FMA and one product per channel; of the pair's two float64 roots G1's is "
               "the hardware vsqrtpd (`lobes.sqrt_divider`) and h.w_i's Newton's (`lobes.sqrt_nr`), which "
               "balances the divider (one vsqrtpd and one vdivpd per vector) against the FMA ports; the loop over "
               "a tile has a compile-time trip count (no remainder loops); and two consecutive tiles that a point "
               "sees both of are one loop of 128 cells, so the per-tile-and-point set-up and the three horizontal "
               "sums are paid once per 128 cells.")
    out.append("")
    out.append("(instr. / vector: the pair loop's instructions per 8 pairs in float64, per 16 in float32, the "
               "vector width's lanes; the tile unrolled: a whole tile of 64 cells for one point, its set-up and its "
               "three sums included, per vector, where LLVM unrolls the constant trip count `TILE_CELLS`.)")
    return out



def old_against_new(quick: bool, flops: int, mach: dict) -> list[str]:
    """The worker processes' timings as the tables of the section (see the module docstring)."""
    bits, flag = cpu_vector_bits()
    ghz = cpu_ghz()
    cores = len(os.sched_getaffinity(0))
    runs = {256: run_worker(256, quick)}
    if bits >= 512:
        runs[512] = run_worker(512, quick)
    new_bits = max(runs)
    lanes64 = bits // 64
    peak_core = 2 * lanes64 * 2 * ghz  # GFLOP/s: 2 FMA pipes x lanes x 2 flops x GHz
    out = ["Old against new kernel (issue 13, item 5).", "",
           f"CPU: `{flag}` in /proc/cpuinfo's flags, so {bits}-bit vectors ({lanes64} doubles, {2 * lanes64} floats); "
           f"{ghz:.2f} GHz (\"cpu MHz\"); {cores} usable cores. Peak {peak_core:.1f} GFLOP/s float64 per core "
           f"(2 FMA pipes x {lanes64} lanes x 2 flops x {ghz:.2f} GHz; the pipe count is not in /proc/cpuinfo: "
           f"2 assumed), {2 * peak_core:.1f} float32. Numba's threads: {runs[new_bits]['threads']}.", "",
           "Bench sphere (P = 51468 unless --quick) against the built-in sky 512x256 (k-d tiles). "
           "Old = point by point at Numba's default width; new = blocked at domega's.", "",
           "| F_r in | vector bits | kernel | wall s | CPU s | pairs/wall-s | pairs/CPU-s | load | zmm / ymm operands |",
           "|---|---|---|---|---|---|---|---|---|"]
    rate = {}
    for b, run in sorted(runs.items()):
        for r in run["sphere"]:
            regs = run[f"registers_{r['precision']}"][r["kernel"]]
            label = {"reference_sum": "blocked (`reference_sum`, k-d tile copies)",
                     STREAM: "streamed (`stream_sum`, the map in place)"}.get(r["kernel"], "point by point (old)")
            rate[(b, r["precision"], r["kernel"])] = r
            out.append(f"| {r['precision']} | {b} | {label} | {r['wall']:.2f} | {r['cpu']:.2f} | "
                       f"{r['pairs'] / r['wall']:.3g} | {r['pairs'] / r['cpu']:.3g} | {r['load']:.2f} | "
                       f"{regs['zmm']} / {regs['ymm']} |")
    out.append("")
    for prec, floor in (("float64", 2e9), ("float32", 4e9)):
        old = rate[(256, prec, "reference_sum_unblocked")]
        new = rate[(new_bits, prec, "reference_sum")]
        per_cpu = new["pairs"] / new["cpu"]
        idle = per_cpu * cores
        verdict = "meets" if idle >= floor else "is below"
        dn = runs[new_bits]["divider_ns"][prec]
        line = (f"- {prec}: new {new['pairs'] / new['wall']:.3g} pairs/wall-s at load {new['load']:.2f}, "
                f"{per_cpu:.3g} pairs/CPU-s ({per_cpu / (old['pairs'] / old['cpu']):.2f}x the old kernel's "
                f"{old['pairs'] / old['cpu']:.3g}); on {cores} idle cores that is {idle:.3g} pairs/s, which "
                f"{verdict} the issue's floor of {floor:.0e}; {per_cpu * 0.53 * flops / 1e9:.1f} GFLOP/s per core "
                f"(47% of the pairs culled) against the FMA peak of {peak_core * (2 if prec == 'float32' else 1):.1f}.")
        regs = runs[new_bits][f"registers_{prec}"]["reference_sum"]
        lanes = regs.get("lanes") or (lanes64 if prec == "float64" else 2 * lanes64)
        per8 = regs.get("inner", 0) * (8 if prec == "float64" else 16) / lanes
        if prec == "float64":
            line += (f" Two square roots and a division per element (the lobes' count per pair) on the hardware "
                     f"divider take {dn:.2f} ns on one core (`_divider`, cache-resident, {new_bits}-bit), which would "
                     f"cap the kernel at {1 / dn:.3g}e9 evaluated pairs per core-second; it evaluates "
                     f"{per_cpu * 0.53:.3g} per CPU-second ({100 * per_cpu * 0.53 * dn / 1e9:.0f}% of that cap). "
                     f"Of the pair's two roots one is the hardware root (`lobes.sqrt_divider`, G1's) and one "
                     f"Newton's steps on the FMA units (`lobes.sqrt_nr`, h.w_i's, build.py's `vector_sqrt`), so "
                     f"that the divider (one vsqrtpd and one vdivpd per vector) and the FMA ports are about equally "
                     f"loaded (CONV-GGXPAIR): the pair loop has {regs.get('inner', '?')} instructions per "
                     f"{lanes} pairs ({per8:.0f} per 8), {regs.get('inner_sqrt', '?')} vector square root(s) and "
                     f"{regs.get('inner_div', '?')} vector division(s).")
        else:
            line += (f" In float32 LLVM replaces the division by a reciprocal estimate (vrcp14ps) and "
                     f"a Newton step and the roots stay on vsqrtps (Newton steps measured slower there); "
                     f"`_divider` takes {dn:.2f} ns per element; the pair loop has {regs.get('inner', '?')} "
                     f"instructions per {lanes} pairs ({per8:.0f} per 16), {regs.get('inner_sqrt', '?')} vector "
                     f"square roots and {regs.get('inner_div', '?')} vector divisions.")
        out.append(line)
        st = rate.get((new_bits, prec, STREAM))
        if st is not None:
            out.append(f"- {prec}, streamed (a lat-long map under the box reading, read in place: grid tiles staged "
                       f"per block of points, CONV-STREAM): {st['pairs'] / st['cpu']:.3g} pairs/CPU-s, "
                       f"{(st['pairs'] / st['cpu']) / per_cpu:.3f}x the blocked kernel over the k-d tile copies "
                       f"({st['pairs'] / st['wall']:.3g} pairs/wall-s at load {st['load']:.2f}).")
    out += ["", "Per-pair cost against map size: `sky.exr` box-upsampled, tiles of 8 x 8 cells, a fixed subset of "
            "the sphere's points (every 256th; every 8th with --quick). ns per pair = CPU-s / pairs (all threads); the evaluated fraction "
            "is the same for both kernels.", "",
            "| map | K | F_r in | evaluated | old ns/pair (CPU) | old wall s | new ns/pair (CPU) | new wall s | "
            "new / old | old vs 512x256 | new vs 512x256 | streamed ns/pair (CPU) | streamed evaluated | "
            "streamed / new | load |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    old_rows = {(r["size"], r["precision"]): r for r in runs[256]["sizes"] if r["kernel"] == "reference_sum_unblocked"}
    new_rows = {(r["size"], r["precision"]): r for r in runs[new_bits]["sizes"] if r["kernel"] == "reference_sum"}
    st_rows = {(r["size"], r["precision"]): r for r in runs[new_bits]["sizes"] if r["kernel"] == STREAM}
    base = {}
    for key, o in old_rows.items():
        n, st = new_rows[key], st_rows[key]
        ons, nns, sns = (1e9 * x["cpu"] / x["pairs"] for x in (o, n, st))
        base.setdefault(key[1], (ons, nns))
        out.append(f"| {key[0]} | {o['k']} | {key[1]} | {100 * n['evaluated']:.1f}% | {ons:.3f} | {o['wall']:.2f} | "
                   f"{nns:.3f} | {n['wall']:.2f} | {nns / ons:.2f} | {ons / base[key[1]][0]:.2f} | "
                   f"{nns / base[key[1]][1]:.2f} | {sns:.3f} | {100 * st['evaluated']:.1f}% | {sns / nns:.2f} | "
                   f"{max(o['load'], n['load'], st['load']):.2f} |")
    out.append("")
    largest = max(new_rows, key=lambda key: new_rows[key]["k"])[0]
    for prec in ("float64", "float32"):
        part = [f"{ {'reference_sum': 'blocked', STREAM: 'streamed'}.get(r['kernel'], 'point by point')} at {b} bits "
                f"{1e9 * r['cpu'] / r['pairs']:.3f}" for b, run in sorted(runs.items()) for r in run["sizes"]
                if r["size"] == largest and r["precision"] == prec]
        out.append(f"- Each change alone, {prec} at {largest} (CPU ns per pair): " + ", ".join(part) + ".")
    return out


# ---- the streamed reading against the k-d tile copies (--stream) ----------------------------------

STREAM_SIZES = ((512, 256), (2048, 1024), (4096, 2048), (8192, 4096))


def upsampled_map(w: int, h: int):
    """``sky.exr`` box-upsampled to w x h as a map with float32 pixels (as a file loads), read-only."""
    from domega.environment import EnvironmentMap
    from domega.environment.io import load_environment
    from domega.sphere import LatLong

    base = load_environment(HDRI / "sky.exr", warn=False)
    img = np.asarray(base.image, dtype=np.float32)
    f = w // img.shape[1]
    r = np.ascontiguousarray(np.repeat(np.repeat(img, f, axis=0), f, axis=1).reshape(-1, 3))
    r.setflags(write=False)
    return EnvironmentMap(LatLong(w, h), r)


def bilinear_rows(brdf, prec: str, sphere, repeats: int, box_cpu_per_pair: float) -> list[str]:
    """Rows of the ``reference-stream`` table for the bilinear reading of the built-in sky 512x256
    (2x2): the streamed ``stream_sum_bilinear`` against the blocked kernel over the k-d tile copies
    of the materialised reading, on every 4th point of the sphere, timed alternately."""
    quad = quadrature(sky(512, 256), "bilinear")
    k, dt = kernels(brdf, prec), np.dtype(prec)
    grid = streamed_bilinear(quad, TILE)
    d, e, axis, sin = tiled(quad.as_arrays(), TILE, dt)
    normals, view = sphere.normals[::4], sphere.view[::4]
    n, wo = normals.astype(dt), view.astype(dt)
    cos_o = np.einsum("pc,pc->p", normals, view).astype(dt)
    p = brdf.params().astype(dt)
    out_kd, out_st = np.zeros((len(n), 3)), np.zeros((len(n), 3))
    block = stream_block(len(n), k.STREAM_BLOCK)
    runs = {"kd": lambda: k.reference_sum(p, n, wo, cos_o, *d, *e, axis, sin, TILE, dt.type(0), out_kd),
            "stream": lambda: k.stream_sum_bilinear(p, n, wo, cos_o, *grid, TILE, dt.type(0), block, out_st)}
    for f in runs.values():
        f()  # compiled or loaded
    t = {name: [] for name in runs}
    for _ in range(repeats):
        for name, f in runs.items():
            t[name].append(timed_cpu(f, 1))
    med = {name: {key: float(np.median([x[key] for x in v])) for key in ("wall", "cpu", "load")}
           for name, v in t.items()}
    pairs = len(n) * quad.size
    ev = {"kd": evaluated_fraction(normals, axis, sin),
          "stream": evaluated_fraction(normals, grid[-2], grid[-1], grid[-3][:, 1] * grid[-3][:, 3])}
    agree = float(np.abs(out_st - out_kd).max() / np.abs(out_kd).max())
    lines = []
    for name, label, tiles in (("kd", "bilinear 2x2: blocked `reference_sum`, k-d tile copies of the arrays",
                                "k-d, 64 sub-cells"),
                               ("stream", f"bilinear 2x2: streamed `stream_sum_bilinear`, the map in place "
                                f"(blocks of {block})", "grid rectangles of sub-cells, <= 64")):
        m = med[name]
        lines.append(f"| {prec} | {label} | {tiles} | {100 * ev[name]:.1f}% | {m['wall']:.3f} | {m['cpu']:.3f} | "
                     f"{pairs / m['wall']:.3g} | {pairs / m['cpu']:.3g} | "
                     f"{m['cpu'] / med['kd']['cpu']:.3f} (bilinear stream / box stream, per pair: "
                     f"{m['cpu'] / pairs / box_cpu_per_pair:.3f}) | {m['load']:.2f} |" if name == "stream" else
                     f"| {prec} | {label} | {tiles} | {100 * ev[name]:.1f}% | {m['wall']:.3f} | {m['cpu']:.3f} | "
                     f"{pairs / m['wall']:.3g} | {pairs / m['cpu']:.3g} | 1.000 | {m['load']:.2f} |")
    lines.append(f"| {prec} | (bilinear streamed against k-d: max abs difference / max value {agree:.1e}) "
                 "| | | | | | | | |")
    return lines


def stream_section(quick: bool) -> None:
    """The ``reference-stream`` section: the streamed kernel (a lat-long map under the box reading,
    read in place) against the blocked kernel over the k-d tile copies of the same quadrature, on the
    bench's sphere against the built-in sky 512x256, in one process, alternating; then the streamed
    kernel's per-pair cost against map size (``sky.exr`` box-upsampled, float32 pixels)."""
    import numba

    mach = machine_details()
    load0 = os.getloadavg()[0]
    brdf = parse_brdf(SPEC)
    sphere = orthographic_sphere(64 if quick else 256)
    quad = quadrature(sky(512, 256), "box")
    repeats = 2 if quick else 3
    lines = [f"BRDF `{SPEC}`, built-in sky 512x256 (K = {quad.size}), orthographic sphere (P = {sphere.size}); "
             f"{numba.get_num_threads()} Numba threads. Both kernels in this process, timed alternately "
             f"({repeats} runs each, medians); CPU seconds are user + sys of the process, all threads.", "",
             "| F_r in | kernel | tiles | evaluated pairs | wall s | CPU s | pairs/wall-s | pairs/CPU-s | streamed / k-d (CPU) | load |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for prec in ("float64", "float32"):
        k, dt = kernels(brdf, prec), np.dtype(prec)
        d, e, axis, sin = tiled(quad.as_arrays(), TILE, dt)
        grid = streamed(quad, TILE)
        n, wo = sphere.normals.astype(dt), sphere.view.astype(dt)
        cos_o = np.einsum("pc,pc->p", sphere.normals, sphere.view).astype(dt)
        p = brdf.params().astype(dt)
        out_kd, out_st = np.zeros((sphere.size, 3)), np.zeros((sphere.size, 3))
        block = stream_block(sphere.size, k.STREAM_BLOCK)
        runs = {"kd": lambda: k.reference_sum(p, n, wo, cos_o, *d, *e, axis, sin, TILE, dt.type(0), out_kd),
                "stream": lambda: k.stream_sum(p, n, wo, cos_o, *grid, TILE, dt.type(0), block, out_st)}
        for f in runs.values():
            f()  # compiled or loaded
        t = {name: [] for name in runs}
        for _ in range(repeats):
            for name, f in runs.items():
                t[name].append(timed_cpu(f, 1))
        med = {name: {key: float(np.median([x[key] for x in v])) for key in ("wall", "cpu", "load")}
               for name, v in t.items()}
        pairs = sphere.size * quad.size
        ev = {"kd": evaluated_fraction(sphere.normals, axis, sin),
              "stream": evaluated_fraction(sphere.normals, grid[-2], grid[-1], grid[-3][:, 1] * grid[-3][:, 3])}
        ratio = med["stream"]["cpu"] / med["kd"]["cpu"]
        agree = float(np.abs(out_st - out_kd).max() / np.abs(out_kd).max())
        for name, label, tiles in (("kd", "blocked `reference_sum`, k-d tile copies", "k-d, 64 cells"),
                                   ("stream", f"streamed `stream_sum`, the map in place (blocks of {block})",
                                    "grid rectangles, <= 64 cells")):
            m = med[name]
            lines.append(f"| {prec} | {label} | {tiles} | {100 * ev[name]:.1f}% | {m['wall']:.3f} | {m['cpu']:.3f} | "
                         f"{pairs / m['wall']:.3g} | {pairs / m['cpu']:.3g} | {ratio if name == 'stream' else 1.0:.3f} | "
                         f"{m['load']:.2f} |")
        lines.append(f"| {prec} | (streamed against k-d: max abs difference / max value {agree:.1e}) | | | | | | | | |")
        lines += bilinear_rows(brdf, prec, sphere, repeats, med["stream"]["cpu"] / pairs)
    lines += ["", "Bilinear rows: the bilinear reading (2x2 sub-cells per node patch, M = 4 W (H - 1) = "
              f"{quadrature(sky(512, 256), 'bilinear').size} points) of the same map, on every 4th point of the "
              "sphere (about the box rows' pair count); `bilinear stream / box stream` is CPU seconds per pair "
              "against the streamed box row above; the k-d row sums the materialised reading's tile copies "
              "(the path before the bilinear reading was streamed; its set-up, the arrays and the k-d tiling, "
              "is not timed here: see the full-size section)."]
    lines += ["", "Streamed per-pair cost against map size: `sky.exr` box-upsampled with float32 pixels, a fixed "
              "subset of the sphere's points (every 256th; every 8th with --quick), one run each.", "",
              "| map | K | F_r in | evaluated | CPU ns/pair | wall s | vs 512x256 | peak RSS of the process so far (GB) | load |",
              "|---|---|---|---|---|---|---|---|---|"]
    import resource

    subset = sphere.normals[::8 if quick else 256]
    sub_view = sphere.view[::8 if quick else 256]
    base = {}
    for w, h in STREAM_SIZES[:2] if quick else STREAM_SIZES:
        env = upsampled_map(w, h)
        q = quadrature(env, "box")
        grid = streamed(q, TILE)
        for prec in ("float64", "float32"):
            k, dt = kernels(brdf, prec), np.dtype(prec)
            n, wo = subset.astype(dt), sub_view.astype(dt)
            cos_o = np.einsum("pc,pc->p", subset, sub_view).astype(dt)
            res_ = np.zeros((len(subset), 3))
            args = (brdf.params().astype(dt), n, wo, cos_o, *grid, TILE, dt.type(0),
                    stream_block(len(subset), k.STREAM_BLOCK), res_)
            k.stream_sum(*args)
            r = timed_cpu(lambda: k.stream_sum(*args), 1)
            ns = 1e9 * r["cpu"] / (len(subset) * w * h)
            base.setdefault(prec, ns)
            ev = evaluated_fraction(subset, grid[-2], grid[-1], grid[-3][:, 1] * grid[-3][:, 3])
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9
            lines.append(f"| {w}x{h} | {w * h} | {prec} | {100 * ev:.1f}% | {ns:.3f} | {r['wall']:.2f} | "
                         f"{ns / base[prec]:.2f} | {rss:.2f} | {r['load']:.2f} |")
        env = q = grid = None  # the map freed before the next size
    lines += ["", f"- Load average {load0:.2f} at the start of this section, {os.getloadavg()[0]:.2f} at its end. "
              "Regenerate: `python bench/bench_reference.py --stream` (`--quick` for a small run)."]
    write_section("reference-stream", "Reference kernel: the streamed lat-long reading (`bench/bench_reference.py "
                  "--stream`)", lines, mach)
    print("\n".join(lines))


def cube_section(quick: bool) -> None:
    """The ``reference-cube-tiles`` section: a cube map's reference tiling by face rectangles
    (``face_tile_order`` and exact cones, O(K)) against the k-d split it had before (the same
    quadrature without its layout), CPU time and cone widths, and the reference sum over each on a
    subset of the bench's sphere (the built-in sky resampled onto the cube)."""
    from domega.environment import EnvironmentMap, Quadrature
    from domega.estimator.reference import _build_tiling
    from domega.sphere import Cubemap

    mach = machine_details()
    load0 = os.getloadavg()[0]
    brdf = parse_brdf(SPEC)
    sphere = orthographic_sphere(32 if quick else 48)
    base = sky(512, 256)
    lines = [f"A cube map's box reading tiled by face rectangles of 8 x 8 texels (`face_tile_order`, cones exact "
             "from the directions, O(K)) against the k-d split (`kd-widest-or-storage`, the rule before: the same "
             "quadrature without its layout). Radiance: the built-in sky 512x256 looked up at each texel centre. "
             "Tiling: one build each, alternately, in this process (CPU = user + sys, all threads); the reference "
             f"sum: BRDF `{SPEC}`, float64, on the orthographic sphere ({sphere.size} points), the same kernel over "
             "either tiling.", "",
             "| cube | K | tiling | build CPU-s | build wall s | face / k-d (CPU) | mean cone half-angle (deg) "
             "| evaluated pairs | sum CPU-s | max rel. difference | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for n in ((64, 256) if quick else (256, 512, 1024)):
        part = Cubemap(n)
        env = EnvironmentMap(part, np.ascontiguousarray(base.radiance[base.partition.locate(part.directions)],
                                                        dtype=np.float32))
        q = quadrature(env, "box")
        flat = Quadrature(q.directions, q.irradiance, "box", q.source)
        _build_tiling(quadrature(EnvironmentMap(Cubemap(8), np.ones((384, 3), dtype=np.float32)), "box"), TILE)
        res, built = {}, {}
        for name, qq in (("face rectangles", q), ("k-d split", flat)):
            out = {}
            res[name] = timed_cpu(lambda: out.setdefault("a", _build_tiling(qq, TILE)), 1)
            built[name] = out["a"]
        outs = {}
        for name, qq in (("face rectangles", q), ("k-d split", flat)):
            reference(qq, brdf, orthographic_sphere(4))  # tiling kept per quadrature; kernel warm
            r = {}
            res[name]["sum"] = timed_cpu(lambda: r.setdefault("e", reference(qq, brdf, sphere)), 1)["cpu"]
            outs[name] = r["e"].radiance
        diff = float(np.abs(outs["face rectangles"] - outs["k-d split"]).max() / np.abs(outs["k-d split"]).max())
        for name in res:
            a, m = built[name], res[name]
            spread = float(np.degrees(np.arcsin(np.minimum(a["sin"], 1.0))).mean())
            ev = evaluated_fraction(sphere.normals, a["axis"], a["sin"])
            lines.append(f"| {n}x{n}x6 | {part.size} | {name} | {m['cpu']:.3f} | {m['wall']:.3f} | "
                         f"{m['cpu'] / res['k-d split']['cpu']:.3f} | {spread:.3f} | {100 * ev:.1f}% | {m['sum']:.2f} | "
                         f"{diff if name == 'face rectangles' else 0.0:.1e} | {m['load']:.2f} |")
        env = q = flat = built = None
    lines += ["", f"- Load average {load0:.2f} at the start of this section, {os.getloadavg()[0]:.2f} at its end. "
              "Regenerate: `python bench/bench_reference.py --cube-tiles` (`--quick` for a small run)."]
    write_section("reference-cube-tiles", "Reference kernel: cube maps tiled by face rectangles "
                  "(`bench/bench_reference.py --cube-tiles`)", lines, mach)
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller problem, fewer repeats")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)  # one vector width, JSON out
    ap.add_argument("--kernel", action="store_true", help="only the old-against-new section (the worker processes)")
    ap.add_argument("--stream", action="store_true", help="only the streamed-against-k-d section (one process)")
    ap.add_argument("--cube-tiles", action="store_true", help="only the cube maps' tiling section (one process)")
    ap.add_argument("--sphere-only", action="store_true", help=argparse.SUPPRESS)  # worker: no map sizes
    ap.add_argument("--before", metavar="SRC",
                    help="with --kernel: also time the kernels of another checkout's src folder (e.g. main's) "
                         "against this one's, one thread each")
    args = ap.parse_args()
    if args.cube_tiles:
        cube_section(args.quick)
        return
    if args.stream:
        stream_section(args.quick)
        return
    if args.worker:
        print(json.dumps(worker(args.quick, args.sphere_only)))
        return
    if args.kernel:
        kernel_section(args.quick, args.before)
        return
    load0 = os.getloadavg()[0]
    c0 = time.process_time()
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
    flops = FLOPS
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
    lines.append(f"- Whole run: {time.process_time() - c0:.0f} CPU-s in this process; "
                 f"load average {load0:.2f} at start, {os.getloadavg()[0]:.2f} at the end.")
    write_section("reference", "Reference sum throughput", lines, mach)
    print("\n".join(lines))
    kernel_section(args.quick)


def kernel_section(quick: bool, before: str | None = None) -> None:
    """The ``reference-kernel`` section: old against new kernel, vector width, map sizes, roofline; with
    ``before`` (another checkout's src folder) a before-against-after table, one thread each."""
    mach = machine_details()
    load0 = os.getloadavg()[0]
    lines = (before_after(quick, before, rounds=1 if quick else 2) + [""]) if before else []
    lines += old_against_new(quick, FLOPS, mach)
    lines.append(f"- Load average {load0:.2f} at the start of this section, {os.getloadavg()[0]:.2f} at its end. "
                 f"Regenerate: `python bench/bench_reference.py --kernel` (or the whole bench without it).")
    write_section("reference-kernel", "Reference kernel: vector width, blocking over points, map size "
                  "(`bench/bench_reference.py`)", lines, mach)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
