"""Run independent trials in worker processes: isolated, with a timeout, or on a Dask cluster.

``local`` runs every task in its own forked process, so an engine that segfaults, aborts or
hangs costs only its own task: the result is ``("failed", reason)`` or ``("timeout", reason)``
and every other task goes on. ``dask`` submits the same tasks to a Dask distributed scheduler
through its ``concurrent.futures`` executor (``Client.get_executor()``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

Outcome = tuple[int, str, Any]  #: (task index, "ok" | "failed" | "timeout", result or reason)


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _child(conn: Connection, fn: Callable, args: tuple) -> None:
    try:
        result = ("ok", fn(*args))
    except BaseException as err:  # noqa: BLE001 - reported to the parent
        tb = traceback.extract_tb(err.__traceback__)
        where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        result = ("failed", f"{type(err).__name__}: {err}{where}")
    try:
        conn.send(result)
    finally:
        conn.close()


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def run_local(
    fn: Callable, tasks: Sequence[tuple], workers: int | None = None, timeout: float | None = None,
) -> Iterator[Outcome]:
    """Yield outcomes as tasks finish, at most ``workers`` processes at a time."""
    ctx = mp.get_context("fork")
    workers = max(1, workers or default_workers())
    pending = list(enumerate(tasks))
    active: dict[Connection, tuple[int, mp.Process, float]] = {}
    while pending or active:
        while pending and len(active) < workers:
            index, args = pending.pop(0)
            parent, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child, args=(child, fn, args), daemon=True)
            proc.start()
            child.close()
            active[parent] = (index, proc, time.monotonic())
        ready = wait(list(active), timeout=0.2)
        for conn in ready:
            index, proc, _ = active.pop(conn)
            try:
                status, value = conn.recv()
            except (EOFError, OSError):
                proc.join()
                code = proc.exitcode
                why = f"worker died ({_signal_name(code)})" if code and code < 0 else \
                    f"worker exited with status {code} before reporting"
                status, value = "failed", why
            conn.close()
            proc.join(timeout=5)
            yield index, status, value
        if timeout is not None:
            now = time.monotonic()
            for conn, (index, proc, started) in list(active.items()):
                if now - started > timeout:
                    proc.kill()
                    proc.join()
                    conn.close()
                    del active[conn]
                    yield index, "timeout", f"no result after {timeout:g} s: killed"


def run_dask(fn: Callable, tasks: Sequence[tuple], scheduler: str,
             timeout: float | None = None) -> Iterator[Outcome]:
    """The same tasks on a Dask distributed cluster at ``scheduler`` (e.g. tcp://host:8786)."""
    from concurrent.futures import TimeoutError as FuturesTimeout
    from concurrent.futures import as_completed

    from distributed import Client

    with Client(scheduler) as client:
        executor = client.get_executor()
        futures = {executor.submit(fn, *args): i for i, args in enumerate(tasks)}
        try:
            for fut in as_completed(futures, timeout=timeout):
                i = futures[fut]
                try:
                    yield i, "ok", fut.result()
                except Exception as err:  # noqa: BLE001 - a failed task is an outcome
                    yield i, "failed", f"{type(err).__name__}: {err}"
        except FuturesTimeout:
            for fut, i in futures.items():
                if not fut.done():
                    fut.cancel()
                    yield i, "timeout", f"no result after {timeout:g} s"


def run_tasks(fn: Callable, tasks: Sequence[tuple], workers: int | None = None,
              timeout: float | None = None, executor: str = "local",
              scheduler: str | None = None) -> Iterator[Outcome]:
    """Dispatch to the local process runner or to Dask."""
    if executor == "dask":
        if not scheduler:
            from bipedbench.errors import SpecError

            raise SpecError("--scheduler", scheduler, "is required with --executor dask")
        return run_dask(fn, tasks, scheduler, timeout)
    return run_local(fn, tasks, workers, timeout)
