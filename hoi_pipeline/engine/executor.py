"""Where per-sample work runs: in this process, or on a dask.distributed cluster.

Workers only compute: they receive their items by value and send results back, and only the
client process touches the cache. So a remote cluster (``tcp://HOST:PORT``) needs no shared
filesystem, just the same installed package.

A cluster that loses every worker does not hang the run: after ``worker_wait`` seconds without
one the stage stops (WorkersLost), keeping the chunks it finished. The worker processes of
``processes`` ignore SIGINT, so that Ctrl-C stops the run in this process alone, which says so in
one line, rather than in every worker with a traceback of its own.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from typing import Any, Callable, Iterator, Sequence

Chunk = tuple[int, Sequence[Any]]

SCHEDULERS = ("sync", "threads", "processes")
IN_FLIGHT_PER_THREAD = 4  # chunks submitted ahead per worker thread: enough to keep each one busy
WORKER_WAIT_S = 60.0  # how long a stage waits for a cluster that has no worker left, by default
_POLL_S = 1.0  # how often a stage waiting for chunks looks whether the cluster still has workers


def run_chunk(fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """Apply ``fn`` to each item of one chunk; module-level so that it pickles."""
    return [fn(item) for item in items]


def check_scheduler(scheduler: str) -> str:
    from .errors import ConfigError

    if scheduler in SCHEDULERS or scheduler.startswith("tcp://"):
        return scheduler
    raise ConfigError(f"unknown scheduler '{scheduler}'; valid: {', '.join(SCHEDULERS)} or tcp://HOST:PORT")


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while worker processes start: they keep that disposition (Python installs
    its KeyboardInterrupt handler only where SIGINT is not ignored), so the Ctrl-C that a
    terminal sends to its whole process group reaches this process alone. Off the main thread,
    where signals cannot be set, nothing changes."""
    try:
        before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


class Executor:
    """Runs chunks of work and yields (chunk index, results) as chunks finish.

    The dask client is started on first use and shared by every stage of one run.
    ``worker_wait``: seconds a stage waits while the cluster has no worker before it stops.
    """

    def __init__(self, scheduler: str = "sync", workers: int = 2, worker_wait: float = WORKER_WAIT_S):
        self.scheduler = check_scheduler(scheduler)
        self.workers = max(1, int(workers))
        self.worker_wait = float(worker_wait)
        self._client = None
        self._cluster = None

    def _client_for_run(self):
        if self._client is None:
            from dask.distributed import Client, LocalCluster

            if self.scheduler.startswith("tcp://"):
                import logging

                # its warnings about a lost worker's results ("Couldn't gather ..., rescheduling")
                # are what WorkersLost says once no worker is left
                logging.getLogger("distributed.client").setLevel(logging.ERROR)
                self._client = Client(self.scheduler)
            else:
                import logging

                processes = self.scheduler == "processes"
                # silence_logs: at shutdown a worker's last heartbeat can race the scheduler's
                # exit and log a traceback; a task's own error reaches us through its future.
                with _sigint_ignored() if processes else contextlib.nullcontext():
                    self._cluster = LocalCluster(
                        n_workers=self.workers if processes else 1,
                        threads_per_worker=1 if processes else self.workers,
                        processes=processes,
                        # a free port: None still binds 8787, and a second run beside the first
                        # (or any other dask) then warns on stderr
                        dashboard_address=":0",
                        silence_logs=logging.CRITICAL,
                    )
                self._client = Client(self._cluster)
        return self._client

    def run(self, fn: Callable[[Any], Any], chunks: Sequence[Chunk]) -> Iterator[tuple[int, list[Any]]]:
        if self.scheduler == "sync" or not chunks:
            for index, items in chunks:
                yield index, run_chunk(fn, items)
            return
        from dask.distributed import wait

        client = self._client_for_run()
        # A bounded window of chunks in flight, each future dropped once its result is taken:
        # the cluster holds a result as long as a future refers to it, so submitting every
        # chunk up front and keeping the futures held every frame of a 20,000-frame dataset in
        # the workers' memory (6 GB each, measured) and every chunk's inputs on the scheduler.
        window = IN_FLIGHT_PER_THREAD * max(1, sum(client.nthreads().values()))
        todo = iter(chunks)
        futures: dict = {}

        def submit_next() -> None:
            chunk = next(todo, None)
            if chunk is not None:
                future = client.submit(run_chunk, fn, list(chunk[1]), pure=False)
                futures[future] = chunk[0]

        for _ in range(window):
            submit_next()
        alone_since = None  # when the cluster was first seen without a worker
        try:
            while futures:
                try:
                    done, _ = wait(list(futures), timeout=_POLL_S, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    alone_since = self._check_workers(client, alone_since)
                    continue
                alone_since = None
                future = next(iter(done))
                results = self._fetch(client, future)
                index = futures.pop(future)
                future.release()  # now, not when the last reference goes: the cluster frees the result
                submit_next()
                yield index, results
        finally:
            client.cancel(list(futures))

    def _fetch(self, client, future) -> Any:
        """``future.result()``, ended by WorkersLost if the cluster is left without a worker
        meanwhile: a chunk that finished on a worker lost since is computed again, which needs
        another one. A watcher thread cancels the future then, so that the fetch returns (a
        timed-out fetch would leave the client a gather that logs a traceback when it ends)."""
        from .errors import WorkersLost

        stop, lost = threading.Event(), []

        def watch() -> None:
            alone_since = None
            while not stop.wait(_POLL_S):
                try:
                    alone_since = self._check_workers(client, alone_since)
                except WorkersLost as e:
                    lost.append(e)
                    client.cancel([future])
                    return

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        try:
            return future.result()
        except BaseException:
            if lost:
                raise lost[0] from None
            raise
        finally:
            stop.set()
            watcher.join()

    def _check_workers(self, client, alone_since: float | None) -> float | None:
        """When the cluster was first seen without a worker (None while it has one); raises
        WorkersLost once that is ``worker_wait`` seconds ago. A cluster's scheduler requeues
        the chunks of a lost worker and waits for another one, which may never come."""
        from .errors import WorkersLost

        if client.nthreads():
            return None
        now = time.monotonic()
        if alone_since is None:
            return now
        if now - alone_since >= self.worker_wait:
            where = self.scheduler if self.scheduler.startswith("tcp://") else \
                f"{client.scheduler.address} (the local cluster of --scheduler {self.scheduler})"
            raise WorkersLost(f"the dask scheduler {where} has had no worker for {self.worker_wait:g} s; "
                              "the stage stops, keeping the chunks it finished")
        return alone_since

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None
