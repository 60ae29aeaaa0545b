"""Writing files whole: every file domega writes goes through :func:`atomic_write`.

A reader (a report, a second compare, an image viewer) never sees a half-written file: the bytes
go to a temporary file in the target's folder, which is then renamed over the target (a rename
within one file system is atomic). Cheap to import: no numerics.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable


def atomic_write(path: str | os.PathLike, writer: Callable[[str], object], mode: int | None = None) -> Path:
    """Call ``writer(tmp)`` on a temporary path next to ``path``, then rename it over ``path``.

    The temporary file has the target's suffix (writers that pick a format by suffix work) and
    mkstemp's private mode 0600 unless ``mode`` is given (e.g. 0o644 for a file to share). The
    folder is created if missing. On any failure the temporary file is removed and the error
    re-raised; ``path`` keeps its old contents. Returns ``path`` as a Path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".domega-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        writer(tmp)
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text(path: str | os.PathLike, text: str, mode: int | None = None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), mode)


def write_bytes(path: str | os.PathLike, data: bytes, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data), mode)
