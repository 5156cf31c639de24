"""Where the runs of a grid execute: a local pool of processes (default) or Ray tasks.

Both run one task per fresh process (the local pool starts a process per task; Ray tasks use
``max_calls=1``), with one torch/BLAS thread each, so a task's result depends only on its arguments:
the same seeds give the same results on either executor. A task is named by ``"module:function"``
and its arguments must be picklable; it runs in the worker as ``function(*args)``.

    with make_executor("local", workers=2) as ex:
        ex.submit("a", "dr_bench.experiments.tasks:execute_run", payload)
        for key, outcome in ex.results():     # as each task finishes; submitting more meanwhile is fine
            print(key, outcome.ok, outcome.value if outcome.ok else outcome.error)

A task that raises, or whose process dies (killed, segfault, out of memory), gives an
:class:`TaskOutcome` with ``ok=False`` and a one-line ``error``; the other tasks go on.
"""

from __future__ import annotations

import importlib
import importlib.util
import multiprocessing
import os
import select
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any

from tqdm import tqdm

from backends.parallel import die_with_parent
from dr_bench.errors import SettingError
from dr_bench.experiments.ray_cluster import join_cluster
from dr_bench.names import EXECUTORS

#: a stopped worker's time to unwind (release its run's lock, remove its temporary files) before it is killed;
#: 5 s was too short on a loaded 2-core host
_STOP_SECONDS = 12.0
_RAY_WAIT_SECONDS = 0.5  # a stopped worker's time to unwind before it is killed
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass(frozen=True)
class TaskOutcome:
    ok: bool
    value: Any = None
    error: str = ""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _single_thread() -> None:
    for name in _THREAD_VARIABLES:
        os.environ[name] = "1"  # torch imported later reads these
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def resolve(target: str) -> Any:
    """The function named ``"module:function"``."""
    module, _, name = target.partition(":")
    if not module or not name:
        raise ValueError(f"a task target is 'module:function', got {target!r}")
    return getattr(importlib.import_module(module), name)


def run_task(target: str, args: tuple[Any, ...]) -> Any:
    """Run one task in this process with one thread (what every worker does)."""
    _single_thread()
    return resolve(target)(*args)


def _stop(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)  # unwinds the task: its locks are released, its checkpoint stays


def _watch_driver(driver: int) -> None:
    """SIGTERM this worker when the driver process ends, however it ends. Its parent is the fork server,
    which outlives the driver while any worker holds the fork server's liveness pipe (every worker does),
    so the parent-death signal alone would never come."""
    try:
        handle: int | None = os.pidfd_open(driver)
    except ProcessLookupError:
        os.kill(os.getpid(), signal.SIGTERM)
        return
    except (AttributeError, OSError):  # no pidfd (not Linux >= 5.3): poll
        handle = None

    def watch() -> None:
        if handle is not None:
            select.select([handle], [], [])
        else:
            while _alive(driver):
                time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="driver-watch", daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def _child(conn: Any, driver: int, target: str, args: tuple[Any, ...]) -> None:
    signal.signal(signal.SIGTERM, _stop)
    parent = os.getppid()
    die_with_parent()  # the fork server: a worker never outlives it
    if os.getppid() != parent:  # it died before the request took effect
        os._exit(143)
    _watch_driver(driver)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the driver, which stops every worker
    # tqdm's default lock is a multiprocessing RLock, which in a fork-server child is a named semaphore that the
    # resource tracker reports as leaked whenever the worker is stopped; a worker shows no bars, a thread lock does
    tqdm.set_lock(threading.RLock())
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # engines print banners from C ("pybullet build time"); results come through the pipe
    os.close(devnull)
    try:
        message: tuple[str, Any] = ("ok", run_task(target, args))
    except SystemExit:
        raise  # stopped by the driver: nothing to report
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        message = ("error", _one_line(exc), traceback.format_exc())
    try:
        conn.send(message)
    except OSError:  # the driver is gone or stopped listening
        pass
    finally:
        conn.close()


class Executor:
    """Submit tasks, then iterate over their outcomes as they finish."""

    kind = ""
    workers = 1

    def submit(self, key: Any, target: str, *args: Any) -> None:
        raise NotImplementedError

    def results(self) -> Iterator[tuple[Any, TaskOutcome]]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def describe(self) -> str:
        return f"{self.kind} ({self.workers} workers)"


class InlineExecutor(Executor):
    """Runs each task in this process when its outcome is asked for (debugging and tests; no isolation)."""

    kind = "inline"

    def __init__(self) -> None:
        self._pending: deque[tuple[Any, str, tuple[Any, ...]]] = deque()

    def submit(self, key: Any, target: str, *args: Any) -> None:
        self._pending.append((key, target, args))

    def results(self) -> Iterator[tuple[Any, TaskOutcome]]:
        while self._pending:
            key, target, args = self._pending.popleft()
            try:
                outcome = TaskOutcome(True, resolve(target)(*args))
            except Exception as exc:  # noqa: BLE001 - reported like the other executors do
                outcome = TaskOutcome(False, error=_one_line(exc))
            yield key, outcome

    def describe(self) -> str:
        return "inline (this process)"


#: imported once by the fork server, so that a task's process starts with them loaded (saves seconds per run)
PRELOAD = ("dr_bench.training", "dr_bench.experiments.tasks", "dr_bench.rollout.evaluation")


def _context() -> multiprocessing.context.BaseContext:
    """Processes forked from a clean, single-threaded fork server that has imported :data:`PRELOAD`."""
    if "forkserver" not in multiprocessing.get_all_start_methods():  # pragma: no cover - not on Linux
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOAD))
    return context


class LocalExecutor(Executor):
    """At most ``workers`` tasks at a time, each in its own fresh process.

    The processes are forked from a fork server (a clean process that only imported the kit), never
    from this process, so no thread or state of the caller leaks into a task.
    """

    kind = "local"

    def __init__(self, workers: int = 2) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise SettingError("workers", f"workers must be a positive integer, got {workers!r}")
        self.workers = workers
        self._context = _context()
        self._pending: deque[tuple[Any, str, tuple[Any, ...]]] = deque()
        self._running: dict[Any, tuple[Any, Any]] = {}  # key -> (process, receiving end of its pipe)
        self.tracebacks: dict[Any, str] = {}

    def submit(self, key: Any, target: str, *args: Any) -> None:
        self._pending.append((key, target, args))

    def _start(self) -> None:
        while self._pending and len(self._running) < self.workers:
            key, target, args = self._pending.popleft()
            receiver, sender = self._context.Pipe(duplex=False)
            process = self._context.Process(target=_child, args=(sender, os.getpid(), target, args))
            process.start()
            sender.close()
            self._running[key] = (process, receiver)

    def results(self) -> Iterator[tuple[Any, TaskOutcome]]:
        while self._pending or self._running:
            self._start()
            by_handle = {}
            for key, (process, receiver) in self._running.items():
                by_handle[receiver] = key
                by_handle[process.sentinel] = key
            ready = wait(list(by_handle))
            finished = []
            for handle in ready:
                key = by_handle[handle]
                if key in finished:
                    continue
                process, receiver = self._running[key]
                message = None
                try:
                    if receiver.poll():
                        message = receiver.recv()
                except (EOFError, OSError):
                    message = None
                if message is None and process.is_alive():
                    continue  # the pipe closed early but the process still runs: wait for its exit
                process.join()
                receiver.close()
                finished.append(key)
                del self._running[key]
                if message is None:
                    code = process.exitcode
                    yield key, TaskOutcome(False, error=f"worker process died (exit code {code})")
                elif message[0] == "ok":
                    yield key, TaskOutcome(True, message[1])
                else:
                    self.tracebacks[key] = message[2]
                    yield key, TaskOutcome(False, error=message[1])

    def close(self) -> None:
        self._pending.clear()
        for process, _ in self._running.values():
            if process.is_alive():
                process.terminate()  # only processes this executor started; all at once, then wait
        for process, receiver in self._running.values():
            process.join(timeout=_STOP_SECONDS)
            if process.is_alive():  # stuck in native code: it has had its chance
                process.kill()
                process.join()
            receiver.close()
        self._running.clear()


def ray_available() -> bool:
    return importlib.util.find_spec("ray") is not None


class RayExecutor(Executor):
    """Each task a Ray task (one CPU, a fresh worker process per task, no retries).

    Without ``address`` a local Ray with ``workers`` CPUs is started for the executor and shut down
    by :meth:`close`; with one (``ray://host:10001``, ``host:6379`` or ``auto``) the tasks go to that
    cluster, whose nodes must have dr-bench installed and share the output folder's file system. A cluster
    without token authentication is refused unless ``insecure`` (:mod:`dr_bench.experiments.ray_cluster`).
    """

    kind = "ray"

    def __init__(self, workers: int = 2, address: str | None = None, insecure: bool = False) -> None:
        if not ray_available():
            raise ValueError("executor 'ray' needs Ray: pip install 'dr-bench[ray]'")
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise SettingError("workers", f"workers must be a positive integer, got {workers!r}")
        import ray

        self.workers, self.address = workers, address
        self._started = False
        if not ray.is_initialized():
            handler = signal.getsignal(signal.SIGTERM)
            if address is None:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
            else:
                join_cluster(ray, address, insecure)
            self._started = True
            if handler is not None and threading.current_thread() is threading.main_thread():
                # ray.init installs its own SIGTERM handler, which ends the driver before close() cancels its tasks
                signal.signal(signal.SIGTERM, handler)
        self._remote = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(run_task)
        self._refs: dict[Any, Any] = {}  # object ref -> key

    def submit(self, key: Any, target: str, *args: Any) -> None:
        self._refs[self._remote.remote(target, args)] = key

    def results(self) -> Iterator[tuple[Any, TaskOutcome]]:
        import ray

        while self._refs:
            # with a timeout: a blocked ray.wait would hold SIGTERM and Ctrl-C off until a task ends
            done, _ = ray.wait(list(self._refs), num_returns=1, timeout=_RAY_WAIT_SECONDS)
            for ref in done:
                key = self._refs.pop(ref)
                try:
                    outcome = TaskOutcome(True, ray.get(ref))
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                    outcome = TaskOutcome(False, error=_one_line(cause) if cause is not exc else str(exc).splitlines()[-1])
                except Exception as exc:  # noqa: BLE001 - worker died, node lost, ...
                    outcome = TaskOutcome(False, error=_one_line(exc))
                yield key, outcome

    def close(self) -> None:
        import ray

        for ref in list(self._refs):
            ray.cancel(ref, force=True)
        self._refs.clear()
        if self._started:
            ray.shutdown()
            self._started = False

    def describe(self) -> str:
        return f"ray ({self.address or f'local, {self.workers} CPUs'})"


def make_executor(kind: str = "local", workers: int = 2, ray_address: str | None = None,
                  ray_insecure: bool = False) -> Executor:
    """``"local"`` (a process pool on this machine) or ``"ray"`` (Ray tasks; ``ray_address`` for a cluster, one
    without authentication only with ``ray_insecure``);
    ``"inline"`` runs the tasks in this process, one after another (for debugging and tests)."""
    if kind == "inline":
        return InlineExecutor()
    if kind not in EXECUTORS:
        raise ValueError(f"unknown executor {kind!r}; valid: {', '.join(EXECUTORS)}")
    if ray_address is not None and kind != "ray":
        raise ValueError("ray_address needs executor 'ray'")
    if kind == "local":
        return LocalExecutor(workers)
    return RayExecutor(workers, ray_address, ray_insecure)


__all__ = ["EXECUTORS", "Executor", "InlineExecutor", "LocalExecutor", "RayExecutor", "TaskOutcome", "make_executor",
           "ray_available", "resolve", "run_task"]
