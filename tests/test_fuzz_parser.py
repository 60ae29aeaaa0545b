"""Fuzzing the BRDF spec parser and the layout detection: every outcome is a value or a DomegaError.

Hypothesis feeds :func:`domega.brdf.parse_brdf` random strings (any text, and text over the
grammar's own characters) and structured near-valid specs (registered and misspelled lobe names
and keys, values that are NaN, inf, negative, huge, r/g/b with the wrong number of parts, a key
twice, sums of up to 70 lobes). Each spec must give a BRDF (whose canonical spec parses to itself,
with finite parameters and at most 64 lobes) or a one-line DomegaError; the only warnings allowed
are DomegaWarnings (a reflectance above 1). Nothing is compiled: parsing is the unit under test.

The layout detection (:mod:`domega.environment.layout`) gets random widths and heights (zero,
negative, huge, near the 2:1, 4:3 and 3:4 ratios) and random source names; the detected layout
must fit the size, and :func:`check_layout` must agree with it. :func:`load_environment` gets
small images of random sizes under every layout, and random paths (with ``{face}``, NUL bytes,
folders): a map or a DomegaError naming the file.

The default suite runs a few hundred cases (counted in ``DEFAULT_CASES``); the ``slow`` test runs
more than 10,000 (``.ci/run``).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from domega.brdf import BRDF, parse_brdf
from domega.brdf.model import LOBES
from domega.environment.io import load_environment, write_exr
from domega.environment.layout import LAYOUTS, check_layout, cross_from_faces, detect_layout, faces_from_cross
from domega.errors import DomegaError, DomegaWarning
from domega.limits import MAX_LOBES

#: hypothesis examples per test in the default suite (the sum is the "few hundred")
DEFAULT_CASES = {"text": 150, "grammar_text": 150, "structured": 250, "sizes": 200, "round_trip": 30,
                 "images": 60, "paths": 80}
SETTINGS = dict(deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# ---- the BRDF spec parser -----------------------------------------------------------------

_KEYS = sorted({k for cls in LOBES.values() for k in cls.spec_keys})
_NAMES = list(LOBES) + ["", "Lambert", "lamber", "ggx ", " ggx", "GGX", "phong2", "blinn-phong", "plastic"]
_NEAR_KEYS = _KEYS + ["", "Alpha", "alpha ", " f0", "eta,k", "albedo_", "x", "fresnel", "ks="]
_GRAMMAR_CHARS = "lambertgxphoncisdfkw0123456789.-+e:=,/ \tnaNI"


@st.composite
def numbers(draw) -> str:
    """A value's text: a float in some format, a special value, or junk."""
    kind = draw(st.sampled_from(["float", "float", "int", "special", "junk"]))
    if kind == "float":
        x = draw(st.floats(allow_nan=True, allow_infinity=True, width=64))
        return draw(st.sampled_from([repr(x), f"{x:g}", f"{x:.3e}"]))
    if kind == "int":
        return str(draw(st.integers(-10, 10 ** 6)))
    if kind == "special":
        return draw(st.sampled_from(["nan", "-nan", "inf", "-inf", "1e999", "-1e999", "1e-400", "0", "-0",
                                     "1", "2", "0.5", "1e308", "NaN", "Infinity", "+1", "0x10", "1_000"]))
    return draw(st.text(alphabet=_GRAMMAR_CHARS, max_size=6))


@st.composite
def values(draw) -> str:
    """One number, r/g/b (sometimes with the wrong number of parts), or a word."""
    parts = draw(st.sampled_from([1, 1, 3, 3, 2, 4, 0]))
    if parts == 0:
        return draw(st.sampled_from(["separable", "correlated", "bogus", "", "schlick"]))
    return "/".join(draw(numbers()) for _ in range(parts))


@st.composite
def lobe_specs(draw) -> str:
    name = draw(st.sampled_from(_NAMES))
    cls = LOBES.get(name)
    pool = list(cls.spec_keys) * 3 + _NEAR_KEYS if cls is not None else _NEAR_KEYS
    items = []
    for key in draw(st.lists(st.sampled_from(pool), max_size=5)):  # keys may repeat
        eq = draw(st.sampled_from(["=", "=", "=", "", "==", " = "]))
        items.append(f"{key}{eq}{draw(values())}")
    colon = draw(st.sampled_from([":", ":", ":", "", "::", " : "]))
    return f"{name}{colon}{draw(st.sampled_from([',', ',', ',', ', ', ',,'])).join(items)}"


@st.composite
def brdf_specs(draw) -> str:
    """A near-valid spec: a sum of lobes, sometimes more than the 64 allowed."""
    n = draw(st.one_of(st.integers(1, 4), st.integers(60, 70)))
    if n > 4:  # a long sum: one lobe repeated (the limit must answer before any parsing)
        return "+".join([draw(lobe_specs())] * n)
    return draw(st.sampled_from(["+", "+", " + ", "++"])).join(draw(lobe_specs()) for _ in range(n))


def parse_outcome(spec: str) -> str:
    """'ok' or 'error' for one spec; anything but a BRDF or a one-line DomegaError fails the test."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            brdf = parse_brdf(spec)
        except DomegaError as exc:
            message = str(exc)
            assert message and "\n" not in message, f"not one line: {message!r}"
            assert not caught or all(issubclass(w.category, DomegaWarning) for w in caught)
            return "error"
    others = [w for w in caught if not issubclass(w.category, DomegaWarning)]
    assert not others, [f"{w.category.__name__}: {w.message}" for w in others]
    assert isinstance(brdf, BRDF) and 1 <= len(brdf.lobes) <= MAX_LOBES
    assert np.isfinite(brdf.params()).all(), (spec, brdf.params())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DomegaWarning)
        again = parse_brdf(brdf.spec)
    assert again.spec == brdf.spec, (spec, brdf.spec, again.spec)  # the canonical spec is a fixed point
    return "ok"


def test_parser_on_random_text():
    @settings(max_examples=DEFAULT_CASES["text"], **SETTINGS)
    @given(spec=st.text(max_size=80))
    def case(spec):
        parse_outcome(spec)

    case()


def test_parser_on_text_over_the_grammars_characters():
    @settings(max_examples=DEFAULT_CASES["grammar_text"], **SETTINGS)
    @given(spec=st.text(alphabet=_GRAMMAR_CHARS, max_size=60))
    def case(spec):
        parse_outcome(spec)

    case()


def test_parser_on_near_valid_specs():
    outcomes = {"ok": 0, "error": 0}

    @settings(max_examples=DEFAULT_CASES["structured"], **SETTINGS)
    @given(spec=brdf_specs())
    def case(spec):
        outcomes[parse_outcome(spec)] += 1

    case()
    assert outcomes["ok"] > 0 and outcomes["error"] > 0, outcomes  # the strategy reaches both


@pytest.mark.parametrize("spec", ["lambert:albedo=0.5+", "+", "ggx:", "ggx:alpha=", "lambert:=", ":", "lambert:albedo=1/",
                                  "ggx:alpha=0.2,smith=", "ggx:alpha=0.2,,", "phong:exponent=1e309", "\x00",
                                  "lambert:albedo=0.5\n+ggx:alpha=0.1", "ggx:alpha=1e-320"])
def test_parser_edge_cases(spec):
    parse_outcome(spec)


def test_parser_refuses_a_spec_that_is_not_a_string():
    for bad in (None, 3, b"lambert:albedo=0.5", ["lambert"]):
        with pytest.raises(DomegaError, match="a BRDF spec is a string"):
            parse_brdf(bad)


# ---- the layout detection -----------------------------------------------------------------

_RATIO = {"latlong": (2, 1), "cross-h": (4, 3), "cross-v": (3, 4)}


@st.composite
def sizes(draw) -> tuple[int, int]:
    """(width, height): random, or at/near one of the layouts' ratios, or degenerate."""
    kind = draw(st.sampled_from(["random", "ratio", "near", "degenerate", "huge"]))
    if kind == "random":
        return draw(st.integers(1, 5000)), draw(st.integers(1, 5000))
    if kind == "degenerate":
        return draw(st.integers(-5, 1)), draw(st.integers(-5, 3))
    a, b = _RATIO[draw(st.sampled_from(list(_RATIO)))]
    n = draw(st.integers(1, 10 ** 6 if kind == "huge" else 2000))
    w, h = a * n, b * n
    if kind == "near":
        w, h = w + draw(st.integers(-2, 2)), h + draw(st.integers(-2, 2))
    return w, h


def layout_outcome(w: int, h: int, source: str) -> str:
    try:
        layout = detect_layout(w, h, source)
    except DomegaError as exc:
        assert source in str(exc)
        # No ratio layout fits, and check_layout refuses each of them.
        for name in _RATIO:
            with pytest.raises(DomegaError):
                check_layout(name, w, h, source)
        return "error"
    a, b = _RATIO[layout]
    assert w * b == h * a and w > 0 and h > 0
    check_layout(layout, w, h, source)  # agrees with the detection
    for other in set(_RATIO) - {layout}:
        with pytest.raises(DomegaError, match=f"--layout {other}"):
            check_layout(other, w, h, source)
    return layout


def test_layout_detection_on_random_sizes_and_names():
    @settings(max_examples=DEFAULT_CASES["sizes"], **SETTINGS)
    @given(size=sizes(), source=st.text(max_size=30))
    def case(size, source):
        layout_outcome(*size, source)

    case()


def test_cross_round_trip():
    @settings(max_examples=DEFAULT_CASES["round_trip"], **SETTINGS)
    @given(n=st.integers(1, 12), layout=st.sampled_from(["cross-h", "cross-v"]), seed=st.integers(0, 2 ** 32 - 1))
    def case(n, layout, seed):
        faces = np.random.default_rng(seed).random((6, n, n, 3))
        cross = cross_from_faces(faces, layout)
        assert detect_layout(cross.shape[1], cross.shape[0], "x") == layout
        np.testing.assert_array_equal(faces_from_cross(cross, layout), faces)

    case()


def load_outcome(path, layout: str) -> str:
    """'ok' or 'error' for one load; anything but a finite map or a DomegaError naming the file fails."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            env = load_environment(path, layout=layout, warn=False)
        except DomegaError as exc:
            shown = str(path).replace("{face}", "")
            assert shown[:20] in str(exc) or "--layout" in str(exc) or str(path) in str(exc), str(exc)
            return "error"
    assert not [w for w in caught if not issubclass(w.category, DomegaWarning)]
    assert np.isfinite(env.radiance).all() and env.partition.size > 0
    assert math.isclose(float(env.partition.solid_angles.sum()), 4 * math.pi, rel_tol=1e-9)
    return "ok"


def _image_case(folder, w, h, layout, faces):
    img = np.full((h, w, 3), 0.25, dtype=np.float32)
    if faces:  # six face files of the given size (square or not)
        for tag in ("px", "nx", "py", "ny", "pz", "nz"):
            write_exr(folder / f"f_{tag}.exr", img)
        return load_outcome(folder / "f_{face}.exr", layout)
    path = write_exr(folder / "m.exr", img)
    return load_outcome(path, layout)


@st.composite
def image_cases(draw):
    w, h = draw(st.one_of(st.tuples(st.integers(1, 40), st.integers(1, 40)),
                          st.sampled_from([(16, 8), (8, 6), (6, 8), (4, 4), (2, 1), (1, 1), (4, 3), (3, 4)])))
    return w, h, draw(st.sampled_from(LAYOUTS)), draw(st.booleans())


def test_load_environment_on_random_sizes_and_layouts(tmp_path):
    @settings(max_examples=DEFAULT_CASES["images"], **SETTINGS)
    @given(case=image_cases())
    def case(case):
        _image_case(tmp_path, *case)

    case()


@st.composite
def paths(draw, folder):
    name = draw(st.text(max_size=20))
    kind = draw(st.sampled_from(["plain", "face", "nul", "folder", "suffix"]))
    if kind == "face":
        name = name + "{face}" + draw(st.sampled_from([".exr", ".hdr", "", "{face}"]))
    elif kind == "nul":
        name = name + "\x00.exr"
    elif kind == "folder":
        return str(folder)
    elif kind == "suffix":
        name = name + draw(st.sampled_from([".exr", ".EXR", ".png", ".pfm", ".hdr", ".json"]))
    return str(folder / name.replace("/", "_")) if name else str(folder) + "/"


def test_load_environment_on_random_paths(tmp_path):
    @settings(max_examples=DEFAULT_CASES["paths"], **SETTINGS)
    @given(data=st.data())
    def case(data):
        path = data.draw(paths(tmp_path))
        assert load_outcome(path, data.draw(st.sampled_from(LAYOUTS))) == "error"  # nothing exists there

    case()


# ---- the slow run: more than 10,000 generated cases -----------------------------------------

@pytest.mark.slow
def test_ten_thousand_parser_and_layout_cases(tmp_path):
    counts = {"text": 0, "structured": 0, "sizes": 0, "images": 0, "paths": 0}
    slow = dict(deadline=None, derandomize=False, database=None, suppress_health_check=list(HealthCheck))

    @settings(max_examples=2000, **slow)
    @given(spec=st.one_of(st.text(max_size=80), st.text(alphabet=_GRAMMAR_CHARS, max_size=60)))
    def text(spec):
        parse_outcome(spec)
        counts["text"] += 1

    @settings(max_examples=2000, **slow)
    @given(spec=brdf_specs())
    def structured(spec):
        parse_outcome(spec)
        counts["structured"] += 1

    @settings(max_examples=2000, **slow)
    @given(size=sizes(), source=st.text(max_size=30))
    def layout(size, source):
        layout_outcome(*size, source)
        counts["sizes"] += 1

    @settings(max_examples=500, **slow)
    @given(case=image_cases())
    def images(case):
        _image_case(tmp_path, *case)
        counts["images"] += 1

    @settings(max_examples=500, **slow)
    @given(data=st.data())
    def random_paths(data):
        load_outcome(data.draw(paths(tmp_path / "none")), data.draw(st.sampled_from(LAYOUTS)))
        counts["paths"] += 1

    for _ in range(2):  # hypothesis stops a run early when it sees no new inputs: run each twice
        text(), structured(), layout(), images(), random_paths()
    total = sum(counts.values())
    print(f"parser/layout fuzz: {counts}, {total} cases")
    assert total >= 10_000, counts
