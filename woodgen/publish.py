"""Publishing a run's outputs all or nothing: an asset switches as a whole.

An asset is everything one output name stands for in its folder: ``a.usdc``,
its ``a_textures/`` folder and its payload layer ``a.payload.usdc``, or
``a.glb``. A run writes every file into a hidden staging folder next to its
destination (:meth:`Publication.stage`) and :meth:`Publication.commit` moves
them into place. Three things make the switch whole:

* **A lock per asset** (``.<stem>.woodgen-lock`` next to the outputs, opened
  with ``O_NOFOLLOW`` and held with ``flock``), taken before the pre-checks and
  held to the end, so two runs writing one name never interleave: the second
  is refused with one line naming the holder. The lock is per name rather than
  per folder so that runs writing different assets into one folder go on side
  by side (a farm's workers, two artists' shots); the kernel drops it when the
  process dies however it dies, so a killed run never blocks the next.
* **A journal** (``journal.json`` in the staging folder, written and synced
  before the first rename) listing every rename of the switch: each old file
  or folder to a backup inside the staging folder, each staged one to its
  place. A failure during the renames (or SIGINT/SIGTERM) undoes those already
  made, in reverse, before the error is reported; a run killed outright
  (SIGKILL, power loss) leaves the journal, and the next run that takes the
  asset's lock undoes the switch from it (or, when the journal says the switch
  was complete, only removes the backups). The staging folder of a journal is
  never cleaned up as a dead run's leftover. Renaming within one folder is
  atomic, so at every moment each file is old or new, and after the commit (or
  the next run's recovery) every asset is wholly old or wholly new.
* **Pre-checks before any work** (:func:`check_targets`): every file and
  folder the switch will replace is checked replaceable (a file where a
  textures folder goes, a folder where a file goes, a textures folder that is
  not writable), so a run cannot fail at the commit for anything knowable up
  front.

A textures folder is replaced whole (the old one goes, with any maps of a
previous run that the new asset does not use), so a USD file never sits over
textures of another run. Several assets of one run switch together for any
error or signal the run sees; after a SIGKILL each asset is recovered on its
own (its journal is in its folder).

Why not versioned folders behind a symlink: the files users and DCCs reference
(``a.usdc``, ``a_textures/...``) would become links, which breaks copying the
folder elsewhere, Windows shares and the byte layout every tool expects.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
from pathlib import Path

from .errors import WoodgenError
from .io import STAGE_PREFIX, _STAGED, clean_stale, os_error_text
from .locking import ExclusiveLock
from .ownership import MARKER, is_ours, make_marked_dir, remove_own

LOCK_SUFFIX = ".woodgen-lock"
JOURNAL = "journal.json"
#: Backups of replaced files and folders, inside the staging folder.
BACKUP = ".old"


def _move(src, dst) -> None:
    """One rename of a switch (a test hook: replaced to inject failures)."""
    os.rename(src, dst)


def lock_path(path) -> Path:
    """The lock file of the asset an output path belongs to."""
    path = Path(path)
    return path.parent / f".{path.stem}{LOCK_SUFFIX}"


class AssetLock(ExclusiveLock):
    """An exclusive lock on an asset's lock file (:mod:`woodgen.locking`), which
    holds the owner's pid and host for the message a second run gets."""

    def __init__(self, path, what):
        super().__init__(path)
        self.what = what

    def holder_text(self) -> str:
        return f"pid {os.getpid()} on {socket.gethostname()}\n"

    def refused(self, why: str) -> WoodgenError:
        return WoodgenError(f"cannot write {self.what}: cannot lock {self.path.name}: it {why}")

    def busy(self, holder: str) -> WoodgenError:
        return WoodgenError(f"cannot write {self.what}: another woodgen ({holder}) is writing "
                            f"this asset; wait for it to finish")

    def failed(self, exc: OSError) -> WoodgenError:
        return WoodgenError(f"cannot write {self.what}: cannot lock {self.path.name} "
                            f"({os_error_text(exc)})")


def check_targets(targets) -> None:
    """Raise :class:`WoodgenError` unless every target can be replaced: files
    ``(path, False)`` must not be folders, folders ``(path, True)`` must be
    real folders (or absent) that this process can empty and move."""
    for path, is_dir in targets:
        path = Path(path)
        if not os.path.lexists(path):
            continue
        if not is_dir:
            if path.is_dir() and not path.is_symlink():
                raise WoodgenError(f"cannot write {path}: it is a folder")
            continue
        if path.is_symlink() or not path.is_dir():
            raise WoodgenError(f"cannot write {path}: it is a file, not a folder; "
                               f"move it away (woodgen writes the textures folder there)")
        for folder in [path, *(p for p in path.rglob("*") if p.is_dir() and not p.is_symlink())]:
            if not os.access(folder, os.W_OK | os.X_OK):
                raise WoodgenError(f"cannot write {path}: folder {folder} is not writable")


def _write_journal(stage: Path, journal: dict) -> None:
    """Write the journal so that it is on disk, whole, before it is acted on."""
    tmp = stage / f".{JOURNAL}.tmp"
    with open(tmp, "w") as fh:
        json.dump(journal, fh, indent=1)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, stage / JOURNAL)
    _sync_folder(stage)


def _sync_folder(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _undo(stage: Path, journal: dict) -> None:
    """Put every old file back and take every new one out (a switch that did not
    finish); safe to repeat after being interrupted itself."""
    folder = stage.parent
    for e in reversed(journal["entries"]):
        final, staged, backup = folder / e["final"], stage / e["final"], stage / BACKUP / e["final"]
        if e["new"] and not os.path.lexists(staged) and os.path.lexists(final):
            _move(final, staged)
        if os.path.lexists(backup):
            _move(backup, final)


def pending(folder, stems=None) -> list[Path]:
    """Staging folders in ``folder`` with the journal of a switch that did not
    finish (a run killed while publishing), for the assets ``stems`` (all when
    None)."""
    out = []
    for st in sorted(Path(folder).glob(f"{STAGE_PREFIX}*")):
        if not is_ours(st):  # a journal only counts in a folder woodgen made
            continue
        try:
            journal = json.loads((st / JOURNAL).read_text())
        except (OSError, ValueError):
            continue
        if stems is None or set(journal.get("stems", ())) & set(stems):
            out.append(st)
    return out


def recover(stage: Path) -> None:
    """Finish a dead run's switch from its journal: undo it, or when it was
    complete keep it; then remove the staging folder. The caller holds the
    locks of every asset the journal names."""
    journal = json.loads((stage / JOURNAL).read_text())
    if journal.get("state") != "published":
        try:
            _undo(stage, journal)
        except OSError as exc:
            raise WoodgenError(f"cannot restore the assets in {stage.parent} from an interrupted run's "
                               f"journal {stage / JOURNAL}: {os_error_text(exc)}") from None
    shutil.rmtree(stage, ignore_errors=True)


class Publication:
    """Stage a run's outputs and switch them into place as a whole (see the module
    docstring).

    Parameters
    ----------
    outputs : list of paths
        The main output files; their assets are locked on ``__enter__``.
    targets : list of (path, is_folder)
        Every file and folder the outputs replace (side files included), checked
        by :func:`check_targets` on ``__enter__`` and switched by :meth:`commit`
        even when the new asset has nothing there (a textures folder of an
        older run goes).
    """

    def __init__(self, outputs, targets=()):
        self.outputs = [Path(p) for p in outputs]
        self.targets = [(Path(p), bool(d)) for p, d in targets] or [(p, False) for p in self.outputs]
        self._locks: list[AssetLock] = []
        self._stages: dict[Path, Path] = {}

    def _stems(self, folder: Path) -> list[str]:
        return sorted({p.stem for p in self.outputs if p.parent.resolve() == folder})

    def __enter__(self):
        try:
            for lp in sorted({lock_path(p) for p in self.outputs}):
                lock = AssetLock(lp, next(p for p in self.outputs if lock_path(p) == lp))
                lock.acquire()
                self._locks.append(lock)
            for folder in sorted({p.parent.resolve() for p in self.outputs}):
                for st in pending(folder, self._stems(folder)):
                    journal = json.loads((st / JOURNAL).read_text())
                    if set(journal["stems"]) <= set(self._stems(folder)):
                        recover(st)
            check_targets(self.targets)
        except BaseException:
            self._release()
            raise
        return self

    def stage(self, path) -> Path:
        """Where to write ``path``: the same name in this run's staging folder
        next to it (so relative references between the files are the same bytes)."""
        path = Path(path)
        folder = path.parent if str(path.parent) else Path(".")
        key = folder.resolve()
        if key not in self._stages:
            clean_stale(folder)
            st = folder / f"{STAGE_PREFIX}{os.getpid()}"
            if os.path.lexists(st) and not remove_own(st):  # a dead run's with our pid went above
                raise WoodgenError(f"cannot write {path}: {st} exists and is not this run's "
                                   f"(woodgen's marker {MARKER} is missing or names another process)")
            try:
                make_marked_dir(st)  # the marker proves the folder is woodgen's (woodgen.ownership)
            except OSError as exc:
                raise WoodgenError(f"cannot write {path}: {os_error_text(exc)}") from None
            self._stages[key] = st
            _STAGED[st] = folder
        return self._stages[key] / path.name

    def final(self, staged) -> Path:
        """Where a file written at ``staged`` (or under its staging folder) lands."""
        staged = Path(staged)
        for st in self._stages.values():
            with contextlib.suppress(ValueError):
                return st.parent / staged.relative_to(st)
        return staged

    def _journals(self) -> dict[Path, dict]:
        """{staging folder: journal}: per folder, every name to switch, folders
        first and the main outputs last (so a reader of an output during the
        switch finds its side files already new)."""
        out = {}
        for key, st in self._stages.items():
            names = {p.name for p in st.iterdir() if p.name not in (BACKUP, MARKER)}
            names |= {p.name for p, _ in self.targets if p.parent.resolve() == key}
            mains = {p.name for p in self.outputs if p.parent.resolve() == key}
            order = sorted(names, key=lambda n: (n in mains, not (st / n).is_dir(), n))
            out[st] = {"pid": os.getpid(), "host": socket.gethostname(), "state": "publishing",
                       "stems": self._stems(key),
                       "entries": [{"final": n, "new": os.path.lexists(st / n)} for n in order]}
        return out

    def commit(self) -> None:
        """Switch every staged output into place, all or nothing. Raises
        :class:`WoodgenError` naming the path that failed, once everything
        already switched is back as it was."""
        journals = self._journals()
        current = None
        try:
            for st, journal in journals.items():
                (st / BACKUP).mkdir(exist_ok=True)
                _write_journal(st, journal)
            for st, journal in journals.items():
                for e in journal["entries"]:
                    current = final = st.parent / e["final"]
                    if os.path.lexists(final):
                        _move(final, st / BACKUP / e["final"])
                    if e["new"]:
                        _move(st / e["final"], final)
            for st, journal in journals.items():
                _write_journal(st, {**journal, "state": "published"})
        except BaseException as exc:
            # undone from what is on disk, not from a list of renames made: a
            # signal may land between a rename and its bookkeeping
            self._rollback(journals)
            if isinstance(exc, OSError):
                raise WoodgenError(f"cannot write {current}: {os_error_text(exc)} "
                                   f"(nothing was replaced)") from None
            raise
        for st in journals:
            _remove(st / BACKUP)
            _remove(st / JOURNAL)

    def _rollback(self, journals) -> None:
        for st, journal in reversed(list(journals.items())):
            if not (st / JOURNAL).exists():
                continue
            try:
                _undo(st, journal)
            except OSError as exc:
                raise WoodgenError(f"cannot restore the old files in {st.parent}: {os_error_text(exc)}; "
                                   f"the next woodgen run writing them restores them from "
                                   f"{st / JOURNAL}") from None
            _remove(st / JOURNAL)

    def _release(self) -> None:
        for lock in reversed(self._locks):
            lock.release()
        self._locks = []

    def __exit__(self, *exc):
        try:
            for st in self._stages.values():
                _STAGED.pop(st, None)
                if not (st / JOURNAL).exists():
                    shutil.rmtree(st, ignore_errors=True)
        finally:
            self._release()
        return False
