"""Shading points in parallel by fixed slabs: one thread-pool runner for the GIL-free kernels.

The points ``0 .. count - 1`` are cut into fixed slabs of ``slab`` points (the last may be
shorter); each slab is filled by one call ``fn(slice)`` of a kernel compiled with ``nogil=True``,
which writes only its own slab of the outputs. The slabs do not depend on the thread count and
each is computed by one thread in a fixed order, so the results are independent of the number of
threads (Numba's, :func:`numba.get_num_threads`, read in the calling thread).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numba


def slabs(count: int, slab: int) -> list[slice]:
    """The fixed slabs of ``slab`` points covering ``0 .. count - 1``."""
    if slab < 1:
        raise ValueError(f"a slab holds at least one point, got {slab}")
    return [slice(a, min(count, a + slab)) for a in range(0, count, slab)]


def run_slabs(fn: Callable[[slice], object], count: int, slab: int) -> None:
    """Call ``fn(s)`` once for every slab ``s`` of :func:`slabs`, on a pool of Numba's thread count.

    With one slab or one thread the slabs run in order in the calling thread. An exception
    raised by ``fn`` is raised here.
    """
    parts = slabs(count, slab)
    threads = numba.get_num_threads()
    if len(parts) <= 1 or threads == 1:
        for part in parts:
            fn(part)
        return
    with ThreadPoolExecutor(min(threads, len(parts))) as pool:
        list(pool.map(fn, parts))
