"""Output paths: every file domega writes is checked before the work, and nothing existing is harmed.

For every command that writes (render -o/--png, lights -o/--gltf/--mitsuba, demo -o, compare -o,
report -o) a path that cannot be written is one line ``domega: error: ...``, exit status 2,
naming the flag and the path, found before any work (the work functions are replaced by ones that
fail the test): an immutable existing file (``chattr +i``), a parent that is a file, a path under
``/proc`` (``os.access`` says yes there as root), a write-protected file or a read-only folder for
a process that may not write them (a forked child that drops to uid 65534). The file the user may
not write stays as it was, no temporary file is left, new files get the umask's mode and a
replaced file keeps its own. ``--scheduler bogus`` is one line too. Progress bars are drawn only
on a terminal (a pseudo-terminal here), so that an error in a log stays one line.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from domega.environment.io import write_exr
from domega.files import TEMP_PREFIX, atomic_write, prepare_output, write_text

REPO_ROOT = Path(__file__).resolve().parents[1]
NOBODY = 65534


def _map(path: Path, h: int = 8, w: int = 16) -> Path:
    rng = np.random.default_rng(3)
    return write_exr(path, 0.2 + rng.random((h, w, 3)))


@pytest.fixture
def small_map(tmp_path) -> Path:
    return _map(tmp_path / "small.exr")


@pytest.fixture
def report_dir(tmp_path) -> Path:
    """A folder whose results.json ``domega report`` accepts (the report is stopped before drawing)."""
    d = tmp_path / "cmp"
    d.mkdir()
    (d / "results.json").write_text(json.dumps({"spec": {"counts": [4]}, "meta": {"report_count": 4},
                                                "rows": [{"map": "m", "brdf": "b", "rel_l2": 0.1}]}))
    return d


def temporaries(folder: Path) -> list[str]:
    return sorted(str(p) for p in Path(folder).rglob(f"{TEMP_PREFIX}*"))


def assert_one_line_error(r, *phrases):
    assert r.code == 2, r
    lines = r.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("domega: error: "), r.err
    assert "Traceback" not in r.err
    for p in phrases:
        assert p in lines[0], (p, lines[0])


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if any command starts its work (rendering, building lights, measuring, drawing)."""
    import domega.api
    import domega.report.html
    from domega.analysis import compare

    def boom(*a, **k):
        raise AssertionError("the work started before the output was checked")

    for mod, name in ((domega.api, "render"), (domega.api, "build_lights"), (domega.api, "load_environment"),
                      (compare, "run_map"), (compare, "cached_reference"), (domega.report.html, "_load_maps")):
        monkeypatch.setattr(mod, name, boom)
    import domega.environment.procedural
    monkeypatch.setattr(domega.environment.procedural, "sky", boom)


def _argv(command: str, flag: str, target: Path, small_map: Path, report_dir: Path) -> list[str]:
    """The command line that writes ``target`` through ``flag`` (the other outputs in a good folder)."""
    good = small_map.parent / "good"
    if command == "render":
        argv = ["render", small_map, "--brdf", "lambert:albedo=0.5", "--res", "4", "-o", good / "r.exr"]
        if flag == "-o":
            argv[-1] = target
        else:
            argv += ["--png", target]
        return argv
    if command == "lights":
        argv = ["lights", small_map, "--method", "grid", "--count", "4", "-o", good / "l.json"]
        if flag == "-o":
            argv[-1] = target
        else:
            argv += [flag, target]
        return argv
    if command == "demo":
        return ["demo", "--res", "4", "-o", target]
    if command == "compare":
        return ["compare", small_map, "--brdf", "lambert:albedo=0.5", "--methods", "grid", "--counts", "4",
                "--res", "4", "--scheduler", "sync", "--quiet", "-o", target]
    assert command == "report"
    return ["report", report_dir, "-o", target]


#: every (command, output flag, suffix of a file it takes; "" for a folder)
WRITERS = [("render", "-o", ".exr"), ("render", "--png", ".png"), ("lights", "-o", ".json"),
           ("lights", "--gltf", ".gltf"), ("lights", "--mitsuba", ".json"), ("demo", "-o", ""),
           ("compare", "-o", ""), ("report", "-o", ".html")]
WRITER_IDS = [f"{c}{f}" for c, f, _ in WRITERS]


def _chattr(flag: str, path: Path) -> bool:
    if shutil.which("chattr") is None:
        return False
    return subprocess.run(["chattr", flag, str(path)], capture_output=True).returncode == 0


# ---- a parent that is a file, /proc, an immutable file: one line, before the work ------------

@pytest.mark.parametrize("command, flag, suffix", WRITERS, ids=WRITER_IDS)
def test_parent_is_a_file(cli, small_map, report_dir, tmp_path, no_work, command, flag, suffix):
    blocker = tmp_path / "out" / "afile"
    blocker.parent.mkdir()
    blocker.write_text("keep me")
    target = blocker / "sub" / f"x{suffix}"
    r = cli(*_argv(command, flag, target, small_map, report_dir))
    assert_one_line_error(r, flag, str(target), "is a file, not a folder")
    assert blocker.read_text() == "keep me"
    assert temporaries(tmp_path) == []


@pytest.mark.parametrize("command, flag, suffix", WRITERS, ids=WRITER_IDS)
def test_path_under_proc(cli, small_map, report_dir, tmp_path, no_work, command, flag, suffix):
    target = Path("/proc") / f"domega-test{suffix}"
    r = cli(*_argv(command, flag, target, small_map, report_dir))
    assert_one_line_error(r, flag, "/proc")
    assert temporaries(tmp_path) == []


@pytest.mark.parametrize("command, flag, suffix", [w for w in WRITERS if w[2]],
                         ids=[i for w, i in zip(WRITERS, WRITER_IDS) if w[2]])
def test_immutable_file_is_refused_and_kept(cli, small_map, report_dir, tmp_path, no_work, command, flag, suffix):
    target = tmp_path / "out" / f"x{suffix}"
    target.parent.mkdir()
    target.write_bytes(b"immutable")
    if not _chattr("+i", target):
        pytest.skip("chattr +i is not available or not supported on this file system")
    try:
        r = cli(*_argv(command, flag, target, small_map, report_dir))
        assert_one_line_error(r, flag, str(target), "immutable", "chattr -i")
        assert target.read_bytes() == b"immutable"
        assert temporaries(tmp_path) == []
    finally:
        _chattr("-i", target)


@pytest.mark.parametrize("command", ["demo", "compare"])
def test_immutable_file_inside_an_output_folder(cli, small_map, report_dir, tmp_path, no_work, command):
    out = tmp_path / "out"
    out.mkdir()
    inside = out / ("sky.exr" if command == "demo" else "results.json")
    inside.write_bytes(b"old")
    if not _chattr("+i", inside):
        pytest.skip("chattr +i is not available or not supported on this file system")
    try:
        r = cli(*_argv(command, "-o", out, small_map, report_dir))
        assert_one_line_error(r, "-o", str(inside), "immutable")
        assert inside.read_bytes() == b"old"
        assert temporaries(tmp_path) == []
    finally:
        _chattr("-i", inside)


@pytest.mark.parametrize("command, flag, suffix", [w for w in WRITERS if w[2]],
                         ids=[i for w, i in zip(WRITERS, WRITER_IDS) if w[2]])
def test_output_that_is_a_folder(cli, small_map, report_dir, tmp_path, no_work, command, flag, suffix):
    target = tmp_path / "out" / f"x{suffix}"
    target.mkdir(parents=True)
    r = cli(*_argv(command, flag, target, small_map, report_dir))
    assert_one_line_error(r, flag, str(target), "folder")
    assert target.is_dir() and temporaries(tmp_path) == []


@pytest.mark.parametrize("command, flag, suffix", [w for w in WRITERS if w[2]],
                         ids=[i for w, i in zip(WRITERS, WRITER_IDS) if w[2]])
def test_output_ending_in_a_slash(cli, small_map, report_dir, tmp_path, no_work, command, flag, suffix):
    target = f"{tmp_path}/x{suffix}/"
    r = cli(*_argv(command, flag, target, small_map, report_dir))
    assert_one_line_error(r, flag, "folder")
    assert not Path(target).exists() and temporaries(tmp_path) == []


def test_device_file_is_refused(cli, small_map, report_dir, no_work):
    # `-o /dev/null.json` is no such thing; a real device under a json name would be replaced by a rename
    r = cli("lights", small_map, "--method", "grid", "--count", "4", "-o", "/dev/null", )
    assert_one_line_error(r, "-o")  # the suffix check; the device check is the API's:
    from domega.errors import DomegaError

    with pytest.raises(DomegaError, match="not a regular file"):
        prepare_output("/dev/null")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_compare_bogus_scheduler_is_one_line_and_touches_nothing(cli, small_map, tmp_path):
    out = tmp_path / "cmp"
    r = cli("compare", small_map, "--brdf", "lambert:albedo=0.5", "--methods", "grid", "--counts", "4",
            "--res", "4", "--scheduler", "bogus", "--quiet", "-o", out)
    assert_one_line_error(r, "--scheduler bogus", "tcp://")
    assert not out.exists()


# ---- a process that may not write: a forked child as uid 65534 -------------------------------

@pytest.fixture
def shared_dir():
    """A folder uid 65534 can reach (pytest's tmp folders are private to root); removed after."""
    if os.geteuid() != 0:
        pytest.skip("needs root to drop to another user (a non-root run is that user already)")
    d = Path(tempfile.mkdtemp(prefix="domega-outputs-"))
    d.chmod(0o777)
    try:
        yield d
    finally:
        for p in d.rglob("*"):
            _chattr("-i", p) if p.is_file() else None
        shutil.rmtree(d, ignore_errors=True)


def as_nobody(argv: list, folder: Path):
    """Run ``domega.cli.main(argv)`` in a forked child that has dropped to uid/gid 65534."""
    from conftest import CliResult

    from domega.cli import build_parser, main

    build_parser()  # import every command's modules while this process may still read them
    err = folder / "stderr.txt"
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 99
        try:
            fd = os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            sys.stderr = sys.stdout = os.fdopen(fd, "w", buffering=1)
            code = main([str(a) for a in argv])
        except BaseException as e:  # noqa: BLE001 - reported through the exit status and the file
            try:
                print(f"child failed: {type(e).__name__}: {e}", file=sys.stderr)
            except BaseException:
                pass
        finally:
            try:
                sys.stderr.flush()
            finally:
                os._exit(code)
    _, status = os.waitpid(pid, 0)
    text = err.read_text()
    err.unlink()
    return CliResult(os.waitstatus_to_exitcode(status), "", "\n".join(
        line for line in text.splitlines() if not line.startswith("wrote ")))


def test_write_protected_file_is_refused_and_kept(shared_dir, small_map):
    __import__("domega.selection")  # imported before the privileges go

    m = shutil.copy(small_map, shared_dir / "m.exr")
    target = shared_dir / "lights.json"
    target.write_text("protected")
    os.chown(target, NOBODY, NOBODY)
    target.chmod(0o444)
    r = as_nobody(["lights", m, "--method", "grid", "--count", "4", "-o", target], shared_dir)
    assert_one_line_error(r, "-o", str(target), "write-protected")
    assert target.read_text() == "protected" and stat.S_IMODE(target.stat().st_mode) == 0o444
    assert temporaries(shared_dir) == []


@pytest.mark.parametrize("command", ["demo", "compare"])
@pytest.mark.parametrize("missing", [False, True], ids=["folder", "folder-inside"])
def test_read_only_folder(shared_dir, small_map, report_dir, command, missing):
    from domega.analysis.compare import SweepSpec, validate

    m = shutil.copy(small_map, shared_dir / "m.exr")
    validate(SweepSpec(maps=(str(m),), brdfs=("lambert:albedo=0.5",), methods=("grid",), estimators=(),
                       counts=(4,), res=4))  # imports the readers while this process may
    ro = shared_dir / "ro"
    ro.mkdir()
    (ro / "old.txt").write_text("old")
    ro.chmod(0o555)
    out = ro / "new" if missing else ro
    r = as_nobody(_argv(command, "-o", out, Path(m), report_dir), shared_dir)
    assert_one_line_error(r, "-o", str(ro))
    assert sorted(p.name for p in ro.iterdir()) == ["old.txt"] and (ro / "old.txt").read_text() == "old"


# ---- modes: the umask for a new file, the old mode for a replaced one -------------------------

MODE_SCRIPT = r"""
import json, os, sys
from pathlib import Path
import numpy as np
from domega.files import write_text, write_bytes
from domega.environment.io import write_exr, write_png
from domega.cli import main
d = Path(sys.argv[1])
out = {}
write_text(d / "a.txt", "x"); write_bytes(d / "b.bin", b"x")
write_exr(d / "c.exr", np.ones((2, 2, 3))); write_png(d / "d.png", np.ones((2, 2, 3)))
assert main(["lights", sys.argv[2], "--method", "median_cut", "--count", "4", "-o", str(d / "l.json"),
             "--gltf", str(d / "l.gltf"), "--mitsuba", str(d / "s" / "m.json")]) == 0
for p in sorted(d.rglob("*")):
    if p.is_file():
        out[str(p.relative_to(d))] = oct(os.stat(p).st_mode & 0o777)
print(json.dumps(out))
"""


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_new_files_get_the_umask_mode(small_map, tmp_path, umask, mode):
    d = tmp_path / "new"
    d.mkdir()
    p = subprocess.run([sys.executable, "-c", MODE_SCRIPT, str(d), str(small_map)], capture_output=True, text=True,
                       timeout=300, preexec_fn=lambda: os.umask(umask), cwd=REPO_ROOT)
    assert p.returncode == 0, p.stderr
    modes = json.loads(p.stdout.strip().splitlines()[-1])
    assert set(modes) == {"a.txt", "b.bin", "c.exr", "d.png", "l.json", "l.gltf", "s/m.json"}
    assert set(modes.values()) == {oct(mode)}, modes


def test_replaced_file_keeps_its_mode(cli, small_map, tmp_path):
    target = tmp_path / "lights.json"
    target.write_text("old")
    target.chmod(0o640)
    r = cli("lights", small_map, "--method", "grid", "--count", "4", "-o", target)
    assert r.code == 0, r.err
    assert stat.S_IMODE(target.stat().st_mode) == 0o640 and json.loads(target.read_text())["count"] == 4
    target.chmod(0o604)
    write_text(target, "new")
    assert stat.S_IMODE(target.stat().st_mode) == 0o604 and target.read_text() == "new"
    assert temporaries(tmp_path) == []


def test_an_explicit_mode_still_wins(tmp_path):
    path = atomic_write(tmp_path / "x.txt", lambda tmp: Path(tmp).write_text("x"), mode=0o600)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_a_symbolic_link_is_written_through(cli, small_map, tmp_path):
    real = tmp_path / "real" / "lights.json"
    real.parent.mkdir()
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert cli("lights", small_map, "--method", "grid", "--count", "4", "-o", link).code == 0
    assert link.is_symlink() and json.loads(real.read_text())["count"] == 4


def test_missing_folders_are_created_and_the_help_says_so(cli, small_map, tmp_path, capsys):
    target = tmp_path / "a" / "b" / "lights.json"
    assert cli("lights", small_map, "--method", "grid", "--count", "4", "-o", target).code == 0
    assert target.is_file()
    from domega.cli import build_parser
    from domega.cli.common import MAKES_FOLDERS

    parser = build_parser()
    for command in ("render", "lights", "demo", "compare", "report"):
        with pytest.raises(SystemExit):
            parser.parse_args([command, "--help"])
        assert MAKES_FOLDERS in " ".join(capsys.readouterr().out.split()), command


# ---- nothing left behind ---------------------------------------------------------------------

def test_a_failed_command_leaves_no_temporary_file(cli, small_map, tmp_path):
    out = tmp_path / "out"
    # the outputs are prepared first, then the BRDF fails: the prepared temporary files go
    r = cli("render", small_map, "--brdf", "plastic:shiny=1", "--res", "4", "-o", out / "r.exr", "--png", out / "r.png")
    assert r.code == 2
    assert temporaries(tmp_path) == []


def test_a_writer_that_fails_leaves_no_temporary_file_and_the_old_file(tmp_path):
    target = tmp_path / "x.exr"
    target.write_bytes(b"old")

    def broken(tmp):
        Path(tmp).write_bytes(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, broken)
    assert target.read_bytes() == b"old" and temporaries(tmp_path) == []


def test_a_prepared_output_is_discarded_unless_committed(tmp_path):
    from domega.files import discard_pending

    out = prepare_output(tmp_path / "x.txt")
    assert out.tmp.exists() and not out.path.exists()
    discard_pending()
    assert not out.tmp.exists() and temporaries(tmp_path) == []


# ---- progress bars only on a terminal --------------------------------------------------------

def _run_on_a_terminal(argv: list, timeout: float = 300):
    """Run ``python -m domega argv`` with stderr on a pseudo-terminal; (exit status, what it drew)."""
    import pty
    import select

    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a new pty is 0 columns wide
    p = subprocess.Popen([sys.executable, "-m", "domega", *map(str, argv)], stdout=subprocess.PIPE,
                         stderr=slave, cwd=REPO_ROOT)
    os.close(slave)
    chunks = []
    while True:
        ready, _, _ = select.select([master], [], [], timeout)
        if not ready:
            p.kill()
            raise AssertionError("no output from the command")
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    p.wait(timeout)
    return p.returncode, b"".join(chunks).decode(errors="replace")


def test_lights_shows_progress_on_a_terminal_only(cli_subprocess, small_map, tmp_path):
    code, drawn = _run_on_a_terminal(["lights", small_map, "--method", "median_cut", "--count", "4",
                                      "-o", tmp_path / "t.json"])
    assert code == 0
    assert "median_cut lights (4)" in drawn and "%" in drawn, drawn
    r = cli_subprocess("lights", small_map, "--method", "median_cut", "--count", "4", "-o", tmp_path / "p.json")
    assert r.code == 0 and r.err == "", r.err  # a pipe: no bar


def test_an_error_in_a_log_is_one_line(cli_subprocess, small_map, tmp_path):
    blocker = tmp_path / "f"
    blocker.write_text("")
    r = cli_subprocess("compare", small_map, "--brdf", "lambert:albedo=0.5", "--methods", "grid", "--counts", "4",
                       "--res", "4", "--scheduler", "sync", "-o", blocker / "out")
    assert_one_line_error(r, "-o", "is a file, not a folder")


# ---- progress inside the work: compare's steps, the builders' stages, the report's sections ----

class Recorder:
    """Stands in for :func:`domega.progress.bar`: records each bar's total, updates and stages."""

    bars: list = []

    def __init__(self, total, desc, unit="step", show=True, leave=False):
        self.total, self.desc, self.show, self.updates, self.stages = total, desc, show, [], []
        Recorder.bars.append(self)

    def update(self, n=1):
        self.updates.append(n)

    def set_postfix_str(self, s, refresh=True):
        self.stages.append(s)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None


@pytest.fixture
def recorder(monkeypatch):
    import domega.progress

    Recorder.bars = []
    monkeypatch.setattr(domega.progress, "bar", Recorder)
    return Recorder


def _two_maps(tmp_path) -> tuple[str, str]:
    return str(_map(tmp_path / "a.exr", 16, 32)), str(_map(tmp_path / "b.exr", 16, 32))


def test_compare_progress_moves_inside_each_map(recorder, tmp_path):
    from domega.analysis.compare import SweepSpec, map_steps, run_sweep

    spec = SweepSpec(maps=_two_maps(tmp_path), brdfs=("lambert:albedo=0.5", "ggx:alpha=0.3"),
                     methods=("grid", "median_cut"), estimators=("eq7-weighted", "eq16-dirac", "eq18-box-point"),
                     counts=(4, 16), res=4)
    run_sweep(spec, tmp_path / "cmp", scheduler="sync", progress=True)
    (bar,) = [b for b in recorder.bars if b.desc == "compare"]
    assert bar.show and bar.total == 2 * map_steps(spec) and sum(bar.updates) == bar.total
    assert len(bar.updates) == bar.total  # one step at a time, not one per map

    recorder.bars = []  # the report of that folder: a step per section
    from domega.report.html import write_report

    write_report(tmp_path / "cmp", progress=True)
    (bar,) = [b for b in recorder.bars if b.desc == "report"]
    assert bar.total == 2 * 2 + 2 and sum(bar.updates) == bar.total  # 4 (map, BRDF) pairs, 2 maps


@pytest.mark.parametrize("method", sorted(__import__("domega.selection", fromlist=["METHODS"]).METHODS))
def test_every_light_builder_reports_its_stages(recorder, method):
    from domega.environment.procedural import sky
    from domega.selection import build_lights
    from domega.selection.methods import STEPS

    build_lights(sky(16, 8), method, 4, progress=True)
    (bar,) = recorder.bars
    assert bar.total == len(STEPS) and bar.stages == list(STEPS) and sum(bar.updates) == len(STEPS)


def _negative_map(tmp_path) -> Path:
    img = 0.2 + np.random.default_rng(5).random((16, 32, 3))
    img[5, 7] = -0.05
    return write_exr(tmp_path / "neg.exr", img)


@pytest.mark.parametrize("scheduler", ["sync", "local"])
def test_warnings_of_the_workers_reach_the_user(cli_subprocess, tmp_path, scheduler):
    m = _negative_map(tmp_path)
    r = cli_subprocess("compare", m, "--brdf", "lambert:albedo=0.5", "--methods", "grid", "--counts", "4",
                       "--res", "4", "--scheduler", scheduler, "-o", tmp_path / "cmp", timeout=600)
    assert r.code == 0, r.err
    lines = [ln for ln in r.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("domega: warning: ") and "absorbed 1 negative" in lines[0], r.err


def test_an_interrupt_that_was_swallowed_stops_every_later_commit(tmp_path):
    """A Ctrl-C raised inside a ctypes callback (llvmlite's object cache, during a Numba compile)
    is dropped by Python; the CLI's SIGINT handler notes it first, and no output is committed."""
    from domega.files import interrupt_noted, note_interrupt, prepare_output

    target = tmp_path / "x.json"
    target.write_text("old")
    out = prepare_output(target)
    out.tmp.write_text("new")
    note_interrupt()
    try:
        assert interrupt_noted()
        with pytest.raises(KeyboardInterrupt):
            out.commit()
    finally:
        note_interrupt(False)
    assert target.read_text() == "old" and temporaries(tmp_path) == []


def test_the_cli_exits_130_after_a_swallowed_interrupt(small_map, tmp_path, monkeypatch, capsys, request):
    """The command's work goes on after a dropped KeyboardInterrupt, but it writes nothing, prints
    only ``domega: interrupted`` and exits 130."""
    import signal

    # SIGINT as an interactive process has it (the CLI leaves an ignored SIGINT ignored, as under
    # `nohup ... &`, which the test harness itself may have been started with)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, previous))

    import domega.api as api
    from domega.cli import main

    real = api.build_lights

    def swallowed(*a, **k):
        result = real(*a, **k)
        try:  # the CLI's handler, as a SIGINT arriving now would run it
            signal.getsignal(signal.SIGINT)(signal.SIGINT, None)
        except KeyboardInterrupt:
            pass  # what a ctypes callback does with it
        return result

    monkeypatch.setattr(api, "build_lights", swallowed)
    out = tmp_path / "l.json"
    out.write_text("old")
    code = main(["lights", str(small_map), "--method", "median_cut", "--count", "4", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 130, err
    assert err.strip().splitlines()[-1] == "domega: interrupted"
    assert out.read_text() == "old" and temporaries(tmp_path) == []
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # given back
    from domega.files import interrupt_noted

    assert not interrupt_noted()  # and the process's next write is not refused
    monkeypatch.undo()
    assert main(["lights", str(small_map), "--method", "median_cut", "--count", "4", "-o", str(out)]) == 0
    assert json.loads(out.read_text())["lights"]


def test_running_out_of_memory_anywhere_is_one_line(small_map, tmp_path, monkeypatch, capsys):
    import domega.api as api
    from domega.cli import main

    def no_memory(*a, **k):
        raise MemoryError

    monkeypatch.setattr(api, "build_lights", no_memory)
    out = tmp_path / "l.json"
    assert main(["lights", str(small_map), "--method", "median_cut", "--count", "4", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == ["domega: error: out of memory; close other programs, or give a smaller map, "
                                        "--res or --count"]
    assert not out.exists() and temporaries(tmp_path) == []
