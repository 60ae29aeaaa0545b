"""Node.js and the npm packages the engine tests use (three, ktx-parse), found without the network.

``.ci/run`` installs them with npm into ``tests/.npm/node_modules`` (ignored by git); a
``DOMEGA_NODE_MODULES`` folder is used instead when set. Tests that need them are skipped, with
the reason, when node or the packages are absent.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

NODE = shutil.which("node")
NODE_MODULES = Path(os.environ.get("DOMEGA_NODE_MODULES") or Path(__file__).parent / ".npm" / "node_modules")


def _missing(*packages: str) -> str | None:
    if NODE is None:
        return "node is not installed (apt-get install nodejs npm; .ci/run does it)"
    absent = [p for p in packages if not (NODE_MODULES / p / "package.json").is_file()]
    if absent:
        return (f"npm packages {', '.join(absent)} are not in {NODE_MODULES} (.ci/run installs them: "
                f"npm install --prefix tests/.npm three ktx-parse; or set DOMEGA_NODE_MODULES)")
    return None


def needs_node(*packages: str):
    why = _missing(*packages)
    return pytest.mark.skipif(why is not None, reason=why or "")
