"""Run independent trials in worker processes: isolated, with a timeout, or on a Dask cluster.

``local`` runs every task in its own forked process, so an engine that segfaults, aborts or
hangs costs only its own task: the result is ``("failed", reason)`` or ``("timeout", reason)``
and every other task goes on. Workers die with their parent (Linux ``PR_SET_PDEATHSIG``, and a
SIGTERM handler in the parent that kills them first) and leave Ctrl-C to the parent. ``dask``
submits the same tasks to a Dask distributed scheduler through its ``concurrent.futures``
executor (``Client.get_executor()``).
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

Outcome = tuple[int, str, Any]  #: (task index, "ok" | "failed" | "timeout", result or reason)
PR_SET_PDEATHSIG = 1  #: prctl option: the signal a process gets when its parent dies (Linux)
_LIVE: set[mp.Process] = set()  #: this process's running workers (killed on SIGTERM)


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _find_prctl() -> Callable | None:
    """libc's prctl, looked up once here: a forked child must not need the dynamic loader."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _find_prctl()


def die_with_parent() -> None:
    """Have Linux SIGKILL this process when its parent dies (a no-op elsewhere)."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)


def _failure(err: BaseException) -> tuple[str, str]:
    tb = traceback.extract_tb(err.__traceback__)
    where = f" (at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return "failed", f"{type(err).__name__}: {err}{where}"


def _child(conn: Connection, fn: Callable, args: tuple, parent: int) -> None:
    die_with_parent()
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler, inherited by fork
    _LIVE.clear()
    try:
        result = ("ok", fn(*args))
    except BaseException as err:  # noqa: BLE001 - SystemExit, KeyboardInterrupt too: reported
        result = _failure(err)
    try:
        conn.send(result)
    except Exception as err:  # noqa: BLE001 - e.g. a result that does not pickle
        conn.send(("failed", f"result could not be sent: {_failure(err)[1]}"))
    finally:
        conn.close()


def _kill_live(signum: int, frame: Any) -> None:
    """SIGTERM in the parent: kill the workers, then die of SIGTERM as if unhandled."""
    for proc in list(_LIVE):
        with contextlib.suppress(Exception):
            proc.kill()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.kill(os.getpid(), signal.SIGTERM)


@contextlib.contextmanager
def _workers_die_on_sigterm() -> Iterator[None]:
    """Install :func:`_kill_live` for SIGTERM while workers run (main thread, default handler only)."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    signal.signal(signal.SIGTERM, _kill_live)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _stop(proc: mp.Process) -> None:
    proc.kill()
    proc.join()
    _LIVE.discard(proc)


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


def _worker_result(conn: Connection, proc: mp.Process) -> tuple[str, Any]:
    """What a finished worker sent, or how it died without sending."""
    try:
        return conn.recv()
    except (EOFError, OSError):
        proc.join()
        code = proc.exitcode
        if code is not None and code < 0:
            return "failed", f"worker died ({_signal_name(code)})"
        return "failed", f"worker exited with status {code} before reporting"


def run_local(
    fn: Callable, tasks: Sequence[tuple], workers: int | None = None, timeout: float | None = None,
    daemon: bool = True,
) -> Iterator[Outcome]:
    """Yield outcomes as tasks finish, at most ``workers`` processes at a time.

    Workers still running when the caller stops iterating (an exception, Ctrl-C) are killed.
    ``daemon=False`` lets a worker start workers of its own.
    """
    ctx = mp.get_context("fork")
    workers = max(1, workers or default_workers())
    pending = list(enumerate(tasks))
    active: dict[Connection, tuple[int, mp.Process, float]] = {}
    with _workers_die_on_sigterm():
        try:
            while pending or active:
                while pending and len(active) < workers:
                    index, args = pending.pop(0)
                    parent, child = ctx.Pipe(duplex=False)
                    proc = ctx.Process(target=_child, args=(child, fn, args, os.getpid()),
                                       daemon=daemon)
                    proc.start()
                    _LIVE.add(proc)
                    child.close()
                    active[parent] = (index, proc, time.monotonic())
                for conn in wait(list(active), timeout=0.2):
                    index, proc, _ = active.pop(conn)
                    status, value = _worker_result(conn, proc)
                    conn.close()
                    proc.join(timeout=5)
                    if proc.exitcode is None:
                        _stop(proc)
                    _LIVE.discard(proc)
                    yield index, status, value
                if timeout is not None:
                    now = time.monotonic()
                    for conn, (index, proc, started) in list(active.items()):
                        if now - started > timeout:
                            _stop(proc)
                            conn.close()
                            del active[conn]
                            yield index, "timeout", f"no result after {timeout:g} s: killed"
        finally:
            for conn, (_, proc, _) in active.items():
                _stop(proc)
                conn.close()


def run_isolated(fn: Callable, args: tuple, timeout: float | None = None) -> tuple[str, Any]:
    """``fn(*args)`` in one worker process: ("ok", result), ("failed", why) or ("timeout", why).

    The worker is not daemonic, so ``fn`` may run workers of its own (``bench --sweep``).
    """
    [(_, status, value)] = list(run_local(fn, [args], 1, timeout, daemon=False))
    return status, value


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
            from bipedbench.core.errors import SpecError

            raise SpecError("--scheduler", scheduler, "is required with --executor dask")
        return run_dask(fn, tasks, scheduler, timeout)
    return run_local(fn, tasks, workers, timeout)
