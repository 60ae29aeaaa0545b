"""Log every Numba compilation and cache load of this process (for ``bench/bench_suite.py --compiles``).

Put this folder on PYTHONPATH and set ``DOMEGA_COMPILE_LOG`` to a folder: every Python process
started so (pytest's workers, the CLI subprocesses, Dask's workers) appends one JSON line per
event to ``DOMEGA_COMPILE_LOG/<pid>.jsonl``: the test running (``PYTEST_CURRENT_TEST``, which
pytest sets in the environment, so subprocesses inherit it), ``kind`` ("compile" or "load": a
Numba on-disk cache hit), the dispatcher's module and name, the signature, the nesting depth (a
callee compiled inside its caller's typing has depth >= 1) and the CPU and wall seconds, children
inside, and ``t`` the wall clock (``time.time()``) at the event's end, so compilations of one
specialisation in two processes at once can be told from a cache missed later. Nothing happens
without ``DOMEGA_COMPILE_LOG``. (``worker`` and ``argv`` tell pytest's workers from the processes they
start, which inherit ``PYTEST_XDIST_WORKER``; ``cache`` is the process's ``DOMEGA_CACHE``: a test that
gives its subprocess a cache of its own compiles there on purpose.)
"""

import os

if os.environ.get("DOMEGA_COMPILE_LOG"):
    import json
    import sys
    import threading
    import time

    from numba.core import caching, event

    _dir = os.environ["DOMEGA_COMPILE_LOG"]
    _depth = threading.local()
    _stack: list = []

    def _write(kind, module, name, sig, depth, cpu, wall):
        rec = {"test": os.environ.get("PYTEST_CURRENT_TEST", "").rsplit(" (", 1)[0], "pid": os.getpid(),
               "kind": kind, "module": module, "name": name, "sig": sig, "depth": depth, "cpu": cpu,
               "wall": wall, "t": time.time(),
               "worker": os.environ.get("PYTEST_XDIST_WORKER", ""), "cache": os.environ.get("DOMEGA_CACHE", ""), "argv": " ".join(getattr(sys, "argv", [])[:3])[:120]}
        with open(os.path.join(_dir, f"{os.getpid()}.jsonl"), "a") as f:
            f.write(json.dumps(rec) + "\n")

    def _level():
        return getattr(_depth, "n", 0)

    class _Compiles(event.Listener):
        def on_start(self, ev):
            _stack.append((time.process_time(), time.perf_counter(), _level()))
            _depth.n = _level() + 1

        def on_end(self, ev):
            cpu0, wall0, depth = _stack.pop()
            _depth.n = depth
            d = ev.data["dispatcher"]
            f = d.py_func
            _write("compile", f.__module__, f.__qualname__, str(ev.data["args"]), depth,
                   time.process_time() - cpu0, time.perf_counter() - wall0)

    event.register("numba:compile", _Compiles())
    _load = caching.Cache.load_overload

    def load_overload(self, sig, target_context):
        cpu0, wall0, depth = time.process_time(), time.perf_counter(), _level()
        _depth.n = depth + 1
        try:
            out = _load(self, sig, target_context)
        finally:
            _depth.n = depth
        if out is not None:
            _write("load", self._py_func.__module__, self._py_func.__qualname__, str(sig), depth,
                   time.process_time() - cpu0, time.perf_counter() - wall0)
        return out

    caching.Cache.load_overload = load_overload
