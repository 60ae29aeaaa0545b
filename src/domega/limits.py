"""Upper bounds on the counts a user gives, each with the memory or time it would need.

A count a user types (``--res``, ``--count``, ``--samples``, ``--subdivisions``, the lobes of a
BRDF sum; ``--mips`` once the bake issue adds it) decides how much memory and time the work
takes. Each has an upper limit here, far above every value the tests, docs and benchmarks use,
and a value above it is refused at once, by a :class:`DomegaError` that names the flag, the limit
and what the value would need, estimated from the sizes involved. The checks are called where
the value is used (the shading points, the quadrature, the light-set builders, the estimators'
entry, the BRDF parser), so the Python API is bounded too; the CLI calls the same checks before
it loads anything.

The estimates are order-of-magnitude: the reference costs one BRDF evaluation per (shading
point, cell) pair, at about PAIRS_PER_SECOND on the 2-core development machine (docs/RESULTS.md).
"""

from __future__ import annotations

import operator

from .errors import DomegaError

#: (shading point, cell) pairs the reference evaluates per second, about (docs/RESULTS.md)
PAIRS_PER_SECOND = 1e9
#: bytes per pixel of a rendered image: the (res, res, 3) float64 image, and per point on the
#: sphere (pi/4 of the pixels) normals, views, radiance (3 float64 each) and an index
BYTES_PER_PIXEL = 24 + 80
#: the cells of the map the estimates quote when the map is not known yet (512x256, RESULTS)
TYPICAL_CELLS = 512 * 256

#: at most this many lobes in a BRDF sum: the kernels are generated and compiled per lobe, and the
#: compile grows faster than the sum (issue 12: 100 lobes took 42 s and 1.3 GB, 200 lobes 175 s
#: and 4.5 GB, 2000 were killed at 20 GB)
MAX_LOBES = 64
#: image width and height of ``render`` and ``demo`` (8192^2 pixels: about 7 GB)
MAX_RES = 8192
#: the sphere images of ``compare`` (one reference per (map, BRDF) pair at this size)
MAX_COMPARE_RES = 4096
#: an estimator's ``--count`` (BRDF regions, samples per point, node budget, nodes per lobe)
MAX_COUNT = 1 << 20
#: ``domega lights --count``: lights are at most the map's cells, and this many before the map
#: is known (the cells of a 16384x8192 map)
MAX_LIGHTS = 1 << 27
#: an estimator's ``--samples`` (cells or lookups per region, nodes per lobe)
MAX_SAMPLES = 1 << 16
#: ``--subdivisions``: s^2 quadrature nodes per cell
MAX_SUBDIVISIONS = 64
#: ``--mips`` (reserved for the bake issue's prefiltered levels; not a flag yet)
MAX_MIPS = 16
#: bytes per quadrature node (a direction and an RGB irradiance, float64)
BYTES_PER_NODE = 48
#: peak bytes per point while a reading's quadrature is built (its float64 directions and R^Delta,
#: 48 bytes kept, and the temporaries of the sub-cell integrals), measured with tracemalloc on a
#: 2048x1024 map: 92 for the bilinear reading, 96 for the box reading; :func:`check_reading_memory`
READING_BYTES_PER_POINT = 96
#: ... and while a :func:`~domega.environment.readings.read` of the bilinear reading is built (its
#: quadrature, the sub-cells' map and the cell of each sub-cell): 176 measured
READ_BYTES_PER_POINT = 176
#: bytes per light of a light set (direction, power, sharpness, selection row and diagnostics)
BYTES_PER_LIGHT = 160


def _size(n_bytes: float) -> str:
    for unit, scale in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes / 2 ** 10:.3g} KiB"


def _time(seconds: float) -> str:
    if seconds >= 86400:
        return f"{seconds / 86400:.3g} days"
    if seconds >= 3600:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds:.3g} s"


def _integer(value, flag: str) -> int:
    if isinstance(value, float) and value.is_integer():
        return int(value)
    try:
        return operator.index(value)
    except TypeError:
        raise DomegaError(f"{flag} must be an integer, got {value!r}") from None


def _refuse(flag: str, value: int, limit: int, need: str, what: str) -> None:
    raise DomegaError(f"{flag} {value} is above the limit of {limit}: {need}; {what}")


def check_lobes(n: int) -> None:
    """Refuse a BRDF sum of more than MAX_LOBES lobes, before anything is compiled."""
    if n > MAX_LOBES:
        # The measurements: compile time about 42 s x (n / 100)^2, memory about 1.3 GB x (n / 100)^1.8.
        t, mem = 42.0 * (n / 100.0) ** 2, 1.3 * 2 ** 30 * (n / 100.0) ** 1.8
        raise DomegaError(f"a BRDF of {n} lobes is above the limit of {MAX_LOBES} lobes in a sum: its kernels would "
                          f"take about {_time(t)} and {_size(mem)} to compile (the compile grows faster than the sum); "
                          "merge lobes with the same parameters (add their albedos or ks) or render the parts "
                          "separately and add the images")


def check_res(res, flag: str = "--res", limit: int = MAX_RES) -> int:
    """``res`` as an int in [1, limit]: an image of res x res pixels."""
    res = _integer(res, flag)
    if res < 1:
        raise DomegaError(f"{flag} must be between 1 and {limit}, got {res}")
    if res > limit:
        pixels = res * res
        points = 0.785 * pixels  # pi/4 of the pixels see the sphere
        _refuse(flag, res, limit,
                f"{res}x{res} = {pixels:.3g} pixels need about {_size(pixels * BYTES_PER_PIXEL)} for the image and "
                f"shading points, and a reference render {points:.3g} x K pairs, about "
                f"{_time(points * TYPICAL_CELLS / PAIRS_PER_SECOND)} for a 512x256 map at ~1e9 pairs/s",
                f"use --res {limit} or less")
    return res


def check_count(count, flag: str = "--count", limit: int = MAX_COUNT, points: int | None = None):
    """An estimator's ``count`` (None: its default) as an int <= limit; ``points`` for the estimate."""
    if count is None:
        return None
    count = _integer(count, flag)
    if count > limit:
        p = points if points is not None else int(0.785 * 256 * 256)
        _refuse(flag, count, limit,
                f"the estimators read it as regions, samples or nodes per shading point, so {count} of them cost "
                f"at least {count:.3g} x {p} points = {count * p:.3g} BRDF evaluations (about "
                f"{_time(count * p / PAIRS_PER_SECOND)} at ~1e9 per second), and their tables about "
                f"{_size(count * BYTES_PER_NODE)} ({BYTES_PER_NODE} bytes each)", f"use {flag} {limit} or less")
    return count


def check_samples(samples, flag: str = "--samples", points: int | None = None):
    """An estimator's ``samples`` (None: its default) as an int <= MAX_SAMPLES."""
    if samples is None:
        return None
    samples = _integer(samples, flag)
    if samples > MAX_SAMPLES:
        p = points if points is not None else int(0.785 * 256 * 256)
        _refuse(flag, samples, MAX_SAMPLES,
                f"{samples} cells, lookups or nodes per region or lobe cost at least {samples:.3g} x L x {p} points "
                f"BRDF evaluations: about {_time(samples * 64 * p / PAIRS_PER_SECOND)} for 64 lights at ~1e9 "
                "per second", f"use {flag} {MAX_SAMPLES} or less")
    return samples


def check_lights(count, flag: str = "--count"):
    """Refuse a light count above MAX_LIGHTS; the builders check the rest (an integer, 1 to the
    map's cells), so any other value is returned as it came."""
    try:
        n = operator.index(count)
    except TypeError:
        return count
    if n > MAX_LIGHTS:
        _refuse(flag, count, MAX_LIGHTS,
                f"{n:.3g} lights need about {_size(n * BYTES_PER_LIGHT)} and at least as many map cells "
                f"({MAX_LIGHTS} is the cell count of a 16384x8192 map)", "use fewer lights")
    return count


def check_subdivisions(subdivisions, cells: int | None = None, flag: str = "--subdivisions"):
    """Sub-cells per cell edge (None: the reading's default) as an int <= MAX_SUBDIVISIONS."""
    if subdivisions is None:
        return None
    s = _integer(subdivisions, flag)
    if s > MAX_SUBDIVISIONS:
        k = cells if cells is not None else TYPICAL_CELLS
        nodes = k * s * s
        _refuse(flag, s, MAX_SUBDIVISIONS,
                f"{s}^2 = {s * s} quadrature nodes per cell make {nodes:.3g} nodes for a {k}-cell map, about "
                f"{_size(nodes * BYTES_PER_NODE)}, and a reference costs {nodes:.3g} pairs per shading point "
                f"({_time(nodes * 0.785 * 256 * 256 / PAIRS_PER_SECOND)} at --res 256 and ~1e9 pairs/s)",
                f"use {flag} {MAX_SUBDIVISIONS} or less")
    return s


def available_memory() -> int | None:
    """Bytes of memory the system can give now (Linux MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def refuse_over_memory(need: int, what: str, purpose: str, advice: str) -> None:
    """Raise, before allocating, when ``need`` bytes exceed what the system can give now: the one
    rule of every memory refusal ("``what`` needs about N ``purpose``, and M is available; ``advice``")."""
    have = available_memory()
    if have is not None and need > have:
        raise DomegaError(f"{what} needs about {_size(need)}{purpose}, and {_size(have)} is available; {advice}")


def check_reading_memory(points: int, what: str, bytes_per_point: int = READING_BYTES_PER_POINT) -> None:
    """Refuse, before allocating, a reading of ``points`` quadrature points that would need more
    memory than the system has now (the bilinear reading of a 16384x8192 map: 537 M sub-cells at
    2x2, about 46 GiB to build, 24 GiB kept). ``what`` names the reading and the map."""
    refuse_over_memory(int(points) * int(bytes_per_point), f"{what} has {points:,} points and",
                       f" to build ({bytes_per_point} bytes per point)",
                       "use --model box (one point per cell), fewer --subdivisions, or a smaller map (resize it)")


def check_mips(mips, flag: str = "--mips"):
    """A pyramid depth as an int in [1, MAX_MIPS]: the place for the bake issue's ``--mips``."""
    mips = _integer(mips, flag)
    if mips < 1 or mips > MAX_MIPS:
        raise DomegaError(f"{flag} must be between 1 and {MAX_MIPS} levels, got {mips} (level {MAX_MIPS} of a map "
                          f"is 2^{MAX_MIPS} = {2 ** MAX_MIPS} times smaller per side than the map)")
    return mips


def prefer_small_pages() -> None:
    """Stop NumPy from asking the kernel for transparent huge pages for this process's arrays.

    Where THP's ``defrag`` is ``madvise`` (this project's machines), each first touch of a large
    NumPy array can stall in direct compaction: measured on a 4096x2048 map, ``domega info`` spent
    0.7 to 1.4 s of system time with huge pages and 0.38 s without (a 200 MB float64 array: 0.45 s
    against 0.07 s). ``info``, ``lights`` and ``render`` call this. For ``render`` it is a trade, measured
    (docs/BENCHMARKS.md, "Grid tilings"): a cube map's, a HEALPix map's or the sub-cells' per-cell arrays
    form 3-4x faster and the 4K load 2.5x, while the cut on a lat-long map, which streams over its tree many
    times, took 5-9% more CPU (0.82 -> 0.86-0.89 CPU-s, under load)."""
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # NumPy < 2
        try:
            from numpy.core.multiarray import _set_madvise_hugepage
        except ImportError:
            return
    _set_madvise_hugepage(False)
