"""The default test suite's time: ``python -m pytest -n 2 tests`` as .ci/run runs it.

Runs the suite of a source tree (``--tree``, default this checkout; ``git archive main | tar -x -C
/tmp/before-suite`` gives main's) with its own ``src`` on PYTHONPATH, under a fresh kernel cache
(``DOMEGA_CACHE`` a new temporary folder, and Numba's ``__pycache__`` index and data files of
``src`` removed, so every kernel compiles as on a fresh clone), or with ``--cache DIR`` a cache
already filled (warm: the run time without compilation). Prints wall, user + sys CPU seconds of
pytest and everything it started (``resource.getrusage(RUSAGE_CHILDREN)``), the 1-minute load
average before and after, the idle estimate (CPU / 2: two workers on two idle cores, ignoring the
serial tail) and the files and tests that take longest (the sums of pytest's ``--durations``
lines, set-up and call: seconds of wall on a loaded machine, so read them as shares).

    python bench/bench_suite.py [--tree /tmp/before-suite] [--cache DIR] [--json out.json] [-- FILES...]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINE = re.compile(r"^\s*([\d.]+)s (setup|call|teardown)\s+(\S+?)::(\S.*)$")


def clear_numba_cache(src: Path) -> int:
    """Remove Numba's on-disk cache of the functions in ``src`` (``cache=True``); the count."""
    n = 0
    for p in list(src.rglob("__pycache__/*.nbi")) + list(src.rglob("__pycache__/*.nbc")):
        p.unlink()
        n += 1
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", type=Path, default=ROOT, help="the checkout whose tests and src run")
    ap.add_argument("--cache", type=Path, default=None, help="a kernel cache already filled (a warm run)")
    ap.add_argument("--workers", default="2")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("files", nargs="*", default=["tests"])
    a = ap.parse_args()
    tree = a.tree.resolve()
    cold = a.cache is None
    cache = Path(tempfile.mkdtemp(prefix="domega-suite-")) if cold else a.cache
    removed = clear_numba_cache(tree / "src") if cold else 0
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "DOMEGA_CACHE": str(cache)}
    cmd = [sys.executable, "-m", "pytest", "-n", a.workers, "-q", "-p", "no:cacheprovider", "--durations=0",
           *a.files]
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = ru.ru_utime + ru.ru_stime
    per_file: dict[str, float] = defaultdict(float)
    per_test: list[tuple[float, str, str]] = []
    for line in p.stdout.splitlines():
        m = LINE.match(line)
        if m:
            s, phase, path, name = float(m[1]), m[2], m[3], m[4]
            per_file[path] += s
            per_test.append((s, phase, f"{path}::{name}"))
    summary = p.stdout.strip().splitlines()[-1] if p.stdout.strip() else ""
    total = sum(per_file.values()) or 1.0
    print(f"tree {tree}; kernel cache {'cold (fresh ' + str(cache) + f', {removed} Numba files of src removed)' if cold else 'warm ' + str(cache)}")
    print(f"`{' '.join(cmd[1:])}`: rc {p.returncode}; {summary}")
    print(f"wall {wall:.0f} s; CPU (user+sys) {cpu:.0f} s ({ru.ru_utime:.0f} + {ru.ru_stime:.0f}); "
          f"CPU/2 {cpu / 2:.0f} s; load average {load0:.2f} -> {load1:.2f}")
    print("\n| file | s (durations) | share | est. CPU s |\n|---|---|---|---|")
    for path, s in sorted(per_file.items(), key=lambda kv: -kv[1])[:a.top]:
        print(f"| {path} | {s:.0f} | {100 * s / total:.1f}% | {cpu * s / total:.0f} |")
    print("\n| test | phase | s |\n|---|---|---|")
    for s, phase, name in sorted(per_test, reverse=True)[:a.top]:
        print(f"| {name[:110]} | {phase} | {s:.1f} |")
    if a.json:
        a.json.write_text(json.dumps({"tree": str(tree), "cold": cold, "cache": str(cache), "rc": p.returncode,
                                      "summary": summary, "wall_s": wall, "cpu_s": cpu, "load": [load0, load1],
                                      "per_file": per_file, "per_test": per_test}, indent=1))
    if p.returncode:
        print(p.stdout[-3000:], p.stderr[-2000:], file=sys.stderr)


if __name__ == "__main__":
    main()
