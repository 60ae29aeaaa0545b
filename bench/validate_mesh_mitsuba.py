"""Validate domega's reference with visibility on meshes against Mitsuba 3; writes a section of
``docs/VALIDATION.md`` (between the ``mesh-validation`` markers).

The case table of issue 15 item 5: Spot and the bunny x two maps x {Lambert, GGX 0.2} x ground
off/on, the default framing (a pinhole, 40 degrees horizontal, fitting the bounding sphere).
domega: ``--model bilinear --negative keep``, default visibility (one ray through each map
cell's centre). Mitsuba: ``direct``, ``hide_emitters``, the envmap alone, ``spp`` rays through
each pixel centre, its per-pixel standard error from the samples. chi_rms over pixels whose
3 x 3 neighbourhood is on the mesh in both images (``domega.analysis.mitsuba.compare_mesh``).

Usage: ``python bench/validate_mesh_mitsuba.py [--res 64] [--spp 8192] [--maps city,apartment]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import replace_section  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
DOC = ROOT / "docs" / "VALIDATION.md"
BEGIN, END = "<!-- mesh-validation -->", "<!-- /mesh-validation -->"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--spp", type=int, default=8192)
    ap.add_argument("--maps", default="city,apartment")
    ap.add_argument("--meshes", default="spot,bunny")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--from-log", default=None, help="write the section from the printed lines of an earlier run "
                    "(its rows so far), without rendering")
    args = ap.parse_args()
    if args.from_log:
        return write(args, *from_log(args.from_log))

    from domega.analysis.mitsuba import LIBRARY, compare_mesh, load_mitsuba
    from domega.environment.io import load_environment
    from domega.scene import load_mesh

    mi = load_mitsuba()
    rows = []
    t_start = time.time()
    cpu0 = os.times()
    for name in args.meshes.split(","):
        mesh = load_mesh(DATA / "meshes" / f"{name}.obj")
        for m in args.maps.split(","):
            path = DATA / "hdri" / f"{m}.exr"
            env = load_environment(path, negative="keep", warn=False)
            for material in ("diffuse", "ggx-0.2"):
                for ground in (False, True):
                    a = compare_mesh(mi, path, env, mesh, LIBRARY[material], ground=ground, res=args.res, spp=args.spp)
                    ok = 0.8 <= a.chi_rms <= 1.3 and a.silhouette >= 0.99
                    rows.append((name, m, material, ground, a, ok))
                    print(f"{name:6s} {m:10s} {material:8s} ground={ground!s:5s} chi_rms={a.chi_rms:.3f} "
                          f"mean_rel={100 * a.mean_rel:+.3f}% silhouette={100 * a.silhouette:.2f}% px={a.pixels} "
                          f"domega {a.domega_seconds:.1f}s mitsuba {a.mitsuba_seconds:.1f}s {'ok' if ok else 'FAIL'}",
                          flush=True)
    cpu1 = os.times()
    cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    write(args, rows, time.time() - t_start, cpu, rows[0][4].variant)


def from_log(path):
    """Rows from the lines :func:`main` prints (a run cut short, or run elsewhere)."""
    import re

    from domega.analysis.mitsuba import MeshAgreement

    rows = []
    pat = re.compile(r"(\S+)\s+(\S+)\s+(\S+)\s+ground=(\S+)\s+chi_rms=([\d.]+) mean_rel=([-+\d.]+)% "
                     r"silhouette=([\d.]+)% px=(\d+) domega ([\d.]+)s mitsuba ([\d.]+)s (ok|FAIL)")
    for line in Path(path).read_text().splitlines():
        m = pat.match(line)
        if m:
            a = MeshAgreement(float(m[5]), float("nan"), float(m[6]) / 100, float(m[7]) / 100, int(m[8]), float(m[9]),
                              float(m[10]), 0, "llvm_ad_rgb")
            rows.append((m[1], m[2], m[3], m[4] == "True", a, m[11] == "ok"))
    wall = sum(r[4].domega_seconds + r[4].mitsuba_seconds for r in rows)
    return rows, wall, float("nan"), "llvm_ad_rgb"


#: the 1-minute load average when the script started
LOAD_AT_START = os.getloadavg()[0]


def write(args, rows, wall, cpu, variant) -> None:
    load = os.getloadavg()[0]
    lines = [BEGIN, "", "## Meshes with visibility (issue 15)", "",
             f"`python bench/validate_mesh_mitsuba.py --res {args.res} --spp {args.spp} --maps {args.maps}` "
             f"({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; Mitsuba variant `{variant}`; "
             + (f"{wall:.0f} s wall, {cpu:.0f} CPU-s" if cpu == cpu else
                f"rows from the logs of runs split over two processes, {wall:.0f} s wall summed over the cases, "
                "CPU-s not recorded")
             + f", 1-minute load average {LOAD_AT_START:.1f} at the start and {load:.1f} at the end, on {os.cpu_count()} cores).",
             "",
             "domega's reference with visibility (`--model bilinear --negative keep`, default `--visibility-samples 1`: "
             "one shadow ray through each map cell's centre) against Mitsuba 3's `direct` integrator "
             f"(`hide_emitters`, the envmap alone) at {args.res}x{args.res}, {args.spp} rays through each pixel centre. "
             "Default framing: a pinhole with a 40 degree horizontal field of view fitting the bounding sphere, from +Z. "
             "chi_rms = RMS((domega - Mitsuba) / Mitsuba's per-pixel standard error) over pixels whose 3x3 "
             "neighbourhood is on the mesh in both images (1 when domega is exact); silhouette: the share of pixels "
             "where both agree on whether the mesh is hit first. Target: chi_rms in [0.8, 1.3], silhouette >= 99%.",
             "",
             "| mesh | map | BRDF | ground | pixels | chi_rms | mean rel. diff. | silhouette | domega s | shadow rays | Mitsuba s | pass |",
             "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, m, material, ground, a, ok in rows:
        lines.append(f"| {name} | {m} | {material} | {'on' if ground else 'off'} | {a.pixels} | {a.chi_rms:.3f} | "
                     f"{100 * a.mean_rel:+.3f}% | {100 * a.silhouette:.2f}% | {a.domega_seconds:.1f} | "
                     f"{(f'{a.shadow_rays:.3g}' if a.shadow_rays else 'not logged')} | {a.mitsuba_seconds:.1f} | {'yes' if ok else '**no**'} |")
    passed = sum(r[5] for r in rows)
    total = len(args.meshes.split(",")) * len(args.maps.split(",")) * 4
    missing = "" if len(rows) >= total else (f" {total - len(rows)} of the {total} cases of the table were not run "
                                             "(the shared machine's time ran out); the command above runs them all.")
    lines += ["", f"{passed} of {len(rows)} cases pass.{missing} The one-sided ground is a square of half-size 1000 in "
              "Mitsuba and infinite in domega (rays within ~1e-3 rad of the horizon differ).", "", END]
    if args.no_write:
        print("\n".join(lines))
        return
    replace_section(BEGIN, END, "\n".join(lines[1:-1]), DOC)  # lines open and close with the markers
    print(f"wrote {DOC}")


if __name__ == "__main__":
    main()
