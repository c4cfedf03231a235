"""Where per-sample work runs: in this process, or on a dask.distributed cluster.

Workers only compute: they receive their items by value and send results back, and only the
client process touches the cache. So a remote cluster (``tcp://HOST:PORT``) needs no shared
filesystem, just the same installed package.
"""

from __future__ import annotations

from typing import Any, Callable, Iterator, Sequence

Chunk = tuple[int, Sequence[Any]]

SCHEDULERS = ("sync", "threads", "processes")
IN_FLIGHT_PER_THREAD = 4  # chunks submitted ahead per worker thread: enough to keep each one busy


def run_chunk(fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """Apply ``fn`` to each item of one chunk; module-level so that it pickles."""
    return [fn(item) for item in items]


def check_scheduler(scheduler: str) -> str:
    from .errors import ConfigError

    if scheduler in SCHEDULERS or scheduler.startswith("tcp://"):
        return scheduler
    raise ConfigError(f"unknown scheduler '{scheduler}'; valid: {', '.join(SCHEDULERS)} or tcp://HOST:PORT")


class Executor:
    """Runs chunks of work and yields (chunk index, results) as chunks finish.

    The dask client is started on first use and shared by every stage of one run.
    """

    def __init__(self, scheduler: str = "sync", workers: int = 2):
        self.scheduler = check_scheduler(scheduler)
        self.workers = max(1, int(workers))
        self._client = None
        self._cluster = None

    def _client_for_run(self):
        if self._client is None:
            from dask.distributed import Client, LocalCluster

            if self.scheduler.startswith("tcp://"):
                self._client = Client(self.scheduler)
            else:
                import logging

                processes = self.scheduler == "processes"
                # silence_logs: at shutdown a worker's last heartbeat can race the scheduler's
                # exit and log a traceback; a task's own error reaches us through its future.
                self._cluster = LocalCluster(
                    n_workers=self.workers if processes else 1,
                    threads_per_worker=1 if processes else self.workers,
                    processes=processes,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                )
                self._client = Client(self._cluster)
        return self._client

    def run(self, fn: Callable[[Any], Any], chunks: Sequence[Chunk]) -> Iterator[tuple[int, list[Any]]]:
        if self.scheduler == "sync" or not chunks:
            for index, items in chunks:
                yield index, run_chunk(fn, items)
            return
        from dask.distributed import as_completed

        client = self._client_for_run()
        # A bounded window of chunks in flight, each future dropped once its result is taken:
        # the cluster holds a result as long as a future refers to it, so submitting every
        # chunk up front and keeping the futures held every frame of a 20,000-frame dataset in
        # the workers' memory (6 GB each, measured) and every chunk's inputs on the scheduler.
        window = IN_FLIGHT_PER_THREAD * max(1, sum(client.nthreads().values()))
        todo = iter(chunks)
        futures: dict = {}
        running = as_completed()

        def submit_next() -> None:
            chunk = next(todo, None)
            if chunk is not None:
                future = client.submit(run_chunk, fn, list(chunk[1]), pure=False)
                futures[future] = chunk[0]
                running.add(future)

        for _ in range(window):
            submit_next()
        try:
            for future in running:
                index, results = futures.pop(future), future.result()
                future.release()  # now, not when the last reference goes: the cluster frees the result
                submit_next()
                yield index, results
        finally:
            client.cancel(list(futures))

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None
