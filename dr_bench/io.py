"""Writing results safely: never a half-written file (temp file, then rename), output paths checked
before the work that fills them, and a lock on a folder while one process writes it.

A rename replaces only a regular file: a target that is a symbolic link, a FIFO, a device (``/dev/null``)
or a socket is refused in one line naming it, and the lock file is opened without following links.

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
import re
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

LOCK_FILE = ".dr-bench.lock"
#: all a lock file holds: its holder's PID (or nothing, between a take-over's truncate and write)
_LOCK_TEXT = re.compile(rb"\d{0,20}\n?")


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
    if os.path.lexists(target) and (target.is_symlink() or not target.is_dir()):
        raise ValueError(f"output folder {target} is {_kind(target)}; dr-bench replaces only folders it can "
                         "remove: remove it or choose another path")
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


#: what ``os.lstat`` says a path is, for targets a rename must not replace
_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))


def check_replaceable(path: str | Path, what: str = "output file") -> None:
    """``path`` is missing or a regular file, which a rename may replace; ValueError naming it otherwise (a
    folder, a symbolic link, a FIFO, a device such as /dev/null, a socket). Links are not followed."""
    try:
        mode = os.lstat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        return
    if stat.S_ISDIR(mode):
        raise ValueError(f"{what} {path} is a folder, not a file")
    if not stat.S_ISREG(mode):
        raise ValueError(f"{what} {path} is {_kind(path)}; dr-bench replaces only regular files, so choose "
                         "another path")


def _kind(path: str | Path) -> str:
    """What ``path`` is, in words ("a file", "a folder", "a FIFO", "a symbolic link (to ...)", ...)."""
    mode = os.lstat(path).st_mode
    if stat.S_ISLNK(mode):
        return f"a symbolic link (to {os.readlink(path)})"
    if stat.S_ISREG(mode):
        return "a file"
    if stat.S_ISDIR(mode):
        return "a folder"
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _naming(exc: OSError, path: Path) -> OSError:
    """``exc`` naming ``path`` (a write that finds the disk full names no file; mkstemp names its temp)."""
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


def temp_file_beside(path: str | Path) -> Path:
    """An empty temporary file in ``path``'s folder (made if missing), with the mode the umask gives.
    ``path`` itself must be one a rename may replace (:func:`check_replaceable`)."""
    path = Path(path)
    check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _naming(exc, path) from None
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
        check_replaceable(path)  # again: it may have changed while ``write`` ran
        os.replace(tmp_path, path)
    except OSError as exc:  # named by the target, not the hidden temp (or nothing: a full disk)
        if exc.filename not in (None, str(tmp_path)):
            raise
        raise _naming(exc, path) from None
    finally:
        tmp_path.unlink(missing_ok=True)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n")


@contextlib.contextmanager
def written_together(folder: str | Path, label: str = "outputs") -> Iterator[Callable[[str], Path]]:
    """Files of ``folder`` written all or none. The block gets ``stage(name)``: the path to write ``folder /
    name`` at, in a hidden folder ``.LABEL.XXXXXXXX.tmp`` in ``folder``; when the block ends without error each
    staged file is renamed onto its place. Renames take no space, so a full disk fails while staging, before
    any file of ``folder`` is touched; on any error the staging folder goes (and an error that names a staged
    file names its place instead). A name is checked as :func:`check_replaceable` when staged."""
    folder = Path(folder)
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    names: list[str] = []

    def stage(name: str) -> Path:
        check_replaceable(folder / name)
        names.append(name)
        return staging / name

    try:
        folder.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{label}.", suffix=".tmp", dir=folder)).absolute()
    except OSError as exc:
        raise _naming(exc, folder) from None
    try:
        os.chmod(staging, 0o777 & ~_umask())
        yield stage
        for name in names:
            check_replaceable(folder / name)  # again: a target may have changed while the block ran
        for name in names:
            os.replace(staging / name, folder / name)
    except OSError as exc:
        inside = exc.filename is not None and str(exc.filename).startswith(str(staging))
        if not inside and exc.filename is not None:
            raise
        where = folder / Path(str(exc.filename)).relative_to(staging) if inside else folder
        raise _naming(exc, where) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        for path in made:  # innermost first: folders made for outputs that never came
            if path.is_dir() and not any(path.iterdir()):
                path.rmdir()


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
        raise ValueError(f"{label}: {existing} is {_kind(existing)}, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{label}: folder {existing} is read-only")


def _not_empty(path: str | Path, what: str, kind: str) -> Path:
    """``path`` as a Path; ValueError for an empty name, which Path would read as the working directory."""
    if str(path) == "":
        raise ValueError(f"{what} is an empty name; name a {kind} (. for the working directory)")
    return Path(path)


def check_output_file(path: str | Path, what: str = "output file") -> Path:
    """``path`` can be written as a file: missing or a regular file (:func:`check_replaceable`), in a
    folder that is (or can be made) writable. Raises ValueError naming the path and the reason; writes nothing."""
    path = _not_empty(path, what, "file")
    check_replaceable(path, what)
    _check_writable_folder(path.parent, f"{what} {path}")
    return path


def check_output_folder(folder: str | Path, what: str = "output folder") -> Path:
    """``folder`` can hold outputs: a writable folder, or one that can be made. Raises ValueError naming
    the path and the reason; writes nothing."""
    folder = _not_empty(folder, what, "folder")
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{what} {folder} is {_kind(folder)}, not a folder")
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
        self.notify = notify or note
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = self._open()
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
        try:
            previous = _read_pid(fd)
            if previous and previous != os.getpid():
                self.notify(f"took over the lock of {self.folder} left by process {previous}, which is no longer "
                            "running")
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except BaseException as exc:  # a full disk, say: leave no lock behind
            self._fd = fd
            self.release()
            if isinstance(exc, OSError):
                raise _naming(exc, self.path) from None
            raise
        self._fd = fd
        return self

    def _open(self) -> int:
        """The lock file, made if missing, opened without following a link (or blocking on a FIFO), and
        refused unless it is a lock file: a plain file with one link that holds at most a PID."""
        flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
        try:
            fd = os.open(self.path, flags, 0o666 & ~_umask())
        except OSError as exc:
            if exc.errno not in (errno.ELOOP, errno.EISDIR, errno.ENXIO):  # a link, a folder, a socket
                raise
            raise self._refusal(_kind(self.path)) from None
        info = os.fstat(fd)
        regular = stat.S_ISREG(info.st_mode)
        # no link count of 2 or more; 0 is a lock its holder has just removed (acquire tries again)
        if regular and info.st_nlink <= 1 and _LOCK_TEXT.fullmatch(os.pread(fd, 64, 0)):
            return fd
        os.close(fd)
        if not regular:
            raise self._refusal(_kind(self.path))
        raise self._refusal("a file with other hard links" if info.st_nlink > 1
                            else "a file that holds more than a PID")

    def _refusal(self, what: str) -> ValueError:
        return ValueError(f"lock {self.path} is {what}, not a lock file; dr-bench does not write through it: "
                          "remove it and run again")

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            if _same_file(self._fd, self.path):  # unlinked while still locked: a waiter sees a stale inode, retries
                self.path.unlink()
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


@contextlib.contextmanager
def locked_folder(folder: str | Path, notify: Callable[[str], None] | None = None,
                  own_files: Iterable[str] = ()) -> Iterator[Path]:
    """Hold :class:`FolderLock` on ``folder`` (made if missing) for the ``with`` block; the folders it
    made are removed again when the block leaves them empty (a command refused early leaves nothing).

    ``own_files``: paths in ``folder`` that only the lock's holder writes; the temporaries of theirs that a
    killed write left (:func:`stale_temps`) are removed once the lock is held, and ``notify`` is told."""
    folder = Path(folder)
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    lock = FolderLock(folder, notify)
    try:
        lock.acquire()
        stale = stale_temps(folder, own_files)
        for path in stale:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        if stale:
            names = ", ".join(str(p.relative_to(folder)) for p in stale)
            lock.notify(f"removed {names} from {folder}: temporary files of a write that was interrupted")
        yield folder
    finally:
        lock.release()
        for path in made:  # innermost first
            if path.is_dir() and not any(path.iterdir()):
                path.rmdir()


def stale_temps(folder: str | Path, names: Iterable[str]) -> list[Path]:
    """The temporaries beside ``folder / name`` for each of ``names`` (relative paths): what
    :func:`temp_file_beside` and :func:`folder_built_beside` make, ``.NAME.XXXXXXXX.tmp``."""
    found: list[Path] = []
    for name in names:
        target = Path(folder) / name
        pattern = re.compile(rf"\.{re.escape(target.name)}\.[a-z0-9_]{{8}}\.tmp")
        if target.parent.is_dir():
            found += sorted(p for p in target.parent.iterdir() if pattern.fullmatch(p.name))
    return found


def _read_pid(fd: int) -> int | None:
    try:
        return int(os.pread(fd, 32, 0).decode().strip() or 0) or None
    except (OSError, ValueError):
        return None


def _same_file(fd: int, path: Path) -> bool:
    try:
        return os.path.samestat(os.fstat(fd), os.lstat(path))
    except FileNotFoundError:
        return False


def note(message: str) -> None:
    """A note for the user on stderr, one line: something the kit did on its own (a lock taken over, a file rebuilt)."""
    print(f"dr-bench: note: {message}", file=sys.stderr, flush=True)
