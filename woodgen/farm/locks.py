"""The output folder's lock for one batch run, and the cleanup of dead runs' leftovers."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import WoodgenError


def clean_partials(out_dir, pids=None) -> int:
    """Remove hidden partial/old asset folders and temporary files in ``out_dir``
    that woodgen made (their marker proves it, :mod:`woodgen.ownership`): those of
    the given process ids, or (``pids=None``) those whose process is gone (a killed
    run's). A live process's work in progress, and anything without woodgen's
    marker however it is named, is never touched."""
    from ..io import PROBE_PREFIX, STAGE_PREFIX, owner_pid
    from ..ownership import remove_if_orphaned

    n = 0
    for pattern in (".*.partial-*", ".*.old-*", ".*.tmp*", f"{STAGE_PREFIX}*", f"{PROBE_PREFIX}*"):
        for p in Path(out_dir).glob(pattern):
            if owner_pid(p.name) is not None and remove_if_orphaned(p, pids):
                n += 1
    return n


LOCK_NAME = ".woodgen-batch.lock"


class FolderLock:
    """An exclusive lock on an output folder for one batch run (``flock`` on
    ``DIR/.woodgen-batch.lock``, holding the run's pid). The kernel drops it when the
    process dies however it dies, so a killed run never blocks the next one; a
    second live batch into the folder is refused with one line.

    The lock file is only ever written when this run created it: it is opened
    without following links (a symlinked lock is refused), and a dead run's lock
    file (a regular file of this user holding a pid, one link) is replaced, never
    rewritten. Anything else at that name is refused with one line.
    """

    def __init__(self, root: Path):
        self.path = Path(root) / LOCK_NAME
        self.fd = None

    def _refuse(self, why: str) -> WoodgenError:
        return WoodgenError(f"cannot lock output folder {self.path.parent}: {LOCK_NAME} {why}; "
                            f"remove it if no woodgen batch is running")

    def _open(self) -> tuple[int, bool] | None:
        """(fd, created) of the lock file, or None if it vanished meanwhile."""
        flags = os.O_NOFOLLOW | os.O_CLOEXEC
        try:
            return os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL | flags, 0o644), True
        except FileExistsError:
            pass
        except OSError as exc:
            raise WoodgenError(f"cannot lock output folder {self.path.parent}: "
                               f"{exc.strerror}") from None
        try:
            return os.open(self.path, os.O_RDONLY | os.O_NONBLOCK | flags), False
        except FileNotFoundError:
            return None
        except OSError as exc:
            if os.path.islink(self.path):
                raise self._refuse("is a symbolic link") from None
            raise WoodgenError(f"cannot lock output folder {self.path.parent}: "
                               f"{exc.strerror}") from None

    def __enter__(self):
        import fcntl

        while True:
            opened = self._open()
            if opened is None:
                continue
            fd, created = opened
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid() or st.st_nlink != 1:
                os.close(fd)
                raise self._refuse("is not a lock file of this user's")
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
                same = os.stat(self.path, follow_symlinks=False).st_ino == st.st_ino
            except FileNotFoundError:
                same = False
            if same and created:
                break
            if same:
                # A dead run's lock file: removed (while locked) and made afresh.
                text = os.read(fd, 64)
                if len(text) > 32 or not text.strip().isdigit() and text.strip():
                    os.close(fd)
                    raise self._refuse("is not woodgen's lock file")
                os.unlink(self.path)
            os.close(fd)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def __exit__(self, *exc):
        if self.fd is not None:
            try:
                if os.stat(self.path, follow_symlinks=False).st_ino == os.fstat(self.fd).st_ino:
                    self.path.unlink()
            except OSError:
                pass
            os.close(self.fd)
            self.fd = None
        return False
