"""Benchmark of the engine bake (issue 14, item 10): the exact split-sum chain against the
Monte Carlo prefilter every bake tool runs, in the same run.

* **Exact bake**: ``sky.exr`` box-upsampled (each pixel repeated f x f; the same lighting on more
  cells) to 2048x1024 (and 4096x2048 with ``--4k``) -> 256^2 x 9 mips (roughness k/8, linear) +
  SH9 + the 128^2 DFG LUT + a 32^2 irradiance cube, wall and CPU seconds (user + sys of this
  process, all threads) per stage, the evaluations per mip and the largest bound / value.
* **Baseline** (written here, as cmgen does it): per texel, N GGX importance samples of h
  (Hammersley points, n = v = r), l = reflect(v, h), L = sum L(l) n.l / sum n.l, L(l) read with
  filtered importance sampling from the box mip chain of mip 0 (trilinear, lod =
  0.5 log2(Omega_s / Omega_p) + 1, Omega_s = 1 / (N pdf), pdf = D / 4), once with cmgen's uniform
  texel solid angle Omega_p = 4 pi / (6 n^2) and once with the exact texel solid angle at the
  sample's direction. Per mip: RMS and max relative error against the exact chain on ``--texels``
  random texels, at 1024 samples and at the sample count of equal CPU time per texel.
* **Sun**: the fireflies (texels whose baseline error exceeds 10x the mip's median error) and
  the map's power above a 4096 luminance clamp (what cmgen's range compression dims).

Writes the ``prefilter`` section of ``docs/BENCHMARKS.md``; the 1-minute load average is
printed with every block (this 2-core machine is shared).

    python bench/bench_prefilter.py [--quick] [--4k] [--texels 1500] [--no-write]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_details, write_section  # noqa: E402

from domega.engine import prefilter as P  # noqa: E402
from domega.environment import LUMINANCE_WEIGHTS, EnvironmentMap  # noqa: E402
from domega.environment.io import load_environment  # noqa: E402
from domega.sphere import LatLong  # noqa: E402
from domega.sphere.cubemap import ktx_locate, ktx_solid_angles, ktx_texel_centres, ktx_trilinear  # noqa: E402

HDRI = Path(__file__).resolve().parents[2] / "shared" / "data" / "hdri"
CLAMP = 4096.0


def upsampled(name: str, f: int) -> EnvironmentMap:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = load_environment(HDRI / f"{name}.exr")
    img = env.image
    if f > 1:
        img = np.repeat(np.repeat(img, f, axis=0), f, axis=1)
    return EnvironmentMap.from_image(LatLong(img.shape[1], img.shape[0]), img, name=f"{name} x{f}")


def box_chain(mip0: np.ndarray) -> list:
    """Mip 0 and its 2x2 solid-angle-weighted means down to 1^2 (the baseline's source)."""
    chain = [mip0.astype(np.float64)]
    n = mip0.shape[1]
    while n > 1:
        sa = ktx_solid_angles(n)[..., None]
        h = n // 2
        e = (chain[-1] * sa).reshape(6, h, 2, h, 2, 3).sum(axis=(2, 4))
        s = sa.reshape(6, h, 2, h, 2, 1).sum(axis=(2, 4))
        chain.append(e / s)
        n = h
    return chain


def hammersley(n: int) -> tuple[np.ndarray, np.ndarray]:
    i = np.arange(n, dtype=np.uint32)
    b = i.copy()
    b = ((b << 16) | (b >> 16)) & 0xFFFFFFFF
    b = ((b & 0x55555555) << 1) | ((b & 0xAAAAAAAA) >> 1)
    b = ((b & 0x33333333) << 2) | ((b & 0xCCCCCCCC) >> 2)
    b = ((b & 0x0F0F0F0F) << 4) | ((b & 0xF0F0F0F0) >> 4)
    b = ((b & 0x00FF00FF) << 8) | ((b & 0xFF00FF00) >> 8)
    return (i + 0.5) / n, b.astype(np.float64) / 2.0 ** 32


def mc_prefilter(chain: list, dirs: np.ndarray, alpha: float, samples: int, exact_omega: bool) -> np.ndarray:
    """The baseline (module docstring) at directions (T, 3)."""
    n0 = chain[0].shape[1]
    u1, u2 = hammersley(samples)
    a2 = alpha * alpha
    cos_h = np.sqrt((1 - u1) / (1 + (a2 - 1) * u1))  # GGX importance sampling of h
    sin_h = np.sqrt(1 - cos_h ** 2)
    phi = 2 * np.pi * u2
    hl = np.stack([sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h], axis=1)  # local, n = +z
    nl = 2 * cos_h * cos_h - 1  # n.l with n = v: l = 2 (v.h) h - v
    keep = nl > 0
    hl, nl = hl[keep], nl[keep]
    d = a2 / (np.pi * ((cos_h[keep] ** 2) * (a2 - 1) + 1) ** 2)
    pdf = d / 4.0  # pdf of l: D (n.h) / (4 v.h) with n = v
    omega_s = 1.0 / (samples * pdf)
    out = np.zeros((len(dirs), 3))
    sa0 = ktx_solid_angles(n0)
    for a in range(0, len(dirs), 64):
        r = dirs[a:a + 64]
        # Frame of each r (Duff et al.), h to the world, l = reflect(r, h).
        sign = np.where(r[:, 2] >= 0, 1.0, -1.0)
        aa = -1.0 / (sign + r[:, 2])
        bb = r[:, 0] * r[:, 1] * aa
        t = np.stack([1 + sign * r[:, 0] ** 2 * aa, sign * bb, -sign * r[:, 0]], axis=1)
        b = np.stack([bb, sign + r[:, 1] ** 2 * aa, -r[:, 1]], axis=1)
        h = hl[None, :, 0:1] * t[:, None] + hl[None, :, 1:2] * b[:, None] + hl[None, :, 2:3] * r[:, None]
        vh = np.einsum("pk,psk->ps", r, h)
        ll = 2 * vh[..., None] * h - r[:, None]
        if exact_omega:
            face, s, tt = ktx_locate(ll)
            j = np.clip(((s + 1) * 0.5 * n0).astype(np.int64), 0, n0 - 1)
            i = np.clip(((tt + 1) * 0.5 * n0).astype(np.int64), 0, n0 - 1)
            omega_p = sa0[face, i, j]
        else:
            omega_p = np.full(ll.shape[:2], 4 * np.pi / (6 * n0 * n0))  # cmgen's uniform texel solid angle
        lod = 0.5 * np.log2(omega_s[None, :] / omega_p) + 1.0  # filtered importance sampling (cmgen's +1)
        rad = ktx_trilinear(chain, ll.reshape(-1, 3), lod.reshape(-1)).reshape(ll.shape[0], ll.shape[1], 3)
        out[a:a + 64] = (rad * nl[None, :, None]).sum(axis=1) / nl.sum()
    return out


def errors(approx: np.ndarray, exact: np.ndarray) -> tuple[float, float, np.ndarray]:
    la = approx @ LUMINANCE_WEIGHTS
    le = exact @ LUMINANCE_WEIGHTS
    rel = np.abs(la - le) / np.maximum(le, 1e-12)
    return float(np.sqrt((rel ** 2).mean())), float(rel.max()), rel


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="512x256 map, size 64, few texels")
    ap.add_argument("--4k", dest="k4", action="store_true", help="also bake 4096x2048")
    ap.add_argument("--texels", type=int, default=1500)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    mach = machine_details()
    f, size, mips = (1, 64, 7) if args.quick else (4, 256, 9)
    texels = 200 if args.quick else args.texels
    lines = []
    env = upsampled("sky", f)
    # Compile first, apart: the numbers below are throughput.
    t0 = time.perf_counter()
    P.bake(upsampled("sky", 1).__class__.from_image(LatLong(32, 16), np.ones((16, 32, 3))), size=4, lut=4)
    compile_s = time.perf_counter() - t0
    print(f"compile/warm-up {compile_s:.1f} s, load {os.getloadavg()[0]:.1f}", flush=True)

    load0 = os.getloadavg()[0]
    c0, t0 = time.process_time(), time.perf_counter()
    bake = P.bake(env, size=size, mips=mips, lut=128)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    load1 = os.getloadavg()[0]
    w, h = env.partition.width, env.partition.height
    lines += [f"Exact bake of `{env.name}` ({w}x{h}, K = {env.partition.size}) -> {size}^2 x {mips} mips + SH9 + "
              f"128^2 LUT + 32^2 irradiance cube, tol 0.5%: **{wall:.1f} s wall, {cpu:.1f} CPU-s** (load "
              f"{load0:.1f} -> {load1:.1f}; Numba compile {compile_s:.1f} s apart). Goal: <= 20 s.", "",
              "| stage | wall s | CPU s | CPU / wall |", "|---|---|---|---|"]
    for k, v in bake.meta["timings"].items():
        c = bake.meta["cpu_timings"][k]
        lines.append(f"| {k} | {v:.2f} | {c:.2f} | {c / max(v, 1e-9):.2f} |")
    lines += ["", "| mip | roughness | face | evaluations / texel | largest bound / value | wall s | CPU s |",
              "|---|---|---|---|---|---|---|"]
    for k in range(mips):
        n = max(1, size >> k)
        lines.append(f"| {k} | {bake.roughness[k]:.3f} | {n} | {bake.meta['evaluations'][k] / (6 * n * n):.0f} | "
                     f"{bake.meta['max_relative_bound'][k]:.4f} | {bake.meta['mip_seconds'][k]:.2f} | "
                     f"{bake.meta['mip_cpu_seconds'][k]:.2f} |")
    print("\n".join(lines), flush=True)

    # Baseline on random texels of each mip >= 1, against the exact chain.
    chain = box_chain(bake.specular[0])
    rng = np.random.default_rng(0)
    cpu_per_texel = {}
    rows = ["", f"Baseline vs the exact chain on {texels} random texels per mip (luminance, relative):", "",
            "| mip | roughness | exact CPU-ms / texel | MC 1024 uniform Omega_p: RMS / max | MC 1024 exact Omega_p: RMS / max "
            "| MC CPU-ms / texel (1024) | equal-CPU samples | MC equal CPU (exact Omega_p): RMS / max | fireflies (1024, uniform) |",
            "|---|---|---|---|---|---|---|---|---|"]
    for k in range(1, mips):
        n = max(1, size >> k)
        tex = rng.choice(6 * n * n, size=min(texels, 6 * n * n), replace=False)
        dirs = ktx_texel_centres(n).reshape(-1, 3)[tex]
        exact = bake.specular[k].reshape(-1, 3)[tex].astype(np.float64)
        alpha = float(bake.roughness[k]) ** 2
        ex_ms = bake.meta["mip_cpu_seconds"][k] / (6 * n * n) * 1e3  # the mip's own CPU time
        c0 = time.process_time()
        mu = mc_prefilter(chain, dirs, alpha, 1024, exact_omega=False)
        mc_ms = (time.process_time() - c0) / len(dirs) * 1e3
        me = mc_prefilter(chain, dirs, alpha, 1024, exact_omega=True)
        ru, xu, relu = errors(mu, exact)
        re_, xe, _ = errors(me, exact)
        eq = max(1, int(2 ** round(math.log2(max(1.0, 1024 * ex_ms / mc_ms)))))
        mq = mc_prefilter(chain, dirs, alpha, eq, exact_omega=True)
        rq, xq, _ = errors(mq, exact)
        fire = int((relu > 10 * np.median(relu)).sum())
        cpu_per_texel[k] = (ex_ms, mc_ms)
        rows.append(f"| {k} | {bake.roughness[k]:.3f} | {ex_ms:.3f} | {ru:.4f} / {xu:.3f} | {re_:.4f} / {xe:.3f} | "
                    f"{mc_ms:.3f} | {eq} | {rq:.4f} / {xq:.3f} | {fire} |")
        print(rows[-1], flush=True)
    lines += rows

    # Sun: the power above a 4096 clamp.
    lum = env.luminance
    scale = np.minimum(1.0, CLAMP / np.maximum(lum, 1e-300))
    lost = 1.0 - float(((env.irradiance * scale[:, None]).sum(axis=0) @ LUMINANCE_WEIGHTS) / env.luminance_power)
    hot = lum > CLAMP
    sun_lost = 1.0 - float((env.irradiance[hot] * scale[hot, None]).sum(axis=0) @ LUMINANCE_WEIGHTS
                           / max(env.irradiance[hot].sum(axis=0) @ LUMINANCE_WEIGHTS, 1e-300)) if hot.any() else 0.0
    lines += ["", f"Sun: peak luminance radiance {lum.max():.3g}; {int(hot.sum())} cells above {CLAMP:g}. Clamping them "
              f"at {CLAMP:g} loses **{100 * lost:.1f}%** of the map's power (the sun itself is dimmed by "
              f"{100 * sun_lost:.1f}%, x{1 / max(1e-12, 1 - sun_lost):.1f}); the exact chain keeps it (or `--sun auto` "
              "cuts it out). Fireflies: texels whose 1024-sample error exceeds 10x the mip's median error."]

    if args.k4 and not args.quick:
        env4 = upsampled("sky", 8)
        load0 = os.getloadavg()[0]
        c0, t0 = time.process_time(), time.perf_counter()
        b4 = P.bake(env4, size=size, mips=mips, lut=128)
        wall4, cpu4 = time.perf_counter() - t0, time.process_time() - c0
        lines += ["", f"4K: `{env4.name}` ({env4.partition.width}x{env4.partition.height}) -> the same bake: "
                  f"**{wall4:.1f} s wall, {cpu4:.1f} CPU-s** (load {load0:.1f} -> {os.getloadavg()[0]:.1f}); "
                  f"largest bound / value {max(b4.meta['max_relative_bound']):.4f}."]
        del b4, env4
    lines += ["", "Regenerate: `python bench/bench_prefilter.py` (about 1.5 min wall on this machine at load 9; "
              "`--4k` adds the 4096x2048 bake; `--quick` for a 512x256 smoke run)."]
    print("\n".join(lines))
    if not args.no_write and not args.quick:
        write_section("prefilter", "prefilter: the exact split-sum bake vs Monte Carlo (issue 14)", lines, mach)


if __name__ == "__main__":
    main()
