"""NumPy work on fixed-size chunks, on threads: the bake's set-up stages (the tree's texel index of
every point, the SH projection) on both cores instead of one.

NumPy releases the GIL inside its loops over large arrays, so chunks of a vectorised computation
run in parallel on threads. The chunks are fixed by ``chunk``, never by the thread count, and their
results come back in chunk order, so a caller that combines them in that order gets the same bits
whatever the number of threads (and the same bits as one serial loop over the same chunks).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numba


def chunk_map(fn, n: int, chunk: int = 1 << 18) -> list:
    """[fn(a, min(n, a + chunk)) for a in range(0, n, chunk)], computed on ``numba.get_num_threads()``
    threads, in chunk order."""
    bounds = [(a, min(n, a + chunk)) for a in range(0, n, chunk)]
    workers = max(1, min(int(numba.get_num_threads()), len(bounds)))
    if workers == 1:
        return [fn(a, b) for a, b in bounds]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(lambda ab: fn(*ab), bounds))
