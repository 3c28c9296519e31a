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
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
import shutil
import time
import traceback
from pathlib import Path

from .errors import SpecError, WoodgenError
from .spec import Spec, load_preset, read_toml

FORMATS = ("usda", "usdc", "usdz", "glb")
VARIABLE = ("species", "diameter", "length", "years", "climate", "sections", "nodes", "schedule",
            "emc", "ring_boundary_strength")
_NAME_OK = re.compile(r"[^A-Za-z0-9_.-]+")


def load_farm(path) -> dict:
    """Read and validate a farm spec; returns ``{"tasks": [...], "formats": [...]}``.

    Every combination's spec is validated here, before any work starts, so a bad
    value is one error line (with the farm file's name) and nothing is written.
    """
    p = Path(path)
    data = read_toml(p, "farm spec")
    known = {"name", "formats", "count", "seed", "preset", "base", "vary"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SpecError(f"{p}: unknown farm key(s): {', '.join(unknown)}")

    base = Spec()
    if "preset" in data:
        base = load_preset(p.parent / str(data["preset"]))
    base_values = base.to_dict()
    base_values.update(data.get("base", {}))
    base = Spec.from_mapping(base_values, origin=f"{p} [base]")

    formats = data.get("formats", ["usdc"])
    if isinstance(formats, str):
        formats = [formats]
    for f in formats:
        if f not in FORMATS:
            raise SpecError(f"{p}: unknown format '{f}' (known: {', '.join(FORMATS)})")
    count = data.get("count", 1)
    if not isinstance(count, int) or not 1 <= count <= 10_000:
        raise SpecError(f"{p}: count must be an integer in [1, 10000], got {count!r}")
    farm_seed = data.get("seed", 0)
    if not isinstance(farm_seed, int) or farm_seed < 0:
        raise SpecError(f"{p}: seed must be a non-negative integer, got {farm_seed!r}")
    template = str(data.get("name", "{species}_d{diameter}_{years}y_s{seed}"))

    vary = data.get("vary", {})
    axes = []
    for key, values in vary.items():
        if key not in VARIABLE:
            raise SpecError(f"{p}: cannot vary '{key}' (can vary: {', '.join(VARIABLE)})")
        expanded = _expand(values, key, p)
        for v in expanded:  # a value bad on its own is an input error for the whole farm
            try:
                Spec().replace(**{key: v})
            except SpecError as exc:
                raise SpecError(f"{p}: vary.{key} = {v!r}: {exc}") from None
        axes.append((key, expanded))

    tasks, names = [], set()
    for combo in itertools.product(*[v for _, v in axes]):
        values = dict(zip([k for k, _ in axes], combo))
        combo_key = json.dumps(values, sort_keys=True)
        for k in range(count):
            seed = _derive_seed(farm_seed, combo_key, k)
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
            except (KeyError, IndexError, ValueError) as exc:
                raise SpecError(f"{p}: bad name template {template!r}: {exc}") from None
            name = _NAME_OK.sub("-", name).strip(".-") or "asset"
            if name in names:
                raise SpecError(f"{p}: name template gives '{name}' twice; add {{seed}} or {{index}}")
            names.add(name)
            task = {"name": name, "spec": spec.to_dict(), "formats": list(formats)}
            if error:
                task["error"] = error
            tasks.append(task)
    if not tasks:
        raise SpecError(f"{p}: the farm makes no assets")
    return {"tasks": tasks, "formats": list(formats)}


def _expand(values, key, origin):
    if isinstance(values, list):
        if not values:
            raise SpecError(f"{origin}: vary.{key} is empty")
        return values
    if isinstance(values, dict):
        try:
            start, stop = float(values["start"]), float(values["stop"])
            if "num" in values:
                n = int(values["num"])
                if n < 1:
                    raise ValueError
                out = [start + (stop - start) * i / max(n - 1, 1) for i in range(n)]
            else:
                step = float(values["step"])
                if step <= 0:
                    raise ValueError
                n = int((stop - start) / step + 1e-9) + 1
                out = [start + i * step for i in range(n)]
        except (KeyError, ValueError, TypeError):
            raise SpecError(f"{origin}: vary.{key} range needs start, stop and a positive "
                            f"step or num") from None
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
    from .io import sha256_file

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
    import woodgen  # registers the USD schema plugin in this worker
    from .pipeline import generate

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
        from .io import atomic_write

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
        err = f"{type(exc).__name__}: {exc}".splitlines()[0]
        if os.environ.get("WOODGEN_DEBUG"):
            traceback.print_exc()
    shutil.rmtree(tmp, ignore_errors=True)
    return {**base, "status": "failed", "seconds": round(time.perf_counter() - t0, 3), "error": err}


def clean_partials(out_dir) -> int:
    """Remove hidden partial/old asset folders left by a killed run."""
    n = 0
    for p in Path(out_dir).glob(".*.partial-*"):
        shutil.rmtree(p, ignore_errors=True)
        n += 1
    for p in Path(out_dir).glob(".*.old-*"):
        shutil.rmtree(p, ignore_errors=True)
        n += 1
    return n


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
    """
    root = Path(out_dir)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WoodgenError(f"cannot create output folder {root}: {exc.strerror}") from None
    if not os.access(root, os.W_OK):
        raise WoodgenError(f"output folder {root} is not writable")
    clean_partials(root)
    tasks = farm["tasks"]
    workers = max(1, workers or os.cpu_count() or 1)
    callback = on_result or (lambda r: None)
    results: dict[str, dict] = {}

    def done(r):
        results[r["name"]] = r
        callback(r)

    if scheduler:
        _run_dask(tasks, str(root), workers, scheduler, done)
    elif workers == 1:
        for t in tasks:
            done(run_asset(t, str(root)))
    else:
        _run_processes(tasks, str(root), workers, done)
    return [results[t["name"]] for t in tasks]


_WORKER_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def _single_thread_env():
    # One BLAS/numba thread per worker process: the cores go to the workers, and
    # results cannot depend on how many threads a reduction was split over. The
    # workers fill the cores, so each dries its log in-process too (no second
    # moisture process: woodgen.moisture.use_process).
    for var in _WORKER_ENV:
        os.environ[var] = "1"
    os.environ["WOODGEN_MOISTURE_PROCESS"] = "0"


def _run_processes(tasks, root, workers, done):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    saved = {v: os.environ.get(v) for v in (*_WORKER_ENV, "WOODGEN_MOISTURE_PROCESS")}
    _single_thread_env()
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_asset, t, root): t for t in tasks}
            for fut in as_completed(futures):
                t = futures[fut]
                try:
                    done(fut.result())
                except BrokenProcessPool:
                    done({"name": t["name"], "status": "failed", "seconds": 0.0,
                          "error": "worker process died (out of memory?)"})
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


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
