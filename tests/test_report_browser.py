"""``domega report``: the HTML page of a compare folder, opened in a real headless Chromium.

The browser is Debian's ``chromium`` (installed by ``.ci/run``), driven by Playwright with
``executable_path``, so no browser is downloaded; the browser tests are skipped, with the
reason, only when that executable is absent.
"""

from __future__ import annotations

import io
import shutil

import numpy as np
import pytest

from domega.environment.io import write_exr

CHROMIUM = shutil.which("chromium")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed (apt-get install chromium)")


def _sky(width: int = 64, height: int = 32) -> np.ndarray:
    v = (np.arange(height) + 0.5) / height
    img = np.empty((height, width, 3))
    img[...] = np.where(v[:, None, None] < 0.5, [0.3, 0.5, 1.0], [0.4, 0.3, 0.2])
    img[5:7, 12:14] = [300.0, 280.0, 250.0]  # a small sun
    img[20:22, 40:44] = [30.0, 10.0, 5.0]  # a warm lamp below the horizon
    return img


@pytest.fixture(scope="module")
def compare_dir(tmp_path_factory):
    """A tiny ``domega compare`` folder: one map, two BRDFs, a box and a Dirac method."""
    from domega.cli import main

    d = tmp_path_factory.mktemp("report")
    env = write_exr(d / "tiny.exr", _sky())
    out = d / "cmp"
    code = main(["compare", str(env), "--brdf", "lambert:albedo=0.8", "ggx:alpha=0.3",
                 "--methods", "median_cut", "importance", "--counts", "4,16", "--res", "8",
                 "--scheduler", "sync", "--quiet", "-o", str(out)])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def report(compare_dir):
    from domega.cli import main

    assert main(["report", str(compare_dir)]) == 0
    path = compare_dir / "report.html"
    assert path.is_file()
    return path


def test_report_is_self_contained(report):
    text = report.read_text()
    assert text.startswith("<!DOCTYPE html>")
    assert "http://" not in text and "https://" not in text  # nothing to fetch
    assert text.count("data:image/png;base64,") >= 2 * 3 + 2  # per pair 3 figures, per map 2
    assert 'class="sortable"' in text


def test_report_without_results_fails_on_one_line(cli, tmp_path):
    r = cli("report", str(tmp_path))
    assert r.code == 2
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and "results.json" in lines[0] and lines[0].startswith("domega: error:")
    assert not (tmp_path / "report.html").exists()


def test_report_count_must_be_the_kept_one(cli, compare_dir, tmp_path):
    r = cli("report", str(compare_dir), "--count", "4", "-o", str(tmp_path / "r.html"))
    assert r.code == 2 and "--report-count 4" in r.err
    assert not (tmp_path / "r.html").exists()


@needs_chromium
def test_report_in_headless_chromium(report, tmp_path):
    from PIL import Image
    from playwright.sync_api import sync_playwright

    problems, requests = [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(report.as_uri(), wait_until="load")

            # Every image is present and decoded.
            images = page.evaluate("Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.alt])")
            assert len(images) >= 8
            broken = [alt for done, width, alt in images if not (done and width > 0)]
            assert not broken, broken
            # Self-contained: the page itself and data: URIs are all that was asked for.
            assert all(u == report.as_uri() or u.startswith("data:") for u in requests), requests

            # The screenshot of the top of the page, taken before any clicks move it.
            shot = tmp_path / "report.png"
            page.screenshot(path=str(shot))

            # Clicking a header sorts its column, again reverses it.
            col = page.evaluate("Array.from(document.querySelectorAll('#rows thead th')).findIndex("
                                "h => h.textContent.trim() === 'rel L2')")
            assert col >= 0
            values = f"Array.from(document.querySelectorAll('#rows tbody tr')).map(r => parseFloat(r.cells[{col}].dataset.v))"
            before = page.evaluate(values)
            assert len(before) > 10 and before != sorted(before)  # so the click has something to do
            header = page.locator("#rows thead th").nth(col)
            header.click()
            asc = page.evaluate(values)
            assert asc == sorted(before)
            assert header.get_attribute("aria-sort") == "ascending"
            header.click()
            assert page.evaluate(values) == sorted(before, reverse=True)
            # The text filter hides the rows that do not match.
            page.fill('input[data-table="rows"]', "importance")
            shown = page.evaluate("Array.from(document.querySelectorAll('#rows tbody tr'))"
                                  ".filter(r => r.style.display !== 'none').map(r => r.cells[2].textContent)")
            assert shown and set(shown) == {"importance"}
        finally:
            browser.close()
    assert not problems, problems

    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    pixels = np.asarray(Image.open(io.BytesIO(data)).convert("L"), dtype=np.float64)
    assert pixels.shape == (900, 1280)
    assert pixels.std() > 10.0  # text, tables and figures, not a blank page
