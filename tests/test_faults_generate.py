"""``woodgen generate`` under faults, in real processes: killed or stopped in the
middle of an export, a disk full in any output; and which temporary names the
cleanup reads a writer's pid from.
"""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # real processes and signals: seconds each


def _hidden(out):
    return sorted(p.name for p in Path(out).glob(".*"))


def _in_process_generate(tmp_path, body: str) -> subprocess.CompletedProcess:
    """Run ``woodgen generate`` in a real process with a hook from ``body`` applied
    to the exporters first (for faults at an exact point of the export)."""
    script = tmp_path / "gen.py"
    script.write_text("import os, signal, sys\n" + body +
                      "\nfrom woodgen_cli.main import main\nsys.exit(main(sys.argv[1:]))\n")
    args = ["generate", "--nodes", "2000", "--sections", "2", "--years", "0.5", "--segments", "16",
            "--texture-size", "64", "-q", "-o", "first.glb", "-o", "second.usda"]
    return subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                          cwd=tmp_path / "w", timeout=300)


KILL_IN_USD_EXPORT = """
import woodgen.export.usd as usd
real = usd._export
def _export(layer, tmp):
    real(layer, tmp)
    os.kill(os.getpid(), signal.{sig})
    import time; time.sleep(5)
usd._export = _export
"""


def test_generate_killed_in_usd_export_leaves_nothing_the_next_run_keeps(tmp_path, monkeypatch):
    (tmp_path / "w").mkdir()
    r = _in_process_generate(tmp_path, KILL_IN_USD_EXPORT.format(sig="SIGKILL"))
    assert r.returncode == -signal.SIGKILL
    w = tmp_path / "w"
    assert not (w / "first.glb").exists() and not (w / "second.usda").exists()
    left = _hidden(w)
    # the staging folder, and the assets' lock files (whose flock died with the run)
    locks = [".first.woodgen-lock", ".second.woodgen-lock"]
    stages = [n for n in left if n not in locks]
    assert stages and all(n.startswith(".woodgen-stage-") for n in stages)
    # named like a temp file of the killed run, but not marked as woodgen's: it stays
    foreign = w / f".second.tmp{int(stages[0].rsplit('-', 1)[1])}.EmCKrI"
    foreign.write_bytes(b"x" * 100)
    from woodgen_cli.main import main

    monkeypatch.chdir(w)
    assert main(["generate", "--nodes", "2000", "--sections", "2", "--years", "0.5", "--segments", "16",
                 "--texture-size", "64", "-q", "-o", "first.glb", "-o", "second.usda"]) == 0
    assert sorted(p.name for p in w.iterdir()) == [foreign.name, "first.glb", "second.usda",
                                                   "second_textures"]


def test_generate_removes_only_what_woodgen_marked(tmp_path, cli):
    """Files and folders named like woodgen's leftovers but not made by it survive a
    generate byte for byte; a dead run's marked staging folder and probe go."""
    from woodgen.ownership import MARKER, marker_text

    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True).stdout)
    w = tmp_path / "w"
    w.mkdir()
    (w / ".photos.old-2019").mkdir()
    (w / ".photos.old-2019" / "beach.jpg").write_bytes(b"\xff\xd8 holiday")
    (w / ".report.tmp4242.txt").write_text("draft\n")
    (w / f".notes.tmp{dead}.usda").write_text("#usda 1.0\n")  # a dead pid, no marker
    (w / f".woodgen-stage-{dead}").mkdir()  # woodgen's name, a dead pid, no marker
    (w / f".woodgen-stage-{dead}" / "keep.txt").write_text("mine\n")
    before = {str(p.relative_to(w)): p.read_bytes() if p.is_file() else None for p in sorted(w.rglob("*"))}
    stale = w / f".woodgen-stage-{dead + 100000}"  # a killed run's, with woodgen's marker
    stale.mkdir()
    (stale / MARKER).write_text(marker_text(dead + 100000))
    (stale / "log.usda").write_text("#usda 1.0\n")
    r = cli(["generate", "--nodes", "2000", "--sections", "2", "--years", "0.5", "--segments", "16",
             "--texture-size", "64", "-q", "-o", "log.usda"], w)
    assert r.returncode == 0, r.stderr
    assert not stale.exists()
    after = {str(p.relative_to(w)): p.read_bytes() if p.is_file() else None for p in sorted(w.rglob("*"))
             if not str(p.relative_to(w)).startswith("log")}
    assert after == before


@pytest.mark.parametrize("sig, code", [("SIGTERM", 143), ("SIGHUP", 129)])
def test_generate_stop_signal_one_line_nothing_written(tmp_path, sig, code):
    (tmp_path / "w").mkdir()
    r = _in_process_generate(tmp_path, KILL_IN_USD_EXPORT.format(sig=sig))
    assert r.returncode == code
    assert r.stderr.strip().splitlines() == [f"woodgen: interrupted ({sig})"]
    assert list((tmp_path / "w").iterdir()) == []


def _generate_two(tmp_path, capsys, monkeypatch):
    from woodgen_cli.main import main

    monkeypatch.chdir(tmp_path)
    code = main(["generate", "--nodes", "2000", "--sections", "2", "--years", "0.5", "--segments",
                 "16", "--texture-size", "64", "-q", "-o", "first.glb", "-o", "second.usda"])
    return code, capsys.readouterr().err


def test_disk_full_in_second_output_one_line_and_no_first(tmp_path, capsys, monkeypatch):
    import errno

    import woodgen.export.usd as usd

    def full(layer, tmp):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp))

    monkeypatch.setattr(usd, "_export", full)
    code, err = _generate_two(tmp_path, capsys, monkeypatch)
    assert code == 2
    assert err.strip().splitlines() == [
        "woodgen: error: cannot write second.usda: No space left on device"]
    assert list(tmp_path.iterdir()) == []  # first.glb did not land alone


def test_disk_full_behind_a_silent_writer_error_is_named(tmp_path, capsys, monkeypatch):
    import woodgen.export.usd as usd
    import woodgen.io as io

    failed = []

    def silent(layer, tmp):
        failed.append(tmp)
        raise RuntimeError("")  # pxr's Tf.ErrorException says nothing in its first line

    monkeypatch.setattr(usd, "_export", silent)
    # plenty of space at the up-front checks, none once the write failed
    monkeypatch.setattr(io, "free_bytes", lambda folder: 4096 if failed else 10**9)
    code, err = _generate_two(tmp_path, capsys, monkeypatch)
    assert code == 2
    assert err.strip().splitlines() == [
        "woodgen: error: cannot write second.usda: No space left on device (4096 bytes free)"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, pid", [
    (".log.tmp15064.usda", 15064), (".log.tmp15064.EmCKrI", 15064),  # ours, and pxr's beside it
    (".s000_64_normal.png.tmp42", 42), (".woodgen-stage-9", 9), (".woodgen-probe55", 55),
    (".a.tmp5.partial-99", 99), (".a.old-8", 8), ("a.tmp", None), ("hinoki_s1", None)])
def test_cleanup_reads_the_writer_pid(name, pid):
    from woodgen.io import owner_pid

    assert owner_pid(name) == pid


def test_disk_full_in_a_texture_names_the_final_path(tmp_path, capsys, monkeypatch):
    import errno
    from pathlib import Path as P

    real = P.write_bytes

    def full(self, data):
        if ".png.tmp" in self.name:  # the texture writer's temporary PNGs
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return real(self, data)

    monkeypatch.setattr(P, "write_bytes", full)
    code, err = _generate_two(tmp_path, capsys, monkeypatch)
    assert code == 2
    line, = err.strip().splitlines()
    assert line.startswith("woodgen: error: cannot write second_textures/.") and \
        line.endswith(": No space left on device"), line
    assert list(tmp_path.iterdir()) == []


# publishing (woodgen.publish) and texture digests, end to end ----------------

TINY = ["--nodes", "2000", "--sections", "2", "--years", "0.5", "--segments", "16",
        "--texture-size", "64", "-q"]

def _cli(args, cwd, **kw):
    return subprocess.run([sys.executable, "-m", "woodgen_cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300, **kw)


def _hashes(folder):
    import hashlib

    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def test_failed_switch_keeps_the_old_asset_and_validate_catches_foreign_textures(tmp_path, cli, monkeypatch):
    import woodgen.publish as pub

    w, other = tmp_path / "w", tmp_path / "other"
    w.mkdir()
    other.mkdir()
    outs = ["-o", "a.usda", "-o", "a.glb"]
    assert cli(["generate", *TINY, "--seed", "1", *outs], w).returncode == 0
    before = _hashes(w)
    # seed 2 over it, the 4th rename of the switch failing: the old asset stays whole
    real, calls = pub._move, [0]

    def move(src, dst):
        calls[0] += 1
        if calls[0] == 4:
            raise OSError(30, "Read-only file system", str(dst))
        real(src, dst)

    with monkeypatch.context() as m:
        m.setattr(pub, "_move", move)
        r = cli(["generate", *TINY, "--seed", "2", *outs], w)
    assert calls[0] >= 4  # the switch got as far as the failing rename (then rolled back)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Read-only file system" in lines[0] and "nothing was replaced" in lines[0]
    assert _hashes(w) == before
    assert cli(["validate", "a.usda"], w).returncode == 0
    # the textures of the seed-2 asset under the seed-1 layer: one line naming the file
    assert cli(["generate", *TINY, "--seed", "2", "-o", "a.usda"], other).returncode == 0
    shutil.rmtree(w / "a_textures")
    shutil.copytree(other / "a_textures", w / "a_textures")
    r = cli(["validate", "a.usda"], w)
    assert r.returncode == 1
    # (the validators' warnings, "  - warning: ...", are not problems)
    problems = [ln for ln in r.stdout.splitlines() if ln.startswith("  - ") and not ln.startswith("  - warning: ")]
    assert len(problems) == 1 and "a.usda" in problems[0] and "not the ones" in problems[0], r.stdout
    assert "a.usda: 1 problem," in r.stdout


def test_usdz_does_not_need_tmpdir_and_a_file_size_limit_names_the_path(tmp_path, cli):
    import resource

    w = tmp_path / "w"
    w.mkdir()
    (tmp_path / "tmpfile").write_text("TMPDIR is a file")
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmpfile")}
    assert _cli(["generate", *TINY, "-o", "a.usdz"], w, env=env).returncode == 0
    assert cli(["validate", "a.usdz"], w).returncode == 0
    before = _hashes(w)

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 << 10, 64 << 10))

    r = _cli(["generate", *TINY, "--seed", "5", "-o", "a.usdz"], w, env=env, preexec_fn=small_files)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("woodgen: error: cannot write a.usdz"), r.stderr
    assert "internal error" not in lines[0]
    assert _hashes(w) == before
    assert sorted(p.name for p in w.iterdir()) == ["a.usdz"]
