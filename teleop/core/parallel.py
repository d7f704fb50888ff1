"""Running independent simulation cases in parallel: local processes or a Dask cluster.

The one place where ``simulate``, ``experiments --seeds`` and ``evaluate``
fan their cases out. Every case is a pure function of its own arguments
(its seed included), so the results are the same whatever runs them and in
whatever order they finish; :func:`map_cases` always returns them in the
order of the inputs.

- ``jobs`` defaults to :func:`available_cores` (the CPUs this process may run
  on, ``os.sched_getaffinity``, which honours ``taskset`` and cgroup cpusets);
  ``jobs=1`` runs in this process, with no pool at all.
- ``scheduler="tcp://HOST:PORT"`` sends the cases to a running Dask
  cluster (``dask scheduler`` / ``dask worker``, from the ``[cluster]`` extra);
  the workers must have the same version of this package installed.
  A :class:`distributed.Client` can be passed instead of an address (tests use
  a ``LocalCluster``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, TypeVar, Union

from teleop.core.errors import UserError

__all__ = ["available_cores", "add_parallel_arguments", "check_jobs", "map_cases", "process_pool"]

if TYPE_CHECKING:
    import argparse
    from multiprocessing.pool import Pool

    from distributed import Client

#: where cases run: a Dask scheduler's address (``tcp://HOST:PORT``) or a connected ``distributed.Client``
Scheduler = Union[str, "Client"]

T = TypeVar("T")
R = TypeVar("R")


def available_cores() -> int:
    """CPUs this process may run on (at least 1)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def add_parallel_arguments(parser: argparse.ArgumentParser, what: str = "cases") -> None:
    """``--jobs N`` (default: the cores available) and ``--scheduler tcp://HOST:PORT``."""
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help=f"local worker processes for the {what} (default: the cores available, "
                             f"{available_cores()} here; results do not depend on it)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help=f"run the {what} on this Dask cluster instead of local processes "
                             "(pip install 'fracture-teleop[cluster]'; workers need this package)")


def check_jobs(jobs: int | None) -> int:
    """``jobs`` validated (UserError for < 1), None meaning the cores available."""
    if jobs is None:
        return available_cores()
    if jobs < 1:
        raise UserError(f"--jobs {jobs}: must be >= 1 (processes)")
    return jobs


def _worker_ignores_sigint() -> None:
    # A terminal's Ctrl-C reaches the whole process group: only the parent acts on it.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def process_pool(jobs: int) -> Pool:
    """A ``multiprocessing.Pool`` whose ``with`` ends by terminating its workers.

    Not ``concurrent.futures.ProcessPoolExecutor``: its ``with`` waits for every
    submitted item on the way out, and even ``shutdown(cancel_futures=True)``
    left the evaluation's workers running after Ctrl-C (the interpreter then
    hung at exit). ``Pool.terminate`` stops them at once; workers ignore SIGINT
    so only the parent decides.
    """
    import multiprocessing

    return multiprocessing.Pool(jobs, initializer=_worker_ignores_sigint)


def _dask_client(scheduler: Scheduler) -> tuple[Client, bool]:
    """(client, we_own_it) for an address or an existing ``distributed.Client``."""
    if not isinstance(scheduler, str):
        return scheduler, False
    if not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise UserError(f"--scheduler {scheduler}: expected tcp://HOST:PORT (a 'dask scheduler' address)")
    try:
        from distributed import Client
    except ImportError:
        raise UserError(f"--scheduler {scheduler}: dask.distributed is not installed "
                        "(pip install 'fracture-teleop[cluster]')") from None
    try:
        return Client(scheduler, timeout="10s"), True
    except OSError as exc:
        raise UserError(f"--scheduler {scheduler}: cannot reach the Dask scheduler: {exc}") from None


def iter_cases(fn: Callable[[T], R], items: Sequence[T], jobs: int = 1,
               scheduler: Scheduler | None = None) -> Iterator[tuple[int, R]]:
    """``(index, fn(item))`` for every item, as they finish (any order).

    ``fn`` must be a module-level function (it is pickled to the workers).
    """
    if scheduler is not None:
        from distributed import as_completed

        client, own = _dask_client(scheduler)
        try:
            # pure=False: two equal items are still two runs (no result caching by argument hash)
            futures = client.map(fn, list(items), pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in as_completed(futures):
                yield index[fut.key], fut.result()
        finally:
            if own:
                client.close()
        return
    if jobs <= 1 or len(items) <= 1:
        for i, item in enumerate(items):
            yield i, fn(item)
        return
    with process_pool(min(jobs, len(items))) as pool:
        indexed = [(fn, i, item) for i, item in enumerate(items)]
        yield from pool.imap_unordered(_call_indexed, indexed)


def _call_indexed(job: tuple[Callable[[Any], Any], int, Any]) -> tuple[int, Any]:
    fn, i, item = job
    return i, fn(item)


def map_cases(fn: Callable[[T], R], items: Sequence[T], jobs: int = 1, scheduler: Scheduler | None = None,
              progress: Callable[[int, int, int, R], None] | None = None) -> list[R]:
    """``[fn(item) for item in items]``, run on ``jobs`` processes or a Dask ``scheduler``.

    Parameters
    ----------
    fn : callable
        A module-level function of one argument (pickled to the workers).
    items : sequence
        Its arguments; each must carry everything the case needs (its seed).
    jobs : int
        Local processes (1: in this process). Ignored with ``scheduler``.
    scheduler : str or distributed.Client, optional
        ``tcp://HOST:PORT`` of a Dask scheduler, or a client.
    progress : callable, optional
        ``progress(done, total, index, result)`` as each case finishes.

    Returns
    -------
    list
        The results in the order of ``items``, whatever finished first.
    """
    out: list[Any] = [None] * len(items)
    for n, (i, r) in enumerate(iter_cases(fn, items, jobs, scheduler), start=1):
        out[i] = r
        if progress is not None:
            progress(n, len(items), i, r)
    return out
