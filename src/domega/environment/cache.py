"""The set-up cache: NumPy arrays derived from a quadrature, kept on disk across processes.

The tiling of the reference (a grid's, :mod:`domega.environment.tiling`, or the k-d split,
:func:`domega.estimator.reference.tile_order`) and the light tree
of the cut (:func:`domega.selection.tree.quadrature_tree`) cost tens of seconds on a 2K map and
depend on nothing but the quadrature's points. They are stored in ``$DOMEGA_CACHE/setup`` (default
``~/.cache/domega/setup``; the kernels live beside it in ``kernels``), one file per entry, written
atomically, named ``<kind>-<key>.arrays``: a magic line, the length of a JSON header, the header,
then every array's raw bytes at 64-byte aligned offsets (read in one call and viewed in place;
NumPy's ``.npz`` reads a zip member at a third of the speed, 1.4 s of a 2K tree's 470 MB).

The key (:func:`key`) is a blake2b digest of the quadrature's content, the directions and R^Delta
arrays actually used (:func:`quadrature_digest`; they already depend on the map's pixels, its
layout, yaw, negative/non-finite policy and reading), of the builder's parameters (tile size, split,
the tiling rule ``environment.tiling.grid_rule`` with that module's source digest), of its source file (:func:`code_digest`) and of :data:`FORMAT`. Each file carries a header,
verified on load: format and domega version, kind, key, every array's name, dtype and shape, and a
CRC-32 of the array bytes. A file that is missing, truncated, unreadable, from another
version, for another key, or whose bytes do not match the checksum is ignored and rebuilt (and
overwritten); the cache never raises to the user, and a cache folder that cannot be written only
means no reuse.

Quadratures with fewer than :data:`SMALL` points (256x256 cells) skip the disk: there the file saves
under 40 ms a process (bench/bench_setup_cache.py: a 256x128 map's tree, about 40 ms built and 6 to
17 ms read, is a 7 MB file), and the test suite's many small maps would fill the cache. At 2048x1024
the tree is read in 0.62 s against 5.5 s built, the tiling in 0.16 s against 2.9 s. Within a process, the
caller keeps what it built per Quadrature object (and per digest), so nothing here is re-read twice.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import weakref
import zlib
from pathlib import Path

import numpy as np

#: bump when a builder's output changes for the same input (the key includes it); 2: the k-d splits
#: of :mod:`.kd` (ties by index, selection instead of sorting)
FORMAT = 2
#: quadratures with fewer points are not cached on disk (rebuilding is cheaper than the file)
SMALL = 65536
MAGIC = b"domega-setup-cache\n"
SUFFIX = ".arrays"
_ALIGN = 64

_digests: "weakref.WeakKeyDictionary[object, str]" = weakref.WeakKeyDictionary()


def cache_root() -> Path:
    """``$DOMEGA_CACHE``, default ``~/.cache/domega`` (not created here)."""
    return Path(os.environ.get("DOMEGA_CACHE") or Path.home() / ".cache" / "domega")


def setup_dir() -> Path:
    """The folder of the set-up entries (not created here)."""
    return cache_root() / "setup"


def _version() -> str:
    from .. import __version__

    return str(__version__)


def _hash_array(h, a: np.ndarray) -> None:
    a = np.ascontiguousarray(a)
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(memoryview(a).cast("B"))


def quadrature_digest(quad) -> str:
    """blake2b (128-bit, hex) of a quadrature's directions, R^Delta, reading and partition spec;
    computed once per Quadrature object."""
    d = _digests.get(quad)
    if d is None:
        h = hashlib.blake2b(digest_size=16)
        h.update(f"{quad.model}|{quad.source}|".encode())
        _hash_array(h, quad.directions)
        _hash_array(h, quad.irradiance)
        d = h.hexdigest()
        _digests[quad] = d
    return d


@functools.lru_cache(maxsize=None)
def code_digest(path: str) -> str:
    """blake2b of a builder's source file: an edited builder never reads its old entries."""
    try:
        return hashlib.blake2b(Path(path).read_bytes(), digest_size=8).hexdigest()
    except OSError:
        return "unreadable"


def key(kind: str, quad, **params) -> str:
    """The entry key of ``kind`` built on ``quad`` with ``params`` (JSON-able)."""
    text = json.dumps({"format": FORMAT, "kind": kind, "quadrature": quadrature_digest(quad), "params": params},
                      sort_keys=True)
    return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()


def uses_disk(quad) -> bool:
    return quad.size >= SMALL


def path_of(kind: str, k: str) -> Path:
    return setup_dir() / f"{kind}-{k}{SUFFIX}"


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    """CRC-32 over the names, dtypes, shapes and bytes of the arrays: it guards against corruption
    (the key, a blake2b digest, guards against mix-ups), at 2.5x blake2b's speed (2.4 GB/s here)."""
    crc = 0
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        crc = zlib.crc32(f"{name}\0{a.dtype.str}{a.shape}".encode(), crc)
        crc = zlib.crc32(memoryview(a).cast("B"), crc)
    return f"crc32:{crc:08x}"


def _layout(arrays: dict[str, np.ndarray]) -> tuple[dict, int]:
    """name -> [dtype, shape, offset from the data start], and the data's length."""
    spec, at = {}, 0
    for n in sorted(arrays):
        a = arrays[n]
        spec[n] = [a.dtype.str, list(a.shape), at]
        at += -(-a.nbytes // _ALIGN) * _ALIGN
    return spec, at


def _header_bytes(kind: str, k: str, arrays: dict[str, np.ndarray]) -> bytes:
    spec, length = _layout(arrays)
    text = json.dumps({"format": FORMAT, "domega": _version(), "kind": kind, "key": k, "arrays": spec,
                       "data": length, "checksum": _checksum(arrays)}).encode()
    head = MAGIC + len(text).to_bytes(8, "little") + text
    return head + b"\0" * (-len(head) % _ALIGN)


def load(kind: str, k: str, names) -> dict[str, np.ndarray] | None:
    """The arrays ``names`` of entry ``kind``/``k`` if its file is there and verifies; else None."""
    try:
        with open(path_of(kind, k), "rb") as f:
            size = os.fstat(f.fileno()).st_size
            lead = f.read(len(MAGIC) + 8)
            if len(lead) != len(MAGIC) + 8 or lead[:len(MAGIC)] != MAGIC:
                return None
            n = int.from_bytes(lead[len(MAGIC):], "little")
            if n > min(size, 1 << 24):
                return None
            text = f.read(n)
            header = json.loads(text.decode())
            if not (header.get("format") == FORMAT and header.get("domega") == _version()
                    and header.get("kind") == kind and header.get("key") == k):
                return None
            spec = header["arrays"]
            start = len(MAGIC) + 8 + n
            start += -start % _ALIGN
            if set(spec) != set(names) or size != start + int(header["data"]):
                return None
            buf = np.empty(int(header["data"]), dtype=np.uint8)
            f.seek(start)
            if f.readinto(memoryview(buf)) != len(buf):
                return None
        arrays = {}
        for name in names:
            dtype, shape, at = spec[name]
            dt = np.dtype(dtype)
            if dt.hasobject:
                return None
            count = int(np.prod(shape, dtype=np.int64))
            if at < 0 or at + count * dt.itemsize > len(buf):
                return None
            arrays[name] = buf[at:at + count * dt.itemsize].view(dt).reshape(shape)
        if _checksum(arrays) != header["checksum"]:
            return None
    except Exception:  # missing, truncated, unreadable, bad JSON, bad header: rebuild
        return None
    buf.setflags(write=False)
    return arrays


def store(kind: str, k: str, arrays: dict[str, np.ndarray]) -> bool:
    """Write entry ``kind``/``k`` atomically; False (and nothing raised) where it cannot be written."""
    from ..errors import DomegaError
    from ..files import atomic_write

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(_header_bytes(kind, k, arrays))
            for n in sorted(arrays):
                a = arrays[n]
                f.write(memoryview(a).cast("B"))
                f.write(b"\0" * (-a.nbytes % _ALIGN))

    try:
        arrays = {n: np.ascontiguousarray(a) for n, a in arrays.items()}
        setup_dir().mkdir(parents=True, exist_ok=True)
        atomic_write(path_of(kind, k), write)  # renamed over the entry once complete
    except (OSError, DomegaError, ValueError, TypeError):
        return False
    return True


def cached(kind: str, quad, build, names, **params) -> dict[str, np.ndarray]:
    """``build()`` (a dict of the arrays ``names``), or the verified entry for ``quad`` and
    ``params`` where the disk has one; a rebuilt entry is written back. Small quadratures
    (:data:`SMALL`) are built directly."""
    if not uses_disk(quad):
        return build()
    k = key(kind, quad, **params)
    got = load(kind, k, names)
    if got is not None:
        return got
    arrays = build()
    store(kind, k, arrays)
    return arrays


def entries() -> dict[str, list[Path]]:
    """Files of the cache by kind: ``kernels`` (every file under kernels/) and one kind per
    set-up prefix (``tiling``, ``tree``); other files of setup/ under ``setup-other``."""
    root = cache_root()
    out: dict[str, list[Path]] = {}
    kd = root / "kernels"
    if kd.is_dir():
        out["kernels"] = sorted(p for p in kd.rglob("*") if p.is_file())
    sd = root / "setup"
    if sd.is_dir():
        for p in sorted(sd.iterdir()):
            if not p.is_file():
                continue
            name = p.name.split("-", 1)[0] if p.suffix == SUFFIX and "-" in p.name else "setup-other"
            out.setdefault(name, []).append(p)
    return out
