"""``domega prefilter``: its flags (a contract), its errors, the folders it writes and resuming.

Most tests run the CLI in this process with ``--scheduler sync`` and a stand-in for
``domega.engine.prefilter.bake`` that returns a Bake of the right shapes and counts its calls:
they test the command, not the numbers. The tests marked ``needs_bake`` run the real bake and
pass once it is in the tree (branch ``bake``).
"""

from __future__ import annotations

import importlib.util
import json
import sys
import types

import numpy as np
import pytest

from domega.environment.io import write_exr
from ibl_readers import read_ktx2

HAS_BAKE = importlib.util.find_spec("domega.engine.prefilter") is not None
needs_bake = pytest.mark.skipif(not HAS_BAKE, reason="domega.engine.prefilter.bake is not in this tree yet "
                                                     "(branch bake; passes after the merge)")


def _sky(seed=0, width=32, height=16):
    img = np.full((height, width, 3), 0.5)
    img[2:4, 5:7] = [30.0 + seed, 20.0, 10.0]
    return img


@pytest.fixture
def maps(tmp_path):
    return [write_exr(tmp_path / f"{name}.exr", _sky(i)) for i, name in enumerate(("alpha", "beta", "gamma"))]


@pytest.fixture
def fake_bake(monkeypatch):
    """A stand-in bake: level k of the cube is constant, the env's mean radiance; calls are recorded."""
    from domega.engine.types import Bake, Sun

    calls = []

    def bake(env, *, size=256, mips=None, roughness_map="linear", brdf="ggx", model="box", subdivisions=None,
             sun="none", sh_order=2, sh_window=None, lut=128, tol=0.005, progress=None):
        calls.append({"map": env.name, "size": size, "mips": mips, "sun": sun, "lut": lut, "progress": progress})
        if progress is not None:  # the real bake's protocol: progress(done, total) after each stage
            progress(1, 2)
            progress(2, 2)
        if getattr(bake, "interrupt_at", None) == len(calls):
            raise KeyboardInterrupt
        mean = env.power / (4 * np.pi)
        spec = [np.broadcast_to(mean, (6, size >> k, size >> k, 3)).astype(np.float32) for k in range(mips)]
        s = Sun(np.array([0.0, 1.0, 0.0]), np.array([5.0, 4.0, 3.0]), 4.2, 2.0, 4) if sun == "auto" else None
        return Bake(spec, np.linspace(0, 1, mips), roughness_map, np.full((6, 8, 8, 3), np.pi, np.float32),
                    np.zeros(((sh_order + 1) ** 2, 3)), {"threejs": np.zeros((9, 3))},
                    np.zeros((lut, lut, 4), np.float32), s, {"map": env.name, "yaw": 0.0})

    module = types.ModuleType("domega.engine.prefilter")
    module.bake = bake
    monkeypatch.setitem(sys.modules, "domega.engine.prefilter", module)
    import domega.engine

    monkeypatch.setattr(domega.engine, "prefilter", module, raising=False)
    bake.calls = calls
    return bake


@pytest.mark.parametrize("argv, words", [
    (["--size", "300"], ["--size 300", "power of two"]),
    (["--size", "2"], ["--size 2", "from 4 to 8192"]),
    (["--size", "64", "--mips", "8"], ["--mips 8", "1 to 7", "down to 1x1"]),
    (["--mips", "0"], ["--mips 0"]),
    (["--sh-order", "5"], ["--sh-order 5", "0 to 4"]),
    (["--lut", "4"], ["--lut 4"]),
    (["--tol", "0"], ["--tol 0"]),
    (["--yaw", "nan"], ["--yaw"]),
])
def test_bad_arguments_fail_on_one_line_before_any_work(cli, maps, tmp_path, argv, words):
    r = cli("prefilter", maps[0], "-o", tmp_path / "out", *argv)
    assert r.code == 2
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("domega: error:"), r.err
    assert all(w in lines[0] for w in words), lines[0]
    assert not (tmp_path / "out").exists()


def test_unknown_format_is_refused_by_name(cli, maps, tmp_path):
    with pytest.raises(SystemExit) as e:
        cli("prefilter", maps[0], "-o", tmp_path / "out", "--format", "rgb9e5")
    assert e.value.code == 2


def test_a_missing_map_and_two_maps_of_one_name(cli, maps, tmp_path):
    r = cli("prefilter", tmp_path / "nope.exr", "-o", tmp_path / "out", "--scheduler", "sync")
    assert r.code == 2 and "nope.exr" in r.err
    (tmp_path / "x").mkdir()
    other = write_exr(tmp_path / "x" / "alpha.exr", _sky())
    r = cli("prefilter", maps[0], other, "-o", tmp_path / "out", "--scheduler", "sync")
    assert r.code == 2 and "alpha" in r.err and r.err.count("\n") == 1


def test_one_map_writes_the_folder_and_resumes(cli, maps, tmp_path, fake_bake):
    out = tmp_path / "out"
    r = cli("prefilter", maps[0], "-o", out, "--size", "16", "--lut", "16", "--scheduler", "sync", "--quiet")
    assert r.code == 0, r.err
    assert fake_bake.calls[0]["size"] == 16 and fake_bake.calls[0]["mips"] == 3  # default: down to 4x4
    assert fake_bake.calls[0]["progress"] is None  # --quiet
    ktx = read_ktx2((out / "specular.ktx2").read_bytes())
    assert [lv.shape[1] for lv in ktx["levels"]] == [16, 8, 4]
    ibl = json.loads((out / "ibl.json").read_text())
    assert len(ibl["run_key"]) == 24 and ibl["lut"]["size"] == 16
    assert not list(out.rglob(".domega-*"))
    # the same arguments again: nothing to do; another argument: baked again
    r = cli("prefilter", maps[0], "-o", out, "--size", "16", "--lut", "16", "--scheduler", "sync")
    assert r.code == 0 and "already baked" in r.out and len(fake_bake.calls) == 1
    r = cli("prefilter", maps[0], "-o", out, "--size", "16", "--lut", "8", "--scheduler", "sync")
    assert r.code == 0 and len(fake_bake.calls) == 2
    assert callable(fake_bake.calls[1]["progress"])  # a bar (drawn on a terminal only)


def test_many_maps_one_folder_each_resumed_after_ctrl_c(cli, maps, tmp_path, fake_bake):
    out = tmp_path / "out"
    args = ["prefilter", *maps, "-o", out, "--size", "8", "--mips", "4", "--lut", "8", "--sun", "auto",
            "--scheduler", "sync"]
    fake_bake.interrupt_at = 2
    r = cli(*args)
    assert r.code == 130 and "interrupted" in r.err
    assert (out / "alpha" / "ibl.json").is_file() and (out / "alpha" / "lights.json").is_file()
    assert not (out / "beta" / "ibl.json").exists() and not list(out.rglob(".domega-*"))
    fake_bake.interrupt_at = None
    r = cli(*args)
    assert r.code == 0, r.err
    assert [c["map"] for c in fake_bake.calls] == ["alpha", "beta", "beta", "gamma"]  # alpha was not baked again
    assert "already baked" in r.out
    for name in ("alpha", "beta", "gamma"):
        ibl = json.loads((out / name / "ibl.json").read_text())
        assert ibl["sun"]["irradiance"] == [5.0, 4.0, 3.0] and ibl["specular"]["mips"] == 4
        assert ibl["provenance"]["map"] == name


def test_half_overflow_names_both_ways_out(cli, tmp_path, fake_bake):
    hot = write_exr(tmp_path / "hot.exr", np.full((16, 32, 3), 1e5))
    r = cli("prefilter", hot, "-o", tmp_path / "out", "--size", "8", "--lut", "8", "--scheduler", "sync")
    assert r.code == 2 and "--format rgba32f" in r.err and "--sun auto" in r.err
    assert not (tmp_path / "out" / "ibl.json").exists()
    r = cli("prefilter", hot, "-o", tmp_path / "out", "--size", "8", "--lut", "8", "--format", "rgba32f",
            "--scheduler", "sync")
    assert r.code == 0 and read_ktx2((tmp_path / "out" / "specular.ktx2").read_bytes())["vkFormat"] == 109


@needs_bake
def test_real_bake_of_a_small_map(cli, maps, tmp_path):
    out = tmp_path / "out"
    r = cli("prefilter", maps[0], "-o", out, "--size", "16", "--lut", "16", "--scheduler", "sync")
    assert r.code == 0, r.err
    ktx = read_ktx2((out / "specular.ktx2").read_bytes())
    assert len(ktx["levels"]) == 3 and np.all(np.isfinite(ktx["levels"][0]))


@needs_bake
def test_real_bake_of_two_maps_on_dask(cli, maps, tmp_path):
    out = tmp_path / "out"
    r = cli("prefilter", *maps[:2], "-o", out, "--size", "8", "--lut", "8", "--scheduler", "local")
    assert r.code == 0, r.err
    assert (out / "alpha" / "ibl.json").is_file() and (out / "beta" / "ibl.json").is_file()


def test_a_bad_scheduler_fails_before_any_folder(cli, maps, tmp_path):
    r = cli("prefilter", *maps[:2], "-o", tmp_path / "out", "--scheduler", "no-such-scheduler")
    assert r.code == 2 and "--scheduler no-such-scheduler" in r.err and r.err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_a_rerun_with_fewer_mips_removes_only_the_old_bakes_own_stale_files(cli, maps, tmp_path, fake_bake):
    out = tmp_path / "out"
    r = cli("prefilter", maps[0], "-o", out, "--size", "16", "--mips", "5", "--lut", "8", "--sun", "auto",
            "--scheduler", "sync", "--quiet")
    assert r.code == 0, r.err
    assert (out / "faces" / "specular_m4_px.exr").is_file() and (out / "lights.json").is_file()
    mine = out / "faces" / "notes.txt"  # not domega's: it stays
    mine.write_text("keep me")
    r = cli("prefilter", maps[0], "-o", out, "--size", "16", "--mips", "2", "--lut", "8", "--scheduler", "sync",
            "--quiet")
    assert r.code == 0, r.err
    ibl = json.loads((out / "ibl.json").read_text())
    listed = set()
    for v in ibl["files"].values():
        for x in ([v] if isinstance(v, str) else v):
            listed.update([x] if isinstance(x, str) else x)
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert on_disk == listed | {"faces/notes.txt"}, on_disk ^ (listed | {"faces/notes.txt"})
    assert not (out / "faces" / "specular_m2_px.exr").exists() and not (out / "lights.json").exists()
    assert mine.read_text() == "keep me"


def test_the_stale_file_cleanup_never_follows_a_linked_folder(cli, maps, tmp_path, fake_bake):
    """faces/ turned into a link to a folder elsewhere: the rerun writes through it, but removes
    nothing there (the old bake's files are not known to be domega's any more)."""
    import shutil

    out = tmp_path / "out"
    args = ["--size", "16", "--lut", "8", "--scheduler", "sync", "--quiet"]
    assert cli("prefilter", maps[0], "-o", out, "--mips", "5", *args).code == 0
    elsewhere = tmp_path / "elsewhere"
    shutil.move(out / "faces", elsewhere)
    (out / "faces").symlink_to(elsewhere, target_is_directory=True)
    old = elsewhere / "specular_m4_px.exr"
    assert old.is_file()
    r = cli("prefilter", maps[0], "-o", out, "--mips", "2", *args)
    assert r.code == 0, r.err
    assert old.is_file()  # not removed through the link
