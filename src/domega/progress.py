"""Progress bars: one home for how domega shows progress on long work.

A bar is drawn on stderr only when stderr is a terminal, so that a log (a pipe, a file, a CI job)
holds only domega's own lines and an error stays one line. Cheap to import: tqdm is imported
when a bar is made.
"""

from __future__ import annotations


def bar(total: int | None, desc: str, unit: str = "step", show: bool = True, leave: bool = False):
    """A tqdm bar of ``total`` steps on stderr; inert (updates do nothing) unless ``show`` and
    stderr is a terminal. Use it as a context manager, or close it, so that Ctrl-C leaves a clean line."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=leave, disable=None if show else True)
