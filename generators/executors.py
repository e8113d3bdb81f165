"""Where the shard tasks of a generation run: in this process, in a local process pool, or on
a Dask cluster (``pip install '.[dist]'``).

A task is ``fn(*args)`` with picklable arguments; it writes its own shard atomically, so a
task that dies leaves no shard and can run again anywhere. On Dask each task is submitted
with ``retries``; a task on a worker that is killed is rescheduled by the scheduler.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import uuid
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Callable, Iterator

from core.errors import UserError


@dataclass(frozen=True)
class Executor:
    """``kind`` ``local`` (``workers`` processes; 1: this process) or ``dask`` (the cluster at
    ``scheduler``, e.g. ``tcp://host:8786``; None: a LocalCluster of ``workers`` processes)."""

    kind: str = "local"
    workers: int = 1
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("local", "dask"):
            raise UserError(f"unknown executor {self.kind!r}; choose local or dask")
        if self.workers < 1:
            raise UserError(f"--workers must be at least 1, got {self.workers}")

    def describe(self) -> str:
        if self.kind == "local":
            return f"local, {self.workers} process{'es' if self.workers > 1 else ''}"
        return f"dask, {self.scheduler or f'LocalCluster of {self.workers} workers'}"


def run_tasks(executor: Executor, fn: Callable, tasks: dict[str, tuple], retries: int = 2) -> Iterator[tuple[str, object]]:
    """``(name, fn(*args))`` for every task ``name -> args``, in the order they finish."""
    if executor.kind == "dask":
        yield from _dask(executor, fn, tasks, retries)
    elif executor.workers <= 1:
        for name, args in tasks.items():
            yield name, fn(*args)
    else:
        yield from _pool(executor.workers, fn, tasks)


PR_SET_PDEATHSIG = 1      # linux/prctl.h


def die_with_parent(parent: int) -> None:
    """A local worker's start-up: on Linux, the kernel kills this worker when the process that
    started it (``parent``) dies, by SIGTERM, SIGKILL or a crash, so no orphan goes on writing
    shards into a run that is over. Elsewhere nothing is done."""
    if not sys.platform.startswith("linux"):
        return
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:            # it died before the line above took effect
        os._exit(1)


def _pool(workers: int, fn: Callable, tasks: dict[str, tuple]) -> Iterator[tuple[str, object]]:
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=die_with_parent,
                             initargs=(os.getpid(),)) as pool:
        pending = {pool.submit(fn, *args): name for name, args in tasks.items()}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield pending.pop(fut), fut.result()
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def dask_client(executor: Executor):
    """A client of the executor's cluster (a new LocalCluster when no scheduler is given)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UserError("--executor dask needs Dask: pip install 'humansdf-bench[dist]'") from None
    if executor.scheduler:
        try:
            return Client(executor.scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise UserError(f"no Dask scheduler answers at {executor.scheduler} ({exc}); start one with "
                            "'dask scheduler' and workers with 'dask worker ADDRESS'") from None
    cluster = LocalCluster(n_workers=executor.workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    return Client(cluster)


def _dask(executor: Executor, fn: Callable, tasks: dict[str, tuple], retries: int) -> Iterator[tuple[str, object]]:
    from distributed import as_completed

    client = dask_client(executor)
    try:
        futures = {client.submit(fn, *args, key=f"hsdf-{name}-{uuid.uuid4().hex[:8]}", pure=False,
                                 retries=retries): name for name, args in tasks.items()}
        # as_completed follows the process's default client unless told the loop: with another
        # client in the process (a notebook's, a test's) it would wait on the wrong event loop.
        for fut in as_completed(futures, loop=client.loop):
            yield futures[fut], fut.result()
    finally:
        cluster = client.cluster
        client.close()
        if cluster is not None and not executor.scheduler:
            cluster.close()
