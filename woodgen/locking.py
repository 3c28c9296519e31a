"""Exclusive locks on files woodgen makes: a batch's output folder, an asset's files.

A lock is a ``flock`` on a small lock file holding the owner's pid; the kernel drops
it when the process dies however it dies, so a killed run never blocks the next one.
The lock file is only ever written when this process created it: it is opened
without following links (a symlink is refused), created exclusively, and a file
already there is taken over only if it looks like a dead run's lock file (a regular
file of this user with one link, holding a pid or nothing): then it is removed while
locked and made afresh, never rewritten. Anything else at that name (a user's file,
a hard link to one) is refused with one line and left untouched. The file is removed
on release.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

from .errors import WoodgenError

#: What a lock file of woodgen holds: a pid, optionally "pid N on HOST".
_HOLDER = re.compile(rb"^\s*(pid )?\d+( on \S+)?\s*$")


class ExclusiveLock:
    """An exclusive lock on the file ``path`` (module docstring). Subclasses give
    the messages: :meth:`refused`, :meth:`busy`, :meth:`failed`, and the text the
    file holds (:meth:`holder_text`)."""

    def __init__(self, path):
        self.path = Path(path)
        self.fd = None

    def holder_text(self) -> str:
        return f"{os.getpid()}\n"

    def refused(self, why: str) -> WoodgenError:
        return WoodgenError(f"cannot lock {self.path}: it {why}")

    def busy(self, holder: str) -> WoodgenError:
        return WoodgenError(f"{self.path} is locked by another woodgen ({holder})")

    def failed(self, exc: OSError) -> WoodgenError:
        return WoodgenError(f"cannot lock {self.path}: {exc.strerror or exc}")

    def _open(self) -> tuple[int, bool] | None:
        """(fd, created) of the lock file, or None if it vanished meanwhile."""
        flags = os.O_NOFOLLOW | os.O_CLOEXEC
        try:
            return os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL | flags, 0o644), True
        except FileExistsError:
            pass
        except OSError as exc:
            raise self.failed(exc) from None
        try:
            return os.open(self.path, os.O_RDONLY | os.O_NONBLOCK | flags), False
        except FileNotFoundError:
            return None
        except OSError as exc:
            if os.path.islink(self.path):
                raise self.refused("is a symbolic link") from None
            raise self.failed(exc) from None

    def acquire(self):
        import fcntl

        while True:
            opened = self._open()
            if opened is None:
                continue
            fd, created = opened
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid() or st.st_nlink != 1:
                os.close(fd)
                raise self.refused("is not a lock file of this user's")
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                try:
                    holder = os.read(fd, 200).decode(errors="replace").strip() or "?"
                finally:
                    os.close(fd)
                raise self.busy(holder) from None
            # The holder before us may have removed the file after we opened it:
            # the lock must be on the file that is there now.
            try:
                same = os.stat(self.path, follow_symlinks=False).st_ino == st.st_ino
            except FileNotFoundError:
                same = False
            if same and created:
                break
            if same:  # a dead run's lock file: removed (while locked) and made afresh
                text = os.read(fd, 201)
                if text.strip() and (len(text) > 200 or not _HOLDER.match(text)):
                    os.close(fd)
                    raise self.refused("is not woodgen's lock file")
                os.unlink(self.path)
            os.close(fd)
        os.write(fd, self.holder_text().encode())
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            if os.stat(self.path, follow_symlinks=False).st_ino == os.fstat(self.fd).st_ino:
                self.path.unlink()
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
