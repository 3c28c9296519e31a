"""The Dask runner: every task submitted to a dask.distributed cluster (a
LocalCluster started here, or an existing scheduler)."""

from __future__ import annotations

from ..errors import WoodgenError
from .local import _single_thread_env
from .task import run_asset


def require_dask() -> None:
    """Raise :class:`~woodgen.errors.WoodgenError` saying how to install Dask unless
    ``dask.distributed`` imports (a ``--scheduler`` run needs it)."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise WoodgenError("--scheduler needs Dask, which is not installed here: "
                           "pip install 'woodgen[farm]'") from None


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
