"""``domega cache info`` and ``domega cache clear``: the on-disk caches under ``$DOMEGA_CACHE``.

Two folders: ``kernels`` (generated Numba kernels and their compiled code,
:mod:`domega.estimator.build`) and ``setup`` (the tilings and light trees of maps,
:mod:`domega.environment.cache`). Both are rebuilt on demand, so clearing is always safe.
"""

from __future__ import annotations

import json
import shutil

from ..errors import DomegaError


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def _summary() -> dict:
    from ..environment.cache import cache_root, entries

    root = cache_root()
    kinds = {}
    for kind, files in entries().items():
        sizes = []
        for f in files:
            try:
                sizes.append(f.stat().st_size)
            except OSError:  # removed meanwhile
                pass
        kinds[kind] = {"entries": len(sizes), "bytes": int(sum(sizes))}
    return {"root": str(root), "folders": {"kernels": str(root / "kernels"), "setup": str(root / "setup")},
            "kinds": kinds, "entries": sum(k["entries"] for k in kinds.values()),
            "bytes": sum(k["bytes"] for k in kinds.values())}


def cmd_cache_info(args) -> int:
    s = _summary()
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"cache {s['root']}")
    for name, folder in s["folders"].items():
        print(f"  {name:8s} {folder}")
    if not s["kinds"]:
        print("  (empty)")
    for kind, k in sorted(s["kinds"].items()):
        print(f"  {kind:12s} {k['entries']:6d} files {_size(k['bytes']):>10s}")
    print(f"  {'total':12s} {s['entries']:6d} files {_size(s['bytes']):>10s}")
    return 0


def cmd_cache_clear(args) -> int:
    from ..environment.cache import cache_root

    root = cache_root()
    which = {"kernels": ("kernels",), "setup": ("setup",)}.get(args.which, ("kernels", "setup"))
    before = _summary()
    for name in which:
        folder = root / name
        if not folder.exists():
            continue
        try:
            shutil.rmtree(folder)
        except OSError as e:
            raise DomegaError(f"cannot clear the cache folder {folder} ({e.strerror or e}); "
                              f"check its permissions, or set DOMEGA_CACHE to another folder") from None
    kinds = before["kinds"]
    gone = {k: v for k, v in kinds.items() if ("kernels" if k == "kernels" else "setup") in which}
    n = sum(v["entries"] for v in gone.values())
    b = sum(v["bytes"] for v in gone.values())
    print(f"cleared {n} files ({_size(b)}) from {', '.join(str(root / w) for w in which)}")
    return 0


def add_commands(sub) -> None:
    p = sub.add_parser("cache", help="show or clear the on-disk caches (kernels, map set-up) under $DOMEGA_CACHE")
    csub = p.add_subparsers(dest="cache_command", required=True)
    info = csub.add_parser("info", help="the cache folders, entries and sizes per kind, and the total")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(func=cmd_cache_info)
    clear = csub.add_parser("clear", help="remove cached files (default: all of them); they are rebuilt on demand")
    g = clear.add_mutually_exclusive_group()
    g.add_argument("--kernels", dest="which", action="store_const", const="kernels", help="only the compiled kernels")
    g.add_argument("--setup", dest="which", action="store_const", const="setup",
                   help="only the map tilings and light trees")
    g.add_argument("--all", dest="which", action="store_const", const="all", help="both (the default)")
    clear.set_defaults(func=cmd_cache_clear, which="all")
