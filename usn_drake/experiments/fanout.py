"""Run work items here, in a local process pool, or on a Ray cluster; results come back as they finish.

A work function is a module-level function ``fn(params: dict) -> dict`` (so it
pickles by name) that does one item from its parameters alone: seeds and all,
so the same item gives the same row wherever it runs. Each worker process
caps its thread pools (torch, numba, BLAS) at ``threads``: N workers on N cores
then do not fight over them. An item that raises comes back as an error row
(``error`` holds the exception) instead of stopping the other items.
``items_per_worker`` replaces a worker process after that many items, for work
that leaks (a Drake trial leaves its diagram behind, see ``trials``); with it,
even one worker runs in a child process.

On Ray, an item whose worker process or node dies is run again elsewhere (``RAY_RETRIES``
times, by Ray itself); one that dies more often than that comes back as an error row, as from
a broken pool. Each item is yielded once.

Stopping a pooled run stops its workers: Ctrl+C or SIGTERM in the parent ends
the items in progress (the store keeps every finished row; the next run redoes
the rest), and a worker whose parent has died (even by SIGKILL) exits within a
second instead of finishing its item for nobody.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, Callable, Iterator

Params = dict[str, Any]
WorkFn = Callable[[Params], dict[str, Any]]
LOCAL_RAY = "local"   # --ray without an address: start a Ray head in this process
RAY_RETRIES = 3       # Ray re-runs an item whose worker or node died this many times, then it is an error row


@dataclass(frozen=True)
class FanOut:
    """Where the items run: ``workers`` processes here (1: in this process), or on Ray
    (``ray_address``: ``"local"`` starts a head here, else the address of a running cluster)."""

    workers: int = 1
    ray_address: str | None = None
    threads_per_worker: int = 1
    items_per_worker: int | None = None   # a fresh pool of workers after this many items each

    def describe(self) -> str:
        if self.ray_address is not None:
            return f"ray ({self.ray_address})"
        if self.workers <= 1 and self.items_per_worker is None:
            return "this process"
        return f"{max(self.workers, 1)} local processes" if self.workers > 1 else "1 local process"


_THREADS_SET: int | None = None


def limit_threads(threads: int) -> None:
    """Cap torch's and numba's thread pools in this process (once)."""
    global _THREADS_SET
    if _THREADS_SET == threads:
        return
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    import torch

    torch.set_num_threads(threads)
    try:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    except ImportError:
        pass
    _THREADS_SET = threads


def call_item(fn: WorkFn, key: str, params: Params, threads: int | None) -> dict[str, Any]:
    """One item, with its key; an exception becomes an error row."""
    if threads is not None:
        limit_threads(threads)
    try:
        row = fn(params)
    except (Exception, SystemExit) as exc:   # reported per item; the run goes on (pydrake raises
        # SystemExit for a C++ failure inside a Python system)
        return {"key": key, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=-4), "params": params}
    return {"key": key, **row}


PARENT_POLL_S = 1.0


def _exit_when_orphaned(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)   # the parent is gone: no one will read this worker's result


def _init_worker(threads: int, parent: int) -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = str(threads)
    threading.Thread(target=_exit_when_orphaned, args=(parent,), name="orphan-watch", daemon=True).start()


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM raises KeyboardInterrupt here while the pool runs, so the pool's workers are stopped
    on the way out (the default action would end this process alone and orphan them)."""
    previous = signal.getsignal(signal.SIGTERM)
    # Off the main thread no handler can be set; a handler from C (None) cannot be restored; an
    # ignored SIGTERM was ignored on purpose.
    if threading.current_thread() is not threading.main_thread() or previous in (None, signal.SIG_IGN):
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End the pool's processes now. Python 3.11's executor has no public way to (shutdown waits for
    the running items, which for a Drake trial is minutes), hence its process table."""
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.join(5.0)
        if process.is_alive():   # it handled SIGTERM itself (e.g. a pool of its own) and kept going
            process.kill()
            process.join(1.0)


def fan_out(fn: WorkFn, items: list[tuple[str, Params]], how: FanOut) -> Iterator[dict[str, Any]]:
    """Rows of ``items`` ((key, params) pairs) in the order they finish."""
    if not items:
        return
    if how.ray_address is not None:
        yield from _on_ray(fn, items, how)
    elif how.workers <= 1 and how.items_per_worker is None:
        for key, params in items:
            yield call_item(fn, key, params, None)
    else:
        workers = max(how.workers, 1)
        # A fresh pool for each batch of items_per_worker items a worker (ProcessPoolExecutor's own
        # max_tasks_per_child can hang on Python 3.11).
        batch = len(items) if how.items_per_worker is None else how.items_per_worker * workers
        for start in range(0, len(items), batch):
            yield from _in_pool(fn, items[start:start + batch], workers,
                                how.threads_per_worker if how.workers > 1 else None)


def _in_pool(fn: WorkFn, items: list[tuple[str, Params]], workers: int, threads: int | None) -> Iterator[dict[str, Any]]:
    # spawn, not fork: torch's and numba's thread pools do not survive a fork safely.
    # A worker that dies (a C++ abort in Drake, the out-of-memory killer) breaks the pool: its items
    # and every one not yet finished come back as error rows (retried by the next run), and the
    # next batch gets a fresh pool.
    with _sigterm_interrupts(), ProcessPoolExecutor(
            workers, mp_context=get_context("spawn"), initializer=_init_worker,
            initargs=(threads or os.cpu_count() or 1, os.getpid())) as pool:
        item_of, pending = {}, set()
        try:
            # submit starts the workers, so an interrupt during it must stop them too.
            for key, params in items:
                item_of[pool.submit(call_item, fn, key, params, threads)] = (key, params)
            pending = set(item_of)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    try:
                        yield future.result()
                    except BrokenProcessPool as exc:
                        key, params = item_of[future]
                        yield {"key": key, "error": f"worker process died: {exc}", "params": params}
        except BaseException:   # Ctrl+C, SIGTERM, or the reader stopped early (GeneratorExit)
            for future in item_of:   # (a finished one ignores it)
                future.cancel()
            _stop_workers(pool)
            raise


def _on_ray(fn: WorkFn, items: list[tuple[str, Params]], how: FanOut) -> Iterator[dict[str, Any]]:
    import ray
    from ray.exceptions import RayError

    started_here = False
    if not ray.is_initialized():
        if how.ray_address == LOCAL_RAY:
            ray.init(num_cpus=max(1, how.workers), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=how.ray_address, log_to_driver=False)
        started_here = True
    try:
        # Ray runs an item again, anywhere, when its worker process or node dies (max_retries); an
        # exception in the item is already its error row (call_item), so none is retried.
        options = {"num_cpus": how.threads_per_worker, "max_retries": RAY_RETRIES, "retry_exceptions": False}
        if how.items_per_worker is not None:
            options["max_calls"] = how.items_per_worker
        remote = ray.remote(**options)(call_item)
        item_of = {remote.remote(fn, key, params, how.threads_per_worker): (key, params) for key, params in items}
        pending = list(item_of)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    yield ray.get(ref)
                except RayError as exc:   # it died more often than retried (or call_item could not start)
                    key, params = item_of[ref]
                    reason = (str(exc).strip().splitlines() or [""])[0]
                    yield {"key": key, "error": f"ray task failed: {type(exc).__name__}: {reason}", "params": params}
    finally:
        if started_here:
            ray.shutdown()
