"""Shared by the benchmarks: machine details and writing one section of docs/BENCHMARKS.md."""

from __future__ import annotations

import os
import platform
import re
import subprocess
import time
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "BENCHMARKS.md"


def machine_details() -> dict:
    info = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "cores": os.cpu_count(),
            "python": platform.python_version()}
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        m = re.search(r"Model name:\s*(.+)", lscpu)
        info["cpu"] = m.group(1).strip() if m else platform.processor()
        mhz = re.search(r"BogoMIPS:\s*([\d.]+)", lscpu)
        flags = lscpu
        if mhz:
            ghz = float(mhz.group(1)) / 2000.0
            info["ghz"] = round(ghz, 2)
            # Zen 4 runs AVX-512 on 256-bit units: 2 FMA pipes x 4 doubles x 2 flops per cycle.
            lanes = 4 if "avx512f" in flags or "avx2" in flags else 2
            info["peak_fp64_gflops"] = round(2 * 2 * lanes * ghz * (os.cpu_count() or 1), 1)
            info["peak_note"] = f"{os.cpu_count()} cores x {ghz:.2f} GHz x 2 FMA pipes x {lanes} doubles x 2"
    except OSError:
        info["cpu"] = platform.processor()
    try:
        with open("/proc/meminfo") as f:
            info["ram_gib"] = round(int(f.readline().split()[1]) / 2**20, 1)
    except OSError:
        pass
    import numba
    import numpy

    info["numpy"], info["numba"] = numpy.__version__, numba.__version__
    info["load"] = os.getloadavg()[0]
    return info


def machine_basics() -> dict:
    """Date, CPU model, usable cores, RAM, load and the core library versions, as strings."""
    import numba
    import numpy
    import scipy

    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        cpu = re.search(r"^Model name:\s*(.+)$", lscpu, re.M).group(1).strip()
    except (OSError, subprocess.CalledProcessError, AttributeError):
        cpu = platform.processor() or "unknown"
    try:
        kb = int(re.search(r"^MemTotal:\s*(\d+) kB", Path("/proc/meminfo").read_text(), re.M).group(1))
        ram = f"{kb / 2**20:.1f} GiB"
    except (OSError, AttributeError):
        ram = "unknown"
    return {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "cpu": cpu,
        "cores": f"{len(os.sched_getaffinity(0))} usable of {os.cpu_count()}",
        "ram": ram,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,
        "load": os.getloadavg()[0],
    }


def replace_section(begin: str, end: str, text: str, doc: Path | None = None) -> None:
    """Replace the text between the markers ``begin`` and ``end`` of ``doc`` (or append it), keeping the rest."""
    doc = DOC if doc is None else doc
    section = f"{begin}\n{text.rstrip()}\n{end}"
    old = doc.read_text() if doc.exists() else "# Benchmarks\n\nTimings are measurements, not tests.\n"
    if begin in old and end in old[old.index(begin):]:
        a = old.index(begin)
        b = old.index(end, a) + len(end)
        new = old[:a] + section + old[b:]
    else:
        new = old.rstrip("\n") + "\n\n" + section + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(new)


def write_section(key: str, title: str, lines: list[str], mach: dict) -> None:
    """Replace (or append) the section between BEGIN/END markers for ``key``, with a machine line."""
    head = (f"Machine: {mach.get('cpu')}, {mach.get('cores')} cores, {mach.get('ram_gib')} GiB; "
            f"Python {mach.get('python')}, NumPy {mach.get('numpy')}, Numba {mach.get('numba')}; "
            f"{mach.get('date')}; load average at start {mach.get('load'):.2f}.")
    replace_section(f"<!-- BEGIN {key} -->", f"<!-- END {key} -->", f"## {title}\n\n{head}\n\n" + "\n".join(lines))
