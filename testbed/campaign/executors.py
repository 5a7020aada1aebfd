"""Where a campaign's runs execute, behind one ``concurrent.futures``-shaped interface.

``open_executor(kind, ...)`` gives an object with ``submit(fn, *args) ->
concurrent.futures.Future``, ``workers`` (runs at once), ``lost(exc)`` (did
this future fail because its worker process died? then the runner submits the
run again), ``interrupt()`` (Ctrl-C: stop now) and ``close()``:

* ``local``: ``LocalPool``, forked worker processes fed one run at a time over
  a pipe each. A worker that dies (killed, segfault, out of memory) fails only
  the future of the run it held (``WorkerLost``) and is replaced; the other
  workers go on. (The standard library's ProcessPoolExecutor breaks as a whole
  when one worker dies, failing every run in flight.)
* ``dask``: a ``distributed.Client`` on a running scheduler (``tcp://HOST:PORT``)
  and its ``get_executor()``; the scheduler itself re-runs the task of a worker
  that died (up to ``distributed.scheduler.allowed-failures``, default 3, then
  ``KilledWorker``, which is recorded as the run's error).
* ``dask-local``: the same on a ``distributed.LocalCluster`` of N single-threaded
  worker processes on 127.0.0.1, no dashboard, and the workers' statistical
  profiler off (it samples every thread each 10 ms; on for a cluster started
  elsewhere unless its workers set ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``).

Only the submitting process writes results (testbed.campaign.store), so every
executor writes the same resumable file.
"""

from __future__ import annotations

import os
import signal
import threading
from collections import deque
from concurrent.futures import Executor, Future
from multiprocessing import get_context
from multiprocessing.connection import wait as mp_wait

EXECUTORS = ("local", "dask", "dask-local")


class WorkerLost(RuntimeError):
    """The worker process running this run died before returning a result."""


def init_worker() -> None:
    """In a worker process: ignore SIGINT (the submitting process handles Ctrl-C) and use
    single-threaded BLAS (one run per core)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    from groundstation.mpc.blas import single_thread_blas

    single_thread_blas()


def _worker_main(conn, initializer) -> None:
    if initializer is not None:
        initializer()
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, args = msg
        try:
            out = (True, fn(*args))
        except BaseException as e:  # noqa: BLE001 (handed to the future)
            out = (False, e)
        try:
            conn.send(out)
        except Exception as e:  # noqa: BLE001 (an unpicklable result or exception)
            conn.send((False, RuntimeError(f"result could not be sent: {type(e).__name__}: {e}")))


class _Worker:
    def __init__(self, ctx, initializer):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, initializer), daemon=True)
        self.proc.start()
        child.close()
        self.future: Future | None = None


class LocalPool(Executor):
    """``workers`` forked processes; a manager thread hands each idle worker the next queued
    run and turns a worker's death into ``WorkerLost`` on its own run only (then forks a
    replacement). Forked: the workers inherit the parent's imported code and registries."""

    def __init__(self, workers: int, initializer=init_worker):
        if workers < 1:
            raise ValueError(f"--jobs must be >= 1, got {workers}")
        self.workers = workers
        self._ctx = get_context("fork")
        self._init = initializer
        self._queue: deque = deque()
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = self._ctx.Pipe(duplex=False)
        self._closing = False
        self._pool = [_Worker(self._ctx, initializer) for _ in range(workers)]
        self.replaced = 0  # workers that died and were replaced
        self._thread = threading.Thread(target=self._manage, name="campaign-pool", daemon=True)
        self._thread.start()

    @property
    def pids(self) -> list[int]:
        """The current worker processes' ids."""
        return [w.proc.pid for w in self._pool]

    @property
    def busy_pids(self) -> list[int]:
        """The ids of the worker processes holding a run now."""
        with self._lock:
            return [w.proc.pid for w in self._pool if w.future is not None]

    def submit(self, fn, /, *args, **kwargs) -> Future:
        if kwargs:
            raise TypeError("LocalPool.submit takes positional arguments only")
        f: Future = Future()
        with self._lock:
            if self._closing:
                raise RuntimeError("cannot submit after shutdown")
            self._queue.append((f, fn, args))
        self._wake_w.send(b"")
        return f

    @staticmethod
    def lost(exc: BaseException) -> bool:
        return isinstance(exc, WorkerLost)

    def _dispatch(self) -> None:
        with self._lock:
            for w in self._pool:
                while w.future is None and self._queue:
                    f, fn, args = self._queue.popleft()
                    if not f.set_running_or_notify_cancel():
                        continue  # cancelled while queued
                    w.future = f
                    try:
                        w.conn.send((fn, args))
                    except (BrokenPipeError, ConnectionResetError):
                        # the worker died since its last result: the run stays its future, and
                        # _service fails it as WorkerLost when the sentinel fires (retried, not an error)
                        pass
                    except Exception as e:  # noqa: BLE001 (unpicklable arguments: that run's error)
                        w.future = None
                        f.set_exception(e)

    def _manage(self) -> None:
        while True:
            self._dispatch()
            with self._lock:
                if self._closing and not self._queue and all(w.future is None for w in self._pool):
                    return
                objs = {w.conn: w for w in self._pool} | {w.proc.sentinel: w for w in self._pool}
            ready = mp_wait([*objs, self._wake_r])
            for r in ready:
                if r is self._wake_r:
                    try:
                        self._wake_r.recv_bytes()
                    except (EOFError, OSError):
                        return
                    continue
                self._service(objs[r])

    def _service(self, w: _Worker) -> None:
        """A worker's pipe is readable or its process ended: take a result, or handle the death."""
        if w not in self._pool:
            return  # already replaced in this round
        try:
            if w.conn.poll():
                ok, val = w.conn.recv()
                f, w.future = w.future, None
                if f is not None:
                    f.set_result(val) if ok else f.set_exception(val)
                return
        except (EOFError, OSError):
            pass
        if w.proc.is_alive():
            return
        # died: its run (if any) is lost; fork a replacement unless shutting down
        w.proc.join()
        f, w.future = w.future, None
        with self._lock:
            i = self._pool.index(w)
            if not self._closing:
                self._pool[i] = _Worker(self._ctx, self._init)
                self.replaced += 1
            else:
                self._pool.pop(i)
        w.conn.close()
        if f is not None:
            f.set_exception(WorkerLost(f"worker process {w.proc.pid} died (exit code {w.proc.exitcode})"))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._closing = True
            if cancel_futures:
                while self._queue:
                    self._queue.popleft()[0].cancel()
        self._wake_w.send(b"")
        if wait:
            self._thread.join()
        for w in list(self._pool):
            try:
                w.conn.send(None)
            except OSError:
                pass
            w.proc.join(timeout=5)
            if w.proc.is_alive():
                w.proc.terminate()
                w.proc.join()

    def interrupt(self) -> None:
        """Ctrl-C: cancel what is queued, terminate the workers (ours, by object), fail their runs."""
        with self._lock:
            self._closing = True
            while self._queue:
                self._queue.popleft()[0].cancel()
            pool = list(self._pool)
        for w in pool:
            w.proc.terminate()
        for w in pool:
            w.proc.join()
        self._wake_w.send(b"")
        self._thread.join(timeout=10)

    def close(self) -> None:
        self.shutdown(wait=True)


class DaskExecutor:
    """A ``distributed`` client's ``concurrent.futures`` executor (``pure=False``: every submit is
    its own task). ``scheduler``: a running cluster's address; else a LocalCluster of
    ``workers`` single-threaded processes on 127.0.0.1 (its dashboard on a free loopback port:
    ``dashboard_address=None`` does not turn it off in this distributed, it takes 8787)."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, timeout_s: float = 20.0):
        import dask
        from distributed import Client, LocalCluster

        self.cluster = None
        if scheduler is None:
            if not workers or workers < 1:
                raise ValueError(f"--workers must be >= 1, got {workers}")
            with dask.config.set({"distributed.worker.profile.enabled": False}):  # handed to the workers
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                            host="127.0.0.1", dashboard_address="127.0.0.1:0")
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(scheduler, timeout=f"{timeout_s}s")
            except (OSError, TimeoutError) as e:
                raise ValueError(f"cannot reach the Dask scheduler at {scheduler} ({type(e).__name__}: {e}); "
                                 f"start one with `dask scheduler` and `dask worker {scheduler}`") from None
        self.address = self.client.scheduler.address
        self._ex = self.client.get_executor(pure=False)

    @property
    def workers(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    def submit(self, fn, /, *args) -> Future:
        return self._ex.submit(fn, *args)

    @staticmethod
    def lost(exc: BaseException) -> bool:
        return False  # the scheduler already re-ran it on another worker (KilledWorker = given up)

    def interrupt(self) -> None:
        self._ex.shutdown(wait=False)
        self.close()

    def close(self) -> None:
        try:
            self._ex.shutdown(wait=False)
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def parse_scheduler(address: str) -> str:
    """A Dask scheduler address tcp://HOST:PORT (or tls://, ucx://, inproc://); ValueError otherwise."""
    proto, sep, rest = str(address).partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or proto not in ("tcp", "tls", "ucx", "inproc") or (proto != "inproc" and not (colon and host
                                                                                                and port.isdigit())):
        raise ValueError(f"--scheduler takes a Dask scheduler address tcp://HOST:PORT, got {address!r}")
    return address


def open_executor(kind: str, jobs: int = 2, workers: int | None = None, scheduler: str | None = None):
    """The executor of ``kind`` (see the module docstring); ValueError on a bad combination."""
    if kind not in EXECUTORS:
        raise ValueError(f"unknown executor {kind!r}: choose one of {EXECUTORS}")
    if kind == "dask":
        if not scheduler:
            raise ValueError("--executor dask needs --scheduler tcp://HOST:PORT (or use --executor dask-local)")
        return DaskExecutor(scheduler=parse_scheduler(scheduler))
    if scheduler:
        raise ValueError(f"--scheduler is for --executor dask, not {kind}")
    if kind == "dask-local":
        return DaskExecutor(workers=workers if workers is not None else jobs)
    return LocalPool(jobs)
