"""Writing results safely: never a half-written file (temp file, then rename), output paths checked
before the work that fills them, and a lock on a folder while one process writes it.

Files get the mode the umask gives (0644 under umask 022), as ``open`` would give them: ``mkstemp``
alone makes them 0600. Reading is safe too: a file that only unpickling reads is refused
(:class:`UntrustedModelError`) unless the caller trusts it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

LOCK_FILE = ".dr-bench.lock"


class UntrustedModelError(ValueError):
    """A model that can be read only by unpickling, which runs code from the file; ``trust_model=True``
    reads it (only for files from a trusted source)."""


def _umask() -> int:
    """The process's umask, read without changing it where Linux allows (os.umask sets it to read it)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def folder_built_beside(target: str | Path, replace: bool = False) -> Iterator[Path]:
    """A hidden folder beside ``target`` to build it in (the umask's mode, not mkdtemp's 0700), renamed onto
    ``target`` when the block ends without error; on an error it is removed, with the parent folders it
    made. An empty folder at ``target`` is replaced; a full one only with ``replace``."""
    target = Path(target)
    made = [p for p in (target.parent, *target.parent.parents) if not p.exists()]
    target.parent.mkdir(parents=True, exist_ok=True)
    building = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        os.chmod(building, 0o777 & ~_umask())
        yield building
        if target.is_dir() and (replace or not any(target.iterdir())):
            shutil.rmtree(target)
        os.replace(building, target)
    except BaseException:
        shutil.rmtree(building, ignore_errors=True)
        for folder in made:  # innermost first
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        raise


def temp_file_beside(path: str | Path) -> Path:
    """An empty temporary file in ``path``'s folder (made if missing), with the mode the umask gives."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
    finally:
        os.close(fd)
    return Path(tmp)


def atomic_write(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it onto ``path``."""
    path = Path(path)
    tmp_path = temp_file_beside(path)
    try:
        write(tmp_path)
        os.replace(tmp_path, path)
    finally:
        tmp_path.unlink(missing_ok=True)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


# ----------------------------------------------------------------------------- output paths
def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (``.`` for a relative path with none)."""
    for candidate in (path, *path.parents):
        if candidate.exists() or candidate.is_symlink():
            return candidate
    return Path(".")


def _check_writable_folder(folder: Path, label: str) -> None:
    """``folder`` (which may not exist yet) can be made and written: its nearest existing ancestor is a
    folder this process may write."""
    existing = _nearest_existing(folder)
    if not existing.is_dir():
        raise ValueError(f"{label}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{label}: folder {existing} is read-only")


def _not_empty(path: str | Path, what: str, kind: str) -> Path:
    """``path`` as a Path; ValueError for an empty name, which Path would read as the working directory."""
    if str(path) == "":
        raise ValueError(f"{what} is an empty name; name a {kind} (. for the working directory)")
    return Path(path)


def check_output_file(path: str | Path, what: str = "output file") -> Path:
    """``path`` can be written as a file: not a folder, in a folder that is (or can be made) writable.
    Raises ValueError naming the path and the reason; writes nothing."""
    path = _not_empty(path, what, "file")
    if path.is_dir():
        raise ValueError(f"{what} {path} is a folder, not a file")
    _check_writable_folder(path.parent, f"{what} {path}")
    return path


def check_output_folder(folder: str | Path, what: str = "output folder") -> Path:
    """``folder`` can hold outputs: a writable folder, or one that can be made. Raises ValueError naming
    the path and the reason; writes nothing."""
    folder = _not_empty(folder, what, "folder")
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{what} {folder} is a file, not a folder")
    _check_writable_folder(folder, f"{what} {folder}")
    return folder


# ----------------------------------------------------------------------------- folder lock
class FolderLock:
    """An exclusive lock on a folder while this process writes it: ``LOCK_FILE`` in the folder, holding
    the holder's PID, locked with ``flock`` (the kernel drops it when the holder dies, however it dies).

    A second holder is refused with a ValueError naming the holder's PID. A lock file left by a process
    that died is taken over, and ``notify`` is told so. Use as a context manager; the file is removed on
    release.
    """

    def __init__(self, folder: str | Path, notify: Callable[[str], None] | None = None) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self.notify = notify or _note
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_pid(fd)
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise
                who = f"process {holder}" if holder else "another process"
                raise ValueError(f"{self.folder} is in use by {who} (lock {self.path}); wait for it to finish "
                                 "or choose another folder") from None
            if _same_file(fd, self.path):  # not a file its last holder removed while we waited
                break
            os.close(fd)
        previous = _read_pid(fd)
        if previous and previous != os.getpid():
            self.notify(f"took over the lock of {self.folder} left by process {previous}, which is no longer running")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)  # unlinked while still locked: a waiter sees a stale inode, retries
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


@contextlib.contextmanager
def locked_folder(folder: str | Path, notify: Callable[[str], None] | None = None) -> Iterator[Path]:
    """Hold :class:`FolderLock` on ``folder`` (made if missing) for the ``with`` block; the folders it
    made are removed again when the block leaves them empty (a command refused early leaves nothing)."""
    folder = Path(folder)
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    lock = FolderLock(folder, notify).acquire()
    try:
        yield folder
    finally:
        lock.release()
        for path in made:  # innermost first
            if path.is_dir() and not any(path.iterdir()):
                path.rmdir()


def _read_pid(fd: int) -> int | None:
    try:
        return int(os.pread(fd, 32, 0).decode().strip() or 0) or None
    except (OSError, ValueError):
        return None


def _same_file(fd: int, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(fd), os.stat(path))
    except FileNotFoundError:
        return False


def _note(message: str) -> None:
    print(f"dr-bench: note: {message}", file=sys.stderr, flush=True)
