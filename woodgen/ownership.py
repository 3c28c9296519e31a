"""What woodgen made, proved by a marker: the one rule for removing leftovers.

A folder or file woodgen creates for work in progress (an asset's partial folder,
an old asset folder set aside, a staging folder, a probe file) carries a marker
written at creation: a small JSON record naming woodgen, the host, the process
id and that process's start time. For a folder the marker is the file
:data:`MARKER` inside it; for a file made only to be removed again (a probe) the
file's own content is the marker. A name alone proves nothing: a user's
``.photos.old-2019/`` or ``.report.tmp4242.txt`` looks like woodgen's names but
carries no marker, so it is never touched.

Something is an orphan (:func:`is_orphaned`), and only then removed
(:func:`remove_if_orphaned`), when all of these hold:

- it is not a symbolic link, is a folder or regular file owned by this user;
- its marker is a regular file owned by this user, names woodgen and this host;
- the process it names is gone: no such pid, or a pid reused by a process that
  started at another time (or the machine was rebooted since).

Writers that publish a marked folder's contents (moving its files into place)
leave :data:`MARKER` behind: it is not part of the output.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import stat
from pathlib import Path

#: The marker file inside every folder woodgen makes for work in progress.
MARKER = ".woodgen-owner.json"
#: Largest marker read (a marker is well under 200 bytes).
_MARKER_MAX = 4096


def _start_time(pid: int) -> str | None:
    """The process's start time (clock ticks since boot, and the boot's id), or
    None where /proc does not say."""
    try:
        stat_line = Path(f"/proc/{pid}/stat").read_text()
        ticks = stat_line.rsplit(")", 1)[1].split()[19]
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except (OSError, IndexError):
        return None
    return f"{boot}:{ticks}"


def marker_text(pid: int | None = None) -> str:
    """The marker record for process ``pid`` (default: this process) on this host."""
    pid = os.getpid() if pid is None else pid
    return json.dumps({"made_by": "woodgen", "host": socket.gethostname(), "pid": pid,
                       "started": _start_time(pid)}, sort_keys=True) + "\n"


def make_marked_dir(path) -> Path:
    """Create the folder ``path`` (its parent must exist, ``path`` must not) with
    this process's marker inside; returns ``path``. Raises ``OSError`` as
    ``os.mkdir`` does."""
    path = Path(path)
    os.mkdir(path)
    try:
        _write_new(path / MARKER)
    except BaseException:
        shutil.rmtree(path, ignore_errors=True)
        raise
    return path


def mark_dir(path) -> None:
    """Put this process's marker into an existing folder woodgen made (an asset
    folder about to be set aside for removal)."""
    marker = Path(path) / MARKER
    with contextlib.suppress(FileNotFoundError):
        if stat.S_ISREG(os.lstat(marker).st_mode):
            os.unlink(marker)
    _write_new(marker)


def make_marked_file(path) -> Path:
    """Create the file ``path`` (it must not exist) holding this process's marker;
    for files made only to be removed again (a probe). Raises ``OSError``."""
    _write_new(Path(path))
    return Path(path)


def _write_new(path: Path) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    try:
        os.write(fd, marker_text().encode())
    finally:
        os.close(fd)


def owner(path) -> dict | None:
    """The marker record of ``path`` if it proves woodgen made it (a folder or
    regular file owned by this user, with a well-formed marker naming woodgen),
    else None. Symbolic links are never followed."""
    path = Path(path)
    try:
        st = os.lstat(path)
        if st.st_uid != os.geteuid():
            return None
        if stat.S_ISDIR(st.st_mode):
            marker = path / MARKER
        elif stat.S_ISREG(st.st_mode):
            marker = path
        else:
            return None
        fd = os.open(marker, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
        try:
            mst = os.fstat(fd)
            if not stat.S_ISREG(mst.st_mode) or mst.st_uid != os.geteuid() or \
                    mst.st_size > _MARKER_MAX:
                return None
            record = json.loads(os.read(fd, _MARKER_MAX).decode())
        finally:
            os.close(fd)
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(record, dict) or record.get("made_by") != "woodgen" or \
            not isinstance(record.get("host"), str) or \
            not isinstance(record.get("pid"), int) or isinstance(record.get("pid"), bool):
        return None
    return record


def is_ours(path) -> bool:
    """Whether ``path`` carries a marker proving woodgen made it."""
    return owner(path) is not None


def is_orphaned(path, pids=None) -> bool:
    """Whether ``path`` is woodgen's work in progress whose process is gone on this
    host. With ``pids``, only the work of those (known dead) processes counts."""
    record = owner(path)
    if record is None or record["host"] != socket.gethostname():
        return False
    pid = record["pid"]
    if pids is not None:
        return pid in pids
    if pid == os.getpid():
        return False
    if not _pid_exists(pid):
        return True
    started = record.get("started")
    now = _start_time(pid)
    return started is not None and now is not None and now != started


def _pid_exists(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_own(path) -> bool:
    """Remove ``path`` if this process made it (its marker names this process on
    this host); returns whether it was removed. Anything else is left alone."""
    path = Path(path)
    record = owner(path)
    if record is None or record["pid"] != os.getpid() or record["host"] != socket.gethostname():
        return False
    return _remove(path)


def remove_if_orphaned(path, pids=None) -> bool:
    """Remove ``path`` (a folder with its contents, or a file) if
    :func:`is_orphaned`; returns whether it was removed. Links inside a removed
    folder are removed, never followed."""
    path = Path(path)
    if not is_orphaned(path, pids):
        return False
    return _remove(path)


def _remove(path: Path) -> bool:
    try:
        if stat.S_ISDIR(os.lstat(path).st_mode):
            shutil.rmtree(path)
        else:
            os.unlink(path)
    except OSError:
        return False
    return True
