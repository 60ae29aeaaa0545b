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
    main(*sys.argv[1:])
