"""dr_bench.io: file modes, output-path checks before any work, and the folder lock."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import pytest

from dr_bench.io import LOCK_FILE, FolderLock, atomic_write_text, check_output_file, check_output_folder, locked_folder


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
