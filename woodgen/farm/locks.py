"""The output folder's lock for one batch run, and the cleanup of dead runs' leftovers."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import WoodgenError
from ..locking import ExclusiveLock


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
            pid = owner_pid(p.name)
            if pid is not None and remove_if_orphaned(p, pids):
                n += 1
            elif pids is not None and pid in pids and _remove_empty_dir(p):
                n += 1  # a worker of ours killed between making its folder and marking it
    return n


def _remove_empty_dir(path: Path) -> bool:
    """Remove ``path`` if it is a folder (not a link) holding nothing but, at most, a
    marker file the worker was killed while writing; nothing else is ever removed
    this way."""
    from ..ownership import MARKER

    try:
        if path.is_symlink() or not path.is_dir():
            return False
        marker = path / MARKER
        if os.listdir(path) == [MARKER] and marker.is_file() and not marker.is_symlink() \
                and marker.stat().st_size < 4096:
            marker.unlink()
        os.rmdir(path)  # refuses a folder that holds anything
    except OSError:
        return False
    return True


LOCK_NAME = ".woodgen-batch.lock"


class FolderLock(ExclusiveLock):
    """An exclusive lock on an output folder for one batch run (``flock`` on
    ``DIR/.woodgen-batch.lock``, holding the run's pid; :mod:`woodgen.locking`): a
    second live batch into the folder is refused with one line, a symlinked or
    foreign file at the lock's name is refused and never written."""

    def __init__(self, root: Path):
        super().__init__(Path(root) / LOCK_NAME)

    def refused(self, why: str) -> WoodgenError:
        return WoodgenError(f"cannot lock output folder {self.path.parent}: {LOCK_NAME} {why}; "
                            f"remove it if no woodgen batch is running")

    def busy(self, holder: str) -> WoodgenError:
        return WoodgenError(f"output folder {self.path.parent} is in use by another woodgen "
                            f"batch (pid {holder}); wait for it to finish or use another folder")

    def failed(self, exc: OSError) -> WoodgenError:
        return WoodgenError(f"cannot lock output folder {self.path.parent}: {exc.strerror}")
