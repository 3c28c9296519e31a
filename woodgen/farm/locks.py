"""The output folder's lock for one batch run, and the cleanup of dead runs' leftovers."""

from __future__ import annotations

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
            if owner_pid(p.name) is not None and remove_if_orphaned(p, pids):
                n += 1
    return n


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
