"""The cut's grid tree against the block tree it replaces on lat-long maps: per-point cost across map sizes.

One thread, CPU time (user + sys, best of 3), sky box-upsampled (``/tmp/maps/sky_WxH.exr``, made by
``bench/bench_scale.py``'s ``make_map``; 512x256 is the shared map), GGX alpha 0.1, a 32x32 orthographic
sphere, the default ``--tol``. Per size and tree: us per shading point, node visits and bucket points per
point, and an estimate of ns per node visit: (time - bucket points x c_p) / visits, with c_p the cost per
evaluation of a ``tol = 0`` cut on a few points (every node and every cell; an upper bound on a bucket
point's cost, so the visit estimate is a lower bound, rough where bucket points dominate, at 512x256).

Run it twice to compare code: ``PYTHONPATH=/tmp/before/src python bench/bench_grid_tree.py 512,2048,8192 cut``
(the code before: the cut's own tree, the block tree) and ``python bench/bench_grid_tree.py 512,2048,8192
cut,block`` (the grid tree, and the block tree built directly). Prints rows; docs/BENCHMARKS.md, section
"Grid tree", quotes them.

``python bench/bench_grid_tree.py build 2048,4096,8192 [threads]``: the build against the read, side by
side in one process (issue 13 item 1: the tree at most 0.5x the read). Per size: OpenImageIO's read of the
file (warm, best of 3) and the grid tree's build from the loaded map (its tables, tiles and cones
included, as a new process builds it; best of 5), CPU s (user + sys) and wall s, for each thread count
(default ``1,2``), then the build's parts one by one (one thread, best of 3 each). Works on older code
too (``PYTHONPATH=/tmp/before/src``): the parts it does not have are left out.
"""

from __future__ import annotations

import sys
import time
import warnings

import numba
import numpy as np

from domega.brdf import parse_brdf
from domega.environment import quadrature
from domega.environment.io import load_environment
from domega.estimator.cut import cut, cut_tree
from domega.shading import ShadingPoints, orthographic_sphere


def _best(fn, n):
    cpu = wall = float("inf")
    for _ in range(n):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - t0)
    return cpu, wall


def build_rows(sizes: str = "2048,4096,8192", threads: str = "1,2") -> None:
    """The grid tree's build against OpenImageIO's read, one process per call (module docstring)."""
    import os

    import OpenImageIO as oiio

    from domega.environment import LUMINANCE_WEIGHTS
    from domega.estimator import grid_tree as gm
    from domega.estimator import reference

    warnings.simplefilter("ignore")
    gm.grid_tree(quadrature(load_environment("/work/shared/data/hdri/sky.exr", warn=False)))  # compile / load
    print("| map | threads | read CPU s | read wall s | build CPU s | build wall s | CPU x read | wall x read | load |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    parts_rows = []
    for w in (int(x) for x in sizes.split(",")):
        path = f"/tmp/maps/sky_{w}x{w // 2}.exr"

        def read():
            inp = oiio.ImageInput.open(path)
            inp.read_image(0, 0, 0, 3, oiio.FLOAT)
            inp.close()

        quad = quadrature(load_environment(path, warn=False))

        def build():
            reference._grids.clear()  # the tables, tiles and cones too, as a new process builds them
            gm._trees.clear()
            gm.grid_tree(quad)

        read()
        for nt in (int(x) for x in threads.split(",")):
            numba.set_num_threads(nt)
            rc, rw = _best(read, 3)
            bc, bw = _best(build, 5)
            print(f"| {w}x{w // 2} | {nt} | {rc:.4f} | {rw:.4f} | {bc:.4f} | {bw:.4f} | {bc / rc:.2f}x | {bw / rw:.2f}x | "
                  f"{os.getloadavg()[0]:.1f} |", flush=True)
        numba.set_num_threads(1)
        parts = [("tables, tiles and cones", lambda: (reference._grids.clear(), reference.streamed(quad, gm.TILE)))]
        g = reference.streamed(quad, gm.TILE)
        grid, tiles, tile_axis, tile_sin = (gm.readonly(g[0]),) + g[1:9], g[9], g[10], g[11]
        if hasattr(gm, "_records"):
            bits = gm._sign_bits(grid[0])
            stats = gm._tile_pass(*grid, tiles, LUMINANCE_WEIGHTS.copy(), gm.CHUNK, bits)
            split = gm._grid_split(grid[1], grid[0].shape[0] // grid[1], tiles)
            order, start, end, left = split
            parts += [("tile pass", lambda: gm._tile_pass(*grid, tiles, LUMINANCE_WEIGHTS.copy(), gm.CHUNK, bits)),
                      ("split of the tile grid", lambda: gm._grid_split(grid[1], grid[0].shape[0] // grid[1], tiles)),
                      ("statistics, cones and records", lambda: gm._records(gm._aligned(len(start)), order, start, end, left,
                                                                           stats, tile_axis, tile_sin, tiles))]
        for name, fn in parts:
            parts_rows.append(f"| {w}x{w // 2} | {name} | {_best(fn, 3)[0]:.4f} |")
        quad = None
    print()
    print("| map | part (one thread) | CPU s |")
    print("|---|---|---:|")
    print("\n".join(parts_rows))


def main(sizes: str = "512,2048,8192", kinds: str = "cut,block") -> None:
    warnings.simplefilter("ignore")
    numba.set_num_threads(1)
    pts = orthographic_sphere(32)
    brdf = parse_brdf("ggx:alpha=0.1")
    for w in (int(s) for s in sizes.split(",")):
        path = "/work/shared/data/hdri/sky.exr" if w == 512 else f"/tmp/maps/sky_{w}x{w // 2}.exr"
        quad = quadrature(load_environment(path, warn=False))
        for kind in kinds.split(","):
            if kind == "cut":
                tree = cut_tree(quad)
            else:
                from domega.selection.tree import BLOCK, block_tree

                tree = block_tree(quad.directions, quad.irradiance, BLOCK)
            cut(tree, brdf, pts)
            ts = []
            for _ in range(3):
                c0 = time.process_time()
                est = cut(tree, brdf, pts)
                ts.append(time.process_time() - c0)
            t = min(ts) / pts.size
            v, lv = float(np.mean(est.evaluated - est.leaves)), float(est.leaves.mean())
            keep = np.flatnonzero(pts.normals[:, 2] > 0.2)[::max(1, pts.size // 12)]
            sub = ShadingPoints(pts.normals[keep], pts.view[keep])
            big = {"bucket": quad.size} if type(tree).__name__ == "LightTree" else {}
            c0 = time.process_time()
            e0 = cut(tree, brdf, sub, tol=0.0, **big)
            cp = (time.process_time() - c0) / sub.size / float(e0.evaluated.mean())
            print(f"| {w}x{w // 2} | {type(tree).__name__} ({tree.packed.strides[0]} B records) | {1e6 * t:.1f} | "
                  f"{v:.0f} | {lv:.0f} | {1e9 * cp:.2f} | {1e9 * (t - lv * cp) / v:.1f} | {tree.size} |", flush=True)
            tree = est = None
        quad = None


if __name__ == "__main__":
    if sys.argv[1:2] == ["build"]:
        build_rows(*sys.argv[2:])
    else:
        main(*sys.argv[1:])
