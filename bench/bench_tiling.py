"""The set-up of the maps that are not lat-long maps under the box reading: the reference's tiling and
the cut's block tree, built by the grid tilings (``environment.tiling``) against the k-d split of a
baseline tree, and what they give the reference and the cut (time, node visits, error).

Layouts: cube maps with ragged faces (n not a multiple of 8) and whole ones, HEALPix (NESTED), and a
lat-long map's sub-cells (the box reading with 2 x 2 subdivisions, the bilinear reading 2 x 2), each
the shared ``sky.exr`` (512 x 256) resampled or read. Every case runs in a child process per source
tree (this checkout's ``src`` and ``--baseline``), one thread (``NUMBA_NUM_THREADS=1``), kernels
compiled beforehand on a small map; CPU seconds (user + sys) are the figures to compare. Per case:
the tiling's build (``_build_tiling``), the block tree's (``quadrature_tree(quad, block=64)``, the set-up
cache off), the reference (float64, GGX alpha 0.2, orthographic sphere ``--res``), the cut (default
tol) with its node visits per point, and the cut's error against the reference; the mean cone
half-angle of the tiles says how compact they are.

    python bench/bench_tiling.py --baseline /tmp/before/src [--res 32] [--cases cube100,hpx256]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKY = Path("/work/shared/data/hdri/sky.exr")
if not SKY.exists():
    SKY = ROOT / "shared" / "data" / "hdri" / "sky.exr"
CASES = ("cube100", "cube300", "cube256", "hpx128", "hpx256", "box2", "bilinear2")


def child(case: str, res: int) -> None:
    import numpy as np

    from domega.brdf import parse_brdf
    from domega.environment import quadrature
    from domega.environment.io import load_environment
    from domega.environment.resample import resample
    from domega.estimator import reference as ref
    from domega.estimator.cut import cut
    from domega.selection import tree as tree_module
    from domega.shading import orthographic_sphere
    from domega.sphere import Cubemap, HEALPix

    env = load_environment(str(SKY), warn=False)
    if case.startswith("cube"):
        quad = quadrature(resample(env, Cubemap(int(case[4:]))), "box")
    elif case.startswith("hpx"):
        quad = quadrature(resample(env, HEALPix(int(case[3:]))), "box")
    elif case == "box2":
        quad = quadrature(env, "box", 2)
    else:
        quad = quadrature(env, "bilinear", 2)
    brdf = parse_brdf("ggx:alpha=0.2")
    small = orthographic_sphere(4)
    # warm-up: every kernel compiled or loaded, and the quadrature's arrays formed (timed apart)
    t0 = time.process_time()
    quad.directions, quad.irradiance  # noqa: B018 (formed, timed apart)
    arrays = time.process_time() - t0
    ref.reference(quad, brdf, small)
    cut(quad, brdf, small)
    ref._tilings.clear()
    tree_module._trees.clear()
    tree_module._by_digest.clear()

    def cpu(f):
        c0, w0 = time.process_time(), time.perf_counter()
        out = f()
        return out, time.process_time() - c0, time.perf_counter() - w0

    tiling, tiling_cpu, _ = cpu(lambda: ref._build_tiling(quad, ref.TILE))
    os.environ["DOMEGA_CACHE"] = "/nonexistent-domega-cache"  # unwritable: no reuse
    tree, tree_cpu, _ = cpu(lambda: tree_module._build_tree(quad, "median", 64))
    spread = float(np.degrees(np.arcsin(np.minimum(tiling["sin"], 1.0))).mean())
    leaf_spread = float(np.degrees(tree.beta[tree.left < 0]).mean())
    points = orthographic_sphere(res)
    r, ref_cpu, _ = cpu(lambda: ref.reference(quad, brdf, points))
    c, cut_cpu, _ = cpu(lambda: cut(tree, brdf, points))
    err = float(np.linalg.norm(c.radiance - r.radiance) / np.linalg.norm(r.radiance))
    print(json.dumps({"case": case, "cells": quad.size, "arrays_cpu": arrays, "tiling_cpu": tiling_cpu,
                      "tree_cpu": tree_cpu, "tile_deg": spread, "leaf_deg": leaf_spread,
                      "wide_tiles": int((tiling["sin"] > 1).sum()), "ref_cpu": ref_cpu, "cut_cpu": cut_cpu,
                      "visits": float((c.evaluated - c.leaves).mean()), "evaluated": float(c.evaluated.mean()),
                      "cut_err": err, "digest": float(np.abs(r.radiance).sum())}))


def run(src: str, case: str, res: int) -> dict:
    env = {**os.environ, "PYTHONPATH": src, "NUMBA_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, __file__, "--child", case, "--res", str(res)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default=None, help="another source tree (e.g. `git archive main` of src)")
    ap.add_argument("--res", type=int, default=32, help="orthographic sphere resolution (default 32)")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child, a.res)
        return
    trees = [("after", str(ROOT / "src"))] + ([("before", a.baseline)] if a.baseline else [])
    print(f"load {os.getloadavg()[0]:.2f}; NUMBA_NUM_THREADS=1; sphere {a.res}x{a.res}, GGX alpha 0.2; CPU-s")
    print("| case | K | tree | tiling CPU-s | block tree CPU-s | tile cone (deg, mean) | wide tiles | leaf cone (deg) "
          "| reference CPU-s | cut CPU-s | cut visits / point | cut error | 1-min load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for case in a.cases.split(","):
        for name, src in trees:
            r = run(src, case, a.res)
            print(f"| {case} | {r['cells']} | {name} | {r['tiling_cpu']:.4f} | {r['tree_cpu']:.4f} | {r['tile_deg']:.3f} "
                  f"| {r['wide_tiles']} | {r['leaf_deg']:.3f} | {r['ref_cpu']:.3f} | {r['cut_cpu']:.3f} | {r['visits']:.0f} "
                  f"| {r['cut_err']:.2e} | {os.getloadavg()[0]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
