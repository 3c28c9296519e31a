"""Publishing all or nothing (:mod:`woodgen.publish`), in real processes: a
failure or a SIGKILL at every rename of the switch leaves the old asset or the
new one, whole; a second writer of one asset is refused; targets in the way
are refused before any work.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

#: Writes a new version ("new") of an asset a.usdc + a_textures/ + a.glb in the
#: folder argv[1]; argv[2] = n: the n-th rename of the switch fails (mode
#: "fail") or kills the process (mode "kill", argv[3]); n = 0: no fault.
PUBLISH = r"""
import os, sys
from pathlib import Path
import woodgen.publish as pub

folder, n, mode = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
real, calls = pub._move, [0]
def move(src, dst):
    calls[0] += 1
    if calls[0] == n:
        if mode == "kill":
            os.kill(os.getpid(), 9)
        if mode == "interrupt":  # a signal right after the rename, before any bookkeeping
            real(src, dst)
            raise KeyboardInterrupt
        raise OSError(28, "No space left on device", str(dst))
    real(src, dst)
pub._move = move
if mode == "kill-after":  # killed once switched, while removing the backups
    pub._remove = lambda path: os.kill(os.getpid(), 9)
outs = [folder / "a.usdc", folder / "a.glb"]
targets = [(outs[0], False), (folder / "a_textures", True), (outs[1], False)]
from woodgen.errors import WoodgenError
try:
    with pub.Publication(outs, targets) as p:
        for o in outs:
            p.stage(o).write_text("new " + o.name)
        tex = p.stage(folder / "a_textures")
        tex.mkdir()
        (tex / "t1.png").write_text("new t1")
        p.commit()
except WoodgenError as exc:
    print(exc, file=sys.stderr)
    sys.exit(2)
"""


#: A run of the asset that takes its lock and writes nothing.
RECOVER = ("import sys; from pathlib import Path; import woodgen.publish as pub\n"
           "with pub.Publication([Path(sys.argv[1]) / 'a.usdc']): pass\n")


def _publish(folder, n=0, mode="fail"):
    return subprocess.run([sys.executable, "-c", PUBLISH, str(folder), str(n), mode],
                          capture_output=True, text=True, timeout=60)


def _old_asset(folder: Path) -> None:
    folder.mkdir()
    (folder / "a.usdc").write_text("old a.usdc")
    (folder / "a.glb").write_text("old a.glb")
    (folder / "a_textures").mkdir()
    (folder / "a_textures" / "t1.png").write_text("old t1")
    (folder / "a_textures" / "t0.png").write_text("old t0")  # the new asset has no t0


def _state(folder: Path) -> dict:
    return {p.relative_to(folder).as_posix(): p.read_text()
            for p in sorted(folder.rglob("*")) if p.is_file() and not p.name.startswith(".")
            and not any(part.startswith(".") for part in p.relative_to(folder).parts)}


OLD = {"a.glb": "old a.glb", "a.usdc": "old a.usdc", "a_textures/t0.png": "old t0",
       "a_textures/t1.png": "old t1"}
NEW = {"a.glb": "new a.glb", "a.usdc": "new a.usdc", "a_textures/t1.png": "new t1"}
#: a_textures, a.glb, a.usdc: each moved aside, then the new one in
RENAMES = 6


def test_publish_replaces_the_asset_whole(tmp_path):
    _old_asset(tmp_path / "w")
    r = _publish(tmp_path / "w")
    assert r.returncode == 0, r.stderr
    assert _state(tmp_path / "w") == NEW
    assert sorted(p.name for p in (tmp_path / "w").iterdir()) == ["a.glb", "a.usdc", "a_textures"]


@pytest.mark.parametrize("n", range(1, RENAMES + 1))
def test_failure_at_each_rename_leaves_the_old_asset(tmp_path, n):
    w = tmp_path / "w"
    _old_asset(w)
    r = _publish(w, n, "fail")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0] and "nothing was replaced" in lines[0]
    assert _state(w) == OLD
    assert sorted(p.name for p in w.iterdir()) == ["a.glb", "a.usdc", "a_textures"]


@pytest.mark.parametrize("n", range(1, RENAMES + 1))
def test_interrupt_right_after_each_rename_leaves_the_old_asset(tmp_path, n):
    w = tmp_path / "w"
    _old_asset(w)
    r = _publish(w, n, "interrupt")
    assert r.returncode != 0 and "KeyboardInterrupt" in r.stderr
    assert _state(w) == OLD
    assert sorted(p.name for p in w.iterdir()) == ["a.glb", "a.usdc", "a_textures"]


@pytest.mark.parametrize("n", range(1, RENAMES + 1))
def test_kill_at_each_rename_is_undone_by_the_next_run(tmp_path, n):
    from woodgen.tools.validate import _publish_checks

    w = tmp_path / "w"
    _old_asset(w)
    r = _publish(w, n, "kill")
    assert r.returncode == -signal.SIGKILL
    # half switched until the next run: validate says so
    assert _publish_checks(w / "a.usdc") and "interrupted" in _publish_checks(w / "a.usdc")[0]
    # another asset's run in the folder does not clean the journal away
    from woodgen.io import clean_stale

    clean_stale(w)
    assert any((p / "journal.json").exists() for p in w.glob(".woodgen-stage-*"))
    # the next run of the asset restores the old one as soon as it holds the lock
    assert subprocess.run([sys.executable, "-c", RECOVER, str(w)], timeout=60).returncode == 0
    assert _state(w) == OLD
    assert not _publish_checks(w / "a.usdc")
    r = _publish(w)
    assert r.returncode == 0, r.stderr
    assert _state(w) == NEW
    assert sorted(p.name for p in w.iterdir()) == ["a.glb", "a.usdc", "a_textures"]


def test_kill_after_the_switch_keeps_the_new_asset(tmp_path):
    """A journal marked published (killed while removing the backups): the next
    run keeps the new asset and only removes the backups."""
    w = tmp_path / "w"
    _old_asset(w)
    r = _publish(w, 0, "kill-after")
    assert r.returncode == -signal.SIGKILL
    [st] = list(w.glob(".woodgen-stage-*"))
    assert json.loads((st / "journal.json").read_text())["state"] == "published"
    assert _state(w) == NEW
    assert subprocess.run([sys.executable, "-c", RECOVER, str(w)], timeout=60).returncode == 0
    assert _state(w) == NEW
    assert sorted(p.name for p in w.iterdir()) == ["a.glb", "a.usdc", "a_textures"]


HOLD = r"""
import sys, time
from pathlib import Path
import woodgen.publish as pub
with pub.Publication([Path(sys.argv[1]) / "a.usdc"]):
    print("locked", flush=True)
    sys.stdin.readline()
"""


TINY = ("--nodes", "2000", "--sections", "3", "--texture-size", "64", "-q")


def test_second_writer_of_an_asset_is_refused_in_one_line(tmp_path, cli):
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        t = time.monotonic()
        r = cli("generate", *TINY, "-o", "a.usda", "-o", "b.glb", cwd=tmp_path)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "another woodgen" in lines[0] and f"pid {holder.pid}" in lines[0]
        assert time.monotonic() - t < 60  # refused before the simulation
        assert not (tmp_path / "b.glb").exists()
    finally:
        holder.communicate("\n", timeout=30)
    assert holder.returncode == 0
    assert list(tmp_path.iterdir()) == []  # the lock file goes with its holder


def test_lock_file_that_is_a_symlink_is_refused(tmp_path, cli):
    (tmp_path / "elsewhere").write_text("x")
    (tmp_path / ".a.woodgen-lock").symlink_to(tmp_path / "elsewhere")
    r = cli("generate", *TINY, "-o", "a.glb", cwd=tmp_path)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot lock" in r.stderr
    assert (tmp_path / "elsewhere").read_text() == "x"


@pytest.mark.parametrize("kind", ["hardlink", "foreign-content"])
def test_lock_name_holding_a_users_file_is_never_written(tmp_path, kind, cli):
    """A hard link to a user's file, or a user's file, at an asset's lock name is
    refused in one line and keeps its bytes."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    lock = tmp_path / ".a.woodgen-lock"
    if kind == "hardlink":
        os.link(victim, lock)
    else:
        lock.write_text("precious\n")
    r = cli("generate", *TINY, "-o", "a.glb", cwd=tmp_path)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot lock .a.woodgen-lock" in r.stderr
    assert victim.read_text() == lock.read_text() == "precious\n"
    assert not (tmp_path / "a.glb").exists()


def test_textures_folder_blocked_by_a_file_fails_before_the_work(tmp_path, cli):
    (tmp_path / "a.usdc").write_text("old")
    (tmp_path / "a.glb").write_text("old")
    (tmp_path / "a_textures").write_text("not a folder")
    t = time.monotonic()
    r = cli("generate", *TINY, "-o", "a.glb", "-o", "a.usdc", cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "a_textures" in lines[0] and "not a folder" in lines[0], r.stderr
    assert time.monotonic() - t < 60
    assert (tmp_path / "a.usdc").read_text() == "old" and (tmp_path / "a.glb").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.glb", "a.usdc", "a_textures"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders: chmod proves nothing")
def test_read_only_textures_folder_fails_before_the_work(tmp_path, cli):
    (tmp_path / "a.usdc").write_text("old")
    tex = tmp_path / "a_textures"
    tex.mkdir()
    (tex / "t.png").write_text("old")
    tex.chmod(0o555)
    try:
        r = cli("generate", *TINY, "-o", "a.usdc", cwd=tmp_path)
    finally:
        tex.chmod(0o755)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "not writable" in r.stderr
    assert (tmp_path / "a.usdc").read_text() == "old"
