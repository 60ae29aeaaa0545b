"""The engine bake's numbers in docs/RESULTS.md (issue 14): SH9 against the exact irradiance on
every shared map, with and without Sloan's window, and the split-sum estimator's error against the
exact reference per roughness (and, on the sun maps, sun + residual split sum against the full map).

* SH: E_SH(n) from the 9 irradiance coefficients (CONV-SH) against the exact Lambert sum
  E(n) = sum_k R^Delta_k max(n.w_k, 0) (brute force, every cell) at the 1536 texel centres of a 16^2
  KTX cube: RMS and max relative error (luminance), and the directions where E_SH < 0.
* split-sum: ``domega.api.render(env, brdf, estimator="split-sum")`` (bake face 128, 8 mips, seamless lookup,
  tol 0.5%) against the reference ``eq7-weighted`` on a 48^2 orthographic sphere: relative L2 over
  the pixels, for GGX alpha = r^2 (Schlick F0 = 0.04, Smith separable, domega's default) at
  r = 0.25, 0.5, 0.75, 1 and for Lambert (albedo 0.8, the SH diffuse).

    python bench/make_results_bake.py [--maps sky,park] [--no-write]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import replace_section  # noqa: E402

from domega.analysis.metrics import relative_l2  # noqa: E402
from domega.brdf import parse_brdf  # noqa: E402
from domega.engine import prefilter as P  # noqa: E402
from domega.engine import sh, split_sum  # noqa: E402
from domega.environment import LUMINANCE_WEIGHTS, quadrature, read  # noqa: E402
from domega.estimator.approximations import estimate  # noqa: E402
from domega.estimator.reference import reference  # noqa: E402
from domega.environment.io import load_environment  # noqa: E402
from domega.shading import orthographic_sphere  # noqa: E402
from domega.sphere.cubemap import ktx_texel_centres  # noqa: E402

def render(env, brdf: str, res: int, estimator: str | None = None) -> np.ndarray:
    """What ``domega.api.render(env, brdf, res=res, estimator=...)`` returns as ``.image`` (benches
    stay below the API, tests/test_registry.py): the reference or the estimator on the ortho sphere."""
    pts = orthographic_sphere(res)
    br = parse_brdf(brdf)
    est = reference(quadrature(env), br, pts) if estimator is None else estimate(estimator, env, br, pts)
    return pts.to_image(est.radiance)


HDRI = Path(__file__).resolve().parents[2] / "shared" / "data" / "hdri"
RESULTS = Path(__file__).resolve().parents[1] / "docs" / "RESULTS.md"
ROUGH = (0.25, 0.5, 0.75, 1.0)
WINDOWS = (0.01, 0.1)
SUN_MAPS = ("sky", "park")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--maps", default=None)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--res", type=int, default=48)
    args = ap.parse_args()
    names = args.maps.split(",") if args.maps else sorted(p.stem for p in HDRI.glob("*.exr"))
    dirs = ktx_texel_centres(16).reshape(-1, 3)
    sh_rows = ["| map | SH9 RMS rel. error | SH9 max rel. error | E_SH < 0 (of 1536) | "
               + " | ".join(f"window {w}: RMS / max / < 0" for w in WINDOWS) + " |",
               "|---|---|---|---|" + "---|" * len(WINDOWS)]
    ss_rows = ["| map | " + " | ".join(f"GGX r={r}" for r in ROUGH) + " | Lambert (SH) | bake CPU-s |",
               "|---|" + "---|" * (len(ROUGH) + 2)]
    ideal_rows = ["| map | " + " | ".join(f"GGX r={r}" for r in ROUGH) + " |", "|---|" + "---|" * len(ROUGH)]
    sun_rows = ["| map | sun: irradiance (W m^-2, lum.) / diameter (deg) / cells | "
                + " | ".join(f"r={r}: full map / sun + residual" for r in ROUGH) + " |",
                "|---|---|" + "---|" * len(ROUGH)]
    for name in names:
        t0 = time.process_time()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = load_environment(HDRI / f"{name}.exr")
        rd = read(env)
        exact = P.brute_force(dirs, rd.map.directions, rd.map.irradiance, rd.map.partition.solid_angles, None)
        le = exact @ LUMINANCE_WEIGHTS

        def stats(coeffs):
            ls = sh.evaluate(coeffs, dirs) @ LUMINANCE_WEIGHTS
            rel = np.abs(ls - le) / le
            return float(np.sqrt((rel ** 2).mean())), float(rel.max()), int((ls < 0).sum())

        base = stats(sh.project_irradiance(rd.map.directions, rd.map.irradiance, 2))
        cells = [f"{base[0]:.4f}", f"{base[1]:.4f}", str(base[2])]
        for w in WINDOWS:
            s = stats(sh.project_irradiance(rd.map.directions, rd.map.irradiance, 2, window=w))
            cells.append(f"{s[0]:.4f} / {s[1]:.4f} / {s[2]}")
        sh_rows.append(f"| {name} | " + " | ".join(cells) + " |")

        pts = orthographic_sphere(args.res)
        errs = []
        ideal = []
        tree = P.SourceTree.of(env)
        for r in ROUGH:
            brdf = f"ggx:alpha={r * r:g},f0=0.04"
            a = render(env, brdf, res=args.res, estimator="split-sum")
            b = render(env, brdf, res=args.res)
            errs.append(relative_l2(a, b))
            # the same split sum with the exact prefiltered quotient at each pixel's r (no mips):
            # the split-sum approximation's own error
            ex = split_sum.shade(None, parse_brdf(brdf), pts.normals, pts.view,
                                 prefiltered=lambda rr, al: P.prefilter_cut(tree, rr, al, 0.001)[0])
            ideal.append(relative_l2(pts.to_image(ex), b))
        a = render(env, "lambert:albedo=0.8", res=args.res, estimator="split-sum")
        b = render(env, "lambert:albedo=0.8", res=args.res)
        errs.append(relative_l2(a, b))
        ss_rows.append(f"| {name} | " + " | ".join(f"{e:.4f}" for e in errs) + f" | {time.process_time() - t0:.1f} |")
        ideal_rows.append(f"| {name} | " + " | ".join(f"{e:.4f}" for e in ideal) + " |")
        print(sh_rows[-1], "\n", ss_rows[-1], flush=True)

        if name in SUN_MAPS:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                bk = P.bake(env, size=split_sum.FACE_SIZE, mips=split_sum.MIPS, sun="auto", lut=0)
            sun = bk.sun
            cells = []
            for r in ROUGH:
                brdf = f"ggx:alpha={r * r:g},f0=0.04"
                br = parse_brdf(brdf)
                ref = render(env, brdf, res=args.res)
                whole = render(env, brdf, res=args.res, estimator="split-sum")
                part = split_sum.shade(bk, br, pts.normals, pts.view) + split_sum.sun_term(sun, br, pts)
                cells.append(f"{relative_l2(whole, ref):.4f} / {relative_l2(pts.to_image(part), ref):.4f}")
            desc = (f"{sun.irradiance @ LUMINANCE_WEIGHTS:.3g} / {sun.angular_diameter:.2f} / {sun.cells}"
                    if sun is not None else "none found")
            sun_rows.append(f"| {name} | {desc} | " + " | ".join(cells) + " |")
            print(sun_rows[-1], flush=True)

    text = ["## The engine bake (issue 14)", "",
            "Generated by `python bench/make_results_bake.py` (shared 512x256 maps, box reading, negative pixels "
            "absorbed).", "",
            "**SH9 irradiance** (CONV-SH) against the exact Lambert sum over every cell, at the 1536 texel centres "
            "of a 16^2 cube (luminance, relative); `E_SH < 0`: directions where the SH irradiance is negative "
            f"(ringing). Sloan's window lambda = {', '.join(map(str, WINDOWS))}:", ""] + sh_rows + [
            "", "**split-sum vs the exact reference** (`render(env, brdf, estimator=\"split-sum\")` against "
            f"`eq7-weighted`, relative L2 over a {args.res}^2 orthographic sphere; GGX alpha = r^2 with Schlick "
            "F0 = 0.04 and domega's separable Smith; Lambert albedo 0.8 through SH9; the estimator's bake: face 128, "
            f"{split_sum.MIPS} mips, read trilinearly and seamlessly):", ""] + ss_rows + [
            "", "**The split sum's own error**: the same split sum with the exact prefiltered quotient L(r) at each "
            "pixel's reflection direction and the lobe's own alpha (`prefilter_cut`, tol 0.1%; no mips, no lookup) "
            "in place of the mip lookup, against the same reference. What is left is the n = v = r approximation "
            "and the DFG factorization; the difference to the table above is the bake's (mip spacing, texel size), and it is signed: at r = 1.0 the baked estimator is nearer the reference on 11 of the 12 maps, its lookup error partly cancelling the approximation's:",
            ""] + ideal_rows
    if len(sun_rows) > 2:
        text += ["", "**Sun maps, `--sun auto`**: the split sum of the whole map, and the sun as a directional light "
                 "plus the split sum of the residual, each against the exact render of the full map (relative L2):",
                 ""] + sun_rows
    print("\n".join(text))
    if not args.no_write:
        replace_section("<!-- BEGIN bake -->", "<!-- END bake -->", "\n".join(text), RESULTS)


if __name__ == "__main__":
    main()
