"""Running a farm: :func:`run_batch` locks the output folder, cleans dead runs'
leftovers and hands the tasks to one of the runners (in this process, local
worker processes in :mod:`.local`, or Dask in :mod:`.cluster`).

Tasks exchange plain dicts (specs and paths), never USD objects, so they run the
same on local worker processes and on any Dask cluster.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

from ..errors import SpecError, WoodgenError
from ..spec import Spec
from .farmfile import _NAME_OK, FORMATS, load_farm  # noqa: F401 - load_farm: the public API
from .locks import FolderLock, clean_partials
from .cluster import _run_dask, require_dask
from .local import _run_processes
from .task import check_names, run_asset

__all__ = ["run_batch", "load_farm"]


def _check_batch_args(farm, workers, scheduler) -> None:
    from ..errors import SpecTypeError

    if not isinstance(farm, dict) or not isinstance(farm.get("tasks"), list) or not all(
            isinstance(t, dict) and {"name", "spec", "formats"} <= set(t) for t in farm["tasks"]):
        raise SpecTypeError("run_batch: farm must be what load_farm returns (a dict whose "
                            "'tasks' list holds name, spec and formats of each asset)")
    names = {}
    for t in farm["tasks"]:  # a hand-made farm: every task checked before any work
        name = t["name"]
        if not isinstance(name, str) or not name or _NAME_OK.search(name) or name.startswith("."):
            raise SpecError(f"run_batch: bad asset name {name!r:.60}")
        first = names.get(name.casefold())  # one folder where case does not count
        if first is not None:
            raise SpecError(f"run_batch: asset name '{name}' given twice"
                            + (f" (as '{first}' and '{name}')" if first != name else ""))
        names[name.casefold()] = name
        if not isinstance(t["formats"], list) or not t["formats"] or \
                not all(isinstance(f, str) and f in FORMATS for f in t["formats"]):
            raise SpecError(f"run_batch: asset '{name}': formats must be a list of "
                            f"{', '.join(FORMATS)}")
        try:
            Spec.from_mapping(t["spec"], origin=f"run_batch: asset '{name}'")
        except WoodgenError as exc:
            msg = str(exc)
            if not msg.startswith("run_batch"):
                msg = f"run_batch: asset '{name}': {msg}"
            raise (type(exc) if isinstance(exc, SpecError) else SpecError)(msg) from None
    if workers is not None:
        if not isinstance(workers, int) or isinstance(workers, bool):
            raise SpecTypeError(f"run_batch: workers must be a whole number, got {workers!r:.40}")
        if workers < 1:
            raise SpecError(f"--workers must be >= 1, got {workers}")
    if scheduler is not None:
        if not isinstance(scheduler, str):
            raise SpecTypeError(f"run_batch: scheduler must be a string, got {scheduler!r:.40}")
        if scheduler != "local" and not scheduler.startswith(_SCHEMES):
            raise WoodgenError(f"bad --scheduler '{scheduler}' (use 'local' or tcp://HOST:PORT)")


_SCHEMES = ("tcp://", "tls://", "inproc://", "ws://", "wss://")


#: Default of ``asset_timeout`` (seconds): an asset that makes no progress for this
#: long is taken as hung.
ASSET_TIMEOUT = 1800.0
#: ``asset_timeout`` taken from the farm file's ``asset_timeout`` key, else
#: :data:`ASSET_TIMEOUT`.
FROM_FARM = "farm"


def run_batch(farm: dict, out_dir, workers: int | None = None, scheduler: str | None = None,
              on_result=None, asset_timeout: float | str | None = FROM_FARM) -> list[dict]:
    """Run every task of a loaded farm; returns one result dict per task (farm order).

    Parameters
    ----------
    farm : dict
        From :func:`load_farm`.
    out_dir : path
        Created if missing.
    workers : int, optional
        Local worker processes (default: the machine's cores). Ignored with a
        ``scheduler`` address.
    scheduler : str, optional
        ``None``: local processes; ``"local"``: start a dask.distributed
        LocalCluster with ``workers`` processes; ``"tcp://HOST:PORT"``: connect to
        an existing Dask scheduler.
    on_result : callable(dict), optional
        Called as each asset finishes (in completion order).
    asset_timeout : float or None, optional
        Seconds a local worker's asset may go without progress before the worker
        is killed (with its children) and that asset fails with one line; the
        others go on. Default (:data:`FROM_FARM`): the farm file's
        ``asset_timeout``, else :data:`ASSET_TIMEOUT`. ``None``: no limit, and
        with one worker the assets are made in this process. Not applied on a
        Dask scheduler.

    The folder is locked for the run (:class:`FolderLock`): a second batch into
    it raises :class:`WoodgenError`. Start-up removes only dead runs' leftovers
    (:func:`clean_partials`). A local worker that dies costs only its asset
    (retried once, :data:`RETRIES`); an interrupt (KeyboardInterrupt, or
    :class:`~woodgen.errors.Interrupted` from the CLI's SIGTERM handler) stops
    every worker at once, removes their partial folders and is re-raised as
    :class:`~woodgen.errors.Interrupted` saying what was kept.

    Raises
    ------
    SpecTypeError
        ``farm``, ``workers`` or ``scheduler`` of the wrong type.
    SpecError, WoodgenError
        A bad task, an asset name too long for the output folder, ``workers <
        1``, a bad ``asset_timeout``, a bad scheduler address, Dask not installed
        (with a ``scheduler``), an unreachable scheduler, an output folder in
        use, unwritable or full.
    """
    _check_batch_args(farm, workers, scheduler)
    if isinstance(asset_timeout, str) and asset_timeout == FROM_FARM:
        asset_timeout = farm.get("asset_timeout", ASSET_TIMEOUT)
    _check_timeout(asset_timeout)
    root = Path(out_dir)
    check_names(farm["tasks"], root)
    if scheduler:
        require_dask()
    created = []
    probe = root
    while not probe.exists() and probe != probe.parent:
        created.append(probe)
        probe = probe.parent
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WoodgenError(f"cannot create output folder {root}: {exc.strerror}") from None
    try:
        with FolderLock(root):
            from ..io import check_writable

            check_writable(root / "x")  # really takes files, and has space
            clean_partials(root)
            return _run_locked(farm["tasks"], root, workers, scheduler, on_result, asset_timeout)
    except Exception:
        for folder in created:  # a run that failed to start leaves no empty folder
            try:
                folder.rmdir()
            except OSError:
                break
        raise


def _check_timeout(asset_timeout) -> None:
    from ..errors import SpecTypeError

    if asset_timeout is None:
        return
    if isinstance(asset_timeout, bool) or not isinstance(asset_timeout, (int, float)):
        raise SpecTypeError(f"run_batch: asset_timeout must be a number of seconds, "
                            f"got {asset_timeout!r:.40}")
    if not 0 < asset_timeout < float("inf"):
        raise SpecError(f"--asset-timeout must be a number of seconds > 0, got {asset_timeout!r}")


def _run_locked(tasks, root: Path, workers, scheduler, on_result, asset_timeout) -> list[dict]:
    workers = workers or os.cpu_count() or 1
    callback = on_result or (lambda r: None)
    results: dict[str, dict] = {}

    def done(r):
        results[r["name"]] = r
        callback(r)

    try:
        if scheduler:
            _run_dask(tasks, str(root), workers, scheduler, done)
        elif workers == 1 and asset_timeout is None:
            for t in tasks:
                done(run_asset(t, str(root)))
        else:  # a worker process even for one worker: a hung asset can be stopped
            _run_processes(tasks, str(root), workers, done, asset_timeout)
    except KeyboardInterrupt as exc:
        from ..errors import Interrupted

        made = sum(r["status"] == "made" for r in results.values())
        clean_partials(root)
        raise Interrupted(getattr(exc, "signum", signal.SIGINT),
                          f"{made} assets made, {len(tasks) - len(results)} not finished "
                          f"(their partial folders removed; rerun to make them)") from None
    finally:
        clean_partials(root)  # leftovers of workers that died during the run
    return [results[t["name"]] for t in tasks]
