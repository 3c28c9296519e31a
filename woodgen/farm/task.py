"""One asset task: its input hash, whether its folder is complete, and making it.

Each asset is written into ``DIR/<name>/`` with its files and a ``manifest.json``
(resolved spec, input hash, generator and library versions, outputs with sha256,
timings). An asset folder is built under a hidden temporary name and renamed into
place only when complete, so a run killed at any moment leaves no half-written
file or folder; a rerun skips every asset whose manifest matches its input hash
and whose files are intact, and makes the rest.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
import traceback
from pathlib import Path

from ..errors import WoodgenError
from ..ownership import MARKER, make_marked_dir, mark_dir, remove_own
from ..spec import Spec


def task_hash(task: dict) -> str:
    """Input hash of one asset: spec, formats and generator version."""
    spec = Spec.from_mapping(task["spec"])
    return hashlib.sha256(f"{spec.input_hash()}|{','.join(task['formats'])}".encode()).hexdigest()


def asset_is_complete(folder: Path, expected_hash: str) -> bool:
    """The asset folder's manifest matches the input hash and every listed file is intact.

    Never raises: a missing, unreadable or damaged manifest (not JSON, not an
    object, outputs that are not a list of ``{file, sha256}`` inside the folder)
    means the asset is incomplete and is made again."""
    from ..io import sha256_file

    try:
        path = Path(folder) / "manifest.json"
        if path.is_symlink() or not path.is_file():
            return False
        manifest = json.loads(path.read_text())
        if not isinstance(manifest, dict) or manifest.get("input_hash") != expected_hash:
            return False
        outputs = manifest.get("outputs")
        if not isinstance(outputs, list) or not outputs:
            return False
        for out in outputs:
            if not isinstance(out, dict) or not isinstance(out.get("file"), str) or \
                    not isinstance(out.get("sha256"), str):
                return False
            rel = Path(out["file"])
            if not out["file"] or rel.is_absolute() or ".." in rel.parts:
                return False
            f = Path(folder) / rel
            if f.is_symlink() or not f.is_file() or sha256_file(f) != out["sha256"]:
                return False
    except (OSError, ValueError, RecursionError):
        return False
    return True


#: Characters woodgen adds to an asset's name in the longest file name it derives
#: from it: ``.NAME.payload.tmpPID.XXXXXX`` (pxr's temporary file of a payload
#: layer), with room for a pid of 10 digits.
NAME_ROOM = len("..payload.tmp.XXXXXX") + 10
#: Characters below an asset folder in the deepest path woodgen writes there
#: (a staging folder, the texture folder, a texture's temporary name), generously.
_DEPTH_ROOM = 160


def check_names(tasks, out_dir) -> None:
    """Raise :class:`~woodgen.errors.SpecError` naming the first asset whose name,
    with what woodgen adds to it (:data:`NAME_ROOM`), is longer than the output
    folder's file system takes in one name, or whose deepest path is longer than
    it takes in a path. Checked before anything is written."""
    from ..errors import SpecError

    root = Path(out_dir)
    probe = root
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        name_max = os.pathconf(probe, "PC_NAME_MAX")
        path_max = os.pathconf(probe, "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    base = len(os.fsencode(os.path.abspath(root)))
    for t in tasks:
        n = len(os.fsencode(t["name"]))
        if n + NAME_ROOM > name_max:
            raise SpecError(f"asset name '{t['name']}' has {n} characters, more than the "
                            f"{name_max - NAME_ROOM} that fit in {root} (its file system takes "
                            f"{name_max} in a name, woodgen adds up to {NAME_ROOM}); shorten the "
                            f"farm's name template")
        if base + 2 * (n + NAME_ROOM) + _DEPTH_ROOM > path_max:
            raise SpecError(f"asset '{t['name']}': the paths of its files in {root} would be longer "
                            f"than the {path_max} characters the file system takes; use a "
                            f"shorter output folder or name template")


def library_versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("numpy", "scipy", "numba", "pyamg", "usd-core", "trimesh", "manifold3d", "pygltflib",
                 "pillow", "DracoPy", "meshoptimizer"):  # the GLB's codecs shape its bytes
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def run_asset(task: dict, out_dir: str, progress=None) -> dict:
    """Make one asset (in whatever process runs it). Never raises: failures come
    back as ``status = "failed"`` with a one-line error. ``progress`` is passed to
    :func:`woodgen.pipeline.generate` (called as the work advances)."""
    import woodgen  # noqa: F401 - registers the USD schema plugin in this worker

    t0 = time.perf_counter()
    name = task["name"]
    root = Path(out_dir)
    final = root / name
    expected = task_hash(task)
    base = {"name": name, "input_hash": expected}
    if task.get("error"):
        return {**base, "status": "failed", "seconds": 0.0, "error": task["error"]}
    if asset_is_complete(final, expected):
        return {**base, "status": "skipped", "seconds": 0.0, "error": None}
    tmp = root / f".{name}.partial-{os.getpid()}"
    try:
        return _make_asset(task, root, tmp, final, expected, base, t0, progress)
    finally:
        # an interrupt (SIGINT, SIGTERM) too: nothing of this asset is left half made
        remove_own(tmp)


def _make_asset(task, root, tmp, final, expected, base, t0, progress=None) -> dict:
    import woodgen
    from ..pipeline import generate

    name = task["name"]
    try:
        remove_own(tmp)
        try:
            make_marked_dir(tmp)
        except FileExistsError:
            raise WoodgenError(f"{tmp} is in the way (not made by this woodgen run)") from None
        spec = Spec.from_mapping(task["spec"])
        outputs = [tmp / f"{name}.{fmt}" for fmt in task["formats"]]
        summary = generate(spec, outputs, progress=progress)
        manifest = {
            "name": name,
            "input_hash": expected,
            "generator": {"name": "woodgen", "version": woodgen.__version__},
            "libraries": library_versions(),
            "spec": spec.to_dict(),
            "formats": task["formats"],
            "outputs": [{"file": Path(o["path"]).relative_to(tmp).as_posix(), "bytes": o["bytes"],
                         "sha256": o["sha256"]}
                        for o in summary["outputs"]],
            "cracks": summary["cracks"],
            "timings": summary["timings"],
        }
        from ..io import atomic_write

        with atomic_write(tmp / "manifest.json") as mtmp:
            mtmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        # Swap the finished folder into place: a stale or partial old folder goes
        # aside first, so DIR/<name> is at every moment absent, old, or complete.
        old = root / f".{name}.old-{os.getpid()}"
        if os.path.lexists(final):
            if final.is_symlink() or not final.is_dir():
                raise WoodgenError(f"{final} is in the way (not an asset folder)")
            mark_dir(final)  # set aside for removal: marked as this run's
            final.rename(old)
        tmp.rename(final)
        with contextlib.suppress(OSError):
            (final / MARKER).unlink()  # the marker is not part of the asset
        remove_own(old)
        return {**base, "status": "made", "seconds": round(time.perf_counter() - t0, 3),
                "outputs": manifest["outputs"], "cracks": summary["cracks"], "error": None}
    except MemoryError:
        err = "out of memory"
    except WoodgenError as exc:
        err = str(exc)
    except Exception as exc:  # noqa: BLE001 - one asset's failure must not stop the farm
        from ..io import error_text

        err = error_text(exc)
        if os.environ.get("WOODGEN_DEBUG"):
            traceback.print_exc()
    remove_own(tmp)
    return {**base, "status": "failed", "seconds": round(time.perf_counter() - t0, 3), "error": err}
