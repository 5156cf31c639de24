"""Provenance: the git state a result records."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from dr_bench.provenance import git_state

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


def test_dirty_means_the_code_differs_not_a_runs_own_tables(tmp_path):
    (tmp_path / "results").mkdir()
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "results" / "summary.csv").write_text("a\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "first")
    clean = git_state(tmp_path)
    assert len(clean["commit"]) == 40 and clean["dirty"] is False
    (tmp_path / "results" / "summary.csv").write_text("b\n")  # a long run rewrote its table
    (tmp_path / "results" / "new.json").write_text("{}")
    assert git_state(tmp_path)["dirty"] is False
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_state(tmp_path) == {"commit": clean["commit"], "dirty": True}


def test_outside_a_checkout_nothing_is_claimed(tmp_path):
    assert git_state(tmp_path) == {"commit": None, "dirty": None}


def test_the_command_names_no_folder_of_the_machine(tmp_path):
    from dr_bench.provenance import command_line

    argv = [str(tmp_path / "venv" / "bin" / "dr-bench"), "diagnose", str(tmp_path / "data" / "real.npz"),
            f"--out={tmp_path / 'r.json'}", "--seed", "3", "/elsewhere/x.npz"]
    assert command_line(argv, tmp_path) == ["dr-bench", "diagnose", "data/real.npz", "--out=r.json", "--seed", "3",
                                            "/elsewhere/x.npz"]
    assert command_line(["/x/dr_bench/cli/__main__.py", "train"], tmp_path) == ["dr-bench", "train"]
