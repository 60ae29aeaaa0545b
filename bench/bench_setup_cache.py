"""The set-up cache (domega.environment.cache): the reference's k-d tiling and the cut's light tree,
cold (built, then written), loaded from the disk (a new Quadrature object, as a second process
sees it: its content hashed, the file read and verified; the best of three) and from the in-process
memo.

``sky.exr`` box-upsampled (every pixel repeated f x f) to each size. Wall and CPU seconds
(``time.process_time``: user + sys of every thread). The cache root is a fresh temporary folder.
Also the small sizes with the disk forced on (SMALL = 0), which sets ``SMALL``.

    python bench/bench_setup_cache.py [2048x1024 4096x2048 ...]
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HDRI = Path(os.environ.get("DOMEGA_HDRI", "/work/shared/data/hdri"))


def timed(f):
    w0, c0 = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - w0, time.process_time() - c0


def main(sizes: list[str]) -> None:
    os.environ["DOMEGA_CACHE"] = tempfile.mkdtemp(prefix="domega-bench-setup-")
    from domega.environment import EnvironmentMap, Quadrature, quadrature
    from domega.environment import cache as setup_cache
    from domega.environment.io import load_environment
    from domega.estimator import reference as ref
    from domega.selection import tree as tr
    from domega.sphere import LatLong

    base = load_environment(HDRI / "sky.exr", warn=False)
    img = base.image
    print(f"cache root {os.environ['DOMEGA_CACHE']}; sky.exr {img.shape[1]}x{img.shape[0]}; "
          f"SMALL = {setup_cache.SMALL} points; load average {os.getloadavg()[0]:.2f}")
    print("| map | K | step | cold wall s | cold CPU s | disk wall s | disk CPU s | memo wall s | file MiB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for size in sizes:
        w, h = (int(x) for x in size.split("x"))
        if w >= img.shape[1]:
            f = w // img.shape[1]
            env = EnvironmentMap.from_image(LatLong(w, h), np.repeat(np.repeat(img, f, axis=0), f, axis=1))
        else:
            f = img.shape[1] // w
            env = EnvironmentMap.from_image(LatLong(w, h), img.reshape(h, f, w, f, 3).mean(axis=(1, 3)))
        quad = quadrature(env)
        small = setup_cache.SMALL
        setup_cache.SMALL = 0  # the disk on at every size, to measure it
        fresh = Quadrature(quad.directions.copy(), quad.irradiance.copy(), quad.model, quad.source)
        _, hw, hc = timed(lambda: setup_cache.quadrature_digest(fresh))
        print(f"| {w}x{h} | {quad.size} | content hash | {hw:.3f} | {hc:.3f} | | | | |", flush=True)
        for step, run, kind in (("tiling", lambda q: ref._tiling(q, ref.TILE), "tiling"),
                                ("light tree", lambda q: tr.quadrature_tree(q), "tree")):
            q1 = Quadrature(quad.directions, quad.irradiance, quad.model, quad.source)
            _, cw, cc = timed(lambda: run(q1))
            _, mw, _ = timed(lambda: run(q1))
            disk = []
            for _ in range(3):  # the best of three fresh reads (a new object each: hashed, read, verified)
                tr._by_digest.clear()
                q2 = Quadrature(quad.directions.copy(), quad.irradiance.copy(), quad.model, quad.source)
                disk.append(timed(lambda: run(q2))[1:])
            dw, dc = min(disk)
            mib = sum(p.stat().st_size for p in setup_cache.setup_dir().glob(f"{kind}-*")) / 2**20
            print(f"| {w}x{h} | {quad.size} | {step} | {cw:.3f} | {cc:.3f} | {dw:.3f} | {dc:.3f} | {mw:.6f} "
                  f"| {mib:.1f} |", flush=True)
            for p in setup_cache.setup_dir().glob(f"{kind}-*"):
                p.unlink()
        setup_cache.SMALL = small
    print(f"load average {os.getloadavg()[0]:.2f}")
    shutil.rmtree(os.environ["DOMEGA_CACHE"], ignore_errors=True)  # up to 2 GB of entries at 4096x2048


if __name__ == "__main__":
    main(sys.argv[1:] or ["128x64", "256x128", "512x256", "2048x1024"])
