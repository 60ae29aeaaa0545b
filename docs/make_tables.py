"""The README's estimator and light-method tables, from the registries.

    python docs/make_tables.py         # rewrites the marked sections of README.md

Each table sits between an opening marker ``<!-- NAME: ... -->`` and ``<!-- /NAME -->``;
tests/test_registry.py fails while README.md differs from what this script writes.
"""

from __future__ import annotations

import re
from pathlib import Path

from domega.estimator import registry
from domega.selection import methods

README = Path(__file__).resolve().parents[1] / "README.md"
TABLES = {"light-methods": methods.markdown, "estimators": registry.markdown}


def render(text: str) -> str:
    """``text`` with every marked table regenerated."""
    for name, table in TABLES.items():
        pattern = re.compile(rf"(<!-- {name}:[^\n]*-->\n).*?(\n<!-- /{name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{README}: no <!-- {name}: ... --> ... <!-- /{name} --> section")
        text = pattern.sub(lambda m: m.group(1) + table() + m.group(2), text)
    return text


if __name__ == "__main__":
    README.write_text(render(README.read_text()))
    print(f"wrote {README}")
