"""Benchmark: full-size maps, 512x256 to 16384x8192 (issue 13): every set-up step and whole commands.

Not a test: it times, prints a markdown table and writes it into its own section of
``docs/BENCHMARKS.md`` (between the ``bench_scale`` markers; other sections are left alone).

    python bench/bench_scale.py [--sizes 512,2048,4096,8192,16384] [--quick] [--no-write] [--rows render]
    python bench/bench_scale.py --rows bilinear --sizes 512,2048,4096,8192 --before /tmp/before/src

Maps: the shared ``sky.exr`` (512x256, half float, negative ringing pixels) upsampled bilinearly
(periodic in azimuth) to each width, written once per size as a half-float ZIP EXR in a temporary
folder, row block by row block (the bench's own footprint stays small). Each measurement runs in
a child process of its own, whose peak RSS comes from ``os.wait4`` and whose CPU seconds
(user + sys, all threads) from the same rusage; the 1-minute load average is read as it starts.

* step rows (one child per size, in-process timings, :func:`child_steps`): OpenImageIO's read alone
  (the yardstick of the issue's ratios), ``read_image``, the non-finite policy, the negative policy
  (``absorb``), ``load_environment`` whole; then what each command builds now on a lat-long map under
  the box reading (the map as its own quadrature, the streamed reference's tiles and cones, the cut's
  grid tree, built from the float32 map, not read from the set-up cache); then the path of the other
  partitions and readings (HEALPix, cube maps, sub-cell readings), timed on this map's cells as
  arrays: the float64 directions and R^Delta, the reference's k-d tiling, the cut's block tree and the
  full median tree (one point per leaf) that a budgeted cut uses; and the bilinear quadrature;
* whole processes, with a warm kernel cache and an empty set-up cache: ``domega --version``,
  ``domega info``, ``domega lights --method median_cut --count 256``, ``domega render`` (box
  reference) and ``domega render --estimator cut`` on a small sphere (its size per row), with the
  cut's relative L2 error against that reference.

The 16384x8192 row runs only with more than 10 GB of memory available (its map is 1.6 GB in
float32); ``--quick`` skips the whole-process renders and the bilinear quadrature. ``--rows steps``
runs only the step rows and merges them into the table in place (each map's step rows replaced, the
command and render rows kept), with ``--baseline DIR`` the same child under that tree right after
("(baseline)" rows), and ``--threads 1`` one Numba thread (single-thread CPU-s). ``--rows render``
runs only the box reference's whole-process renders and merges those rows into the table already
in docs/BENCHMARKS.md, keeping the others; ``--rows cut`` runs those and the cut's render after each (its
error against that reference), merged likewise; ``--rows commands`` likewise runs only OpenImageIO's read and
the whole ``--version``, ``info`` and ``lights`` processes, and with ``--baseline DIR`` (another source tree,
e.g. ``git archive main`` unpacked) the same ``info`` and ``lights`` of that tree right after each, marked
"(baseline)": a before and an after in one run.
``--rows bilinear [--before OLD/src]`` runs only the bilinear reading's rows: its set-up for the
reference (the quadrature, and the streamed sum's tiles and cones; in an older tree the float64
arrays and the k-d tiling) against OpenImageIO's read, and a whole-process ``domega render --model
bilinear``, for this tree and, side by side in the same run, the tree at ``--before`` (``git archive
main | tar -x -C OLD``); it merges the rows into the full-size table and into its own before/after
section.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine_basics, replace_section  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SOURCE = REPO.parent / "shared" / "data" / "hdri" / "sky.exr"
DOC = REPO / "docs" / "BENCHMARKS.md"
BEGIN, END = "<!-- bench_scale:begin -->", "<!-- bench_scale:end -->"
SIZES = (512, 2048, 4096, 8192, 16384)
#: sphere resolution of the render rows per map width: small at large maps, so the 16K row takes seconds
SPHERE = {512: 64, 2048: 32, 4096: 16, 8192: 16, 16384: 8}
BRDF = "ggx:alpha=0.2"
#: the 16K row needs this much available memory (its map is 1.6 GB in float32)
BIG_FREE = 10e9
#: the bench never runs a measurement whose process would hold more than this (a shared machine)
MAX_BYTES = 7.5e9
#: peak bytes per map cell of each measurement (peak RSS less the 0.2 GB of an idle process; info and
#: lights measured at 4096x2048 and 8192x4096 after issue 13's float32 storage, the block tree and
#: the cut at 4096x2048 with it, the box reference's render (the map read in place, CONV-STREAM) at
#: 4096x2048 and 8192x4096, the rest at 2048x1024 before it): what decides whether it runs at a
#: size (``MAX_BYTES``)
BYTES_PER_CELL = {"steps": 40, "quadrature": 80, "tiling": 140, "tree": 380, "block": 130, "bilinear": 32 + 4 * 92,
                  "render_bilinear": 40, "info": 40, "lights": 50, "render": 24, "cut": 42}


def cpu_flags() -> tuple[str, str]:
    """(CPU model, widest vector extension) from /proc/cpuinfo."""
    model, flags = "unknown", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and model == "unknown":
                model = line.split(":", 1)[1].strip()
            if line.startswith("flags") and not flags:
                flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    width = ("512-bit (avx512f)" if "avx512f" in flags else "256-bit (avx2)" if "avx2" in flags
             else "128-bit (sse2)" if "sse2" in flags else "unknown")
    return model, width


def available() -> float:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) * 1024.0
    return 0.0


# ---- the maps -------------------------------------------------------------------------------------


def make_map(width: int, folder: Path) -> Path:
    """sky.exr bilinearly upsampled to width x width/2, written by row blocks (half float, ZIP)."""
    import OpenImageIO as oiio

    from domega.environment.io import read_image

    path = folder / f"sky_{width}x{width // 2}.exr"
    if path.exists():
        return path
    src = read_image(SOURCE).astype(np.float64)
    h0, w0 = src.shape[:2]
    h, w = width // 2, width
    x = (np.arange(w) + 0.5) * (w0 / w) - 0.5
    x0 = np.floor(x).astype(np.int64)
    fx = (x - x0)[None, :, None]
    xa, xb = x0 % w0, (x0 + 1) % w0
    spec = oiio.ImageSpec(w, h, 3, oiio.HALF)
    spec.attribute("compression", "zip")
    tmp = str(path) + ".tmp.exr"
    out = oiio.ImageOutput.create(tmp)
    if out is None or not out.open(tmp, spec):
        raise SystemExit(f"cannot write {tmp}: {oiio.geterror()}")
    block = max(1, (1 << 22) // w)
    for y0 in range(0, h, block):
        y = (np.arange(y0, min(h, y0 + block)) + 0.5) * (h0 / h) - 0.5
        ya = np.clip(np.floor(y).astype(np.int64), 0, h0 - 1)
        yb = np.clip(ya + 1, 0, h0 - 1)
        fy = np.clip(y - ya, 0.0, 1.0)[:, None, None]
        rows = src[ya] * (1 - fy) + src[yb] * fy
        px = rows[:, xa] * (1 - fx) + rows[:, xb] * fx
        if not out.write_scanlines(y0, y0 + len(y), 0, np.ascontiguousarray(px, dtype=np.float32)):
            raise SystemExit(f"cannot write {tmp}: {out.geterror()}")
    out.close()
    os.replace(tmp, path)
    return path


# ---- children -------------------------------------------------------------------------------------


def _popen_wait4(argv, env):
    """Run a command: wall and CPU seconds (user + sys, all threads), peak RSS, load at the start.

    Peak RSS comes from ``/usr/bin/time -v`` where it exists (``os.wait4`` of a forked child
    reports at least the parent's own RSS at the fork), else from ``os.wait4``."""
    load = os.getloadavg()[0]
    timer = Path("/usr/bin/time").exists()
    with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe, \
            tempfile.NamedTemporaryFile("r", suffix=".time") as ft:
        full = ["/usr/bin/time", "-v", "-o", ft.name, *argv] if timer else list(argv)
        t0 = time.perf_counter()
        p = subprocess.Popen(full, stdout=fo, stderr=fe, env=env, text=True)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0)
        fe.seek(0)
        out, err = fo.read(), fe.read()
        rss = ru.ru_maxrss * 1024
        if timer:
            text = Path(ft.name).read_text()
            for line in text.splitlines():
                if "Maximum resident set size" in line:
                    rss = int(line.split(":")[1]) * 1024
    return {"wall": wall, "cpu": ru.ru_utime + ru.ru_stime, "rss": rss, "load": load,
            "code": p.returncode, "out": out, "err": err}


def fits(what: str, cells: int) -> bool:
    return BYTES_PER_CELL[what] * cells + 0.2e9 <= MAX_BYTES


def too_big(what: str, cells: int) -> str:
    return (f"not run: about {(BYTES_PER_CELL[what] * cells + 0.2e9) / 1e9:.1f} GB at {BYTES_PER_CELL[what]} bytes "
            f"per cell, over the bench's {MAX_BYTES / 1e9:.1f} GB")


#: the step rows, in the table's order (what each command runs now: the labels name the path)
READ_ROW = "OpenImageIO read"
MAPQ_ROW = "quadrature, box (lat-long: the map itself, `MapQuadrature`)"
STREAM_ROW = "tiles and cones, streamed (reference, lat-long box)"
GRID_ROW = "grid tree (cut, lat-long box; its tables, tiles and cones included)"
ARRAYS_ROW = "float64 directions and R^Delta (`as_arrays`: what the k-d tiling and the block tree read)"
KD_ROW = "k-d tiling (reference: a quadrature with no grid, here the map's cells as arrays)"
BLOCK_ROW = "block tree, k-d (cut: a quadrature with no grid, here the map's cells as arrays)"
#: the grid tilings (environment.tiling) and the block trees on them, per layout, at about the map's K:
#: HEALPix at nside W / 4 (1.5 K cells), a cube map of odd n = sqrt(K / 6) (ragged faces), and the
#: bilinear reading 2 x 2 of the map halved (W x (H - 2) sub-cells); each quadrature's arrays formed first,
#: untimed (the arrays row above is their cost at K)
LAYOUT_ROWS = (("healpix", "tiling (reference), HEALPix NESTED, nside W/4 (1.5 K cells)",
                "block tree (cut), HEALPix NESTED, nside W/4 (1.5 K cells)"),
               ("cube", "tiling (reference), cube map, odd n ~ sqrt(K/6) (ragged faces)",
                "block tree (cut), cube map, odd n ~ sqrt(K/6) (ragged faces)"),
               ("subcells", "tiling (reference), bilinear 2x2 sub-cells of the map halved (~K)",
                "block tree (cut), bilinear 2x2 sub-cells of the map halved (~K)"))
TREE_ROW = "light tree (cut, median, one point per leaf: a cut with a budget)"
BILINEAR_ROW = "quadrature, bilinear 2x2"
PROCESS_ROW = "(the steps' process)"
STEP_ROWS = (READ_ROW, "read_image", "non-finite policy", "negative policy (absorb)",
             "load_environment (all of the above)", MAPQ_ROW, STREAM_ROW, GRID_ROW, ARRAYS_ROW, KD_ROW, BLOCK_ROW,
             TREE_ROW, *(name for _, *names in LAYOUT_ROWS for name in names), BILINEAR_ROW, PROCESS_ROW)
#: the step rows of older runs, whose paths the commands no longer take on a lat-long map (``--rows steps``
#: replaces them with the rows above)
OLD_STEP_ROWS = ("quadrature, box", "k-d tiling (reference)", "light tree (cut, block 64; the cut's)",
                 "light tree (cut, median)", "light tree (cut, grid tiles; the cut's on a lat-long map)",
                 "k-d tiling (reference: the path of HEALPix, ragged cube faces, sub-cell readings)",
                 "block tree (cut: the path of cube maps, HEALPix, sub-cell readings)")


def layout_quadrature(kind: str, env):
    """The quadrature of a LAYOUT_ROWS layout at about ``env``'s K cells, its arrays formed."""
    import numpy as np

    from domega.environment import EnvironmentMap, quadrature
    from domega.sphere import Cubemap, HEALPix, LatLong

    w, h = env.partition.width, env.partition.height
    rng = np.random.default_rng(0)
    if kind == "healpix":
        part = HEALPix(max(1, w // 4))
        q = quadrature(EnvironmentMap(part, rng.random((part.size, 3), dtype=np.float32)), "box")
    elif kind == "cube":
        part = Cubemap(int(np.sqrt(w * h / 6)) | 1)
        q = quadrature(EnvironmentMap(part, rng.random((part.size, 3), dtype=np.float32)), "box")
    else:
        r = np.asarray(env.radiance).reshape(h // 2, 2, w // 2, 2, 3).mean(axis=(1, 3))
        q = quadrature(EnvironmentMap(LatLong(w // 2, h // 2), r.reshape(-1, 3)), "bilinear", 2)
    q.directions, q.irradiance  # formed (float64), untimed
    return q
#: the cheap steps are timed this many times (the best by CPU time is kept), the read among them
REPEAT = 3


def child_steps(path: str, bilinear: bool) -> None:
    """In a child: time each set-up step on ``path``; print one JSON object.

    What each command runs now on a lat-long map under the box reading (CONV-STREAM): the map is its
    own quadrature (``MapQuadrature``, no per-cell array), the reference's tiles and cones are the
    grid's (``reference.streamed``, O(K / 64)), the cut's tree is the grid tree (built from the float32
    map). The float64 arrays are what the other partitions and readings hold (HEALPix, cube maps,
    sub-cell readings), timed on this map's cells (the same K); the k-d tiling and the k-d block tree,
    the path of a quadrature with no grid, on those arrays; and the grid tilings (environment.tiling)
    and the block trees on them on each layout of ``LAYOUT_ROWS`` at about the same K (a baseline tree
    without the grid tilings takes its k-d path there)."""
    import resource

    import OpenImageIO as oiio

    rows = {}

    def timed(name, fn, repeat=1):
        best = None
        for i in range(repeat):
            load = os.getloadavg()[0]
            t0, c0 = time.perf_counter(), time.process_time()
            value = fn()
            got = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "load": load}
            if best is None or got["cpu"] < best["cpu"]:
                best = got
            if i < repeat - 1:
                del value
        rows[name] = best
        return value

    def oiio_read():
        inp = oiio.ImageInput.open(path)
        px = inp.read_image(0, 0, 0, 3, oiio.FLOAT)
        inp.close()
        return px

    from domega.environment.absorb import search_tree
    from domega.environment.io import load_environment, read_image
    from domega.environment.policies import apply_negative, apply_nonfinite
    from domega.environment.readings import quadrature
    from domega.estimator import grid_tree as grid_module
    from domega.estimator import reference
    from domega.estimator.reference import TILE, _build_tiling
    from domega.selection import tree as tree_module
    from domega.selection.tree import BLOCK, block_tree, light_tree
    from domega.sphere import LatLong

    def streamed(quad):  # the reference's tiles and cones of a lat-long map (no cache: a new process's)
        reference._grids.clear()
        return reference.streamed(quad, TILE)

    def grid_build(quad):  # the cut's tree of a lat-long map under the box reading, from the map (no cache)
        reference._grids.clear()
        grid_module._trees.clear()
        return grid_module.grid_tree(quad)

    # Warm-up: compile or load every kernel on a small map, read the file once (page cache).
    small = LatLong(64, 32)
    search_tree(small.directions)
    env = load_environment(str(SOURCE), warn=False)
    q = quadrature(env)
    streamed(q)
    grid_build(q)
    qa = q.as_arrays()
    _build_tiling(qa, TILE)
    light_tree(qa.directions, qa.irradiance)
    block_tree(qa.directions, qa.irradiance, BLOCK)
    for kind, *_ in LAYOUT_ROWS:  # the grid tilings' kernels too
        lq = layout_quadrature(kind, load_environment(str(SOURCE), warn=False))
        _build_tiling(lq, TILE)
        tree_module._build_tree(lq, "median", BLOCK)
    del env, q, qa, lq
    px = oiio_read()
    del px

    px = timed(READ_ROW, oiio_read, REPEAT)
    del px
    img = timed("read_image", lambda: read_image(path))
    img, _ = timed("non-finite policy", lambda: apply_nonfinite(img, "error", path))
    h, w = img.shape[:2]
    part = LatLong(w, h)
    sa = part.solid_angles
    rad = img.reshape(-1, 3)  # the map's radiance is the file's float32 pixels, as load_environment keeps them
    img = None
    timed("negative policy (absorb)", lambda: apply_negative(rad, sa, "absorb", path, warn=False, partition=part,
                                                             inplace=True))
    rad = None
    env = timed("load_environment (all of the above)", lambda: load_environment(path, warn=False))
    k = env.partition.size
    q = timed(MAPQ_ROW, lambda: quadrature(env, "box"))
    timed(STREAM_ROW, lambda: streamed(q), REPEAT)
    timed(GRID_ROW, lambda: grid_build(q), REPEAT)
    grid_module._trees.clear()
    if bilinear:
        from domega.errors import DomegaError

        if not fits("bilinear", k):
            rows[BILINEAR_ROW] = {"refused": too_big("bilinear", k)}
        else:
            try:
                timed(BILINEAR_ROW, lambda: bilinear_setup(env))
            except DomegaError as e:
                rows[BILINEAR_ROW] = {"refused": str(e)}
    for what, name in (("quadrature", ARRAYS_ROW), ("tiling", KD_ROW), ("block", BLOCK_ROW), ("tree", TREE_ROW)):
        if not fits(what, k):
            rows[name] = {"refused": too_big(what, k)}
    if ARRAYS_ROW not in rows:
        qa = timed(ARRAYS_ROW, lambda: q.as_arrays())
        if KD_ROW not in rows:
            timed(KD_ROW, lambda: _build_tiling(qa, TILE))
        if BLOCK_ROW not in rows:
            timed(BLOCK_ROW, lambda: block_tree(qa.directions, qa.irradiance, BLOCK))
        if TREE_ROW not in rows:
            timed(TREE_ROW, lambda: light_tree(qa.directions, qa.irradiance))
        del qa
    for kind, tiling_row, block_row in LAYOUT_ROWS:
        cells = int(1.5 * k) if kind == "healpix" else k
        if not fits("block", cells) or not fits("tiling", cells):
            rows[tiling_row] = {"refused": too_big("tiling", cells)}
            rows[block_row] = {"refused": too_big("block", cells)}
            continue
        lq = layout_quadrature(kind, env)
        timed(tiling_row, lambda q=lq: _build_tiling(q, TILE))
        timed(block_row, lambda q=lq: tree_module._build_tree(q, "median", BLOCK))
        lq = None
    print(json.dumps({"rows": rows, "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))


def bilinear_setup(env):
    """What the reference needs of the bilinear reading (2x2) before its sum. Since the reading is
    streamed (CONV-STREAM): the quadrature (the map and O(sH + sW) tables) and the sub-cell grid's
    tiles and cones (``streamed_bilinear``). Before it (a tree without ``streamed_bilinear``, e.g.
    ``--before``): the materialised float64 arrays and their k-d tiling."""
    from domega.environment.readings import quadrature
    from domega.estimator import reference as ref

    q = quadrature(env, "bilinear")
    if hasattr(ref, "streamed_bilinear"):
        return q, ref.streamed_bilinear(q, ref.TILE)
    return q, ref._build_tiling(q, ref.TILE)


def child_bilinear(path: str) -> None:
    """In a child (new or ``--before`` code): OpenImageIO's read, ``load_environment`` and
    :func:`bilinear_setup` on ``path``, after a warm-up on a small map; print one JSON object."""
    import resource

    import OpenImageIO as oiio

    from domega.environment import EnvironmentMap
    from domega.environment.io import load_environment
    from domega.sphere import LatLong

    small = EnvironmentMap(LatLong(64, 32), np.ones((64 * 32, 3), dtype=np.float32))
    bilinear_setup(small)  # compiled or loaded

    def oiio_read():
        inp = oiio.ImageInput.open(path)
        px = inp.read_image(0, 0, 0, 3, oiio.FLOAT)
        inp.close()
        return px

    oiio_read()  # the page cache
    rows = {}
    for name, fn in (("OpenImageIO read", oiio_read), ("load_environment", lambda: load_environment(path, warn=False))):
        load = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        value = fn()
        rows[name] = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "load": load}
    env = value
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    setup = bilinear_setup(env)
    rows["bilinear 2x2 set-up"] = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "load": load}
    del setup
    print(json.dumps({"rows": rows, "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))


def bench_bilinear(width: int, folder: Path, cache: Path, before: str | None) -> tuple[list[dict], list[dict]]:
    """``--rows bilinear``: the bilinear reading's set-up (in a child) and a whole-process bilinear
    reference render, with this tree and (``before``) an older one's ``src``, side by side. Returns
    (rows for the full-size table, rows for the before/after table)."""
    path = make_map(width, folder)
    size, cells = f"{width}x{width // 2}", width * (width // 2)
    res = SPHERE[width]
    trees = [("after", str(REPO / "src"))] + ([("before", before)] if before else [])
    main_rows, pairs = [], []
    for label, src in trees:
        env = {**os.environ, "DOMEGA_CACHE": str(cache / label), "PYTHONPATH": src}
        what = "render_bilinear" if label == "after" else "bilinear"
        out = {"tree": label, "size": size}
        if not fits(what, cells):
            out["note"] = too_big(what, cells)
            pairs.append(out)
            continue
        r = _popen_wait4([sys.executable, __file__, "--child-bilinear", str(path)], env)
        if r["code"] != 0:
            out["note"] = "failed: " + r["err"].strip().splitlines()[-1][:200]
            pairs.append(out)
            continue
        steps = json.loads(r["out"].strip().splitlines()[-1])
        out["read"], out["setup"], out["steps_rss"] = steps["rows"]["OpenImageIO read"], steps["rows"][
            "bilinear 2x2 set-up"], steps["rss"]
        img = folder / f"bil_{label}_{width}.exr"
        warm = [sys.executable, "-m", "domega", "render", str(folder / "sky_512x256.exr"), "--model", "bilinear",
                "--brdf", BRDF, "--res", "8", "-o", str(folder / "warm_bil.exr")]
        subprocess.run(warm, env=env, check=True, capture_output=True)  # kernels compiled, outside the timing
        shutil.rmtree(cache / label / "setup", ignore_errors=True)  # an empty set-up cache
        w = _popen_wait4([sys.executable, "-m", "domega", "render", str(path), "--model", "bilinear", "--brdf", BRDF,
                          "--res", str(res), "-o", str(img)], env)
        if w["code"] != 0:
            out["note"] = "render failed: " + w["err"].strip().splitlines()[-1][:200]
        else:
            out["render"] = w
        pairs.append(out)
        if label == "after":
            read = out["read"]
            s = out["setup"]
            main_rows.append({"size": size, "row": "quadrature, bilinear 2x2", "cpu": s["cpu"], "wall": s["wall"],
                              "load": s["load"], "ratio": s["wall"] / read["wall"],
                              "ratio_cpu": s["cpu"] / max(read["cpu"], 1e-9)})
            if "render" in out:
                main_rows.append({"size": size, "row": f"`domega render --model bilinear` reference, {res}x{res} sphere",
                                  "cpu": w["cpu"], "wall": w["wall"], "load": w["load"], "rss": w["rss"],
                                  "budget": 4 * 12 * cells + 1e9})
    a = folder / f"bil_after_{width}.exr"
    b = folder / f"bil_before_{width}.exr"
    if a.exists() and b.exists():
        pairs[0]["error_vs_before"] = rel_l2(a, b)
    for f in (a, b):
        f.unlink(missing_ok=True)
    return main_rows, pairs


def bilinear_table(info: dict, pairs: list[dict], before: str | None) -> str:
    lines = [
        "## Full-size maps: the bilinear reading streamed (`bench/bench_scale.py --rows bilinear`)",
        "",
        f"Measured {info['date']} on {info['cpu']} ({info['vector']} vectors), {info['cores']} cores, {info['ram']} "
        f"RAM; Python {info['python']}, NumPy {info['numpy']}, Numba {info['numba']}; 1-minute load at the start "
        f"{info['load']:.2f}. Maps: the shared `sky.exr` bilinearly upsampled (as the full-size table). `after` is "
        "this tree (the bilinear reading of a lat-long map summed in place, CONV-STREAM), `before` "
        + (f"the tree at `{before}` (`git archive main`)" if before else "not run (no `--before`)") +
        ": its bilinear reading materialised float64 arrays (48 bytes a sub-cell) and took the k-d tiling. "
        "Set-up: `quadrature(env, 'bilinear')` and what the reference builds before its sum (after: the "
        "sub-cell grid's tiles and cones; before: the arrays and the k-d tiling), timed in a child process after "
        "a warm-up, against OpenImageIO's read of the same file in that process. Render: the whole process "
        f"`domega render MAP --model bilinear --brdf {BRDF} --res N` with a warm kernel cache and an empty "
        "set-up cache (N per row as the full-size table's renders), its peak RSS from `/usr/bin/time -v`; "
        "the error column is the after image's relative L2 difference from the before image. A tree whose "
        f"process would hold more than {MAX_BYTES / 1e9:.1f} GB is not run. Regenerate: `python bench/bench_scale.py "
        "--rows bilinear --sizes 512,2048,4096,8192 --before /tmp/before/src`.",
        "",
        "| map | tree | read s (wall) | set-up CPU-s | set-up wall s | set-up / read (wall) | set-up load "
        "| render CPU-s | render wall s | render peak RSS (GB) | render load | rel. L2 vs before | note |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in pairs:
        if "read" not in r:
            lines.append(f"| {r['size']} | {r['tree']} | | | | | | | | | | | {r.get('note', '')} |")
            continue
        s, w = r["setup"], r.get("render")
        rend = (f"{w['cpu']:.2f} | {w['wall']:.2f} | {w['rss'] / 1e9:.2f} | {w['load']:.2f}" if w else " | | | ")
        err = f"{r['error_vs_before']:.1e}" if "error_vs_before" in r else ""
        lines.append(f"| {r['size']} | {r['tree']} | {r['read']['wall']:.3f} | {s['cpu']:.3f} | {s['wall']:.3f} | "
                     f"{s['wall'] / r['read']['wall']:.2f} | {s['load']:.2f} | {rend} | {err} | {r.get('note', '')} |")
    return "\n".join(lines) + "\n"


# ---- the table ------------------------------------------------------------------------------------


def rel_l2(a_path: Path, b_path: Path) -> float:
    from domega.environment.io import read_image

    a, b = read_image(a_path).astype(np.float64), read_image(b_path).astype(np.float64)
    return float(np.sqrt(((a - b) ** 2).sum() / max((b ** 2).sum(), 1e-300)))


def bench_size(width: int, folder: Path, cache: Path, quick: bool, only: str = "all",
               baseline: Path | None = None) -> list[dict]:
    path = make_map(width, folder)
    py = sys.executable
    env = {**os.environ, "DOMEGA_CACHE": str(cache), "PYTHONPATH": str(REPO / "src")}
    size = f"{width}x{width // 2}"
    rows = []
    if only == "render":
        return _render_rows(width, path, folder, env, rows)
    if only == "cut":
        _render_rows(width, path, folder, env, rows)
        return _cut_row(width, path, folder, env, rows)
    if only == "commands":
        return _command_rows(width, path, folder, cache, env, rows, baseline)
    _step_rows(width, path, env, quick, rows)
    if only == "steps":
        if baseline is not None:  # the same child under the other tree, right after: rows marked (baseline)
            _step_rows(width, path, {**env, "PYTHONPATH": str(baseline / "src")}, quick, rows, " (baseline)")
        return rows
    read = next(r for r in rows if r["row"] == READ_ROW)
    budget = 4 * 12 * width * (width // 2) + 1e9  # item 7: 4x the float32 map + 1 GB
    cells = width * (width // 2)

    def whole(name, argv, clear=True, what=None, **extra):
        if what is not None and not fits(what, cells):
            rows.append({"size": size, "row": name, "note": too_big(what, cells)})
            return None
        if clear:
            shutil.rmtree(cache / "setup", ignore_errors=True)
        res = _popen_wait4([py, "-m", "domega", *map(str, argv)], env)
        if res["code"] != 0:
            rows.append({"size": size, "row": name, "note": "failed: " + res["err"].strip().splitlines()[-1][:200]})
            return None
        rows.append({"size": size, "row": name, "cpu": res["cpu"], "wall": res["wall"], "load": res["load"],
                     "rss": res["rss"], "budget": budget, **extra})
        return res

    whole("`domega --version`", ["--version"])
    version = rows[-1]["wall"]
    whole("`domega info`", ["info", path], what="info", floor=3 * read["wall"] + version + 1)
    whole("`domega lights --method median_cut --count 256`",
          ["lights", path, "--method", "median_cut", "--count", "256", "-o", folder / "l.json"], what="lights",
          floor=4 * read["wall"] + version + 2)
    if not quick:
        res = SPHERE[width]
        ref, cut = folder / f"ref_{width}.exr", folder / f"cut_{width}.exr"
        whole(render_row(width), ["render", path, "--brdf", BRDF, "--res", res, "-o", ref], what="render")
        r = whole(f"`domega render --estimator cut`, {res}x{res} sphere",
                  ["render", path, "--brdf", BRDF, "--res", res, "--estimator", "cut", "-o", cut], what="cut")
        if r is not None and ref.exists():
            rows[-1]["error"] = rel_l2(cut, ref)
    return rows


def _step_rows(width: int, path: Path, env: dict, quick: bool, rows: list[dict], mark: str = "") -> list[dict]:
    """The step rows of one map: :func:`child_steps` in a child of its own (``env``: its tree and threads)."""
    size = f"{width}x{width // 2}"
    r = _popen_wait4([sys.executable, __file__, "--child-steps", str(path)] + ([] if quick else ["--bilinear"]), env)
    if r["code"] != 0:
        raise SystemExit(f"steps at {size} failed:\n{r['err']}")
    steps = json.loads(r["out"].strip().splitlines()[-1])
    read = steps["rows"][READ_ROW]
    for name, s in steps["rows"].items():
        if "refused" in s:
            rows.append({"size": size, "row": name + mark, "note": s["refused"]})
            continue
        rows.append({"size": size, "row": name + mark, "cpu": s["cpu"], "wall": s["wall"], "load": s["load"],
                     "ratio": s["wall"] / read["wall"], "ratio_cpu": s["cpu"] / max(read["cpu"], 1e-9)})
    rows.append({"size": size, "row": PROCESS_ROW + mark, "rss": steps["rss"], "wall": r["wall"], "cpu": r["cpu"],
                 "load": r["load"]})
    return rows


def merge_steps(text: str, new_lines: list[str]) -> str:
    """``text`` (the section) with each map's step rows replaced by those of ``new_lines`` for the maps they
    cover, at the top of the map's rows: the rows of the same name, the older runs' ``OLD_STEP_ROWS`` and
    any step row marked "(baseline)" go; the other rows (the commands', and a step not run this time, such
    as the bilinear quadrature under ``--quick``) are kept as they are, after them."""
    def key(line):
        cells = line.split("|")
        return cells[1].strip(), cells[2].strip()

    maps = {key(line)[0] for line in new_lines}
    measured = {m: {key(line)[1] for line in new_lines if key(line)[0] == m} | set(OLD_STEP_ROWS) for m in maps}
    base = lambda row: row[:-len(" (baseline)")] if row.endswith(" (baseline)") else row  # noqa: E731
    lines = text.splitlines()
    table = [i for i, line in enumerate(lines) if line.startswith("| ") and not line.startswith("| map ")]
    if not table:
        return text
    first, last = table[0], table[-1]
    body = lines[first:last + 1]
    order = []  # the maps in the table's order, then new ones
    for line in body + new_lines:
        if key(line)[0] not in order:
            order.append(key(line)[0])
    out = []
    for m in order:
        if m in maps:
            out += [line for line in new_lines if key(line)[0] == m]
            out += [line for line in body if key(line)[0] == m and key(line)[1] not in measured[m]
                    and not (key(line)[1] != base(key(line)[1]) and base(key(line)[1]) in STEP_ROWS)]
        else:
            out += [line for line in body if key(line)[0] == m]
    return "\n".join(lines[:first] + out + lines[last + 1:]) + "\n"


def child_read(path: str) -> None:
    """In a child: OpenImageIO's read of ``path`` alone, warm (read once before); print one JSON object."""
    import OpenImageIO as oiio

    def read():
        inp = oiio.ImageInput.open(path)
        px = inp.read_image(0, 0, 0, 3, oiio.FLOAT)
        inp.close()
        return px

    del_ = read()  # the page cache, as the steps' child does
    del del_
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    read()
    print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "load": load}))


def _command_rows(width: int, path: Path, folder: Path, cache: Path, env: dict, rows: list[dict],
                  baseline: Path | None) -> list[dict]:
    """``--rows commands``: OpenImageIO's read, ``domega --version``, ``domega info`` and ``domega lights
    --method median_cut --count 256`` as whole processes, side by side, and with ``--baseline`` the same two
    commands of another source tree right after each (rows marked "(baseline)")."""
    size, cells = f"{width}x{width // 2}", width * (width // 2)
    budget = 4 * 12 * cells + 1e9
    r = _popen_wait4([sys.executable, __file__, "--child-read", str(path)], env)
    if r["code"] != 0:
        raise SystemExit(f"read at {size} failed:\n{r['err']}")
    read = json.loads(r["out"].strip().splitlines()[-1])
    rows.append({"size": size, "row": "OpenImageIO read (beside the command rows)", "cpu": read["cpu"], "wall": read["wall"], "load": read["load"],
                 "ratio": 1.0, "ratio_cpu": 1.0})
    trees = [("", env)]
    if baseline is not None:
        trees.append((" (baseline)", {**env, "PYTHONPATH": str(baseline / "src"), "DOMEGA_CACHE": str(cache) + "-baseline"}))

    def whole(name, argv, what, tree_env, **extra):
        if what is not None and not fits(what, cells):
            rows.append({"size": size, "row": name, "note": too_big(what, cells)})
            return None
        shutil.rmtree(Path(tree_env["DOMEGA_CACHE"]) / "setup", ignore_errors=True)
        res = _popen_wait4([sys.executable, "-m", "domega", *map(str, argv)], tree_env)
        if res["code"] != 0:
            rows.append({"size": size, "row": name, "note": "failed: " + res["err"].strip().splitlines()[-1][:200]})
            return None
        rows.append({"size": size, "row": name, "cpu": res["cpu"], "wall": res["wall"], "load": res["load"],
                     "rss": res["rss"], "budget": budget, **extra})
        return res

    whole("`domega --version`", ["--version"], None, env)
    version = rows[-1]["wall"]
    for mark, tree_env in trees:
        whole("`domega info`" + mark, ["info", path], "info", tree_env, floor=3 * read["wall"] + version + 1)
    for mark, tree_env in trees:
        whole("`domega lights --method median_cut --count 256`" + mark,
              ["lights", path, "--method", "median_cut", "--count", "256", "-o", folder / f"l{len(mark)}.json"], "lights",
              tree_env, floor=4 * read["wall"] + version + 2)
    return rows


def render_row(width: int) -> str:
    res = SPHERE[width]
    return f"`domega render` box reference, {res}x{res} sphere"


def _render_rows(width: int, path: Path, folder: Path, env: dict, rows: list[dict]) -> list[dict]:
    """``--rows render``: the box reference's whole-process render alone (the map read in place)."""
    size, cells = f"{width}x{width // 2}", width * (width // 2)
    name = render_row(width)
    if not fits("render", cells):
        rows.append({"size": size, "row": name, "note": too_big("render", cells)})
        return rows
    res = _popen_wait4([sys.executable, "-m", "domega", "render", str(path), "--brdf", BRDF, "--res", str(SPHERE[width]),
                        "-o", str(folder / f"ref_{width}.exr")], env)
    if res["code"] != 0:
        rows.append({"size": size, "row": name, "note": "failed: " + res["err"].strip().splitlines()[-1][:200]})
        return rows
    rows.append({"size": size, "row": name, "cpu": res["cpu"], "wall": res["wall"], "load": res["load"],
                 "rss": res["rss"], "budget": 4 * 12 * cells + 1e9})
    return rows


def _cut_row(width: int, path: Path, folder: Path, env: dict, rows: list[dict]) -> list[dict]:
    """``--rows cut``: the cut's whole-process render after the reference's (``_render_rows``), with its
    relative L2 error against that reference image."""
    size, cells, res = f"{width}x{width // 2}", width * (width // 2), SPHERE[width]
    name = f"`domega render --estimator cut`, {res}x{res} sphere"
    if not fits("cut", cells):
        rows.append({"size": size, "row": name, "note": too_big("cut", cells)})
        return rows
    ref, cut = folder / f"ref_{width}.exr", folder / f"cut_{width}.exr"
    r = _popen_wait4([sys.executable, "-m", "domega", "render", str(path), "--brdf", BRDF, "--res", str(res),
                      "--estimator", "cut", "-o", str(cut)], env)
    if r["code"] != 0:
        rows.append({"size": size, "row": name, "note": "failed: " + r["err"].strip().splitlines()[-1][:200]})
        return rows
    rows.append({"size": size, "row": name, "cpu": r["cpu"], "wall": r["wall"], "load": r["load"], "rss": r["rss"],
                 "budget": 4 * 12 * cells + 1e9, "error": rel_l2(cut, ref) if ref.exists() else None})
    return rows


def merge_rows(text: str, new_lines: list[str]) -> str:
    """``text`` (the section) with each of ``new_lines`` in place of the table line of the same map and
    row, or after that map's last line when it has none (``--rows``: the other rows are kept)."""
    lines = text.splitlines()
    for line in new_lines:
        key = line.split("|")[1:3]
        at = [i for i, old in enumerate(lines) if old.startswith("|") and old.split("|")[1:3] == key]
        if at:
            lines[at[0]] = line
            continue
        same_map = [i for i, old in enumerate(lines) if old.startswith("|") and old.split("|")[1:2] == key[:1]]
        lines.insert(same_map[-1] + 1 if same_map else len(lines), line)
    return "\n".join(lines) + "\n"


def table(info: dict, rows: list[dict], sizes) -> str:
    def f(v, fmt):
        return "" if v is None else format(v, fmt)

    lines = [
        "## Full-size maps (`bench/bench_scale.py`)",
        "",
        f"Measured {info['date']} on {info['cpu']} ({info['vector']} vectors, from /proc/cpuinfo), {info['cores']} "
        f"cores, {info['ram']} RAM; Python {info['python']}, NumPy {info['numpy']}, Numba {info['numba']}. "
        f"1-minute load average at the start {info['load']:.2f} (per row in the table: the machine is shared, "
        "so CPU seconds, user + sys of all threads, are the figure to compare). Maps: the shared `sky.exr` "
        "bilinearly upsampled, half-float ZIP EXR. Steps are timed inside one process per size (kernels "
        "compiled beforehand); commands are whole processes with a warm kernel cache and an empty set-up "
        f"cache; renders use `--brdf {BRDF}` on the sphere size given. The ratios are a step's CPU and wall "
        "time over OpenImageIO's read of the same file (the issue's yardstick: steps <= 1, tree and tiling "
        "<= 0.5); the RSS budget is item 7's 4x the map's float32 size + 1 GB; the wall floor is item 1's "
        "for whole processes (`info` 3x the read + start-up + 1 s, `lights` 4x the read + start-up + 2 s, "
        "start-up being `domega --version`'s wall time). A measurement whose process would hold more than "
        f"{MAX_BYTES / 1e9:.1f} GB (bytes per cell as measured, `BYTES_PER_CELL` in the bench) is not run on this shared machine. "
        "Re-run with `python bench/bench_scale.py` (`--sizes 512,2048`, `--quick`).",
        "",
        "| map | row | CPU-s | wall s | CPU / read CPU | wall / read wall | 1-min load | peak RSS (GB) "
        "| RSS budget (GB) | wall floor (s) | error |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        if "note" in r:
            lines.append(f"| {r['size']} | {r['row']} | | | | | | | | | {r['note']} |")
            continue
        lines.append(f"| {r['size']} | {r['row']} | {f(r.get('cpu'), '.3f')} | {f(r.get('wall'), '.3f')} "
                     f"| {f(r.get('ratio_cpu'), '.2f')} | {f(r.get('ratio'), '.2f')} | {f(r.get('load'), '.2f')} "
                     f"| {f(r['rss'] / 1e9 if 'rss' in r else None, '.2f')} "
                     f"| {f(r['budget'] / 1e9 if 'budget' in r else None, '.2f')} | {f(r.get('floor'), '.2f')} "
                     f"| {f(r.get('error'), '.2e')} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)), help="map widths (default all five)")
    ap.add_argument("--quick", action="store_true", help="no renders, no bilinear quadrature")
    ap.add_argument("--no-write", action="store_true", help="print only; do not update docs/BENCHMARKS.md")
    ap.add_argument("--keep", default=None, help="folder for the upsampled maps (kept; default a temporary one)")
    ap.add_argument("--rows", choices=("all", "steps", "render", "cut", "commands", "bilinear"), default="all",
                    help="steps: only the set-up steps (one child per size), merged into the table in place (each "
                         "map's step rows replaced, the others kept; with --baseline the same child under that tree "
                         "right after, rows marked (baseline)); render: only the box reference's whole-process render rows, merged into the table in place; "
                         "cut: the box reference's and the cut's whole-process render rows (the cut's error against "
                         "that reference), merged likewise; "
                         "commands: only OpenImageIO's read, --version, info and lights, merged likewise; "
                         "bilinear: only the bilinear reading's rows (set-up and a whole-process render), merged in, and "
                         "its own before/after section")
    ap.add_argument("--threads", type=int, default=None, help="NUMBA_NUM_THREADS for every child (1: single-thread "
                    "CPU-s, the figure to compare under load)")
    ap.add_argument("--baseline", default=None, help="with --rows commands or steps: another source tree (e.g. `git archive main` "
                    "unpacked) whose info and lights run right after this tree's, rows marked (baseline)")
    ap.add_argument("--before", default=None,
                    help="with --rows bilinear: the src folder of an older tree, run side by side (git archive main)")
    ap.add_argument("--child-read", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-bilinear", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-steps", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--bilinear", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_steps:
        child_steps(args.child_steps, args.bilinear)
        return 0
    if args.child_read:
        child_read(args.child_read)
        return 0
    if args.child_bilinear:
        child_bilinear(args.child_bilinear)
        return 0
    baseline = Path(args.baseline).resolve() if args.baseline else None
    if args.threads:
        os.environ["NUMBA_NUM_THREADS"] = str(args.threads)  # every child inherits it
    sizes = [int(s) for s in args.sizes.split(",")]
    model, vector = cpu_flags()
    info = {**machine_basics(), "cpu": model, "vector": vector}
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="domega-scale-"))
    folder.mkdir(parents=True, exist_ok=True)
    cache = Path(tempfile.mkdtemp(prefix="domega-scale-cache-"))
    rows = []
    try:
        # Warm the kernel cache (the reference and the cut for BRDF) on the smallest map.
        warm = make_map(512, folder)
        env = {**os.environ, "DOMEGA_CACHE": str(cache), "PYTHONPATH": str(REPO / "src")}
        if args.rows == "bilinear":
            return bilinear_main(info, sizes, folder, cache, args)
        if args.rows == "commands":  # the kernels info and lights use, for each tree
            for tree in [env] + ([{**env, "PYTHONPATH": str(baseline / "src"), "DOMEGA_CACHE": str(cache) + "-baseline"}]
                                 if baseline else []):
                for argv in (["info", str(warm)], ["lights", str(warm), "--method", "median_cut", "--count", "256",
                                                   "-o", str(folder / "warm.json")]):
                    subprocess.run([sys.executable, "-m", "domega", *argv], env=tree, check=True, capture_output=True)
        for extra in ([], ["--estimator", "cut"])[:0 if args.rows in ("commands", "steps") else 1 if args.rows == "render"
                                                   else 2]:
            subprocess.run([sys.executable, "-m", "domega", "render", str(warm), "--brdf", BRDF, "--res", "8",
                            "-o", str(folder / "warm.exr"), *extra], env=env, check=True, capture_output=True)
        for width in sizes:
            if width >= 16384 and available() < BIG_FREE:
                rows.append({"size": f"{width}x{width // 2}", "row": "(skipped)",
                             "note": f"{available() / 1e9:.1f} GB available, {BIG_FREE / 1e9:.0f} GB needed"})
                continue
            t0 = time.perf_counter()
            rows += bench_size(width, folder, cache, args.quick, args.rows, baseline)
            print(f"{width}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
            if not args.no_write:  # after every size: a long run that is stopped keeps what it measured
                write(info, rows, sizes, args.rows)
            for map_file in folder.glob("sky_*.exr"):
                if not args.keep and map_file.name != warm.name:
                    map_file.unlink()
    finally:
        shutil.rmtree(cache, ignore_errors=True)
        shutil.rmtree(str(cache) + "-baseline", ignore_errors=True)
        if not args.keep:
            shutil.rmtree(folder, ignore_errors=True)
    text = table(info, rows, sizes)
    print(text)
    if not args.no_write:
        write(info, rows, sizes, args.rows)
        print(f"updated {DOC}", file=sys.stderr)
    return 0


BIL_BEGIN, BIL_END = "<!-- bench_scale_bilinear:begin -->", "<!-- bench_scale_bilinear:end -->"


def bilinear_main(info: dict, sizes, folder: Path, cache: Path, args) -> int:
    """``--rows bilinear``: per size, :func:`bench_bilinear`; the full-size table's bilinear rows merged
    in place, and the before/after section."""
    rows, pairs = [], []
    for width in sizes:
        if width >= 16384 and available() < BIG_FREE:
            pairs.append({"size": f"{width}x{width // 2}", "tree": "(skipped)",
                          "note": f"{available() / 1e9:.1f} GB available, {BIG_FREE / 1e9:.0f} GB needed"})
            continue
        t0 = time.perf_counter()
        new_rows, new_pairs = bench_bilinear(width, folder, cache, args.before)
        rows += new_rows
        pairs += new_pairs
        print(f"{width}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        if not args.no_write:  # after every size
            write(info, rows, sizes, "bilinear")
            write_bilinear(info, pairs, args.before)
    print(table(info, rows, sizes))
    print(bilinear_table(info, pairs, args.before))
    return 0


def write_bilinear(info: dict, pairs: list[dict], before: str | None) -> None:
    """The before/after section: this run's rows merged into the table already there (by map and
    tree), so a run of one size (16384 alone, say) keeps the others."""
    text = bilinear_table(info, pairs, before)
    doc = DOC.read_text()
    if BIL_BEGIN in doc and BIL_END in doc:
        old = doc[doc.index(BIL_BEGIN) + len(BIL_BEGIN):doc.index(BIL_END)].strip("\n") + "\n"
        new_lines = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| map ")]
        text = merge_rows(old, new_lines)
    replace_section(BIL_BEGIN, BIL_END, text, DOC)


def write(info: dict, rows: list[dict], sizes, only: str) -> None:
    """The section: the whole table, or (``--rows render``) the existing one with these rows merged in."""
    text = table(info, rows, sizes)
    if only != "all":
        doc = DOC.read_text()
        if BEGIN in doc and END in doc:
            old = doc[doc.index(BEGIN) + len(BEGIN):doc.index(END)].strip("\n") + "\n"
            new_lines = [line for line in text.splitlines()[text.splitlines().index(
                "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|") + 1:] if line.startswith("|")]
            text = merge_steps(old, new_lines) if only == "steps" else merge_rows(old, new_lines)
    replace_section(BEGIN, END, text, DOC)


if __name__ == "__main__":
    raise SystemExit(main())
