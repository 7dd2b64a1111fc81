"""Where a batch's tasks run: a process pool on this machine (``--scheduler
local``) or an existing Dask distributed cluster (``--scheduler
tcp://HOST:8786``; the ``distributed`` package, ``pip install
'ccm-cli[dask]'``). ccm has no network code of its own.

Both offer the client the same few calls: `submit` a task, `wait` for some
to finish, read a finished one's `outcome`, `recover` after workers died,
`close`. ``slots`` is how many tasks the client keeps submitted at once.

A worker that dies loses no data, since every file is written under a
temporary name and renamed (`files`), and tasks are idempotent. On this
machine the pool notices the death (`BrokenProcessPool`), the client starts a
new pool and submits again every task that was running, at most `RETRIES`
times each: the local pool keeps no more tasks submitted than it has workers,
so each of them was running. On a cluster the scheduler reschedules the tasks
of a worker it lost on the others, up to its ``allowed-failures`` (3 by
default) before it gives up on a task (``KilledWorker``).
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import signal
import threading
import time
import uuid
from concurrent.futures.process import BrokenProcessPool

from ccm_cli.batch import tasks
from ccm_cli.errors import UsageError

#: Times a task is submitted again after its worker died (local pool).
RETRIES = 3
#: Seconds to wait for a cluster's scheduler to answer, and for its workers.
CONNECT_SECONDS = 30
WORKERS_SECONDS = 120

OK = "ok"
DIED = "died"
FAILED = "failed"


#: Seconds between a local worker's checks that its client is still there.
ORPHAN_SECONDS = 0.5


def _init_worker(client: int) -> None:
    # Ctrl-C reaches the client alone, which ends the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A client killed outright (SIGKILL, the OOM killer) cannot end its pool,
    # and a forked worker holds both ends of the pool's pipes, so it would
    # wait for work forever: it ends itself once its parent is gone.
    threading.Thread(target=_watch, args=(client,), name="ccm-client-watch", daemon=True).start()


def _watch(client: int) -> None:
    while os.getppid() == client:
        time.sleep(ORPHAN_SECONDS)
    os._exit(1)


class LocalPool:
    """``workers`` processes of this machine (forked where `parallel`
    finds that safe, so they start with the client's loaded jobs)."""

    name = "local"

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self.slots = self.workers
        self.restarts = 0
        self.pool = self._start()

    def _start(self):
        from ccm_cli import parallel

        context = multiprocessing.get_context(parallel.start_method())
        return concurrent.futures.ProcessPoolExecutor(
            self.workers, mp_context=context, initializer=_init_worker, initargs=(os.getpid(),)
        )

    def describe(self) -> str:
        return f"{self.workers} local worker process{'es' if self.workers > 1 else ''}"

    def submit(self, task):
        return self.pool.submit(tasks.run_task, task)

    def wait(self, handles, timeout: float) -> list:
        done, _ = concurrent.futures.wait(
            handles, timeout=timeout, return_when=concurrent.futures.FIRST_COMPLETED
        )
        return list(done)

    def outcome(self, handle):
        """``(OK, Result)``, ``(DIED, message)`` or ``(FAILED, message)``."""
        try:
            return OK, handle.result()
        except BrokenProcessPool as exc:
            return DIED, f"a worker process died ({exc})"
        except Exception as exc:  # a bug, or MemoryError: not retried
            return FAILED, f"task failed: {type(exc).__name__}: {exc}"

    def recover(self) -> None:
        """A new pool in place of a broken one."""
        if getattr(self.pool, "_broken", False):
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = self._start()
            self.restarts += 1

    def close(self, *, cancel: bool = False) -> None:
        if cancel:
            # Running tasks are ended at once (Ctrl-C, a fatal error): their
            # half-written temporaries are the client's to remove.
            processes = list(getattr(self.pool, "_processes", {}).values())
            self.pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                process.terminate()
            for process in processes:
                process.join(5)
            return
        self.pool.shutdown(wait=True)


class Cluster:
    """An existing Dask distributed cluster at ``address``; waits for
    ``workers`` of its workers (default 1) to be there."""

    def __init__(self, address: str, workers: int | None = None):
        try:
            import distributed
        except ImportError:
            raise UsageError(
                f"--scheduler {address}: running on a Dask cluster needs the distributed "
                "package; expected it installed (pip install 'ccm-cli[dask]')"
            ) from None
        self.address = address
        self.distributed = distributed
        try:
            self.client = distributed.Client(address, timeout=CONNECT_SECONDS, set_as_default=True)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(
                f"--scheduler {address}: cannot reach a Dask scheduler there ({exc}); "
                "expected the address `dask scheduler` prints, tcp://HOST:8786"
            ) from None
        try:
            self.client.wait_for_workers(workers or 1, timeout=WORKERS_SECONDS)
        except (OSError, TimeoutError) as exc:
            self.client.close()
            raise UsageError(
                f"--scheduler {address}: fewer than {workers or 1} workers joined in "
                f"{WORKERS_SECONDS} s ({exc})"
            ) from None
        threads = sum(self.client.nthreads().values())
        self.threads = threads
        # A task waiting on every thread, so a worker never idles for the client.
        self.slots = max(2, 2 * threads)

    def describe(self) -> str:
        return f"the Dask cluster at {self.address} ({self.threads} threads)"

    def submit(self, task):
        # A key of its own: a cluster shared by several batches must not take
        # one batch's task for another's.
        key = f"ccm-{task.kind}-{uuid.uuid4().hex}"
        return self.client.submit(tasks.run_task, task, pure=False, key=key)

    def wait(self, handles, timeout: float) -> list:
        try:
            done, _ = self.distributed.wait(handles, timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        return list(done)

    def outcome(self, handle):
        if handle.status == "finished":
            return OK, handle.result()
        try:
            exc = handle.exception()
        except Exception as error:  # cancelled, or the connection lost
            exc = error
        return FAILED, f"task failed: {type(exc).__name__}: {exc}"

    def recover(self) -> None:
        pass  # the scheduler has rescheduled the tasks of lost workers already

    def close(self, *, cancel: bool = False) -> None:
        # Tasks running on the cluster finish on their own (their files are
        # whole either way); queued ones are cancelled with the client.
        self.client.close()


def connect(scheduler: str, workers: int | None):
    """The scheduler ``--scheduler`` names: ``local`` or a Dask address."""
    if scheduler == "local":
        from ccm_cli import parallel

        cores = parallel.default_jobs()
        return LocalPool(workers or cores)
    if "://" not in scheduler and ":" not in scheduler:
        raise UsageError(
            f"--scheduler {scheduler!r}: expected local or a Dask scheduler's address, "
            "tcp://HOST:8786"
        )
    return Cluster(scheduler, workers)
