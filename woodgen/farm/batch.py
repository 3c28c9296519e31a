"""Asset farms: many variants of a base preset, on local processes or Dask.

A farm spec (TOML) names a base preset and the variations::

    name = "{species}_d{diameter}_{years}y_s{seed}"   # folder/file name template
    formats = ["usdc", "glb"]      # one file per format in each asset folder
    count = 2                      # random seeds per combination
    seed = 7                       # farm seed the per-asset seeds derive from
    preset = "hinoki_5y.toml"      # optional, relative to the farm file
    [base]                         # values over the preset
    nodes = 5000
    [vary]                         # lists, or ranges {start, stop, step} / {start, stop, num}
    species = ["hinoki", "sugi"]
    diameter = [0.2, 0.3]
    years = { start = 1, stop = 5, step = 2 }

Each asset is written into ``DIR/<name>/`` with its files and a ``manifest.json``
(resolved spec, input hash, generator and library versions, outputs with sha256,
timings). An asset folder is built under a hidden temporary name and renamed into
place only when complete, so a run killed at any moment leaves no half-written
file or folder; a rerun skips every asset whose manifest matches its input hash
and whose files are intact, and makes the rest.

Tasks exchange plain dicts (specs and paths), never USD objects, so they run the
same on local worker processes and on any Dask cluster.

Local workers are spawned processes handed one asset at a time (:class:`_Pool`).
They die with the batch process however it ends (``PR_SET_PDEATHSIG``), ignore
SIGINT and SIGTERM (the parent stops them), and a worker's death costs only the
asset it was making, which is retried once. The output folder is locked by the
run, and cleanup only ever removes what dead processes left.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import shutil
import signal
import time
import traceback
from pathlib import Path

from ..errors import SpecError, WoodgenError
from ..spec import Spec, load_preset, read_toml

FORMATS = ("usda", "usdc", "usdz", "glb")
VARIABLE = ("species", "diameter", "length", "years", "climate", "sections", "nodes", "schedule",
            "emc", "ring_boundary_strength")
_NAME_OK = re.compile(r"[^A-Za-z0-9_.-]+")


#: Most assets one farm may make unless the caller raises it (``--max-assets``):
#: the farm's size is counted before anything is expanded.
MAX_ASSETS = 10_000


def load_farm(path, max_assets: int = MAX_ASSETS) -> dict:
    """Read and validate a farm spec; returns ``{"tasks": [...], "formats": [...]}``.

    Every combination's spec is validated here, before any work starts, so a bad
    value is one error line (with the farm file's name) and nothing is written.
    The number of assets is counted from the ``vary`` lists and ranges before any
    is expanded; more than ``max_assets`` is an error.
    """
    p = Path(path)
    if not isinstance(max_assets, int) or isinstance(max_assets, bool) or max_assets < 1:
        raise SpecError(f"max_assets must be a whole number >= 1, got {max_assets!r}")
    data = read_toml(p, "farm spec")
    _check_farm_keys(data, p)
    base = _farm_base(data, p)
    formats = _farm_formats(data, p)
    count, farm_seed = _farm_count_and_seed(data, p)
    template = str(data.get("name", "{species}_d{diameter}_{years}y_s{seed}"))
    axes = _farm_axes(data.get("vary", {}), count, max_assets, p)
    tasks, names = [], set()
    for combo in itertools.product(*[v for _, v in axes]):
        values = dict(zip([k for k, _ in axes], combo))
        combo_key = json.dumps(values, sort_keys=True)
        for k in range(count):
            task = _farm_task(base, values, _derive_seed(farm_seed, combo_key, k), k, template, formats, p)
            if task["name"] in names:
                raise SpecError(f"{p}: name template gives '{task['name']}' twice; add {{seed}} or {{index}}")
            names.add(task["name"])
            tasks.append(task)
    if not tasks:
        raise SpecError(f"{p}: the farm makes no assets")
    return {"tasks": tasks, "formats": list(formats)}


def _check_farm_keys(data: dict, p: Path) -> None:
    known = {"name", "formats", "count", "seed", "preset", "base", "vary"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SpecError(f"{p}: unknown farm key(s): {', '.join(unknown)}")
    for key, kind, what in (("base", dict, "a table"), ("vary", dict, "a table"),
                            ("preset", str, "a file name"), ("name", str, "a string")):
        if key in data and not isinstance(data[key], kind):
            raise SpecError(f"{p}: '{key}' must be {what}, got {data[key]!r:.60}")


def _farm_base(data: dict, p: Path) -> Spec:
    """The spec every task starts from: defaults, the preset, then ``[base]``."""
    base = Spec()
    if "preset" in data:
        base = load_preset(p.parent / str(data["preset"]))
    base_values = base.to_dict()
    base_values.update(data.get("base", {}))
    return Spec.from_mapping(base_values, origin=f"{p} [base]")


def _farm_formats(data: dict, p: Path) -> list:
    formats = data.get("formats", ["usdc"])
    if isinstance(formats, str):
        formats = [formats]
    if not isinstance(formats, list) or not formats:
        raise SpecError(f"{p}: formats must be a list of {', '.join(FORMATS)}")
    for f in formats:
        if f not in FORMATS:
            raise SpecError(f"{p}: unknown format {f!r:.40} (known: {', '.join(FORMATS)})")
    if len(set(formats)) != len(formats):
        raise SpecError(f"{p}: formats lists a format twice")
    return formats


def _farm_count_and_seed(data: dict, p: Path) -> tuple[int, int]:
    count = data.get("count", 1)
    if not isinstance(count, int) or isinstance(count, bool) or not 1 <= count <= 10_000:
        raise SpecError(f"{p}: count must be an integer in [1, 10000], got {count!r:.40}")
    farm_seed = data.get("seed", 0)
    if not isinstance(farm_seed, int) or isinstance(farm_seed, bool) or farm_seed < 0:
        raise SpecError(f"{p}: seed must be a non-negative integer, got {farm_seed!r:.40}")
    return count, farm_seed


def _farm_axes(vary: dict, count: int, max_assets: int, p: Path) -> list:
    """[(key, values)] of the varied parameters, counted against ``max_assets``
    before any range is expanded, each value checked on its own."""
    total = count
    for key, values in vary.items():
        if key not in VARIABLE:
            raise SpecError(f"{p}: cannot vary '{key}' (can vary: {', '.join(VARIABLE)})")
        total *= _count(values, key, p)
    if total > max_assets:
        raise SpecError(f"{p}: the farm makes {total:,} assets, more than the limit of "
                        f"{max_assets:,} (check the vary ranges, or raise the limit with "
                        f"--max-assets)")
    axes = []
    for key, values in vary.items():
        expanded = _expand(values, key, p)
        for v in expanded:  # a value bad on its own is an input error for the whole farm
            try:
                Spec().replace(**{key: v})
            except SpecError as exc:
                raise SpecError(f"{p}: vary.{key} = {v!r}: {exc}") from None
        axes.append((key, expanded))
    return axes


def _farm_task(base: Spec, values: dict, seed: int, k: int, template: str, formats: list, p: Path) -> dict:
    """One task: its name (from the template), spec and formats."""
    try:
        spec = base.replace(**values, seed=seed)
        error = None
    except SpecError as exc:
        # Values fine one by one but not together (an age variant past this
        # combination's years, say): this asset fails, the others go on.
        spec, error = base.replace(seed=seed), str(exc)
    fields = spec.to_dict()
    fields.update(values)
    fields["index"] = k
    try:
        name = template.format(**fields)
    except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:
        raise SpecError(f"{p}: bad name template {template!r:.60}: {exc}") from None
    name = _NAME_OK.sub("-", name).strip(".-") or "asset"
    task = {"name": name, "spec": spec.to_dict(), "formats": list(formats)}
    if error:
        task["error"] = error
    return task


def _range(values, key, origin) -> tuple[float, float, float | None, int]:
    """(start, stop, step or None, number of values) of a ``{start, stop, step}`` or
    ``{start, stop, num}`` range, without expanding it."""
    try:
        if set(values) - {"start", "stop", "step", "num"} or ("num" in values) == ("step" in values):
            raise ValueError
        for v in values.values():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError
        start, stop = float(values["start"]), float(values["stop"])
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise ValueError
        if "num" in values:
            if not isinstance(values["num"], int) or values["num"] < 1:
                raise ValueError
            return start, stop, None, values["num"]
        step = float(values["step"])
        if not (math.isfinite(step) and step > 0) or stop < start:
            raise ValueError
        n = (stop - start) / step + 1e-9
        if not math.isfinite(n):
            raise ValueError
        return start, stop, step, int(n) + 1
    except (KeyError, ValueError, TypeError, OverflowError):
        raise SpecError(f"{origin}: vary.{key} range needs numbers start <= stop and a positive "
                        f"step, or a whole num >= 1") from None


def _count(values, key, origin) -> int:
    """How many values a ``vary`` entry has, counted without expanding it."""
    if isinstance(values, list):
        if not values:
            raise SpecError(f"{origin}: vary.{key} is empty")
        return len(values)
    if isinstance(values, dict):
        return _range(values, key, origin)[3]
    return 1


def _expand(values, key, origin):
    if isinstance(values, list):
        if not values:
            raise SpecError(f"{origin}: vary.{key} is empty")
        return values
    if isinstance(values, dict):
        start, stop, step, n = _range(values, key, origin)
        if step is None:
            out = [start + (stop - start) * i / max(n - 1, 1) for i in range(n)]
        else:
            out = [start + i * step for i in range(n)]
        out = [round(v, 9) for v in out]
        return [int(v) if key in ("sections", "nodes") else v for v in out]
    return [values]


def _derive_seed(farm_seed: int, combo_key: str, k: int) -> int:
    """A per-asset seed that depends only on the farm seed, the combination and k,
    never on the order assets are listed or run in."""
    h = hashlib.sha256(f"{farm_seed}|{combo_key}|{k}".encode()).digest()
    return int.from_bytes(h[:4], "little")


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
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _make_asset(task, root, tmp, final, expected, base, t0) -> dict:
    import woodgen
    from ..pipeline import generate

    name = task["name"]
    try:
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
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
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        if old.exists():
            shutil.rmtree(old, ignore_errors=True)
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
    shutil.rmtree(tmp, ignore_errors=True)
    return {**base, "status": "failed", "seconds": round(time.perf_counter() - t0, 3), "error": err}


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


def _check_batch_args(farm, workers, scheduler) -> None:
    from ..errors import SpecTypeError

    if not isinstance(farm, dict) or not isinstance(farm.get("tasks"), list) or not all(
            isinstance(t, dict) and {"name", "spec", "formats"} <= set(t) for t in farm["tasks"]):
        raise SpecTypeError("run_batch: farm must be what load_farm returns (a dict whose "
                            "'tasks' list holds name, spec and formats of each asset)")
    names = set()
    for t in farm["tasks"]:  # a hand-made farm: every task checked before any work
        name = t["name"]
        if not isinstance(name, str) or not name or _NAME_OK.search(name) or name.startswith("."):
            raise SpecError(f"run_batch: bad asset name {name!r:.60}")
        if name in names:
            raise SpecError(f"run_batch: asset name '{name}' given twice")
        names.add(name)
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


def run_batch(farm: dict, out_dir, workers: int | None = None, scheduler: str | None = None,
              on_result=None) -> list[dict]:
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
        A bad task, ``workers < 1``, a bad scheduler address, an unreachable
        scheduler, an output folder in use, unwritable or full.
    """
    _check_batch_args(farm, workers, scheduler)
    root = Path(out_dir)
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
            return _run_locked(farm["tasks"], root, workers, scheduler, on_result)
    except Exception:
        for folder in created:  # a run that failed to start leaves no empty folder
            try:
                folder.rmdir()
            except OSError:
                break
        raise


def _run_locked(tasks, root: Path, workers, scheduler, on_result) -> list[dict]:
    workers = workers or os.cpu_count() or 1
    callback = on_result or (lambda r: None)
    results: dict[str, dict] = {}

    def done(r):
        results[r["name"]] = r
        callback(r)

    try:
        if scheduler:
            _run_dask(tasks, str(root), workers, scheduler, done)
        elif workers == 1:
            for t in tasks:
                done(run_asset(t, str(root)))
        else:
            _run_processes(tasks, str(root), workers, done)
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


_WORKER_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def _single_thread_env():
    # One BLAS/numba thread per worker process: the cores go to the workers, and
    # results cannot depend on how many threads a reduction was split over. The
    # workers fill the cores, so each dries its log in-process too (no second
    # moisture process: woodgen.simulation.options.options_from_environment).
    for var in _WORKER_ENV:
        os.environ[var] = "1"
    os.environ["WOODGEN_MOISTURE_PROCESS"] = "0"


def _run_processes(tasks, root, workers, done):
    saved = {v: os.environ.get(v) for v in (*_WORKER_ENV, "WOODGEN_MOISTURE_PROCESS")}
    _single_thread_env()
    try:
        _Pool(root, min(workers, len(tasks))).run(tasks, done)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: Times an asset is started again after the worker making it died.
RETRIES = 1


class _Pool:
    """Local worker processes (spawned), one task at a time each, handed out by
    this process only when a worker is free, so nothing is queued in a worker.

    A worker that dies (out of memory, killed) costs only its own asset: that asset
    is retried once on a fresh worker and the others go on. Workers die with this
    process however it ends (:func:`_die_with_parent`), and on an exception here
    (an interrupt) every worker is killed at once and its partial folder removed.
    """

    def __init__(self, root: str, size: int):
        import multiprocessing as mp

        self.root = root
        self.size = max(1, size)
        self.ctx = mp.get_context("spawn")
        self.workers = []  # [process, connection, task or None]
        self.dead_pids = set()

    def _start(self):
        parent_end, child_end = self.ctx.Pipe()
        proc = self.ctx.Process(target=_worker_main, args=(child_end, self.root, os.getpid()),
                                name="woodgen-batch-worker")
        proc.start()
        child_end.close()
        self.workers.append([proc, parent_end, None])

    def run(self, tasks, done):
        from multiprocessing.connection import wait

        pending = list(reversed(tasks))  # pop() from the end: farm order
        attempts = {}
        try:
            while pending or any(w[2] is not None for w in self.workers):
                while len(self.workers) < min(self.size, len(pending) + self._busy()):
                    self._start()
                for w in self.workers:
                    if w[2] is None and pending:
                        w[2] = pending.pop()
                        w[1].send(w[2])
                busy = [w for w in self.workers if w[2] is not None]
                ready = set(wait([w[1] for w in busy] + [w[0].sentinel for w in busy]))
                for w in busy:
                    proc, conn, task = w
                    result = None
                    if conn in ready:
                        try:
                            result = conn.recv()
                        except (EOFError, OSError):
                            result = None
                    if result is not None:
                        w[2] = None
                        done(result)
                        continue
                    if proc.sentinel in ready or not proc.is_alive():
                        self._bury(w)
                        n = attempts.get(task["name"], 0)
                        if n < RETRIES:
                            attempts[task["name"]] = n + 1
                            pending.append(task)  # next to start
                        else:
                            done({"name": task["name"], "input_hash": task_hash(task),
                                  "status": "failed", "seconds": 0.0,
                                  "error": f"worker process died {n + 1} times making it "
                                           f"({_exit_text(proc.exitcode)}; out of memory?)"})
                for w in [w for w in self.workers if w[2] is None and not w[0].is_alive()]:
                    self._bury(w)
        except BaseException:
            self._kill_all()
            raise
        finally:
            self._close()

    def _busy(self) -> int:
        return sum(w[2] is not None for w in self.workers)

    def _bury(self, w):
        proc, conn, _ = w
        proc.join()
        conn.close()
        self.workers.remove(w)
        self.dead_pids.add(proc.pid)
        clean_partials(self.root, pids={proc.pid})

    def _kill_all(self):
        for proc, _, _ in self.workers:
            if proc.is_alive():
                proc.kill()
        for w in list(self.workers):
            self._bury(w)

    def _close(self):
        for proc, conn, _ in self.workers:
            try:
                conn.send(None)
            except OSError:
                pass
        for w in list(self.workers):
            w[0].join(timeout=30)
            if w[0].is_alive():
                w[0].kill()
            self._bury(w)


def _exit_text(code) -> str:
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def _die_with_parent(parent_pid: int) -> None:
    """Make this process die when ``parent_pid`` does, however it dies (SIGKILL
    included): Linux's PR_SET_PDEATHSIG, else a thread polling the parent."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError):
        import threading

        def watch():
            while True:
                if os.getppid() != parent_pid:
                    os._exit(1)
                time.sleep(0.5)

        threading.Thread(target=watch, name="woodgen-parent-watch", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)


def _worker_main(conn, root: str, parent_pid: int) -> None:
    """A batch worker: make the assets the parent sends, one at a time, until it
    sends None or goes away."""
    _die_with_parent(parent_pid)
    # Ctrl-C reaches the whole process group, and Slurm signals every process of a
    # job step: the parent decides what stops and kills the workers itself, so a
    # worker never goes on to another asset (and is not retried as if it had died).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        conn.send(run_asset(task, root))


def _run_dask(tasks, root, workers, scheduler, done):
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler == "local":
            _single_thread_env()
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=50)
            client = Client(cluster)
        else:
            if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
                raise WoodgenError(f"bad --scheduler '{scheduler}' (use 'local' or tcp://HOST:PORT)")
            try:
                client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise WoodgenError(f"cannot reach Dask scheduler {scheduler}: {exc}") from None
        with client:
            futures = [client.submit(run_asset, t, root, pure=False, key=f"woodgen-{t['name']}")
                       for t in tasks]
            by_key = {f.key: t for f, t in zip(futures, tasks)}
            for fut in as_completed(futures):
                try:
                    done(fut.result())
                except Exception as exc:  # noqa: BLE001 - a dead worker fails one asset
                    t = by_key[fut.key]
                    done({"name": t["name"], "status": "failed", "seconds": 0.0,
                          "error": f"{type(exc).__name__}: {exc}".splitlines()[0]})
    finally:
        if cluster is not None:
            cluster.close()
