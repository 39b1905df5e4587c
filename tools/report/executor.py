"""Run independent study specs in parallel with a progress bar.

Default: :class:`concurrent.futures.ProcessPoolExecutor` with ``jobs`` workers, spawned with one
BLAS thread each (forked workers would share the parent's BLAS pool and oversubscribe the
cores); ``jobs=1`` runs in this process, no pool. For a cluster: ``dask`` (a
``distributed.Client`` on ``DASK_SCHEDULER_ADDRESS`` if set, else a local cluster of ``jobs``
workers) or ``ray`` (``ray.init(address="auto")`` if a cluster is running, else local). Both
are imported only when asked for, with a clear error when missing. The progress bar is rich's.
Only glue is written here.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import importlib
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from tools.errors import BenchError

EXECUTORS = ("process", "dask", "ray")
BLAS_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
Spec = dict[str, Any]


def _import(name: str, what: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError:
        raise BenchError(f"--executor {what}: the {name!r} package is not installed "
                         f"(pip install {'dask[distributed]' if what == 'dask' else 'ray'})"
                         ) from None


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """Workers spawned inside inherit one BLAS thread each (no oversubscription)."""
    saved = {k: os.environ.get(k) for k in BLAS_ENV}
    os.environ.update({k: "1" for k in BLAS_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _process(func: Callable[[Spec], Any], specs: list[Spec], jobs: int
             ) -> Iterator[tuple[int, Any]]:
    if jobs <= 1:
        for i, spec in enumerate(specs):
            yield i, func(spec)
        return
    ctx = multiprocessing.get_context("spawn")
    with _one_blas_thread(), cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {pool.submit(func, spec): i for i, spec in enumerate(specs)}
        for fut in cf.as_completed(futures):
            yield futures[fut], fut.result()


def _dask(func: Callable[[Spec], Any], specs: list[Spec], jobs: int
          ) -> Iterator[tuple[int, Any]]:
    distributed = _import("distributed", "dask")
    address = os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        client = distributed.Client(address)
    else:
        with _one_blas_thread():
            client = distributed.Client(n_workers=max(jobs, 1), threads_per_worker=1,
                                        processes=True, dashboard_address=None)
    try:
        futures = client.map(func, specs, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in distributed.as_completed(futures):
            yield index[fut.key], fut.result()
    finally:
        client.close()


def _ray(func: Callable[[Spec], Any], specs: list[Spec], jobs: int
         ) -> Iterator[tuple[int, Any]]:
    ray = _import("ray", "ray")
    if not ray.is_initialized():
        try:
            ray.init(address="auto", ignore_reinit_error=True)
        except (ConnectionError, RuntimeError):
            ray.init(num_cpus=max(jobs, 1), ignore_reinit_error=True)
    remote = ray.remote(func)
    refs = [remote.remote(spec) for spec in specs]
    index = {r: i for i, r in enumerate(refs)}
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            yield index[ref], ray.get(ref)


def run_all(func: Callable[[Spec], Any], specs: Iterable[Spec], jobs: int | None = None,
            executor: str = "process", quiet: bool = False,
            on_result: Callable[[int, Any], None] | None = None) -> tuple[list[Any], float]:
    """Run ``func`` on every spec; results in spec order and the wall time (s).

    Parameters
    ----------
    func : callable
        A picklable (module-level) function of one spec.
    specs : iterable of dict
        Each with an ``"id"`` shown in the progress bar.
    jobs : int or None
        Workers (default ``os.cpu_count()``).
    executor : {"process", "dask", "ray"}
    quiet : bool
        No progress bar.
    on_result : callable, optional
        Called in this process as ``on_result(index, result)`` when each study ends.
    """
    items = list(specs)
    n_jobs = int(jobs or os.cpu_count() or 1)
    if n_jobs < 1:
        raise BenchError(f"--jobs {jobs!r}: expected >= 1")
    runners = {"process": _process, "dask": _dask, "ray": _ray}
    if executor not in runners:
        raise BenchError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    results: list[Any] = [None] * len(items)
    t0 = time.perf_counter()
    console = Console(file=sys.stderr)
    columns = (TextColumn("[bold]studies"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TextColumn("{task.description}"))
    with Progress(*columns, console=console, disable=quiet, transient=False) as progress:
        task = progress.add_task("", total=len(items))
        for i, res in runners[executor](func, items, n_jobs):
            results[i] = res
            progress.update(task, advance=1, description=str(items[i].get("id", i)))
            if on_result is not None:
                on_result(i, res)
    return results, time.perf_counter() - t0
