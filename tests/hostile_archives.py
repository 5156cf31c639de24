"""Hostile zip archives, written byte by byte: decompression bombs, .npy headers that lie, corrupt deflate
streams and compression methods nobody reads. ``zipfile`` cannot write most of them.

A bomb's member is one byte repeated, deflated in blocks that each end with a full flush, so that every block after the
first is the same bytes: 1.5 GB take 1.5 MB and well under a second to make.
"""

from __future__ import annotations

import io
import json
import struct
import zipfile
import zlib
from collections.abc import Iterable, Mapping

import numpy as np

STORED, DEFLATED = 0, 8
BLOCK = 1 << 24  #: bytes per repeated deflate block


class Entry:
    """One member of a hand-written zip: its name, method, CRC-32, sizes and the bytes stored."""

    def __init__(self, name: str, method: int, crc: int, size: int, stored: bytes) -> None:
        self.name, self.method, self.crc, self.size, self.stored = name, method, crc, size, stored


def deflated(name: str, data: bytes, method: int = DEFLATED) -> Entry:
    """``data`` deflated; ``method`` is what the headers claim (6, say, for a method nobody reads)."""
    packer = zlib.compressobj(9, zlib.DEFLATED, -15)
    return Entry(name, method, zlib.crc32(data), len(data), packer.compress(data) + packer.flush())


def bomb(name: str, prefix: bytes, count: int, fill: bytes = b"\0") -> Entry:
    """``prefix`` then ``count`` bytes ``fill`` (a space keeps a JSON file valid), deflated as a
    decompression bomb (about 1000:1)."""
    packer = zlib.compressobj(9, zlib.DEFLATED, -15)
    chunk = fill * BLOCK
    parts = [packer.compress(prefix) + packer.flush(zlib.Z_FULL_FLUSH)]
    crc = zlib.crc32(prefix)
    block = packer.compress(chunk) + packer.flush(zlib.Z_FULL_FLUSH)  # after a full flush: no history
    full, rest = divmod(count, BLOCK)
    parts += [block] * full
    for _ in range(full):
        crc = zlib.crc32(chunk, crc)
    parts.append(packer.compress(chunk[:rest]) + packer.flush())
    return Entry(name, DEFLATED, zlib.crc32(chunk[:rest], crc), len(prefix) + count, b"".join(parts))


def raw_zip(entries: Iterable[Entry]) -> bytes:
    """A zip archive of ``entries`` exactly as given (no zip64: every size under 4 GiB)."""
    out, central = io.BytesIO(), io.BytesIO()
    entries = list(entries)
    for e in entries:
        offset, name = out.tell(), e.name.encode()
        out.write(struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, 0, e.method, 0, 0x21, e.crc, len(e.stored),
                              e.size, len(name), 0) + name + e.stored)
        central.write(struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, e.method, 0, 0x21, e.crc,
                                  len(e.stored), e.size, len(name), 0, 0, 0, 0, 0, offset) + name)
    start = out.tell()
    out.write(central.getvalue())
    out.write(struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, len(entries), len(entries), len(central.getvalue()),
                          start, 0))
    return out.getvalue()


def npy_header(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    """A .npy file's magic and header, for ``shape`` and ``dtype`` (nothing after it)."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def transitions_members(n: int = 4) -> dict[str, bytes]:
    """The .npy members of a small valid transitions file of ``n`` rows (one episode)."""
    obs = np.zeros((n + 1, 11))
    obs[:, 0] = np.arange(n + 1)
    done = np.zeros(n, bool)
    done[-1] = True
    return {"observations.npy": npy(obs[:-1]), "actions.npy": npy(np.zeros((n, 3))),
            "next_observations.npy": npy(obs[1:]), "rewards.npy": npy(np.ones(n)),
            "terminals.npy": npy(np.zeros(n, bool)), "timeouts.npy": npy(done)}


def bomb_npz(zeros: int = 1_500_000_000) -> bytes:
    """A transitions file whose observations inflate to ``zeros`` bytes (1.5 MB on disk for 1.5 GB)."""
    rows = zeros // (11 * 8)
    members = transitions_members()
    members.pop("observations.npy")
    return raw_zip([bomb("observations.npy", npy_header((rows, 11)), rows * 11 * 8),
                    *(deflated(name, data) for name, data in members.items())])


def lying_npz(shape: tuple[int, ...] = (10**12, 11)) -> bytes:
    """A transitions file whose observations header claims ``shape`` over a few bytes of data."""
    members = {**transitions_members(), "observations.npy": npy_header(shape) + bytes(64)}
    return raw_zip(deflated(name, data) for name, data in members.items())


def corrupt_deflate_npz() -> bytes:
    """A transitions file whose first member's deflate stream starts a block of the reserved type 3."""
    entries = [deflated(name, data) for name, data in transitions_members().items()]
    entries[0].stored = bytes([entries[0].stored[0] | 0b110]) + entries[0].stored[1:]
    return raw_zip(entries)


def method_npz(method: int = 6) -> bytes:
    """A transitions file whose members claim compression ``method`` (6: implode, which zipfile cannot read)."""
    return raw_zip(deflated(name, data, method) for name, data in transitions_members().items())


def rezipped(model: bytes, replace: Mapping[str, bytes] | None = None, add: Iterable[Entry] = ()) -> bytes:
    """A model zip's members again, some replaced, with ``add`` appended (a bomb, say)."""
    with zipfile.ZipFile(io.BytesIO(model)) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    members.update(replace or {})
    return raw_zip([*(deflated(name, data) for name, data in members.items()), *add])


def with_box_shape(model: bytes, key: str, shape: list[int]) -> bytes:
    """A plain SB3 zip whose data declares ``key`` (observation_space, action_space) a Box of ``shape``, its
    bounds one number each (which a reader broadcasts to the shape)."""
    with zipfile.ZipFile(io.BytesIO(model)) as archive:
        data = json.loads(archive.read("data"))
    data[key].update({"_shape": shape, "shape": shape, "low": "-inf", "high": "inf"})
    return rezipped(model, {"data": json.dumps(data).encode()})
