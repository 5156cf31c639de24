"""dr_bench.io: file modes, output-path checks before any work, the folder lock, and paths planted to turn
writes against the user (links, FIFOs, sockets, hard links)."""

from __future__ import annotations

import errno
import os
import re
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from dr_bench.io import (
    LOCK_FILE, FolderLock, atomic_write, atomic_write_json, atomic_write_text, check_output_file, check_output_folder,
    folder_built_beside, locked_folder, temp_file_beside, written_together,
)


def test_written_files_get_the_mode_the_umask_gives(tmp_path):
    previous = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "a.json", "{}\n")
        os.umask(0o027)
        other = atomic_write_text(tmp_path / "b.json", "{}\n")
    finally:
        os.umask(previous)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert stat.S_IMODE(other.stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.json"]  # no temporary file left


@pytest.mark.parametrize("make, check, words", [
    (lambda p: (p / "f").write_text("x"), lambda p: check_output_file(p / "f" / "out.json"), "is a file, not a folder"),
    (lambda p: (p / "f").mkdir(), lambda p: check_output_file(p / "f"), "is a folder, not a file"),
    (lambda p: (p / "f").write_text("x"), lambda p: check_output_folder(p / "f"), "is a file, not a folder"),
    (lambda p: (p / "f").write_text("x"), lambda p: check_output_folder(p / "f" / "a" / "b"), "is a file, not a folder"),
])
def test_output_paths_that_cannot_be_written_are_named_before_any_work(tmp_path, make, check, words):
    make(tmp_path)
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(ValueError, match=words) as info:
        check(tmp_path)
    assert str(tmp_path / "f") in str(info.value)
    assert sorted(tmp_path.rglob("*")) == before


def test_a_read_only_folder_is_refused(tmp_path, monkeypatch):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    if os.geteuid() == 0:  # root writes anyway; ask as the kernel would answer anyone else
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode: False if os.fspath(p) == str(folder) else real(p, mode))
    try:
        with pytest.raises(ValueError, match=f"folder {folder} is read-only"):
            check_output_file(folder / "x.npz", "--out")
        with pytest.raises(ValueError, match="read-only"):
            check_output_folder(folder / "run")
    finally:
        folder.chmod(0o755)
    check_output_file(tmp_path / "new" / "deeper" / "x.npz")  # folders still to make are fine


def test_a_second_holder_is_refused_with_the_holders_pid(tmp_path):
    with FolderLock(tmp_path / "run"):
        assert (tmp_path / "run" / LOCK_FILE).read_text().strip() == str(os.getpid())
        with pytest.raises(ValueError, match=f"in use by process {os.getpid()}"):
            FolderLock(tmp_path / "run").acquire()
    assert not (tmp_path / "run" / LOCK_FILE).exists()
    with FolderLock(tmp_path / "run"):  # free again
        pass


def test_the_lock_of_a_dead_process_is_taken_over_and_said(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / LOCK_FILE).write_text(dead.stdout)  # what a killed holder leaves: its PID, no flock
    notes: list[str] = []
    with FolderLock(tmp_path, notify=notes.append):
        assert (tmp_path / LOCK_FILE).read_text().strip() == str(os.getpid())
    assert len(notes) == 1 and f"left by process {dead.stdout.strip()}" in notes[0]


def test_a_locked_folder_made_for_nothing_is_removed_again(tmp_path):
    with locked_folder(tmp_path / "a" / "b"):
        assert (tmp_path / "a" / "b").is_dir()
    assert list(tmp_path.iterdir()) == []
    with locked_folder(tmp_path / "a" / "b"):
        (tmp_path / "a" / "b" / "kept.txt").write_text("x")
    assert [p.name for p in (tmp_path / "a" / "b").iterdir()] == ["kept.txt"]


def _planted(tmp_path: Path, kind: str) -> Path:
    """A path in ``tmp_path`` that is no regular file of ours: a link to a precious file, a FIFO, a socket."""
    (tmp_path / "precious").write_text("precious")
    path = tmp_path / "planted"
    if kind == "symlink":
        path.symlink_to(tmp_path / "precious")
    elif kind == "fifo":
        os.mkfifo(path)
    else:
        server = socket.socket(socket.AF_UNIX)
        server.bind(str(path))
        server.close()
    return path


@pytest.mark.parametrize("kind, words", [("symlink", "is a symbolic link (to "), ("fifo", "is a FIFO"),
                                         ("socket", "is a socket")])
def test_a_planted_link_fifo_or_socket_is_never_replaced_or_written_through(tmp_path, kind, words):
    planted = _planted(tmp_path, kind)
    checks = [lambda: check_output_file(planted, "--out"), lambda: atomic_write_text(planted, "x"),
              lambda: atomic_write_json(planted, {}), lambda: temp_file_beside(planted)]
    for check in checks:
        with pytest.raises(ValueError, match="only regular files") as info:
            check()
        assert f"{planted} {words}" in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(ValueError, match=re.escape(f"{planted} {words}")):
        check_output_folder(planted)
    assert (tmp_path / "precious").read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["planted", "precious"]  # no temporary file left
    assert stat.S_ISLNK(os.lstat(planted).st_mode) == (kind == "symlink")


def test_dev_null_is_refused_as_an_output(tmp_path):
    with pytest.raises(ValueError, match="--out /dev/null is a character device; dr-bench replaces only regular"):
        check_output_file("/dev/null", "--out")


def test_a_folder_is_not_built_onto_a_link(tmp_path):
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "zoo").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ValueError, match="zoo is a symbolic link"), folder_built_beside(tmp_path / "zoo", replace=True):
        pass
    assert (tmp_path / "zoo").is_symlink() and sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere", "zoo"]


@pytest.mark.parametrize("plant, words", [
    (lambda lock, precious: lock.symlink_to(precious), "is a symbolic link (to "),
    (lambda lock, precious: os.link(precious, lock), "is a file with other hard links"),
    (lambda lock, precious: os.mkfifo(lock), "is a FIFO"),
    (lambda lock, precious: lock.write_text("precious data\n"), "is a file that holds more than a PID"),
    (lambda lock, precious: lock.mkdir(), "is a folder"),
])
def test_a_planted_lock_is_refused_and_no_file_is_truncated(tmp_path, plant, words):
    precious = tmp_path / "precious"
    precious.write_text("precious")
    run = tmp_path / "run"
    run.mkdir()
    plant(run / LOCK_FILE, precious)
    with pytest.raises(ValueError, match=re.escape(f"lock {run / LOCK_FILE} {words}")), locked_folder(run):
        pass
    assert precious.read_text() == "precious"
    assert os.path.lexists(run / LOCK_FILE)  # left for the user to look at, untouched


def test_a_lock_that_cannot_be_written_is_not_left_behind(tmp_path, monkeypatch):
    def full(fd, data, offset):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "pwrite", full)
    with pytest.raises(OSError, match="No space left on device") as info, locked_folder(tmp_path / "run"):
        pass
    assert info.value.filename == str(tmp_path / "run" / LOCK_FILE)
    assert list(tmp_path.iterdir()) == []


def test_a_write_that_finds_the_disk_full_names_its_target(tmp_path):
    def full(tmp):
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError) as info:
        atomic_write(tmp_path / "out.json", full)
    assert (info.value.errno, info.value.filename) == (errno.ENOSPC, str(tmp_path / "out.json"))
    assert list(tmp_path.iterdir()) == []


def test_temporaries_a_killed_write_left_are_removed_at_the_next_lock_and_said(tmp_path):
    run = tmp_path / "run"
    (run / "zoo").mkdir(parents=True)
    left = [run / ".checkpoint.zip.a1b2c3d_.tmp", run / "logs" / ".progress.csv.zzzzzzzz.tmp"]
    kept = [run / ".checkpoint.zip.tmp", run / ".other.zip.a1b2c3d_.tmp", run / "checkpoint.zip"]
    for path in [*left, *kept]:
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(b"x" * 100)
    (run / ".zoo.abcdefgh.tmp").mkdir()
    (run / ".zoo.abcdefgh.tmp" / "model.zip").write_text("x")
    notes: list[str] = []
    with locked_folder(run, notify=notes.append, own_files=("checkpoint.zip", "zoo", "logs/progress.csv")):
        assert [p for p in left if p.exists()] == [] and not (run / ".zoo.abcdefgh.tmp").exists()
        assert all(p.exists() for p in kept)
    assert notes == [(f"removed .checkpoint.zip.a1b2c3d_.tmp, .zoo.abcdefgh.tmp, logs/.progress.csv.zzzzzzzz.tmp "
                      f"from {run}: temporary files of a write that was interrupted")]
    with locked_folder(run, notify=notes.append, own_files=("checkpoint.zip",)):
        pass
    assert len(notes) == 1  # nothing left to say


def test_files_written_together_are_all_renamed_into_place_or_none(tmp_path):
    (tmp_path / "a.md").write_text("old a")
    with written_together(tmp_path, "set") as stage:
        stage("a.md").write_text("new a")
        stage("b.csv").write_text("new b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.csv"]
    assert (tmp_path / "a.md").read_text() == "new a"
    with pytest.raises(OSError, match="b.csv") as info:
        with written_together(tmp_path, "set") as stage:
            stage("a.md").write_text("newer a")
            raise OSError(errno.ENOSPC, "No space left on device", str(stage("b.csv")))
    assert info.value.filename == str(tmp_path / "b.csv")  # its place, not the hidden staging folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.csv"]
    assert (tmp_path / "a.md").read_text() == "new a"
    os.mkfifo(tmp_path / "c.png")
    with pytest.raises(ValueError, match="replaces only regular files"):
        with written_together(tmp_path, "set") as stage:
            stage("c.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.csv", "c.png"]
    with pytest.raises(KeyError):
        with written_together(tmp_path / "made" / "here", "set") as stage:
            stage("d.md").write_text("d")
            raise KeyError("any error")
    assert not (tmp_path / "made").exists()  # the folders it made go with it
