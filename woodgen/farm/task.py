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
    """The asset folder's manifest matches the input hash and every listed file is intact."""
    from ..io import sha256_file

    try:
        manifest = json.loads((folder / "manifest.json").read_text())
    except (OSError, ValueError):
        return False
    if manifest.get("input_hash") != expected_hash:
        return False
    for out in manifest.get("outputs", []):
        f = folder / out["file"]
        if not f.is_file() or sha256_file(f) != out["sha256"]:
            return False
    return bool(manifest.get("outputs"))


def library_versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("numpy", "scipy", "numba", "pyamg", "usd-core", "trimesh", "manifold3d", "pygltflib"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def run_asset(task: dict, out_dir: str) -> dict:
    """Make one asset (in whatever process runs it). Never raises: failures come
    back as ``status = "failed"`` with a one-line error."""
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
        return _make_asset(task, root, tmp, final, expected, base, t0)
    finally:
        # an interrupt (SIGINT, SIGTERM) too: nothing of this asset is left half made
        remove_own(tmp)


def _make_asset(task, root, tmp, final, expected, base, t0) -> dict:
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
        summary = generate(spec, outputs)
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
