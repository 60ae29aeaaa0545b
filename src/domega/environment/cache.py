"""The set-up cache: NumPy arrays derived from a quadrature, kept on disk across processes.

The k-d tiling of the reference (:func:`domega.estimator.reference.tile_order`) and the light tree
of the cut (:func:`domega.selection.tree.quadrature_tree`) cost tens of seconds on a 2K map and
depend on nothing but the quadrature's points. They are stored in ``$DOMEGA_CACHE/setup`` (default
``~/.cache/domega/setup``; the kernels live beside it in ``kernels``), one ``.npz`` per entry,
written atomically, named ``<kind>-<key>.npz``.

The key (:func:`key`) is a blake2b digest of the quadrature's content, the directions and R^Delta
arrays actually used (:func:`quadrature_digest`; they already depend on the map's pixels, its
layout, yaw, negative/non-finite policy and reading), of the builder's parameters (tile size, split
rule), of its source file (:func:`code_digest`) and of :data:`FORMAT`. Each file carries a header,
verified on load: format and domega version, kind, key, every array's name, dtype and shape, and a
blake2b checksum of the array bytes. A file that is missing, truncated, unreadable, from another
version, for another key, or whose bytes do not match the checksum is ignored and rebuilt (and
overwritten); the cache never raises to the user, and a cache folder that cannot be written only
means no reuse.

Quadratures with fewer than :data:`SMALL` points (256x256 cells) skip the disk: there the file saves
under 50 ms a process (bench/bench_setup_cache.py: a 256x128 map's tree, 52 ms built and 17 ms read,
is a 7 MB file), and the test suite's many small maps would fill the cache. Within a process, the
caller keeps what it built per Quadrature object (and per digest), so nothing here is re-read twice.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import weakref
from pathlib import Path

import numpy as np

#: bump when a builder's output changes for the same input (the key includes it)
FORMAT = 1
#: quadratures with fewer points are not cached on disk (rebuilding is cheaper than the file)
SMALL = 65536
_HEADER = "__header__"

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
    return setup_dir() / f"{kind}-{k}.npz"


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.blake2b(digest_size=16)
    for name in sorted(arrays):
        h.update(name.encode() + b"\0")
        _hash_array(h, arrays[name])
    return h.hexdigest()


def _header(kind: str, k: str, arrays: dict[str, np.ndarray]) -> dict:
    return {"format": FORMAT, "domega": _version(), "kind": kind, "key": k,
            "arrays": {n: [np.asarray(a).dtype.str, list(np.shape(a))] for n, a in sorted(arrays.items())},
            "checksum": _checksum(arrays)}


def load(kind: str, k: str, names) -> dict[str, np.ndarray] | None:
    """The arrays ``names`` of entry ``kind``/``k`` if its file is there and verifies; else None."""
    try:
        with np.load(path_of(kind, k), allow_pickle=False) as z:
            header = json.loads(bytes(z[_HEADER]).decode())
            if not (header.get("format") == FORMAT and header.get("domega") == _version()
                    and header.get("kind") == kind and header.get("key") == k):
                return None
            spec = header["arrays"]
            if set(spec) != set(names) or set(z.files) != set(names) | {_HEADER}:
                return None
            arrays = {n: z[n] for n in names}
        for n, a in arrays.items():
            if [a.dtype.str, list(a.shape)] != spec[n]:
                return None
        if _checksum(arrays) != header["checksum"]:
            return None
    except Exception:  # missing, truncated, not a zip, bad JSON, bad header: rebuild
        return None
    for a in arrays.values():
        a.setflags(write=False)
    return arrays


def store(kind: str, k: str, arrays: dict[str, np.ndarray]) -> bool:
    """Write entry ``kind``/``k`` atomically; False (and nothing raised) where it cannot be written."""
    from ..errors import DomegaError
    from ..files import atomic_write

    try:
        header = np.frombuffer(json.dumps(_header(kind, k, arrays)).encode(), dtype=np.uint8)
        fields = {_HEADER: header, **{n: np.ascontiguousarray(a) for n, a in arrays.items()}}
        setup_dir().mkdir(parents=True, exist_ok=True)
        # straight into the temporary file (it has the .npz suffix), renamed over the entry when complete
        atomic_write(path_of(kind, k), lambda tmp: np.savez(tmp, **fields))
    except (OSError, DomegaError, ValueError):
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
            name = p.name.split("-", 1)[0] if p.suffix == ".npz" and "-" in p.name else "setup-other"
            out.setdefault(name, []).append(p)
    return out
