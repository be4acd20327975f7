"""How this process computes in parallel: its threads (:func:`set_threads`), and one place that
runs independent tasks in this process, on a local Dask cluster or on a remote scheduler: `dbn3d
extract` (a task a view) and `dbn3d evaluate` (a task a train/test run) share it."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator

from .errors import StoreError

SCHEDULER_TIMEOUT = 5  # seconds to reach a remote Dask scheduler


def set_threads(n: int) -> None:
    """Run this process's numba kernels (normals, keypoints, descriptors, the scene's segmentation)
    and torch (the DBN) on ``n`` threads; ``dbn3d COMMAND --threads N``.

    Beside other busy processes give fewer threads than the machine has cores: the DBN's matrix
    products wait at every barrier for a thread that has no core (training on both of two cores
    beside one busy process: 2.4 times the time on one; docs/benchmarks.md, beside another job).

    Parameters
    ----------
    n : int
        At least 1; numba runs at most the threads it started with (``NUMBA_NUM_THREADS``).
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"set_threads: n must be an integer >= 1, got {n!r}")
    import numba
    import torch

    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(n)


def run_tasks(fn: Callable, tasks: Iterable[tuple], *, workers: int = 1, scheduler: str | None = None) -> Iterator:
    """Yield ``fn(*task)`` for every task: in order in this process when ``workers <= 1`` and no
    ``scheduler`` is given, else as they complete, on a local Dask cluster of ``workers`` processes
    (one thread each) or on the Dask scheduler at ``scheduler`` (``tcp://host:8786``). ``fn`` and
    the tasks' arguments must pickle; a task's exception is raised here.

    Raises
    ------
    StoreError
        When ``scheduler`` cannot be reached within :data:`SCHEDULER_TIMEOUT` seconds.
    """
    tasks = list(tasks)
    if scheduler is None and int(workers) <= 1:
        for task in tasks:
            yield fn(*task)
        return
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is None:
        # distributed's own log only above ERROR: a worker whose heartbeat meets the scheduler already
        # closed at the end logs a traceback, which is no error of the run (a task's error is raised here)
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.CRITICAL)
        client = Client(cluster)
    else:
        try:  # a few seconds, not distributed's 30 s: an unreachable scheduler is a typo or a stopped one
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise StoreError(f"cannot reach the Dask scheduler {scheduler} within {SCHEDULER_TIMEOUT} s "
                             f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    try:
        futures = [client.submit(fn, *task, pure=False) for task in tasks]
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
