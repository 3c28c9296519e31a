"""The output folder's lock for one batch run, and the cleanup of dead runs' leftovers."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from ..errors import WoodgenError


def clean_partials(out_dir, pids=None) -> int:
    """Remove hidden partial/old asset folders and temporary files in ``out_dir``:
    those of the given process ids, or (``pids=None``) those whose process is dead
    (a killed run's). A live process's work in progress is never touched."""
    from ..io import PROBE_PREFIX, STAGE_PREFIX, owner_pid, pid_alive

    n = 0
    for pattern in (".*.partial-*", ".*.old-*", ".*.tmp*", f"{STAGE_PREFIX}*", f"{PROBE_PREFIX}*"):
        for p in Path(out_dir).glob(pattern):
            pid = owner_pid(p.name)
            if pid is None:
                continue
            if (pid not in pids) if pids is not None else (pid == os.getpid() or pid_alive(pid)):
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                try:
                    p.unlink()
                except OSError:
                    continue
            n += 1
    return n


LOCK_NAME = ".woodgen-batch.lock"


class FolderLock:
    """An exclusive lock on an output folder for one batch run (``flock`` on
    ``DIR/.woodgen-batch.lock``, holding the run's pid). The kernel drops it when the
    process dies however it dies, so a killed run never blocks the next one; a
    second live batch into the folder is refused with one line."""

    def __init__(self, root: Path):
        self.path = Path(root) / LOCK_NAME
        self.fd = None

    def __enter__(self):
        import fcntl

        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise WoodgenError(f"cannot lock output folder {self.path.parent}: "
                                   f"{exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                try:
                    holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
                finally:
                    os.close(fd)
                raise WoodgenError(f"output folder {self.path.parent} is in use by another woodgen "
                                   f"batch (pid {holder}); wait for it to finish or use another "
                                   f"folder") from None
            # The holder before us may have removed the file after we opened it:
            # the lock must be on the file that is there now.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            try:
                self.path.unlink()
            except OSError:
                pass
            os.close(self.fd)
            self.fd = None
        return False
