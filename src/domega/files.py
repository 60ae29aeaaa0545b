"""Writing files whole: every file domega writes goes through :func:`prepare_output` and
:func:`atomic_write`.

A reader (a report, a second compare, an image viewer) never sees a half-written file: the bytes
go to a temporary file in the target's folder, which is then renamed over the target (a rename
within one file system is atomic).

Problems are found before any work. :func:`prepare_output` creates the missing folders and the
temporary file itself (``O_EXCL``, next to the target) and checks that this process may write the
target: an existing target is opened for appending, without truncating, which fails on an
immutable file (``chattr +i``, even for root) and on a file the process may not write (mode 444
for another user). A test such as ``os.access`` is not enough: it says yes to ``/proc`` as root.
Every failure is one :class:`~domega.errors.DomegaError` naming the path (and the flag that gave
it) and what to do. The returned :class:`OutputFile` is filled later and renamed over the target
(:meth:`OutputFile.commit`).

Modes. A new file gets the mode the umask gives (``0o666 & ~umask``), a replaced file keeps its
old mode (and, where permitted, owner and group). A symbolic link is written through: the file
it points to is replaced, the link stays.

No temporary file is left behind: it is removed on any failure, on Ctrl-C
(:exc:`KeyboardInterrupt` goes through the same ``except``), by :func:`discard_pending` (the CLI
calls it on every exit) and at interpreter exit. Cheap to import: no numerics.
"""

from __future__ import annotations

import atexit
import errno
import os
import stat
import tempfile
from pathlib import Path
from typing import Callable

from .errors import DomegaError

__all__ = ["OutputFile", "atomic_write", "discard_pending", "interrupt_noted", "new_file_mode", "note_interrupt",
           "prepare_folder", "prepare_output", "write_bytes", "write_text"]

TEMP_PREFIX = ".domega-"
#: prepared outputs not yet committed or discarded (removed by :func:`discard_pending`)
_pending: set["OutputFile"] = set()
#: set by :func:`note_interrupt` (the CLI's SIGINT handler): no output is committed after it
_interrupted = False


def note_interrupt(noted: bool = True) -> None:
    """Record that the user interrupted (Ctrl-C). A KeyboardInterrupt raised where Python cannot
    propagate it (inside a ctypes callback, e.g. llvmlite's object cache during a Numba
    compilation) is printed and dropped; the work then goes on, but every later
    :meth:`OutputFile.commit` raises KeyboardInterrupt instead of writing, so nothing of the
    interrupted command lands. ``noted=False`` clears the record (a new command in this process)."""
    global _interrupted
    _interrupted = noted


def interrupt_noted() -> bool:
    """Whether :func:`note_interrupt` was called in this process."""
    return _interrupted


def _umask() -> int:
    """The process umask, read without changing it where Linux says it (/proc/self/status)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)  # elsewhere: set and restore
    os.umask(old)
    return old


def new_file_mode() -> int:
    """The mode a new file gets from the umask, as ``open(path, "w")`` would give it."""
    return 0o666 & ~_umask()


def _name(path, flag: str | None) -> str:
    return f"{flag} {path}" if flag else str(path)


def _reason(e: OSError) -> str:
    return e.strerror or type(e).__name__


def _folder_error(path, flag, folder: Path, e: OSError) -> DomegaError:
    """A DomegaError for a folder that cannot be made or written in."""
    what = _name(path, flag)
    if isinstance(e, (FileExistsError, NotADirectoryError)) or e.errno in (errno.EEXIST, errno.ENOTDIR):
        # find the component that is a file
        p = folder
        while str(p) not in ("", ".", "/") and not p.exists():
            p = p.parent
        blocker = p if p.exists() and not p.is_dir() else folder
        return DomegaError(f"{what}: {blocker} is a file, not a folder; choose another output path")
    if isinstance(e, PermissionError) or e.errno in (errno.EACCES, errno.EPERM):
        while not folder.exists() and folder != folder.parent:  # the folder that refused a new entry
            folder = folder.parent
        return DomegaError(f"{what}: may not write in the folder {folder} ({_reason(e)}); "
                           f"choose another folder or change its permissions")
    if e.errno == errno.EROFS:
        return DomegaError(f"{what}: the folder {folder} is on a read-only file system; choose another folder")
    return DomegaError(f"{what}: cannot create a file in the folder {folder} ({_reason(e)}); choose another folder")


def _make_folder(path, flag, folder: Path) -> None:
    if folder.is_dir():
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        if e.errno in (errno.ENOENT, errno.EROFS, errno.ENOSPC, errno.EIO):  # e.g. under /proc
            raise DomegaError(f"{_name(path, flag)}: cannot create the folder {folder} ({_reason(e)}); "
                              f"choose another folder") from None
        raise _folder_error(path, flag, folder, e) from None


class OutputFile:
    """A file being written: the temporary file ``tmp`` next to the target ``path``.

    Made by :func:`prepare_output`. Fill ``tmp`` (or pass the OutputFile to :func:`atomic_write`
    and the writers built on it), then :meth:`commit` renames it over ``path`` with the final
    mode; :meth:`discard` removes it. As a context manager it discards on an exception.
    ``os.fspath`` and ``str`` give the target path.
    """

    def __init__(self, path: Path, tmp: Path, mode: int, owner: tuple[int, int] | None, flag: str | None):
        self.path, self.tmp, self.mode, self.owner, self.flag = path, tmp, mode, owner, flag
        self.done = False
        _pending.add(self)

    def __fspath__(self) -> str:
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)

    def __repr__(self) -> str:
        return f"OutputFile({str(self.path)!r})"

    def commit(self) -> Path:
        """Give the temporary file its final mode and rename it over the target."""
        assert not self.done, f"{self.path} was already written"
        if _interrupted:  # Ctrl-C came and was swallowed on the way (note_interrupt): write nothing
            self.discard()
            raise KeyboardInterrupt
        try:
            if self.owner is not None:
                try:
                    os.chown(self.tmp, *self.owner)
                except OSError:  # not permitted: the new file is ours
                    pass
            os.chmod(self.tmp, self.mode)
            os.replace(self.tmp, self.path)
        except OSError as e:
            self.discard()
            raise DomegaError(f"{_name(self.path, self.flag)}: cannot replace the file ({_reason(e)}); "
                              f"check its permissions and attributes (lsattr)") from None
        except BaseException:
            self.discard()
            raise
        self.done = True
        _pending.discard(self)
        return self.path

    def discard(self) -> None:
        """Remove the temporary file; the target stays as it was."""
        self.done = True
        _pending.discard(self)
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass
        except OSError:  # nothing more to do on the way out
            pass

    def __enter__(self) -> "OutputFile":
        return self

    def __exit__(self, kind, value, tb) -> None:
        if not self.done:
            self.discard()


def prepare_output(path: str | os.PathLike, flag: str | None = None) -> OutputFile:
    """Check that ``path`` can be written and create its temporary file; an :class:`OutputFile`.

    Creates the missing folders. Raises a one-line DomegaError (naming ``flag`` when given) for
    a folder that cannot be made or written in, a parent that is a file, a target that is a
    folder or not a regular file, and a target this process may not write (immutable, write
    protected). Nothing existing is changed.
    """
    if isinstance(path, OutputFile):
        return path
    if str(path).endswith(("/", os.sep)):
        raise DomegaError(f"{_name(path, flag)}: names a folder (it ends in {os.sep}); give a file name")
    shown = Path(path)
    target = Path(os.path.realpath(shown)) if shown.is_symlink() else shown  # write through a link
    what = _name(shown, flag)
    if target.is_dir():
        raise DomegaError(f"{what}: is a folder; give a file name")
    folder = target.parent if str(target.parent) else Path(".")
    _make_folder(shown, flag, folder)
    owner = None
    if os.path.lexists(target):
        try:
            st = os.stat(target)
        except OSError as e:
            raise DomegaError(f"{what}: cannot read the existing file's attributes ({_reason(e)})") from None
        if not stat.S_ISREG(st.st_mode):
            raise DomegaError(f"{what}: exists and is not a regular file (a device, pipe or socket); "
                              f"give a file name")
        try:  # may this process write the file? (append, no truncation: nothing changes)
            os.close(os.open(target, os.O_WRONLY | os.O_APPEND))
        except OSError as e:
            if e.errno == errno.EPERM:
                raise DomegaError(f"{what}: the file is immutable or append-only (see lsattr); "
                                  f"remove the attribute (chattr -i) or choose another name") from None
            if e.errno == errno.EACCES:
                raise DomegaError(f"{what}: the file is write-protected; change its permissions (chmod u+w) "
                                  f"or choose another name") from None
            raise DomegaError(f"{what}: cannot write the file ({_reason(e)}); choose another name") from None
        mode = stat.S_IMODE(st.st_mode)
        owner = (st.st_uid, st.st_gid)
    else:
        mode = new_file_mode()
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=target.suffix, dir=folder)
    except OSError as e:
        raise _folder_error(shown, flag, folder, e) from None
    os.close(fd)
    if owner is not None and (not hasattr(os, "getuid") or owner == (os.getuid(), os.getgid())):
        owner = None  # ours already (or no owners on this system)
    return OutputFile(target, Path(tmp), mode, owner, flag)


def prepare_folder(path: str | os.PathLike, flag: str | None = None) -> Path:
    """Make folder ``path`` (and its parents) and check a file can be created in it; a DomegaError
    naming ``flag`` otherwise. Leaves nothing but the folder."""
    folder = Path(path)
    what = _name(folder, flag)
    if folder.exists() and not folder.is_dir():
        raise DomegaError(f"{what}: is a file, not a folder; give a folder name")
    _make_folder(folder, flag, folder)
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=folder)
    except OSError as e:
        raise _folder_error(folder, flag, folder, e) from None
    os.close(fd)
    os.unlink(tmp)
    return folder


def discard_pending() -> None:
    """Remove the temporary file of every prepared output not yet written (the CLI calls this on
    every exit, Ctrl-C included; also run at interpreter exit)."""
    for out in list(_pending):
        out.discard()


atexit.register(discard_pending)


def atomic_write(path: str | os.PathLike | OutputFile, writer: Callable[[str], object],
                 mode: int | None = None) -> Path:
    """Call ``writer(tmp)`` on a temporary path next to ``path``, then rename it over ``path``.

    ``path`` is a path or an :class:`OutputFile` from :func:`prepare_output` (checked before
    the work). The temporary file has the target's suffix (writers that pick a format by suffix
    work). The result gets ``mode`` if given, else the old file's mode, or the umask's for a new
    file. The folder is created if missing. On any failure (or Ctrl-C) the temporary file is
    removed and ``path`` keeps its old contents; an OSError of the writer is re-raised, or becomes a
    DomegaError naming the flag for an output prepared with one. Returns the target as a Path.
    """
    out = prepare_output(path)
    with out:
        try:
            writer(str(out.tmp))
        except OSError as e:
            if out.flag is None:  # the API's callers get the OSError itself
                raise
            raise DomegaError(f"{_name(out.path, out.flag)}: cannot write ({_reason(e)})") from None
        if mode is not None:
            out.mode = mode
        return out.commit()


def write_text(path: str | os.PathLike | OutputFile, text: str, mode: int | None = None) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), mode)


def write_bytes(path: str | os.PathLike | OutputFile, data: bytes, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data), mode)
