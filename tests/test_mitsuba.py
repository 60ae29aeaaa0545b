"""domega's reference sum against Mitsuba 3, an independent renderer.

The same unit sphere, camera and environment map are rendered by Mitsuba (``direct`` integrator,
``envmap`` emitter, ``orthographic`` sensor, box filter; see ``domega.analysis.mitsuba``) with K seeds, and
by domega's reference sum under the bilinear reading (Mitsuba's envmap node model). Pixel by pixel,
z = (domega - Mitsuba mean) / Mitsuba stderr; the bilinear reading must give RMS(z) in [0.8, 1.3]
at a spp where Mitsuba's stderr is below 1% of every compared value. The box reading is reported
alongside (printed; run with ``-s`` or ``-rA`` to see it; ``bench/validate_mitsuba.py`` records it
in ``docs/VALIDATION.md``).

Both sides read the raw file: Mitsuba integrates the signed half-float values of the EXR
(DWAB ringing leaves mild negatives in these maps), so domega loads it with ``negative='keep'``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from conftest import HDRI_DIR
from domega.analysis.mitsuba import (MATERIALS, agreement, interior_pixels, load_mitsuba, null_rms_z, render_domega,
                                     render_mitsuba, rotation_y)

pytestmark = pytest.mark.slow

MAPS = ("city", "apartment")
RES = 32  # 600 interior pixels x 3 channels: RMS(z) known to ~3%, and CI stays short
SPP = 2048
SEEDS = tuple(range(32))  # stderr from 32 renders; null RMS(z) = sqrt(31/29) = 1.034

#: acceptance band for RMS(z) under the bilinear reading (null value 1.034 with 32 seeds).
RMS_Z_RANGE = (0.8, 1.3)
#: compare only where Mitsuba's stderr is below 1% of the value (else the test is blunt).
MAX_REL_STDERR = 0.01
#: Whole pixel square inside this radius: no pixel is partly covered by the silhouette.
INTERIOR = 0.9
#: 2 x 2 Gauss-Legendre over each pixel: footprint-rule error <= 3e-4 RMS relative on these maps
#: (measured against 6 x 6), ~0.1 stderr; the pixel centre alone is off by ~1% RMS for GGX 0.1.
FOOTPRINT_ORDER = 2


@pytest.fixture(scope="module")
def mi():
    try:
        return load_mitsuba()
    except ImportError as exc:
        pytest.skip(f"Mitsuba 3 comparison needs the mitsuba package: {exc}")


def map_path(name: str):
    path = HDRI_DIR / f"{name}.exr"
    if not path.exists():
        pytest.skip(f"shared map {path} is absent")
    return path


@lru_cache(maxsize=None)
def environment(name: str):
    from domega.environment.io import load_environment

    # Mitsuba integrates the file's signed values, so keep the negatives (module docstring).
    return load_environment(map_path(name), negative="keep", warn=False)


def mitsuba_estimate(mi, name: str, material: str):
    pixels = interior_pixels(RES, INTERIOR)
    return render_mitsuba(mi, map_path(name), MATERIALS[material], RES, SPP, SEEDS, pixels)


@pytest.mark.parametrize("material", list(MATERIALS))
@pytest.mark.parametrize("name", MAPS)
def test_bilinear_reading_agrees_with_mitsuba(mi, name, material):
    from domega.environment import quadrature

    est = mitsuba_estimate(mi, name, material)
    rel_se = est.relative_stderr
    assert rel_se.max() < MAX_REL_STDERR, (
        f"Mitsuba's stderr reaches {100 * rel_se.max():.2f}% of a pixel value at {SPP} spp x {len(SEEDS)} seeds; "
        "raise SPP so the comparison is at the 1% level")

    env = environment(name)
    brdf = MATERIALS[material].brdf()
    bilinear = agreement(render_domega(quadrature(env, "bilinear"), brdf, RES, est.pixels, FOOTPRINT_ORDER), est)
    box = agreement(render_domega(quadrature(env, "box"), brdf, RES, est.pixels, FOOTPRINT_ORDER), est)
    print(f"\n{name} {material} ({est.variant}, {RES}x{RES}, {SPP} spp x {len(SEEDS)} seeds, "
          f"{bilinear.values} values, stderr {100 * np.median(rel_se):.2f}% median / {100 * rel_se.max():.2f}% max, "
          f"null RMS(z) {null_rms_z(len(SEEDS)):.3f})")
    for label, a in (("bilinear", bilinear), ("box", box)):
        print(f"  {label:8s} RMS(z) {a.rms_z:.3f}  mean z {a.mean_z:+.3f}  mean rel {100 * a.mean_rel:+.3f}%  "
              f"max |rel| {100 * a.max_abs_rel:.2f}%")
    lo, hi = RMS_Z_RANGE
    assert lo <= bilinear.rms_z <= hi, (
        f"{name} {material}: domega's bilinear reading is {bilinear.rms_z:.3f} Mitsuba standard errors RMS "
        f"from Mitsuba (mean z {bilinear.mean_z:+.3f}, mean rel {100 * bilinear.mean_rel:+.3f}%); "
        f"expected {lo}..{hi}")

    if material == "ggx-0.1":
        # The comparison can fail: on the sharpest lobe, nodes at u = i/W instead of Mitsuba's
        # (i + 1/2)/W (the map turned by half a pixel about the pole) must leave the band.
        shifted = env.rotated(rotation_y(np.pi / env.partition.width))
        a = agreement(render_domega(quadrature(shifted, "bilinear"), brdf, RES, est.pixels, FOOTPRINT_ORDER), est)
        print(f"  nodes shifted by half a pixel: RMS(z) {a.rms_z:.3f}, mean rel {100 * a.mean_rel:+.3f}%")
        assert a.rms_z > hi, f"{name}: a half-pixel node shift went unnoticed (RMS(z) {a.rms_z:.3f})"
