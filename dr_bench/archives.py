"""Zip archives and ``.npz`` files read with what they declare checked before a byte is inflated.

A zip member declares its inflated size (``ZipInfo.file_size``, past which ``zipfile`` never inflates),
and a ``.npy`` array its shape and dtype (its header). Before anything is inflated:

- an archive may inflate to its kind's limit in all (``LIMITS``: 2 GiB of transitions, 1 GiB of model),
  and, past ``FLOOR``, to at most ``RATIO`` times its own size: the kit's files inflate 1.05-1.3 times,
  a decompression bomb about 1000 times;
- a JSON member to ``JSON_LIMIT`` (parsing takes many times its size);
- an array to the bytes its member holds (a header cannot claim more), and a space read from a model to
  ``MAX_SPACE_SIZE`` numbers;
- members compressed by a method ``zipfile`` cannot read, or encrypted, are refused.

``DR_BENCH_READ_LIMIT_GIB`` (a number of GiB) replaces the first two limits with one, for a file you
trust. Problems raise :class:`ArchiveError`: one line that goes after the file's name, which the caller
gives ("... would inflate to 1.5 GB, more than ...").
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
import zlib
from collections.abc import Mapping
from typing import IO, Any

import numpy as np

LIMITS = {"transitions": 2 << 30, "model": 1 << 30}
RATIO, FLOOR = 32, 32 << 20
JSON_LIMIT = 8 << 20
MAX_SPACE_SIZE = 1 << 20  #: numbers a space read from a model may hold (an image of 512 x 512 x 4)
LIMIT_VARIABLE = "DR_BENCH_READ_LIMIT_GIB"
METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate", zipfile.ZIP_BZIP2: "bzip2",
           zipfile.ZIP_LZMA: "lzma"}
#: what inflating a member that passed the checks can still raise: a corrupt stream, a wrong CRC, ...
CORRUPT = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError, RuntimeError)
_HEADERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


class ArchiveError(ValueError):
    """An archive refused: its message follows the file's name ("is corrupt (...)")."""


def one_line(exc: BaseException) -> str:
    """An exception as one line: its type and its message with the whitespace collapsed."""
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def _size(n: float) -> str:
    """A byte count in words: "512 bytes", "1.5 MB", "88.0 TB"."""
    for unit in ("bytes", "kB", "MB", "GB"):
        if n < 1000:
            return f"{n:.0f} bytes" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} TB"


def read_limit(kind: str, size: int) -> int:
    """The most an archive of ``kind`` ("transitions", "model") and ``size`` bytes may inflate to."""
    given = os.environ.get(LIMIT_VARIABLE, "").strip()
    if not given:
        return min(LIMITS[kind], max(FLOOR, RATIO * size))
    try:
        gib = float(given)
    except ValueError:
        gib = math.nan
    if not (math.isfinite(gib) and gib > 0):
        raise ArchiveError(f"cannot be read: {LIMIT_VARIABLE} must be a positive number of GiB, got {given!r}")
    return int(gib * (1 << 30))


def check_zip(archive: zipfile.ZipFile, kind: str, size: int) -> None:
    """Every member readable (no encryption, a method ``zipfile`` inflates) and all of them together within
    :func:`read_limit`: checked from the declared sizes, nothing inflated."""
    total = 0
    for info in archive.infolist():
        if info.flag_bits & 0x1:
            raise ArchiveError(f"is encrypted (member {info.filename!r}), which is not read")
        if info.compress_type not in METHODS:
            raise ArchiveError(f"uses compression method {info.compress_type} (member {info.filename!r}), which "
                               f"cannot be read (only {', '.join(METHODS.values())})")
        total += info.file_size
    limit = read_limit(kind, size)
    if total > limit:
        raise ArchiveError(f"would inflate to {_size(total)}, more than the {_size(limit)} a {kind} file of "
                           f"{_size(size)} may (a decompression bomb?); for a file you trust, set {LIMIT_VARIABLE} "
                           "to a number of GiB")


def checked_zip(source: str | os.PathLike[str] | bytes, kind: str) -> zipfile.ZipFile:
    """``zipfile.ZipFile`` of ``source`` (a path, or an archive's bytes) once :func:`check_zip` passed. A
    file that is no zip raises what ``ZipFile`` raises (``BadZipFile``, ``OSError``)."""
    size = len(source) if isinstance(source, bytes) else os.path.getsize(source)
    archive = zipfile.ZipFile(io.BytesIO(source) if isinstance(source, bytes) else source)
    try:
        check_zip(archive, kind, size)
    except BaseException:
        archive.close()
        raise
    return archive


def read_member(archive: zipfile.ZipFile, name: str) -> bytes:
    """A member of a checked archive, inflated; 'is corrupt (...)' when it cannot be."""
    try:
        return archive.read(name)
    except CORRUPT as exc:
        raise ArchiveError(f"is corrupt (member {name!r}: {one_line(exc)})") from None


def read_json_member(archive: zipfile.ZipFile, name: str) -> Any:
    """A JSON member of a checked archive, no larger than ``JSON_LIMIT``; 'is corrupt (...)' when it
    cannot be read."""
    declared = archive.getinfo(name).file_size
    if declared > JSON_LIMIT:
        raise ArchiveError(f"is refused: its {name} would inflate to {_size(declared)}, more than the "
                           f"{_size(JSON_LIMIT)} a JSON member may")
    try:
        return json.loads(read_member(archive, name))
    except ArchiveError:
        raise
    except ValueError as exc:  # bad JSON, bad UTF-8
        raise ArchiveError(f"is corrupt ({one_line(exc)})") from None


def _check_npy(member: IO[bytes], info: zipfile.ZipInfo) -> None:
    """The .npy header at the start of ``member``: a version numpy writes, no Python objects, and no
    more data than the member holds."""
    version = np.lib.format.read_magic(member)
    if version not in _HEADERS:
        raise ArchiveError(f"is not readable: its member {info.filename!r} is a .npy file of version {version}")
    shape, _, dtype = _HEADERS[version](member)
    if dtype.hasobject:
        raise ArchiveError(f"holds Python objects in {info.filename!r} (a pickle), which are not read")
    declared, holds = math.prod(shape) * dtype.itemsize, info.file_size - member.tell()
    if declared > holds:
        raise ArchiveError(f"is corrupt: its array {info.filename!r} declares shape {shape} of {dtype} "
                           f"({_size(declared)}), more than the {_size(holds)} its member holds")


def read_npz(source: str | os.PathLike[str] | bytes, kind: str) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` file (a path or its bytes), keyed as ``np.load`` keys them, read only after
    :func:`check_zip` and each array's header (:func:`_check_npy`) passed; never unpickles."""
    try:
        archive = checked_zip(source, kind)
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ArchiveError(f"is not a readable zip archive ({one_line(exc)})") from None
    arrays: dict[str, np.ndarray] = {}
    with archive:
        for info in archive.infolist():
            key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            try:
                with archive.open(info) as member:
                    _check_npy(member, info)
                with archive.open(info) as member:
                    arrays[key] = np.lib.format.read_array(member, allow_pickle=False)
            except ArchiveError:
                raise
            except CORRUPT as exc:
                raise ArchiveError(f"is corrupt (member {info.filename!r}: {one_line(exc)})") from None
    return arrays


def zip_bytes(files: Mapping[str, bytes]) -> bytes:
    """Files as an in-memory zip archive."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, content in files.items():
            archive.writestr(name, content)
    return buffer.getvalue()


def bounded_shape(shape: Any) -> tuple[int, ...]:
    """A space's shape read from a model file, refused when it holds more than ``MAX_SPACE_SIZE`` numbers
    (its bounds would be built that large before anything could check them)."""
    shape = tuple(int(n) for n in shape)
    if any(n < 0 for n in shape) or math.prod(shape) > MAX_SPACE_SIZE:
        raise ValueError(f"declares a space of shape {shape}, more than the {MAX_SPACE_SIZE} numbers a space may "
                         "hold")
    return shape
