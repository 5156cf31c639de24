"""A robot batch split over worker processes, for engines whose Python calls hold the GIL (PyBullet).

The calling process computes the first contiguous share of the rows itself and each of ``cores - 1``
worker processes one of the others, each share a :class:`backends.base.LoopBatch`, so every robot is
computed exactly as the reference loop computes it. The caller would otherwise sleep while the workers
step. States and controls travel through one shared-memory block; commands and errors through a pipe per
worker. A worker exits when its pipe closes, and on Linux also when the process that made it dies
(``PR_SET_PDEATHSIG``), so no worker outlives its batch.
"""

from __future__ import annotations

import contextlib
import ctypes
import mmap
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from backends.base import (
    HOPPER_ASSET,
    LoopBatch,
    PhysicalParameters,
    PhysicsBackend,
    RobotBatch,
    _state_rows,
    batch_controls,
    batch_rows,
)

_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_WORKER_JOIN_SECONDS = 5.0


def die_with_parent() -> None:
    """Ask Linux to SIGTERM this process when its parent dies (a no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _shared_file(size: int) -> int:
    """A file descriptor of ``size`` bytes that lives in memory and vanishes with its last holder."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("dr-bench-batch")
    else:
        handle = tempfile.TemporaryFile()
        fd = os.dup(handle.fileno())
        handle.close()
    os.ftruncate(fd, size)
    return fd


def _views(buffer: Any, n: int, nq: int, nu: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    qpos = np.ndarray((n, nq), dtype=np.float64, buffer=buffer, offset=0)
    qvel = np.ndarray((n, nq), dtype=np.float64, buffer=buffer, offset=8 * n * nq)
    ctrl = np.ndarray((n, nu), dtype=np.float64, buffer=buffer, offset=16 * n * nq)
    return qpos, qvel, ctrl


def _serve(conn: Connection, memory_fd: int) -> None:
    """One worker: robots ``start..stop-1`` of the batch, driven by commands on ``conn``."""
    backend_class, asset, options, n, nq, nu, start, stop = conn.recv()
    memory = mmap.mmap(memory_fd, 8 * n * (2 * nq + nu))
    qpos, qvel, ctrl = _views(memory, n, nq, nu)
    mine = slice(start, stop)
    try:
        batch = LoopBatch([backend_class(asset, **options) for _ in range(stop - start)])
    except Exception as exc:  # noqa: BLE001 - reported to the parent as one line
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ok", None))
    try:
        while True:
            try:
                command, *args = conn.recv()
            except (EOFError, OSError):
                break
            if command == "close":
                break
            try:
                if command == "step":
                    batch.step(ctrl[mine], args[0])
                    qpos[mine], qvel[mine] = batch.get_state()
                elif command == "set_state":
                    local = np.asarray(args[0], dtype=np.int64)
                    batch.set_state(local, qpos[start + local], qvel[start + local])
                    qpos[start + local], qvel[start + local] = batch.get_state(local)  # only these moved
                elif command == "set_parameters":
                    batch.set_parameters(args[0], args[1])
                else:
                    raise ValueError(f"unknown batch command {command!r}")
                conn.send(("ok", None))
            except Exception as exc:  # noqa: BLE001 - reported to the parent as one line
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        batch.close()


def _worker_main(argv: Sequence[str]) -> None:
    """Entry of ``python -m backends.parallel SOCKET_FD MEMORY_FD`` (started by :class:`ProcessBatch`)."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the parent, which closes the batch
    conn = Connection(int(argv[0]))
    try:
        _serve(conn, int(argv[1]))
    finally:
        conn.close()


class ProcessBatch(RobotBatch):
    """``n`` robots of ``backend_class`` on ``cores`` processes: this one and ``cores - 1`` workers, each
    looping over its share."""

    def __init__(self, backend_class: type[PhysicsBackend], n: int, cores: int,
                 asset: str | Path = HOPPER_ASSET, **options: Any) -> None:
        self._conns: list[Connection] = []
        self._processes: list[subprocess.Popen] = []
        self._memory: mmap.mmap | None = None
        self._n = int(n)
        cores = max(1, min(int(cores), self._n))
        bounds = np.linspace(0, self._n, cores + 1).round().astype(int)
        # bad settings fail here, in the caller's process
        self._local = LoopBatch([backend_class(asset, **options) for _ in range(int(bounds[1]))])
        self._dt, self._joints, self._actuated = self._local.dt, self._local.joint_names, self._local.actuated_joints
        self.nq, self.nu = len(self._joints), len(self._actuated)
        self.workers = cores - 1
        size = 8 * self._n * (2 * self.nq + self.nu)
        memory_fd = _shared_file(size)
        try:
            self._memory = mmap.mmap(memory_fd, size)
            self._qpos, self._qvel, self._ctrl = _views(self._memory, self._n, self.nq, self.nu)
            self._qpos[:], self._qvel[:] = self._local.sims[0].get_state()
            self._shares = [(int(a), int(b)) for a, b in zip(bounds[1:-1], bounds[2:])]
            for start, stop in self._shares:
                # A fresh interpreter per worker (not fork: the caller may run torch or MuJoCo threads;
                # not multiprocessing's spawn: it re-runs an unguarded __main__ script).
                ours, theirs = socket.socketpair()
                process = subprocess.Popen(
                    [sys.executable, "-m", "backends.parallel", str(theirs.fileno()), str(memory_fd)],
                    pass_fds=(theirs.fileno(), memory_fd), close_fds=True,
                )
                theirs.close()
                self._processes.append(process)
                self._conns.append(Connection(ours.detach()))
                self._conns[-1].send((backend_class, os.fspath(asset), dict(options), self._n, self.nq, self.nu,
                                      start, stop))
            self._gather(range(self.workers))
        except BaseException:
            self.close()
            raise
        finally:
            os.close(memory_fd)

    @property
    def n(self) -> int:
        return self._n

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._joints

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        return self._actuated

    def _gather(self, workers: Sequence[int]) -> None:
        errors = []
        for k in workers:
            try:
                status, message = self._conns[k].recv()
            except (EOFError, OSError):
                status, message = "error", f"worker process {self._processes[k].pid} died"
            if status != "ok":
                errors.append(message)
        if errors:
            raise RuntimeError(f"batch worker failed: {errors[0]}")

    @contextlib.contextmanager
    def _gathering(self, workers: Sequence[int]) -> Iterator[None]:
        """The caller's share of a command, between sending it to ``workers`` and collecting their replies
        (collected even when the caller's share fails, so the next command reads its own replies)."""
        try:
            yield
        finally:
            self._gather(workers)

    def _owners(self, rows: np.ndarray) -> dict[int, np.ndarray]:
        """Worker -> the local indices of the given rows it holds."""
        owners = {}
        for k, (start, stop) in enumerate(self._shares):
            mine = rows[(rows >= start) & (rows < stop)]
            if mine.size:
                owners[k] = mine - start
        return owners

    def _read_local(self, rows: np.ndarray | None = None) -> None:
        """Copy the caller's robots' states (or only these rows') into the shared block."""
        if rows is None:  # every step: a slice, with no row lookup
            mine = self._local.n
            self._qpos[:mine], self._qvel[:mine] = self._local.get_state()
        else:
            self._qpos[rows], self._qvel[rows] = self._local.get_state(rows)

    def set_parameters(self, params: PhysicalParameters, rows=None) -> None:
        rows = batch_rows(rows, self._n)
        owners = self._owners(rows)
        for k, local in owners.items():
            self._conns[k].send(("set_parameters", params, local.tolist()))
        with self._gathering(list(owners)):
            self._local.set_parameters(params, rows[rows < self._local.n])

    def set_state(self, rows, qpos: np.ndarray, qvel: np.ndarray) -> None:
        rows = batch_rows(rows, self._n)
        qpos, qvel = _state_rows(rows, qpos, qvel)
        self._qpos[rows], self._qvel[rows] = qpos, qvel
        owners = self._owners(rows)
        for k, local in owners.items():
            self._conns[k].send(("set_state", local.tolist()))
        mine = rows < self._local.n
        with self._gathering(list(owners)):
            if mine.any():
                self._local.set_state(rows[mine], qpos[mine], qvel[mine])
                self._read_local(rows[mine])

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._qpos.copy(), self._qvel.copy()

    def step(self, ctrl: np.ndarray, n_steps: int = 1) -> None:
        ctrl = batch_controls(ctrl, *self._ctrl.shape)
        self._ctrl[:] = ctrl
        for conn in self._conns:
            conn.send(("step", int(n_steps)))
        with self._gathering(range(self.workers)):
            self._local.step(ctrl[: self._local.n], n_steps)  # while the workers step theirs
            self._read_local()

    def close(self) -> None:
        for conn in self._conns:
            try:
                conn.send(("close",))
            except (BrokenPipeError, OSError):
                pass
        for conn, process in zip(self._conns, self._processes):
            try:
                process.wait(_WORKER_JOIN_SECONDS)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            conn.close()
        self._conns, self._processes = [], []
        if getattr(self, "_local", None) is not None:
            self._local.close()
            self._local = None
        if self._memory is not None:
            del self._qpos, self._qvel, self._ctrl
            self._memory.close()
            self._memory = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass


if __name__ == "__main__":
    _worker_main(sys.argv[1:])
