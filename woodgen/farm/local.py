"""Local worker processes: spawned, handed one asset at a time (:class:`_Pool`).

They die with the batch process however it ends (``PR_SET_PDEATHSIG``), ignore
SIGINT, SIGTERM and SIGHUP from their first instruction on (they start with those
blocked, so a burst of signals never interrupts one half started; the parent
stops them), and a worker's death costs only the asset it was making, which is
retried once. A worker that reports no progress on its asset for the asset
timeout is killed with every process below it, and that asset alone fails.
"""

from __future__ import annotations

import os
import signal
import time

from .locks import clean_partials
from .task import run_asset, task_hash


_WORKER_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def _single_thread_env():
    # One BLAS/numba thread per worker process: the cores go to the workers, and
    # results cannot depend on how many threads a reduction was split over. The
    # workers fill the cores, so each dries its log in-process too (no second
    # moisture process: woodgen.simulation.options.options_from_environment).
    for var in _WORKER_ENV:
        os.environ[var] = "1"
    os.environ["WOODGEN_MOISTURE_PROCESS"] = "0"


def _run_processes(tasks, root, workers, done, asset_timeout=None):
    saved = {v: os.environ.get(v) for v in (*_WORKER_ENV, "WOODGEN_MOISTURE_PROCESS")}
    _single_thread_env()
    try:
        _Pool(root, min(workers, len(tasks)), asset_timeout).run(tasks, done)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: Times an asset is started again after the worker making it died.
RETRIES = 1
#: A worker reports progress at most this often (seconds).
HEARTBEAT = 1.0
_PROGRESS = "progress"
#: Signals the workers ignore: the parent decides what stops them.
_STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


class _Pool:
    """Local worker processes (spawned), one task at a time each, handed out by
    this process only when a worker is free, so nothing is queued in a worker.

    A worker that dies (out of memory, killed) costs only its own asset: that asset
    is retried once on a fresh worker and the others go on. A worker whose asset
    makes no progress for ``asset_timeout`` seconds is killed with its children
    (:func:`_kill_tree`) and the asset fails, not retried. Workers die with this
    process however it ends (:func:`_die_with_parent`), and on an exception here
    (an interrupt) every worker is killed at once and its partial folder removed.
    """

    def __init__(self, root: str, size: int, asset_timeout: float | None = None):
        import multiprocessing as mp

        self.root = root
        self.size = max(1, size)
        self.asset_timeout = asset_timeout
        self.ctx = mp.get_context("spawn")
        self.workers = []  # [process, connection, task or None, time of its last progress]
        self.dead_pids = set()

    def _start(self):
        parent_end, child_end = self.ctx.Pipe()
        proc = self.ctx.Process(target=_worker_main, args=(child_end, self.root, os.getpid()),
                                name="woodgen-batch-worker")
        # The worker starts with the stop signals blocked (the mask is inherited)
        # and unblocks them once it ignores them: a signal in between is dropped
        # instead of interrupting its start-up with a traceback. Here they arrive
        # as soon as the mask is restored.
        from multiprocessing import resource_tracker

        from ..errors import Interrupted

        resource_tracker.ensure_running()  # before: starting it unblocks SIGINT and SIGTERM
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            proc.start()
            child_end.close()
            self.workers.append([proc, parent_end, None, time.monotonic()])
        except Interrupted:
            raise  # its handler holds the signals back until the process exits
        except BaseException:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
            raise
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def _wait_time(self) -> float | None:
        """Seconds until the first busy worker's asset runs out of time."""
        if self.asset_timeout is None:
            return None
        busy = [w[3] for w in self.workers if w[2] is not None]
        return max(0.0, min(busy) + self.asset_timeout - time.monotonic()) if busy else None

    def _hung(self, w) -> bool:
        return self.asset_timeout is not None and w[2] is not None and \
            time.monotonic() - w[3] > self.asset_timeout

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
                        w[2], w[3] = pending.pop(), time.monotonic()
                        w[1].send(w[2])
                busy = [w for w in self.workers if w[2] is not None]
                ready = set(wait([w[1] for w in busy] + [w[0].sentinel for w in busy],
                                 self._wait_time()))
                for w in busy:
                    proc, conn, task, _ = w
                    result = None
                    if conn in ready:
                        try:
                            result = conn.recv()
                        except (EOFError, OSError):
                            result = None
                    if result == _PROGRESS:
                        w[3] = time.monotonic()
                        continue
                    if result is not None:
                        w[2] = None
                        done(result)
                        continue
                    if self._hung(w) and proc.sentinel not in ready:
                        _kill_tree(proc.pid)
                        self._bury(w)
                        done({"name": task["name"], "input_hash": task_hash(task),
                              "status": "failed", "seconds": round(self.asset_timeout, 3),
                              "error": f"no progress for {self.asset_timeout:g} s, stopped "
                                       f"(hung? the limit is --asset-timeout)"})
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
        proc, conn = w[0], w[1]
        proc.join()
        conn.close()
        self.workers.remove(w)
        self.dead_pids.add(proc.pid)
        clean_partials(self.root, pids={proc.pid})

    def _kill_all(self):
        for w in self.workers:
            if w[0].is_alive():
                w[0].kill()
        for w in list(self.workers):
            self._bury(w)

    def _close(self):
        for w in self.workers:
            try:
                w[1].send(None)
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
    # Ctrl-C reaches the whole process group, Slurm signals every process of a job
    # step, a closed terminal hangs up its foreground group: the parent decides
    # what stops and kills the workers itself, so a worker never goes on to
    # another asset (and is not retried as if it had died). The signals were
    # blocked from the start (_Pool._start): ignored first, then unblocked.
    for signum in _STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    import woodgen.pipeline  # noqa: F401 - imported before the first asset's clock starts

    last = [0.0]

    def progress(*_):
        now = time.monotonic()
        if now - last[0] >= HEARTBEAT:
            last[0] = now
            conn.send(_PROGRESS)

    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        last[0] = 0.0
        progress()  # started: the asset's clock counts from here
        conn.send(run_asset(task, root, progress=progress))


def _children(pid: int) -> list[int]:
    """Process ids of ``pid``'s children (every thread's), from /proc; [] elsewhere."""
    out = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as fh:
                out += [int(x) for x in fh.read().split()]
    except OSError:
        pass
    return out


def _kill_tree(pid: int) -> None:
    """SIGKILL ``pid`` and every process below it. Each is stopped (SIGSTOP) as it is
    found, so none starts another child while the tree is walked."""
    found, i = [pid], 0
    while i < len(found):
        try:
            os.kill(found[i], signal.SIGSTOP)
        except OSError:
            pass
        found += [c for c in _children(found[i]) if c not in found]
        i += 1
    for p in found:
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass
