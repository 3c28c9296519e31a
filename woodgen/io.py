"""Atomic output: every file woodgen writes goes to a temporary name with the
same extension in the destination folder and is renamed into place, so a run
killed at any moment leaves no half-written file.

Several outputs of one run land together or not at all
(:class:`woodgen.publish.Publication`): they are written into a hidden staging
folder next to their destination and switched into place as a whole. Temporary
files and staging folders carry the writing process's id, so a later run removes
those of killed runs (:func:`clean_stale`) and never those of a run still going,
nor a staging folder holding the journal of an unfinished switch.

Write failures (disk full, permission denied, a folder that takes no files) are
raised as :class:`~woodgen.errors.WoodgenError` naming the path and the cause.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
from pathlib import Path

from .errors import WoodgenError

#: Below this much free space in an output folder nothing is started (bytes).
MIN_FREE_BYTES = 1 << 20
STAGE_PREFIX = ".woodgen-stage-"
#: Active staging folders -> the folder their files land in (for error messages,
#: which name the final path, not the staging one).
_STAGED: dict[Path, Path] = {}
PROBE_PREFIX = ".woodgen-probe"
#: Where the writer's pid is in each kind of name (checked in this order: an asset
#: name may itself contain '.tmp5').
_PID_IN_NAME = [re.compile(p) for p in (r"\.partial-(\d+)$", r"\.old-(\d+)$",
                                        r"^\.woodgen-stage-(\d+)$", r"^\.woodgen-probe(\d+)$",
                                        r"\.tmp(\d+)(?:\.[^.]+)?$")]


@contextlib.contextmanager
def atomic_write(path):
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    The temporary name keeps the extension (``.name.tmp1234.usda``) because some
    writers (pxr, trimesh) pick the format from it. On error the temporary file is
    removed and a failed write (disk full, permission denied, pxr unable to write)
    raises :class:`WoodgenError` naming ``path`` and the cause.
    """
    path = Path(path)
    folder = check_writable(path, probe=False)
    tmp = folder / f".{path.stem}.tmp{os.getpid()}{path.suffix}"
    try:
        yield tmp
        os.replace(tmp, path)
    except WoodgenError:
        raise
    except OSError as exc:
        raise WoodgenError(f"cannot write {shown(path)}: {os_error_text(exc)}") from None
    except Exception as exc:  # noqa: BLE001 - a writer library's own error type (pxr)
        raise write_error(path, exc) from None
    finally:
        with contextlib.suppress(OSError):
            if tmp.exists():
                tmp.unlink()
        _remove_pxr_temps(tmp)


def shown(path) -> Path:
    """The path a user asked for: a file inside an active staging folder is named
    by where it will land."""
    path = Path(path)
    for st, dest in _STAGED.items():
        try:
            return dest / path.relative_to(st)
        except ValueError:
            continue
    return path


def write_error(path, exc: BaseException) -> WoodgenError:
    """One-line :class:`WoodgenError` for a failed write of ``path``: the disk being
    full when it is, else the writer's own message (pxr's error commentary)."""
    folder = Path(path).parent if str(Path(path).parent) else Path(".")
    path = shown(path)
    if isinstance(exc, OSError):
        return WoodgenError(f"cannot write {path}: {os_error_text(exc)}")
    free = free_bytes(folder)
    if free is not None and free < MIN_FREE_BYTES:
        return WoodgenError(f"cannot write {path}: {os.strerror(errno.ENOSPC)} "
                            f"({free} bytes free)")
    text = error_text(exc)
    detail = text.split(": ", 1)[1] if ": " in text else ""
    # pxr repeats one failure in a cascade of commentaries: the first says it
    detail = detail.split("; ", 1)[0]
    return WoodgenError(f"cannot write {path}: {detail or text.rstrip(': ')}")


def error_text(exc: BaseException) -> str:
    """An exception's message on one line; for pxr's Tf.ErrorException (whose text
    starts with a newline and a C++ location) the error commentaries."""
    parts = [str(a.commentary) for a in getattr(exc, "args", ()) if hasattr(a, "commentary")]
    if parts:
        return f"{type(exc).__name__}: " + "; ".join(" ".join(p.split()) for p in parts if p)
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[0] if lines else ''}"


def os_error_text(exc: OSError) -> str:
    return exc.strerror or os.strerror(exc.errno) if exc.errno else str(exc)


def free_bytes(folder) -> int | None:
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return None
    return st.f_bavail * st.f_frsize


def _remove_pxr_temps(tmp: Path) -> None:
    # pxr's TfSafeOutputFile writes '<name minus extension>.XXXXXX' next to the
    # target and leaves it behind when the write fails.
    for p in tmp.parent.glob(f"{tmp.stem}.??????"):
        with contextlib.suppress(OSError):
            p.unlink()


def check_writable(path, probe: bool = True, missing_ok: bool = False) -> Path:
    """Raise :class:`WoodgenError` unless ``path`` can be created or replaced; returns
    its folder. With ``probe`` a file is really created (and removed) in the folder,
    which catches folders that look writable but take no files (``/proc``, a
    read-only mount), and a folder with less than :data:`MIN_FREE_BYTES` free is
    refused as full. With ``missing_ok`` a folder that does not exist yet is
    checked at its nearest existing parent (:func:`make_folders` creates it)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if missing_ok and not folder.exists():
        parent = folder
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise WoodgenError(f"cannot write {path}: {parent} is not a folder")
        check_writable(parent / path.name, probe=probe)
        return folder
    if folder.exists() and not folder.is_dir():
        raise WoodgenError(f"cannot write {path}: {folder} is not a folder")
    if not folder.is_dir():
        raise WoodgenError(f"cannot write {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise WoodgenError(f"cannot write {path}: folder {folder} is not writable")
    if path.is_dir():
        raise WoodgenError(f"cannot write {path}: it is a folder")
    if probe:
        from .ownership import make_marked_file

        test = folder / f"{PROBE_PREFIX}{os.getpid()}"
        try:
            make_marked_file(test)  # marked: a run killed right here leaves a removable probe
            os.unlink(test)
        except FileExistsError:
            pass
        except OSError as exc:
            raise WoodgenError(f"cannot write {path}: folder {folder} takes no new files "
                               f"({os_error_text(exc)})") from None
        free = free_bytes(folder)
        if free is not None and free < MIN_FREE_BYTES:
            raise WoodgenError(f"cannot write {path}: {os.strerror(errno.ENOSPC)} "
                               f"({free} bytes free in {folder})")
    return folder


def owner_pid(name: str) -> int | None:
    """The process id in a temporary, partial or staging name woodgen made."""
    for rx in _PID_IN_NAME:
        m = rx.search(name)
        if m:
            return int(m.group(1))
    return None


def clean_stale(folder, patterns=(".*.tmp*", f"{STAGE_PREFIX}*", f"{PROBE_PREFIX}*")) -> int:
    """Remove the temporary files and staging folders in ``folder`` that a killed
    run of woodgen left: only those whose marker proves woodgen made them and whose
    process is gone (:func:`woodgen.ownership.remove_if_orphaned`); a live run's
    work, a staging folder holding the journal of an unfinished switch, and
    anything without woodgen's marker however it is named, stay."""
    from .ownership import remove_if_orphaned

    n = 0
    for pattern in patterns:
        for p in Path(folder).glob(pattern):
            if owner_pid(p.name) is None or (p / "journal.json").exists():
                continue  # an interrupted publish: the next run of its asset restores it
            n += remove_if_orphaned(p)
    return n


def sha256_file(path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def make_folders(paths) -> list[Path]:
    """Create the missing folders of ``paths`` (parents first); returns the ones
    created, deepest first, for :func:`remove_empty_folders`."""
    made: list[Path] = []
    for p in paths:
        folder = Path(p).parent
        missing = []
        while str(folder) and not folder.exists():
            missing.append(folder)
            folder = folder.parent
        for f in reversed(missing):
            try:
                f.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                remove_empty_folders(made)
                raise WoodgenError(f"cannot create folder {f}: {os_error_text(exc)}") from None
            made.insert(0, f)
    return made


def remove_empty_folders(folders) -> None:
    """Remove each of ``folders`` (deepest first) that is empty."""
    for f in folders:
        with contextlib.suppress(OSError):
            f.rmdir()
