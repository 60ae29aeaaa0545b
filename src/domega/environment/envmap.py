"""An environment map: radiance per cell of a partition, and its irradiance R^Delta.

Radiance R (W m^-2 sr^-1) is what the file stores. The seed's R^Delta (Ben-Artzi 2005, Eq. 12)
folds the solid angle into the lighting, R^Delta_k = R_k Delta omega_k (W m^-2), so that the
reflection sum becomes the plain dot product R^Delta F_r^T. The two are different quantities and
carry different names here: ``radiance`` and ``irradiance``.

A map lives in its own frame (the frame of the file); ``to_world`` rotates it into the world, so
turning an environment is exact and costs nothing until it is resampled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

from ..sphere import Partition, check_rotation

#: Rec. 709 / sRGB luminance weights, for linear RGB radiance.
LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])


@dataclass(frozen=True, eq=False)
class EnvironmentMap:
    """Per-cell RGB radiance on ``partition``, rotated into the world by ``to_world``.

    ``radiance`` has shape (K, 3), read-only: float64, or float32 when given a read-only,
    C-contiguous float32 array (a map loaded from a file keeps its float32 pixels, half the memory
    of a float64 copy, issue 13 item 7; every sum over it is taken in float64). ``image`` gives it
    in the partition's image layout. ``report`` records what the load policies changed (see
    ``policies``).
    """

    partition: Partition
    radiance: np.ndarray
    to_world: np.ndarray = field(default_factory=lambda: np.eye(3))
    name: str = ""
    report: dict = field(default_factory=dict)

    def __post_init__(self):
        r = self.radiance
        if not (isinstance(r, np.ndarray) and r.dtype in (np.float64, np.float32) and r.flags.c_contiguous
                and not r.flags.writeable):
            r = np.array(r, dtype=np.float64, order="C")  # our own copy; a read-only float64/32 array is used as it is
        if r.ndim != 2 or r.shape != (self.partition.size, 3):
            raise ValueError(f"radiance must have shape ({self.partition.size}, 3), got {r.shape}")
        r.setflags(write=False)
        object.__setattr__(self, "radiance", r)
        m = check_rotation(self.to_world, "to_world").copy()
        m.setflags(write=False)
        object.__setattr__(self, "to_world", m)

    @classmethod
    def from_image(cls, partition: Partition, image: np.ndarray, **kw) -> "EnvironmentMap":
        """Build from radiance in the partition's image layout, e.g. (H, W, 3) for lat-long."""
        return cls(partition, partition.from_image(np.asarray(image, dtype=np.float64)), **kw)

    # ---- the seed's quantities -----------------------------------------------------------

    @cached_property
    def irradiance(self) -> np.ndarray:
        """R^Delta (K, 3) = R Delta omega, W m^-2 per cell; read-only."""
        e = self.radiance * self.partition.solid_angles[:, None]  # seed Eq. 12: fold dOmega into the lighting
        e.setflags(write=False)
        return e

    @cached_property
    def power(self) -> np.ndarray:
        """Sum of R^Delta over the sphere, RGB (W m^-2), under the box reading; read-only.

        Summed cell by cell in index order, as ``irradiance.sum(axis=0)`` does, without forming
        ``irradiance`` (the same bits)."""
        if "irradiance" in self.__dict__:
            p = self.irradiance.sum(axis=0)
        else:
            p = _power(self.radiance, np.ascontiguousarray(self.partition.solid_angles, dtype=np.float64))
        p.setflags(write=False)
        return p

    @cached_property
    def radiance_hash(self) -> str:
        """blake2b (128-bit, hex) of the float64 radiance bytes in cell order: the map's content,
        independent of ``to_world`` (a lights.json records it to recognise its map). After
        ``start_radiance_hash``, the value its thread computed (the same)."""
        job = self.__dict__.pop("_radiance_hash_job", None)
        if job is not None:
            thread, box = job
            thread.join()
            if "hex" in box:
                return box["hex"]
        return radiance_blake2b(self.radiance)

    def start_radiance_hash(self) -> None:
        """Compute ``radiance_hash`` in a background thread, so that a caller that will need it (a
        lights.json's ``source``) overlaps it with its own work: blake2b and NumPy's float32 to
        float64 cast release the GIL, as do the light-set kernels. Reading ``radiance_hash`` waits for
        the thread; a failure there is left to that reading, which hashes again."""
        if "radiance_hash" in self.__dict__ or "_radiance_hash_job" in self.__dict__:
            return
        import threading

        box: dict = {}
        radiance = self.radiance

        def run():
            try:
                box["hex"] = radiance_blake2b(radiance)
            except BaseException:  # noqa: BLE001 (radiance_hash hashes again in the caller's thread)
                pass

        thread = threading.Thread(target=run, name="domega-radiance-hash", daemon=True)
        self.__dict__["_radiance_hash_job"] = (thread, box)  # as cached_property writes: the class is frozen
        thread.start()

    @property
    def luminance_power(self) -> float:
        """Luminance of ``power`` (Rec. 709 weights)."""
        return float(self.power @ LUMINANCE_WEIGHTS)

    @property
    def luminance(self) -> np.ndarray:
        """Luminance radiance (K,) per cell (``radiance @ LUMINANCE_WEIGHTS``, block by block)."""
        return luminance(self.radiance)

    # ---- geometry -------------------------------------------------------------------------

    @cached_property
    def directions(self) -> np.ndarray:
        """World-frame centre directions (K, 3) of the cells; read-only."""
        if np.array_equal(self.to_world, np.eye(3)):
            return self.partition.directions  # read-only already: no second (K, 3) copy
        d = self.partition.directions @ self.to_world.T
        d.setflags(write=False)
        return d

    def locate(self, world_directions: np.ndarray) -> np.ndarray:
        """Cell index of each world-frame direction."""
        return self.partition.locate(np.asarray(world_directions, dtype=np.float64) @ self.to_world)

    def rotated(self, rotation: np.ndarray) -> "EnvironmentMap":
        """The same map turned by ``rotation`` (world frame); exact, no resampling."""
        m = check_rotation(rotation)
        return EnvironmentMap(self.partition, self.radiance, m @ self.to_world, self.name, self.report)

    @property
    def image(self) -> np.ndarray:
        """Radiance in the partition's image layout."""
        return self.partition.to_image(self.radiance)

    def brightest(self) -> tuple[int, np.ndarray, float]:
        """(cell, world direction, luminance radiance) of the brightest cell: the first of the largest
        luminance (``np.argmax`` of :attr:`luminance`'s, a NaN first), taken block by block
        (BRIGHTEST_BLOCK cells: the same kernel, the same bits) without the (K,) float64 array of
        luminance (268 MB of new pages at 8192x4096)."""
        r = self.radiance
        if len(r) == 0:
            raise ValueError("an empty map has no brightest cell")
        best, k = -np.inf, 0
        for b0 in range(0, len(r), BRIGHTEST_BLOCK):
            lum = luminance(r[b0:b0 + BRIGHTEST_BLOCK])
            i = int(np.argmax(lum))
            if np.isnan(lum[i]):  # np.argmax's first NaN (no earlier block had one)
                best, k = lum[i], b0 + i
                break
            if lum[i] > best:  # strictly: the first of equal maxima, as np.argmax
                best, k = lum[i], b0 + i
        d = self.partition.directions_of(np.array([k]))[0] @ self.to_world.T  # one cell, not all K
        return k, d, float(best)


#: cells per block of :meth:`EnvironmentMap.brightest` (a 512 kB float64 luminance block, reused from cache)
BRIGHTEST_BLOCK = 1 << 16
#: rows per block of the blocked per-cell reductions (a float64 (BLOCK, 3) temporary is 24 MB)
BLOCK = 1 << 20
#: rows per block of ``radiance_blake2b``'s float64 copy (768 kB: one buffer, reused from cache)
HASH_BLOCK = 1 << 15


def radiance_blake2b(radiance: np.ndarray) -> str:
    """blake2b (128-bit, hex) of the float64 bytes of ``radiance`` (K, 3) in cell order
    (``EnvironmentMap.radiance_hash``): float32 storage is hashed through one reused float64 buffer,
    block by block, the same bytes as hashing ``radiance.astype(np.float64)`` whole."""
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    r = radiance
    if r.dtype == np.float64:
        h.update(memoryview(r).cast("B"))
        return h.hexdigest()
    buf = np.empty((min(HASH_BLOCK, len(r)), 3))
    for b0 in range(0, len(r), HASH_BLOCK):
        blk = r[b0:b0 + HASH_BLOCK]
        out = buf[:len(blk)]
        np.copyto(out, blk)  # exact: every float32 is a float64
        h.update(memoryview(out).cast("B"))
    return h.hexdigest()


def luminance(values: np.ndarray, solid_angles: np.ndarray | None = None, positive: bool = False) -> np.ndarray:
    """(K,) float64 luminance of per-cell RGB ``values`` (K, 3), times ``solid_angles`` (K,) first
    when given (seed Eq. 12: of R^Delta), clipped at 0 if ``positive``. Block by block, with the
    bits of ``np.maximum((values * solid_angles[:, None]) @ LUMINANCE_WEIGHTS, 0)`` on the whole
    array (the product is NumPy's, row for row) and no (K, 3) float64 temporary."""
    v = np.asarray(values)
    if v.ndim == 1:  # one channel already
        out = np.asarray(v, dtype=np.float64) * (1.0 if solid_angles is None else solid_angles)
        return np.maximum(out, 0.0) if positive else out
    if v.ndim == 2 and v.shape[1] == 3 and v.dtype in (np.float32, np.float64):
        sa = np.zeros(0) if solid_angles is None else np.ascontiguousarray(solid_angles, dtype=np.float64)
        return _luminance_runs(np.ascontiguousarray(v), sa, solid_angles is not None, positive)
    out = np.empty(len(v))
    for b0 in range(0, len(v), BLOCK):
        blk = np.asarray(v[b0:b0 + BLOCK], dtype=np.float64)
        if solid_angles is not None:
            blk = blk * solid_angles[b0:b0 + BLOCK, None]
        lum = blk @ LUMINANCE_WEIGHTS
        out[b0:b0 + len(blk)] = np.maximum(lum, 0.0) if positive else lum
    return out


#: cells per thread below which :func:`luminance` runs on one thread (a thread's start costs about what
#: 2^18 cells do)
PARALLEL_CELLS = 1 << 18


def _luminance_runs(v, sa, scaled, positive):
    """:func:`_luminance` over (K, 3) float ``v``, its cells cut into one run per Numba thread, each filled
    by its own thread (the kernel releases the GIL); each cell's value is its own, so the same bits
    whatever the thread count (tests/test_map_pass.py)."""
    import numba

    k = v.shape[0]
    w = np.ascontiguousarray(LUMINANCE_WEIGHTS)
    out = np.empty(k)
    threads = max(1, min(int(numba.get_num_threads()), k // PARALLEL_CELLS))
    if threads == 1:
        _luminance(v, sa, scaled, positive, w, out, 0, k)
        return out
    from concurrent.futures import ThreadPoolExecutor

    bounds = [k * t // threads for t in range(threads + 1)]
    with ThreadPoolExecutor(threads, thread_name_prefix="domega-luminance") as pool:
        for f in [pool.submit(_luminance, v, sa, scaled, positive, w, out, bounds[t], bounds[t + 1])
                  for t in range(threads)]:
            f.result()
    return out


@njit(cache=True, nogil=True, fastmath={"contract"})
def _luminance(v, sa, scaled, positive, w, out, lo, hi):
    # Cells lo..hi-1 into ``out``. NumPy's (K, 3) @ (3,) is w0 x0 + w1 x1 + w2 x2 with the two additions
    # fused into FMAs (the 'contract' flag lets LLVM do the same): tests/test_memory_layout.py pins the
    # bits against it.
    for k in range(lo, hi):
        x0, x1, x2 = np.float64(v[k, 0]), np.float64(v[k, 1]), np.float64(v[k, 2])
        if scaled:
            x0 = _no_fma(x0 * sa[k])  # seed Eq. 12, rounded like NumPy's product
            x1 = _no_fma(x1 * sa[k])
            x2 = _no_fma(x2 * sa[k])
        y = x0 * w[0] + x1 * w[1] + x2 * w[2]
        if positive and y < 0.0:  # np.maximum(y, 0): -0.0 and NaN stay as they are
            y = 0.0
        out[k] = y


@njit(inline="never")
def _no_fma(x):
    return x  # a call boundary, so the product before it is rounded, never fused into an FMA


def positive_luminance(values: np.ndarray, solid_angles: np.ndarray | None = None) -> np.ndarray:
    """max(0, luminance of ``values`` Delta omega), the energy a box light set splits
    (:func:`luminance` with ``positive``)."""
    return luminance(values, solid_angles, positive=True)


def has_power(env: EnvironmentMap) -> bool:
    """Whether the map's luminance power sum R^Delta is positive (an all-zero map has none)."""
    return bool(float(env.power @ LUMINANCE_WEIGHTS) > 0.0)


def no_power_message(env: EnvironmentMap, source: str) -> str:
    """What is wrong with a map without power (see :func:`has_power`), for a warning or an error."""
    what = ("is 0 in every pixel" if not np.any(env.radiance)
            else f"has no positive power (RGB {np.round(env.power, 6).tolist()})")
    return f"{source}: the map {what}, so it lights nothing"


@njit(cache=True)
def _power(radiance, solid_angles):
    # seed Eq. 12 summed over the cells in index order (NumPy's order for an axis-0 sum)
    p = np.zeros(3)
    for k in range(radiance.shape[0]):
        for c in range(3):
            p[c] += radiance[k, c] * solid_angles[k]
    return p


@njit(cache=True)
def _power_clamped(radiance, solid_angles):
    # _power of max(R, 0), in the same order: the clamp policy's power without its copy of the map
    p = np.zeros(3)
    for k in range(radiance.shape[0]):
        for c in range(3):
            v = np.float64(radiance[k, c])
            if v < 0.0:
                v = 0.0
            p[c] += v * solid_angles[k]
    return p
