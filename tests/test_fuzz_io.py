"""Malformed image files end in a DomegaError that names the file, never in a traceback.

Hypothesis mutates valid OpenEXR (ZIP and PIZ, half), Radiance RGBE and PFM files: flipped bits,
overwritten header bytes, zeroed runs, truncations, and headers that declare huge sizes. Every
mutated file must either load as a finite environment map or raise :class:`DomegaError` whose
message names the file; through the CLI, ``domega info`` must exit 0 or 2 with no traceback.
The default suite runs a few hundred cases; the ``slow`` test runs 10,000 (``.ci/run``).
"""

from __future__ import annotations

import contextlib
import io
import re
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from domega.environment.io import _write, load_environment, read_image
from domega.errors import DomegaError

from conftest import HDRI_DIR

#: a mutated file must get its answer well within this (a hang detector, not a timing test)
ANSWER_SECONDS = 120.0
FORMATS = ("exr-zip", "exr-piz", "hdr", "pfm")


def _seed_pixels() -> np.ndarray:
    """A small real map (a shared one, downsampled), or a procedural one without the shared data."""
    real = HDRI_DIR / "city.exr"
    if real.exists():
        return read_image(real)[::8, ::8].copy()
    y, x = np.mgrid[0:32, 0:64]
    return np.stack([1.0 + np.sin(x / 5.0), 1.0 + np.cos(y / 3.0), np.full(x.shape, 0.5)], -1).astype(np.float32)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory) -> dict[str, bytes]:
    import OpenImageIO as oiio

    folder = tmp_path_factory.mktemp("seeds")
    pixels = _seed_pixels()
    out = {}
    for fmt in FORMATS:
        path = folder / ("seed." + fmt.split("-")[0])
        attrs = {"compression": fmt.split("-")[1]} if fmt.startswith("exr") else {}
        _write(str(path), pixels, oiio.HALF if fmt.startswith("exr") else oiio.FLOAT, attrs)
        out[fmt] = path.read_bytes()
    return out


@st.composite
def mutations(draw):
    """A list of (operation, position fraction, value) applied in order to a file's bytes."""
    ops = st.tuples(st.sampled_from(["flip", "set", "zero", "truncate", "insert", "header"]),
                    st.floats(0.0, 1.0, allow_nan=False), st.integers(0, 255))
    return draw(st.lists(ops, min_size=1, max_size=4))


def mutate(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op, where, value in ops:
        if not b:
            break
        # Headers are where parsers go wrong: 'header' aims at the first 256 bytes.
        span = min(len(b), 256) if op == "header" else len(b)
        i = min(int(where * span), len(b) - 1)
        if op == "flip":
            b[i] ^= 1 << (value % 8)
        elif op in ("set", "header"):
            b[i] = value
        elif op == "zero":
            b[i:i + 1 + value % 64] = bytes(len(b[i:i + 1 + value % 64]))
        elif op == "truncate":
            del b[i:]
        else:
            b[i:i] = bytes([value]) * (1 + value % 16)
    return bytes(b)


def huge_header(fmt: str, data: bytes) -> bytes:
    """The file with its declared size set to 10^6 x 10^6 pixels (the pixel data unchanged)."""
    if fmt.startswith("exr"):
        i = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
        return data[:i] + struct.pack("<4i", 0, 0, 999_999, 999_999) + data[i + 16:]
    if fmt == "hdr":
        return re.sub(rb"-Y \d+ \+X \d+", b"-Y 1000000 +X 1000000", data, count=1)
    return re.sub(rb"PF\n\d+ \d+", b"PF\n1000000 1000000", data, count=1)


def check_loads_or_refuses(path: Path) -> str:
    """'ok' or 'error' for one file; anything but a DomegaError naming the file fails the test."""
    try:
        env = load_environment(path, warn=False)
    except DomegaError as exc:
        assert str(path) in str(exc), f"the error does not name the file: {exc}"
        assert "\n" not in str(exc).strip(), f"the error is not one line: {exc!r}"
        return "error"
    assert np.isfinite(env.radiance).all()
    return "ok"


def run_cli_info(path: Path) -> tuple[int, str]:
    from domega.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["info", str(path)])
    return code, err.getvalue()


def _fuzz(seeds, tmp_path, fmt, ops) -> str:
    path = tmp_path / ("case." + fmt.split("-")[0])
    path.write_bytes(mutate(seeds[fmt], ops))
    t0 = time.perf_counter()
    outcome = check_loads_or_refuses(path)
    assert time.perf_counter() - t0 < ANSWER_SECONDS
    return outcome


@pytest.mark.parametrize("fmt", FORMATS)
def test_mutated_files_load_or_fail_cleanly(seeds, tmp_path, fmt):
    @settings(max_examples=75, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(ops=mutations())
    def case(ops):
        _fuzz(seeds, tmp_path, fmt, ops)

    case()


@pytest.mark.parametrize("fmt", FORMATS)
def test_huge_declared_size_is_refused(seeds, tmp_path, fmt):
    path = tmp_path / ("huge." + fmt.split("-")[0])
    path.write_bytes(huge_header(fmt, seeds[fmt]))
    with pytest.raises(DomegaError, match=re.escape(str(path))):
        load_environment(path, warn=False)


def test_header_with_invalid_text_is_an_error(seeds, tmp_path):
    # A byte changed inside an EXR attribute's type name makes OpenImageIO quote non-UTF-8 bytes
    # in its error message; reading that message once raised UnicodeDecodeError.
    data = bytearray(seeds["exr-zip"])
    i = data.index(b"channels\0chlist\0")
    data[i + len("channels") + 4] = 0xD0  # chlist -> chl\xd0st
    path = tmp_path / "bad_attr.exr"
    path.write_bytes(bytes(data))
    assert check_loads_or_refuses(path) == "error"


def test_cli_info_on_mutated_files_exits_0_or_2(seeds, tmp_path):
    @settings(max_examples=40, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(fmt=st.sampled_from(FORMATS), ops=mutations())
    def case(fmt, ops):
        path = tmp_path / ("cli." + fmt.split("-")[0])
        path.write_bytes(mutate(seeds[fmt], ops))
        code, err = run_cli_info(path)
        assert code in (0, 2), err
        assert "Traceback" not in err
        if code == 2:
            assert err.startswith("domega: error: ") and str(path) in err

    case()


@pytest.mark.slow
def test_ten_thousand_mutated_files(seeds, tmp_path):
    outcomes = {"ok": 0, "error": 0}

    @settings(max_examples=2500, deadline=None, derandomize=False, database=None,
              suppress_health_check=list(HealthCheck))
    @given(fmt=st.sampled_from(FORMATS), ops=mutations())
    def case(fmt, ops):
        outcomes[_fuzz(seeds, tmp_path, fmt, ops)] += 1

    for _ in range(4):  # 4 x 2500 cases: hypothesis caps one run's examples
        case()
    assert sum(outcomes.values()) >= 10_000
    print(f"10k fuzz: {outcomes}")


def test_map_larger_than_memory_is_refused_before_reading(seeds, tmp_path, monkeypatch):
    # A map whose load needs more than the system's available memory is refused up front, with
    # the size and the memory it would need, instead of dying in an allocation.
    import domega.limits as limits

    path = tmp_path / "map.exr"
    path.write_bytes(seeds["exr-zip"])
    monkeypatch.setattr(limits, "available_memory", lambda: 1 << 10)
    with pytest.raises(DomegaError, match=r"map\.exr: a \d+x\d+ map needs about .* to load, and 1 KiB is available; "
                                          "use a smaller map"):
        load_environment(path, warn=False)
    monkeypatch.setattr(limits, "available_memory", lambda: None)  # unknown: no refusal
    assert load_environment(path, warn=False).partition.size > 0
