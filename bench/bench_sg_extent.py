"""Benchmark: lights that know their extent against point lights.

Not a test, and it writes no document: it prints a markdown table of the ratio

    point-light error / sg-extent error

per shared map, BRDF and light count, for weighted median cut lights. The point-light error is
the better of ``eq16-dirac`` (each light at its energy centroid) and ``eq18-box-point`` (at its
region's cell nearest the centroid); errors are relative L2 norms over the pixels of an
orthographic sphere against the reference sum (box reading). The target is a ratio >= 2 at GGX
alpha <= 0.2.

    python bench/bench_sg_extent.py [--maps sky,studio] [--counts 16,64,256] [--res 32]
                                    [--nodes 64]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from domega.brdf import parse_brdf
from domega.environment import quadrature
from domega.environment.io import load_environment
from domega.estimator.approximations import SG_NODES, estimate
from domega.estimator.reference import reference
from domega.selection import build_lights
from domega.shading import orthographic_sphere

HDRI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "hdri"
ALPHAS = (0.05, 0.1, 0.2)
FAMILIES = (("F=1", "ggx:alpha={}"), ("f0=0.04", "ggx:alpha={},f0=0.04"),
            ("lambert+ggx", "lambert:albedo=0.5+ggx:alpha={},f0=0.04"))


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default=None, help="comma-separated map names (default: all in ../shared/data/hdri)")
    ap.add_argument("--counts", default="16,64,256")
    ap.add_argument("--res", type=int, default=32)
    ap.add_argument("--nodes", type=int, default=SG_NODES, help="sg-extent cubature nodes per lobe")
    args = ap.parse_args(argv)
    maps = args.maps.split(",") if args.maps else sorted(p.stem for p in HDRI.glob("*.exr"))
    counts = [int(c) for c in args.counts.split(",")]
    pts = orthographic_sphere(args.res)
    cols = [(f, a, spec.format(a)) for f, spec in FAMILIES for a in ALPHAS]
    print(f"ratio point / sg-extent, median cut, {args.res}x{args.res} sphere, {args.nodes} nodes per lobe\n")
    print("| map | L | " + " | ".join(f"{f} a={a}" for f, a, _ in cols) + " |")
    print("|" + "---|" * (2 + len(cols)))
    ratios = []
    for name in maps:
        env = load_environment(HDRI / f"{name}.exr", warn=False)
        q = quadrature(env)
        refs = {spec: reference(q, parse_brdf(spec), pts, progress=False).radiance for _, _, spec in cols}
        for count in counts:
            lights = build_lights(env, "median_cut", count)
            row = []
            for _, _, spec in cols:
                brdf, ref = parse_brdf(spec), refs[spec]
                point = min(rel(estimate(e, env, brdf, pts, lights).radiance, ref) for e in ("eq16-dirac", "eq18-box-point"))
                sg = rel(estimate("sg-extent", env, brdf, pts, lights, count=args.nodes).radiance, ref)
                row.append(point / sg)
            ratios += row
            print(f"| {name} | {count} | " + " | ".join(f"{r:.2f}" for r in row) + " |", flush=True)
    r = np.array(ratios)
    print(f"\nbelow 2: {int((r < 2).sum())} of {r.size}; median {np.median(r):.2f}, smallest {r.min():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
