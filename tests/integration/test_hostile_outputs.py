"""Output paths turned against the user, and disks that fill: a planted lock link, a FIFO or /dev/null as an
output, a run killed in the middle of a checkpoint, a full disk. Each command gives one line naming the path,
touches no file it was not asked to write, and leaves nothing behind."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
from conftest import train_killed_after

from dr_bench.cli import main
from dr_bench.experiments.benchmark import run_benchmark
from dr_bench.experiments.grid import Grid
from dr_bench.io import LOCK_FILE
from dr_bench.training import RunSpec, train

T = "reinforce"
TINY = ["--eval-every", "1", "--eval-episodes", "1", "--quiet"]


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    capsys.readouterr()
    code = main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


def test_a_lock_link_planted_in_a_run_folder_overwrites_nothing(tmp_path, capsys):
    (tmp_path / "precious").write_text("precious")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / LOCK_FILE).symlink_to(tmp_path / "precious")
    code, err = _run(["train", "--algo", T, "--episodes", "2", *TINY, "--out", str(tmp_path / "run")], capsys)
    assert (code, len(err)) == (2, 1) and f"lock {tmp_path / 'run' / LOCK_FILE} is a symbolic link" in err[0], err
    assert (tmp_path / "precious").read_text() == "precious"
    assert [p.name for p in (tmp_path / "run").iterdir()] == [LOCK_FILE]


@pytest.mark.parametrize("argv", [
    ["collect", "--episodes", "1", "--quiet", "--out", "{out}.npz"],
    ["train", "--algo", T, "--episodes", "2", *TINY, "--out", "run", "--rerun", "{out}.rrd"],
])
def test_a_fifo_or_a_link_to_dev_null_as_an_output_is_refused_before_any_work(tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    for name in ("pipe", "pipe.npz", "pipe.rrd"):
        os.mkfifo(tmp_path / name)
    (tmp_path / "null.npz").symlink_to(os.devnull)
    (tmp_path / "null.rrd").symlink_to(os.devnull)
    for out in ("pipe", "null"):
        code, err = _run([a.replace("{out}", out) for a in argv], capsys)
        assert (code, len(err)) == (2, 1) and f"{out}." in err[0] and "replaces only regular files" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null.npz", "null.rrd", "pipe", "pipe.npz", "pipe.rrd"]
    assert Path(os.devnull).is_char_device()


def test_a_checkpoint_temporary_left_by_a_kill_is_removed_at_the_next_run(tmp_path, monkeypatch, capsys):
    spec = RunSpec(algo=T, seed=2, episodes=4, eval_every=2, eval_episodes=1)
    train_killed_after(monkeypatch, spec, tmp_path / "run", points=2)
    left = tmp_path / "run" / ".checkpoint.zip.k1ll3d_x.tmp"  # what SIGKILL in the middle of agent.save leaves
    shutil.copy(tmp_path / "run" / "checkpoint.zip", left)
    capsys.readouterr()
    train(spec, tmp_path / "run", progress=False)
    assert f"removed {left.name} from {tmp_path / 'run'}" in capsys.readouterr().err
    assert not [p.name for p in (tmp_path / "run").iterdir() if p.name.endswith(".tmp")]


def _mount_tmpfs(where: Path, size: str) -> None:
    """A tmpfs of ``size`` at ``where``; the test is skipped where this process cannot mount one (not root)."""
    where.mkdir(exist_ok=True)
    mounted = os.geteuid() == 0 and shutil.which("mount") and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True).returncode == 0
    if not mounted:
        pytest.skip("a full disk needs a small tmpfs, which only root can mount")


def _fill(where: Path, leave: int = 0) -> None:
    """Fill the file system of ``where`` with the file ``where/fill``, all but ``leave`` bytes: room for the
    first of several files and not for the last."""
    with open(where / "fill", "wb", buffering=0) as handle:
        try:
            while True:
                handle.write(b"\0" * 4096)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
        handle.truncate(max(0, handle.tell() - leave))


@pytest.fixture
def full_disk(tmp_path: Path):
    """A folder on a 64 KiB tmpfs, filled up; skipped where this process cannot mount one (not root)."""
    where = tmp_path / "full"
    _mount_tmpfs(where, "64k")
    try:
        _fill(where)
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)


@pytest.fixture
def roomy_disk(tmp_path: Path):
    """A folder on a 16 MiB tmpfs, for what a test writes before it fills the disk with :func:`_fill`."""
    where = tmp_path / "roomy"
    _mount_tmpfs(where, "16m")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)


@pytest.mark.parametrize("argv, named", [
    (["train", "--algo", T, "--episodes", "2", *TINY, "--out", "{full}/run"], "{full}/run/" + LOCK_FILE),
    (["collect", "--episodes", "1", "--quiet", "--out", "{full}/x.npz"], "{full}/x.npz"),
])
def test_a_full_disk_is_named_and_nothing_is_left_on_it(full_disk, capsys, argv, named):
    code, err = _run([a.replace("{full}", str(full_disk)) for a in argv], capsys)
    assert (code, len(err)) == (2, 1), err
    assert err[0] == f"dr-bench: error: {named.replace('{full}', str(full_disk))}: no space left on device"
    assert [p.name for p in full_disk.iterdir()] == ["fill"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("finished") / "run"
    train(RunSpec(algo=T, seed=1, episodes=2, eval_every=1, eval_episodes=1), folder, progress=False)
    return folder


@pytest.mark.parametrize("argv, what, leave", [
    (["report", "{run}", "--out", "{full}/table"], "table", 16 << 10),  # room for the tables, not the plots
    (["evaluate", "{run}/model.zip", "--episodes", "1", "--out", "{full}/e.json", "--rerun", "{full}/e.rrd"], "e.rrd",
     0),
    (["collect", "--episodes", "1", "--quiet", "--format", "minari", "--out", "{full}/ds"], "ds", 0),
])
def test_a_multi_file_output_onto_a_full_disk_is_one_line_and_leaves_nothing(roomy_disk, finished_run, capsys, argv,
                                                                            what, leave):
    _fill(roomy_disk, leave)
    code, err = _run([a.replace("{full}", str(roomy_disk)).replace("{run}", str(finished_run)) for a in argv], capsys)
    assert (code, len(err)) == (2, 1), err
    assert err[0].startswith(f"dr-bench: error: {roomy_disk}/{what}") and "space" in err[0], err
    assert [p.name for p in roomy_disk.iterdir()] == ["fill"]


def test_a_benchmark_summary_onto_a_full_disk_keeps_the_last_set_whole(roomy_disk, capsys):
    grid = Grid(configs=("lower",), algos=(T,), backends=("mujoco",), seeds=(0,), episodes=2, eval_every=2,
                eval_episodes=1)
    out = roomy_disk / "bench"
    files = run_benchmark(grid, out, executor="inline", progress=False).files
    assert sorted(p.name for p in files.values()) == sorted(p.name for p in out.iterdir() if p.suffix in
                                                            (".csv", ".md", ".png"))
    (out / "summary.md").write_text("the last summary\n")  # a report that fails must leave this one
    before = {p.name: p.read_bytes() for p in files.values()}
    _fill(roomy_disk, leave=16 << 10)  # room for the tables, not the plots
    code, err = _run(["report", "--benchmark", str(out)], capsys)
    assert (code, len(err)) == (2, 1) and err[0].startswith(f"dr-bench: error: {out}/") and "space" in err[0], err
    assert {p.name: p.read_bytes() for p in files.values()} == before
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], list(out.iterdir())


@pytest.mark.parametrize("argv, flag", [
    (["diagnose-suite", "--cases", "1", "--quiet", "--out", "{tmp}/suite", "--results-dir", "{tmp}/plain/x"],
     "--results-dir {tmp}/plain/x/suite_cases.csv"),
    (["backends", "--parity", "--parity-out", "{tmp}/plain/parity.json"], "--parity-out {tmp}/plain/parity.json"),
])
def test_an_output_that_cannot_be_written_is_refused_before_the_work(tmp_path, capsys, argv, flag):
    (tmp_path / "plain").write_text("a file where a folder should be")
    started = time.perf_counter()
    code, err = _run([a.replace("{tmp}", str(tmp_path)) for a in argv], capsys)
    assert (code, len(err)) == (2, 1), err
    assert err[0].startswith(f"dr-bench: error: {flag.replace('{tmp}', str(tmp_path))}: {tmp_path / 'plain'} is a file")
    assert time.perf_counter() - started < 20  # no case run, no engine stepped
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]
