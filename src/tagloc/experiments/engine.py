"""Dask distributed as the engine for many runs (``tagloc experiment``, ``tagloc tune``).

With a scheduler address the runs go to that cluster (a lab's ``dask scheduler``, or the one
dask-jobqueue starts on Slurm). Without one a :class:`distributed.LocalCluster` is started with one
single-threaded worker process per core. Worker processes are spawned, never forked: the client
process may already run OpenCV's threads (the simulated camera), and a fork after that can deadlock
(see the history of this module's predecessor, the process pool in ``experiment.py``).

A task is a small spec (a :class:`~tagloc.experiments.runner.RunSpec`: names, numbers and a map
path); each worker loads the world and the map once and caches them (``cedri_world``,
``load_experiment_map``). A worker that dies mid-run loses nothing: the scheduler gives its runs
to another worker.
"""

from __future__ import annotations

import logging
import os
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

from tagloc.errors import ConfigError

#: How long [s] to wait for a scheduler given by address.
CONNECT_TIMEOUT_S = 20.0


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, progress: bool = True) -> Iterator:
    """A :class:`distributed.Client` on ``scheduler``, or on a new local cluster of ``workers`` processes.

    Parameters
    ----------
    scheduler : str or None
        Address of a running scheduler (``tcp://host:8786``); None starts a local cluster.
    workers : int or None
        Worker processes of the local cluster (one thread each); None = one per core. Ignored with
        ``scheduler``.
    progress : bool
        Print the Dask dashboard's address to stderr when the scheduler serves one.
    """
    import dask
    from distributed import Client, LocalCluster

    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    with dask.config.set({"distributed.worker.multiprocessing-method": "spawn"}):
        if scheduler:
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except OSError as exc:
                raise ConfigError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
            cluster = None
        else:
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
            client = Client(cluster)
        try:
            if progress:
                print(describe(client), file=sys.stderr)
            yield client
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


def describe(client) -> str:
    """One line: the scheduler, its workers, and the dashboard's address when it has one."""
    info = client.scheduler_info()
    dashboard = info.get("services", {}).get("dashboard")
    line = f"dask: scheduler {info.get('address', '?')}, {len(info.get('workers', {}))} worker(s)"
    if dashboard:
        host = client.scheduler.address.split("://", 1)[-1].rsplit(":", 1)[0]
        line += f", dashboard http://{host}:{dashboard}/status"
    else:
        line += ", no dashboard"
    return line


def run_tasks(client, fn: Callable, items: Iterable, keys: Iterable[str]) -> Iterator[tuple[Any, Any]]:
    """Submit ``fn(item)`` for each item as one task; yield ``(item, result)`` as each one finishes.

    ``keys`` name the tasks on the dashboard (one per item; a random suffix keeps them apart from
    other clients' tasks on a shared scheduler). Results come in completion
    order; a task whose worker died is run again elsewhere by the scheduler. On an exception
    (Ctrl-C included) the tasks not yet finished are cancelled.
    """
    from distributed import as_completed

    items = list(items)
    tag = uuid.uuid4().hex[:8]
    futures = {client.submit(fn, item, key=f"{key}-{tag}"): item for item, key in zip(items, keys, strict=True)}
    try:
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)
