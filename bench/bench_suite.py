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

    python bench/bench_suite.py [--tree /tmp/before-suite] [--cache DIR] [--json out.json] [--compiles]
                                [-- FILES...]

``--compiles``: every Python process of the run (pytest's workers, the CLI subprocesses, Dask's
workers) logs each Numba compilation and on-disk cache load with the test that was running
(``bench/compile_log/sitecustomize.py``); the report adds the compile CPU seconds per file and per
kernel, the number of distinct specialisations (function, signature) compiled, and those compiled
more than once (in two processes: two workers at once, or a subprocess before the cache held it).
"""

from __future__ import annotations

import argparse
import hashlib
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


def _kernel(module: str) -> str:
    """A generated module's template (``domega_cut_<hash>`` -> ``gen:cut``), else the module."""
    return "gen:" + module.split("_")[1] if module.startswith("domega_") else module


_F32 = "(Array(float32, 2"  # a signature whose first argument is a float32 map


def _workers(recs: list) -> set:
    """The pids of pytest's workers: ``-c`` processes (execnet), or in a log without ``argv`` the
    processes that ran tests of three files or more (a subprocess runs inside one test)."""
    files: dict[int, set] = defaultdict(set)
    argv: dict[int, str] = {}
    for r in recs:
        files[r["pid"]].add(r["test"].split("::")[0])
        if "argv" in r:
            argv[r["pid"]] = r["argv"]
    return {p for p in files if (argv[p] == "-c" if p in argv else len(files[p]) >= 3)}


def repeats(recs: list) -> dict:
    """The outermost compilations of a specialisation (module, function, signature) after its first,
    by cause: ``concurrent`` (it began before an earlier one in another process had ended: neither
    could find the other's cache), ``later`` (it began after: the cache was missed or not written),
    ``own cache`` (a process with another ``DOMEGA_CACHE``: a test's cold cache), ``unknown`` (no
    time stamp); and per process kind (pytest's workers, the processes they start) the
    CPU-s of such repeats against all compile CPU-s there. Each value (CPU-s, count)."""
    workers = _workers(recs)
    by: dict[tuple, list] = defaultdict(list)
    for r in recs:
        if r["kind"] == "compile" and r["depth"] == 0:
            by[(r["module"], r["name"], r["sig"])].append(r)
    out = {k: [0.0, 0] for k in ("concurrent", "later", "own cache", "unknown")}
    kind = {"workers": [0.0, 0.0], "children": [0.0, 0.0]}
    for v in by.values():
        v.sort(key=lambda r: r.get("t", 0.0) - r["wall"])
        for i, r in enumerate(v):
            k = kind["workers" if r["pid"] in workers else "children"]
            k[1] += r["cpu"]
            if i == 0 or all(q["pid"] == r["pid"] for q in v[:i]):
                continue
            if "cache" in r and all(q.get("cache") != r["cache"] for q in v[:i]):
                cause = "own cache"  # a test's private DOMEGA_CACHE (a cold cache on purpose)
            elif "t" not in r or any("t" not in q for q in v[:i]):
                cause = "unknown"
            else:
                begin = r["t"] - r["wall"]
                cause = "concurrent" if any(q["pid"] != r["pid"] and q["t"] > begin for q in v[:i]) else "later"
            out[cause][0] += r["cpu"]
            out[cause][1] += 1
            k[0] += r["cpu"]
    return {**{k: tuple(x) for k, x in out.items()}, **{k: tuple(x) for k, x in kind.items()}}


def report_compiles(log: Path, top: int) -> dict:
    """Print and return the compile log's sums (``--compiles``): the outermost events only (a callee
    compiled inside its caller's typing is in the caller's time)."""
    recs = [json.loads(line) for f in sorted(log.glob("*.jsonl")) for line in f.read_text().splitlines()]
    outer = [r for r in recs if r["depth"] == 0]
    comp = [r for r in outer if r["kind"] == "compile"]
    loads = [r for r in outer if r["kind"] == "load"]
    spec: dict[tuple, list] = defaultdict(list)  # (module, function, signature) -> its compilations
    for r in recs:
        if r["kind"] == "compile":
            spec[(r["module"], r["name"], r["sig"])].append(r)
    twice = {k: v for k, v in spec.items() if len({r["pid"] for r in v}) > 1}
    per_file: dict[str, float] = defaultdict(float)
    per_kernel: dict[str, list] = defaultdict(lambda: [0.0, 0])
    per_test: dict[str, float] = defaultdict(float)
    for r in comp:
        per_file[r["test"].split("::")[0] or "(no test)"] += r["cpu"]
        k = per_kernel[f"{_kernel(r['module'])}.{r['name']}"]
        k[0] += r["cpu"]
        k[1] += 1
        per_test[r["test"] or "(no test)"] += r["cpu"]
    total = sum(r["cpu"] for r in comp)
    dup = sum(r["cpu"] for v in twice.values() for r in v[1:] if r["depth"] == 0)
    print(f"\ncompiles: {len(comp)} outermost ({total:.0f} CPU-s) in {len({r['pid'] for r in recs})} processes; "
          f"{len(spec)} distinct specialisations (function, signature), {len(twice)} compiled in more than one "
          f"process ({dup:.0f} CPU-s of repeats); {len(loads)} cache loads ({sum(r['cpu'] for r in loads):.0f} CPU-s)")
    rep = repeats(recs)
    print(f"repeats by cause: {rep['concurrent'][1]} compiled while another process compiled the same "
          f"({rep['concurrent'][0]:.0f} CPU-s), {rep['later'][1]} after another process had compiled it "
          f"({rep['later'][0]:.0f} CPU-s), {rep['own cache'][1]} in a test's own kernel cache ({rep['own cache'][0]:.0f} CPU-s), "
          f"{rep['unknown'][1]} with no time stamp ({rep['unknown'][0]:.0f} CPU-s); "
          f"in pytest's workers {rep['workers'][0]:.0f} CPU-s of {rep['workers'][1]:.0f} compiled there, "
          f"in the processes they start {rep['children'][0]:.0f} CPU-s of {rep['children'][1]:.0f}")
    print("\n| kernel specialisation (signature hash) | compiles | processes | CPU-s | first test |\n|---|---|---|---|---|")
    ranked = sorted(spec.items(), key=lambda kv: -sum(r["cpu"] for r in kv[1] if r["depth"] == 0))
    for (module, name, sig), v in ranked[:top]:
        first = v[0]["test"] or "(no test)"
        h = hashlib.blake2b((module + sig).encode(), digest_size=3).hexdigest()
        print(f"| {_kernel(module)}.{name} ({h}{', float32 map' if sig.startswith(_F32) else ''}) | {len(v)} | "
              f"{len({r['pid'] for r in v})} | {sum(r['cpu'] for r in v if r['depth'] == 0):.1f} | {first[:90]} |")
    print("\n| file | compile CPU-s |\n|---|---|")
    for f, s in sorted(per_file.items(), key=lambda kv: -kv[1])[:top]:
        print(f"| {f} | {s:.0f} |")
    print("\n| kernel (outermost compiles) | CPU-s | compiles |\n|---|---|---|")
    for k, (s, n) in sorted(per_kernel.items(), key=lambda kv: -kv[1][0])[:top]:
        print(f"| {k} | {s:.0f} | {n} |")
    print("\n| test | compile CPU-s |\n|---|---|")
    for t, s in sorted(per_test.items(), key=lambda kv: -kv[1])[:top]:
        print(f"| {t[:110]} | {s:.1f} |")
    return {"log": str(log), "outer": len(comp), "cpu_s": total, "distinct": len(spec), "repeated": len(twice),
            "repeated_cpu_s": dup, "repeats": rep, "loads": len(loads), "load_cpu_s": sum(r["cpu"] for r in loads),
            "per_file": per_file, "per_kernel": {k: v for k, v in per_kernel.items()}, "per_test": per_test}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", type=Path, default=ROOT, help="the checkout whose tests and src run")
    ap.add_argument("--cache", type=Path, default=None, help="a kernel cache already filled (a warm run)")
    ap.add_argument("--workers", default="2")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--compiles", action="store_true", help="log every Numba compilation (module docstring)")
    ap.add_argument("files", nargs="*", default=["tests"])
    a = ap.parse_args()
    tree = a.tree.resolve()
    cold = a.cache is None
    cache = Path(tempfile.mkdtemp(prefix="domega-suite-")) if cold else a.cache
    removed = clear_numba_cache(tree / "src") if cold else 0
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "DOMEGA_CACHE": str(cache)}
    log = None
    if a.compiles:
        log = Path(tempfile.mkdtemp(prefix="domega-compiles-"))
        env["PYTHONPATH"] += os.pathsep + str(ROOT / "bench" / "compile_log")
        env["DOMEGA_COMPILE_LOG"] = str(log)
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
    compiles = report_compiles(log, a.top) if log else None
    if a.json:
        a.json.write_text(json.dumps({"tree": str(tree), "cold": cold, "cache": str(cache), "rc": p.returncode,
                                      "summary": summary, "wall_s": wall, "cpu_s": cpu, "load": [load0, load1],
                                      "per_file": per_file, "per_test": per_test, "compiles": compiles}, indent=1))
    if p.returncode:
        print(p.stdout[-3000:], p.stderr[-2000:], file=sys.stderr)


if __name__ == "__main__":
    main()
