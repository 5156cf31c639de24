"""The hostile inputs of issue 15, replayed: what a careless user types, and what must come back.

Each command case: the command line, its exit status (2; 130 or 143 for a signal), the words of the
single line on stderr, and that nothing was left behind (the folder as it was before). Process cases
start real commands and signal them, with tiny budgets.
"""

from __future__ import annotations

import io
import json
import os
import signal
import stat
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dr_bench.cli import main
from dr_bench.io import LOCK_FILE

TINY = ["--eval-every", "1", "--eval-episodes", "1", "--quiet"]
#: a run that lasts far longer than any test waits for it
LONG = ["--episodes", "100000", "--eval-every", "1000", "--eval-episodes", "1", "--quiet"]


@pytest.fixture
def place(tmp_path: Path) -> Path:
    """A folder holding the things a careless user points commands at."""
    (tmp_path / "afile").write_text("not a folder\n")
    for folder in ("adir", "adir.npz", "adir.json", "adir.rrd", "r_where.png"):
        (tmp_path / folder).mkdir()
    (tmp_path / "heavy.json").write_text(json.dumps({"torso_mass": 1e308}))
    (tmp_path / "bool.json").write_text('{"torso_mass": true}')
    (tmp_path / "binary.json").write_bytes(b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR")
    (tmp_path / "text.npz").write_text("observations,actions\n1,2\n")
    n = 5
    obs = np.zeros((n, 11))
    np.savez(tmp_path / "short.npz", observations=obs, actions=np.zeros((n - 1, 3)), next_observations=obs,
             rewards=np.zeros(n), terminals=np.ones(n, bool), timeouts=np.zeros(n, bool))
    np.savez(tmp_path / "scalar.npz", observations=np.array(1.0), actions=np.zeros((n, 3)), next_observations=obs,
             rewards=np.zeros(n), terminals=np.ones(n, bool), timeouts=np.zeros(n, bool))
    for name in ("string.json", "stringdomain"):  # a JSON string where a mapping of parameters belongs
        (tmp_path / name).write_text('"target"')
    return tmp_path


def _tree(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_size if p.is_file() else -1 for p in root.rglob("*")}


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse refuses a bad value as it reads the command line
        code = exc.code
    return code, capsys.readouterr().err.strip().splitlines()


T = "reinforce"
BIG = str(2**64)  # past every seed: NumPy's legacy seeding stops at 2**32 - 1, torch overflows here
SEED_WORDS = "argument --seed: must be an integer from 0 to 4294967295, got"
GYM = ["collect", "--gym-env", "Hopper-v5", "--episodes", "1", "--quiet", "--out", "g.npz"]
CASES = {
    # everything checked before anything is written
    "seed -1": (["train", "--algo", T, "--episodes", "2", "--seed", "-1", "--out", "run"], f"{SEED_WORDS} -1"),
    "train: seed 2**64": (["train", "--algo", T, "--episodes", "2", "--seed", BIG, "--out", "run"], SEED_WORDS),
    "evaluate: seed -1": (["evaluate", "model.zip", "--seed", "-1"], f"{SEED_WORDS} -1"),
    "evaluate: seed 2**64": (["evaluate", "model.zip", "--seed", BIG], f"{SEED_WORDS} {BIG}"),
    "collect: seed 2**64": (["collect", "--episodes", "1", "--seed", BIG, "--out", "x.npz"], SEED_WORDS),
    "calibrate: seed -1": (["calibrate", "--real", "short.npz", "--seed", "-1", "--out", "p.json"], SEED_WORDS),
    "calibrate cmaes: seed -1": (["calibrate", "--real", "short.npz", "--method", "cmaes", "--seed", "-1", "--out",
                                  "p.json"], SEED_WORDS),
    "diagnose: seed -1": (["diagnose", "short.npz", "--seed", "-1", "--out", "d.json"], SEED_WORDS),
    "perf recording: seed -1": (["perf", "recording", "model.zip", "--seed", "-1"], SEED_WORDS),
    "benchmark: seed 2**32": (["benchmark", "--algos", T, "--episodes", "2", "--seeds", str(2**32), "--out", "b"],
                              "--seeds must be integers from 0 to 4294967295"),
    "train: domain file holds a string": (["train", "--algo", T, "--episodes", "2", "--train-domain", "string.json",
                                           "--out", "run"], "domain file string.json holds no mapping"),
    "train: domain file without .json": (["train", "--algo", T, "--episodes", "2", "--train-domain", "stringdomain",
                                          "--out", "run"], "domain file stringdomain holds no mapping"),
    "train: empty --out": (["train", "--algo", T, "--episodes", "2", "--out", ""], "run folder is an empty name"),
    "diagnose: 0-d observations": (["diagnose", "scalar.npz", "--out", "d.json"],
                                   "'observations' is a single value (shape ())"),
    "collect: gym module not there": ([*GYM[:2], "nosuchmodule:Foo-v0", *GYM[3:]], "No module named 'nosuchmodule'"),
    "collect: gym frame_skip 0": ([*GYM, "--gym-kwargs", '{"frame_skip": 0}'],
                                  "cannot make Gymnasium env 'Hopper-v5': ZeroDivisionError"),
    "int field refuses 2.5": (["train", "--algo", T, "--episodes", "2", "--set", "hidden_size=2.5", "--out", "run"],
                              "hidden_size has the wrong type: it must be an integer, got 2.5"),
    "NaN learning rate": (["train", "--algo", T, "--episodes", "2", "--set", "learning_rate=nan", "--out", "run"],
                          "learning_rate must be a finite number"),
    "a2c batch_size 1.5": (["train", "--algo", "a2c", "--episodes", "2", "--set", "batch_size=1.5", "--out", "run"],
                           "batch_size has the wrong type: it must be an integer, got 1.5"),
    "ppo zoo key 2.5": (["train", "--algo", "ppo", "--timesteps", "64", "--set", "n_steps=2.5", "--out", "run"],
                        "n_steps has the wrong type: it must be an integer"),
    "ppo bad overrides": (["train", "--algo", "ppo", "--timesteps", "64", "--set", "overrides=5", "--out", "run"],
                          "overrides has the wrong type: it must be a mapping"),
    "1e308 kg torso": (["train", "--algo", T, "--episodes", "2", "--train-domain", "heavy.json", "--out", "run"],
                       "torso_mass must be at most 100 kg"),
    "true as a mass": (["train", "--algo", T, "--episodes", "2", "--eval-domain", "bool.json", "--out", "run"],
                       "torso_mass must be a number, got True"),
    "binary domain file": (["train", "--algo", T, "--episodes", "2", "--train-domain", "binary.json", "--out", "run"],
                           "domain file binary.json is not valid JSON: 'utf-8' codec can't decode byte 0x89"),
    "diagnose: negative seed": (["diagnose", "short.npz", "--seed", "-1", "--out", "d.json"],
                                "argument --seed: must be an integer from 0 to 4294967295, got -1"),
    "diagnose-suite: negative seed": (["diagnose-suite", "--cases", "1", "--seed", "-2", "--out", "suite"],
                                      "argument --seed: must be an integer from 0 to 4294967295, got -2"),
    "diagnose-suite: beside no suite": (["diagnose-suite", "--cases", "1", "--beside", "afile", "--out", "suite",
                                         "--results-dir", ""], "--beside: afile holds no finished suite cases"),
    "diagnose-cases: no transitions": (["diagnose-cases", "--transitions", "0", "--out", "cases"],
                                       "--transitions must be a positive integer, got 0"),
    # output paths, before any work
    "collect: parent is a file": (["collect", "--episodes", "1", "--out", "afile/x.npz"], "afile is a file, not a folder"),
    "collect: target is a folder": (["collect", "--episodes", "1", "--out", "adir.npz"], "adir.npz is a folder, not a file"),
    "collect: recording is a folder": (["collect", "--episodes", "1", "--out", "x.npz", "--rerun", "adir.rrd"],
                                       "adir.rrd is a folder, not a file"),
    "calibrate: target is a folder": (["calibrate", "--real", "short.npz", "--out", "adir.json"], "adir.json is a folder"),
    "calibrate: parent is a file": (["calibrate", "--real", "short.npz", "--out", "afile/p.json"], "afile is a file"),
    "diagnose: parent is a file": (["diagnose", "short.npz", "--out", "afile/r.json"], "afile is a file, not a folder"),
    "diagnose: its plot is a folder": (["diagnose", "short.npz", "--out", "r.json"], "r_where.png is a folder"),
    "evaluate: target is a folder": (["evaluate", "model.zip", "--out", "adir"], "adir is a folder, not a file"),
    "evaluate: parent is a file": (["evaluate", "model.zip", "--out", "afile/e.json"], "afile is a file, not a folder"),
    "train: folder is a file": (["train", "--algo", T, "--episodes", "2", "--out", "afile"], "afile is a file, not a folder"),
    "train: parent is a file": (["train", "--algo", T, "--episodes", "2", "--out", "afile/run"], "afile is a file"),
    "train: recording is a folder": (["train", "--algo", T, "--episodes", "2", "--rerun", "adir.rrd", "--out", "run"],
                                     "adir.rrd is a folder, not a file"),
    "benchmark: folder is a file": (["benchmark", "--algos", T, "--episodes", "2", "--out", "afile"], "afile is a file"),
    "tune: folder is a file": (["tune", "--algos", T, "--timesteps", "100", "--out", "afile"], "afile is a file"),
    "inspect --export: target is a folder": (["inspect", "x.rrd", "--export", "adir.npz"], "adir.npz is a folder"),
    "inspect --export: parent is a file": (["inspect", "x.rrd", "--export", "afile/x.npz"], "afile is a file"),
    # messages that name the problem
    "text file named .npz": (["calibrate", "--real", "text.npz", "--out", "p.json"], "text.npz: not a readable .npz"),
    "actions shorter than observations": (["calibrate", "--real", "short.npz", "--out", "p.json"],
                                          "'actions' has 4 rows but 'observations' has 5"),
    "Ray cluster not there": (["benchmark", "--algos", T, "--episodes", "2", "--executor", "ray", "--ray-address",
                               "127.0.0.1:1", "--out", "bench"], "cannot join the Ray cluster at 127.0.0.1:1"),
}


@pytest.mark.parametrize("name", CASES)
def test_a_hostile_input_gets_one_line_exit_2_and_leaves_nothing(name, place, capsys, monkeypatch):
    argv, words = CASES[name]
    monkeypatch.chdir(place)
    before = _tree(place)
    code, err = _run(argv, capsys)
    assert (code, len(err)) == (2, 1), err
    assert err[0].startswith("dr-bench: error: ") and words in err[0], err
    assert _tree(place) == before


@pytest.mark.parametrize("seed", [-1, 2**32, 2**64, 1.5, True])
def test_the_library_refuses_the_seeds_the_command_line_refuses(seed):
    from dr_bench.experiments.grid import DroidSetup, Grid
    from dr_bench.rollout.collection import collect, collect_gym
    from dr_bench.training import RunSpec

    for make in (lambda: RunSpec(algo=T, episodes=2, seed=seed), lambda: collect(episodes=1, seed=seed),
                 lambda: collect_gym("Hopper-v5", episodes=1, seed=seed), lambda: DroidSetup(seed=seed),
                 lambda: Grid(episodes=2, seeds=(0, seed))):
        with pytest.raises(ValueError, match="must be (an integer|integers) from 0 to 4294967295"):
            make()
    assert RunSpec(algo=T, episodes=2, seed=2**32 - 1).seed == 2**32 - 1


#: per engine: settings its constructor's types refuse, and the words of the refusal
BAD_SETTINGS = {
    "pybullet": [("solver_iterations=abc", "solver_iterations must be a positive integer, got 'abc'"),
                 ("solver_iterations=2.5", "solver_iterations must be a positive integer, got 2.5"),
                 ("solver_iterations=-5", "solver_iterations must be a positive integer, got -5"),
                 ("emulate_armature=maybe", "emulate_armature must be true or false, got 'maybe'"),
                 ("emulate_armature=2", "emulate_armature must be true or false, got 2")],
    "mujoco": [("threads=0", "threads must be a positive integer or null, got 0"),
               ("threads=abc", "threads must be a positive integer or null, got 'abc'")],
}
TAKE_BACKEND_OPTIONS = {"collect": ["collect", "--episodes", "1", "--out", "x.npz"],
                        "calibrate": ["calibrate", "--real", "short.npz", "--out", "p.json"],
                        "diagnose": ["diagnose", "short.npz", "--out", "d.json"]}


@pytest.mark.parametrize("command", TAKE_BACKEND_OPTIONS)
def test_a_backend_option_of_the_wrong_type_is_refused_before_any_work(backend, command, place, capsys, monkeypatch):
    monkeypatch.chdir(place)
    before = _tree(place)
    for option, words in BAD_SETTINGS[backend]:
        code, err = _run([*TAKE_BACKEND_OPTIONS[command], "--backend", backend, "--backend-option", option], capsys)
        assert (code, len(err)) == (2, 1) and err[0] == f"dr-bench: error: --backend-option {words}", err
    assert _tree(place) == before


def test_a_render_mode_that_needs_a_display_is_refused_without_one(place, capsys, monkeypatch):
    monkeypatch.chdir(place)
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    before = _tree(place)
    code, err = _run([*GYM, "--gym-kwargs", '{"render_mode": "human"}'], capsys)
    assert (code, len(err)) == (2, 1) and "render_mode 'human' needs a display" in err[0], err
    assert _tree(place) == before
    code, err = _run([*GYM, "--max-episode-steps", "3", "--gym-kwargs", '{"render_mode": "rgb_array"}'], capsys)
    assert code == 0, err  # offscreen drawing needs no display


def test_a_read_only_folder_is_named_before_any_work(place, capsys, monkeypatch):
    if os.geteuid() == 0:
        pytest.skip("root writes into read-only folders (tests/unit/test_io.py checks the rule itself)")
    monkeypatch.chdir(place)
    (place / "ro").mkdir(mode=0o555)
    for argv in (["collect", "--episodes", "1", "--out", "ro/x.npz"], ["train", "--algo", T, "--episodes", "2",
                                                                        "--out", "ro/run"]):
        code, err = _run(argv, capsys)
        assert (code, len(err)) == (2, 1) and "ro is read-only" in err[0], err


def test_a_failed_fresh_run_leaves_nothing_and_the_corrected_command_runs_there(tmp_path, capsys):
    out = str(tmp_path / "run")
    code, err = _run(["train", "--algo", T, "--episodes", "3", *TINY, "--set", "learning_rate=1e30", "--out", out],
                     capsys)
    assert (code, len(err)) == (2, 1) and "training diverged" in err[0], err
    assert not (tmp_path / "run").exists()
    previous = os.umask(0o022)
    try:
        code, err = _run(["train", "--algo", T, "--episodes", "3", *TINY, "--out", out], capsys)
    finally:
        os.umask(previous)
    assert code == 0, err
    run = tmp_path / "run"
    modes = {str(p.relative_to(run)): stat.S_IMODE(p.stat().st_mode) for p in run.rglob("*") if p.is_file()}
    assert {name for name in modes if not name.startswith("logs/events.out.tfevents.")} == {
        "spec.json", "curve.csv", "checkpoint.zip", "progress.json", "model.zip", "metrics.json",
        "logs/progress.csv", "logs/monitor.csv"}
    assert set(modes.values()) == {0o644}, modes  # the umask's mode, not mkstemp's 0600


def test_a_corrupt_progress_file_is_named(tmp_path, capsys):
    argv = ["train", "--algo", T, "--episodes", "2", *TINY, "--out", str(tmp_path / "run")]
    assert _run(argv, capsys)[0] == 0
    for name in ("metrics.json", "model.zip"):
        (tmp_path / "run" / name).unlink()
    (tmp_path / "run" / "progress.json").write_text('{"rows": [')
    code, err = _run(argv, capsys)
    assert (code, len(err)) == (2, 1) and f"{tmp_path / 'run' / 'progress.json'} is corrupt" in err[0], err


def test_a_ppo_model_without_its_normalizer_statistics_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train", "--algo", "ppo", "--timesteps", "64", "--set", "n_steps=32", "--set", "batch_size=32", *TINY,
            "--out", str(run)]
    assert _run(argv, capsys)[0] == 0
    with zipfile.ZipFile(run / "model.zip") as archive:
        files = {n: archive.read(n) for n in archive.namelist()}
    assert "vecnormalize.npz" in files  # the zoo preset normalizes observations
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in files.items():
            if name != "vecnormalize.npz":
                archive.writestr(name, data)
    (tmp_path / "bare.zip").write_bytes(buffer.getvalue())
    code, err = _run(["evaluate", str(tmp_path / "bare.zip"), "--episodes", "1", "--out", str(tmp_path / "e.json")],
                     capsys)
    assert (code, len(err)) == (2, 1) and "no VecNormalize statistics" in err[0], err
    assert not (tmp_path / "e.json").exists()


def test_comparing_by_a_root_that_is_not_there_names_it(tmp_path, capsys):
    rrd = str(tmp_path / "a.rrd")
    code, err = _run(["collect", "--episodes", "1", "--max-episode-steps", "5", "--quiet", "--rerun", rrd,
                      "--out", str(tmp_path / "a.npz")], capsys)
    assert code == 0, err
    code, err = _run(["inspect", rrd, "--compare", rrd, "--root", "nosuch"], capsys)
    assert (code, len(err)) == (2, 1) and "no root 'nosuch'; its roots: collect" in err[0], err


# ------------------------------------------------------------------------------------ processes
def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                                        os.environ.get("PYTHONPATH", "")])}
    # Ctrl-C's default action in the driver even when this test runs in the background: a shell's background
    # job ignores SIGINT, the ignoring is inherited, and Python then installs no KeyboardInterrupt handler
    return subprocess.Popen([sys.executable, "-m", "dr_bench.cli", *argv], cwd=cwd, env=env, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _holder(lock: Path, process: subprocess.Popen, seconds: float = 90.0) -> int:
    """The PID in ``lock`` once it is there (the command started writing)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        text = lock.read_text().strip() if lock.is_file() else ""
        if text:
            return int(text)
        assert process.poll() is None, process.stderr.read()
        time.sleep(0.2)
    raise AssertionError(f"no lock {lock} after {seconds} s")


def _wait_for(path: Path, process: subprocess.Popen, seconds: float = 90.0) -> None:
    deadline = time.monotonic() + seconds
    while not path.is_file():
        assert process.poll() is None, process.stderr.read()
        assert time.monotonic() < deadline, f"no {path} after {seconds} s"
        time.sleep(0.2)


def _gone(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


def test_a_second_command_on_a_locked_run_folder_is_refused_and_a_dead_holders_lock_taken_over(tmp_path, capsys):
    argv = ["train", "--algo", T, *LONG, "--out", str(tmp_path / "run")]
    first = _start(argv, tmp_path)
    try:
        holder = _holder(tmp_path / "run" / LOCK_FILE, first)
        assert holder == first.pid
        code, err = _run(argv, capsys)
        assert (code, len(err)) == (2, 1) and f"in use by process {first.pid}" in err[0], err
        _wait_for(tmp_path / "run" / "progress.json", first)  # the first checkpoint is committed
        first.kill()  # SIGKILL: no cleanup, the lock file stays
        first.wait(timeout=10)
    finally:
        if first.poll() is None:
            first.kill()
    assert (tmp_path / "run" / LOCK_FILE).is_file() and (tmp_path / "run" / "progress.json").is_file()
    code, err = _run(["train", "--algo", T, "--episodes", "2", *TINY, "--out", str(tmp_path / "run")], capsys)
    assert code == 2 and len(err) == 2, err
    assert f"took over the lock of {tmp_path / 'run'} left by process {first.pid}" in err[0]
    assert "holds a different run" in err[1]
    assert not (tmp_path / "run" / LOCK_FILE).exists()


DRIVERS = {
    "benchmark": ["benchmark", "--configs", "lower", "--backends", "mujoco", "--algos", T, "--seeds", "0", *LONG,
                  "--workers", "1", "--out", "out"],
    "tune": ["tune", "--algos", T, "--param", "learning_rate=0.001", "--seeds", "0", *LONG, "--workers", "1",
             "--out", "out"],
}


def _run_folder(root: Path, driver: subprocess.Popen, seconds: float = 90.0) -> Path:
    """The folder of the run a worker trains (the one its lock is in) once it has started."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        locks = list((root / "runs").rglob(LOCK_FILE)) if (root / "runs").is_dir() else []
        if locks:
            return locks[0].parent
        assert driver.poll() is None, driver.stderr.read()
        time.sleep(0.2)
    raise AssertionError(f"no run started under {root} after {seconds} s")


@pytest.mark.parametrize("command, signum, status", [
    ("benchmark", signal.SIGTERM, 143), ("benchmark", signal.SIGINT, 130), ("benchmark", signal.SIGKILL, -9),
    ("tune", signal.SIGTERM, 143),
])
def test_workers_stop_with_their_driver_and_the_run_stays_resumable(tmp_path, command, signum, status):
    driver = _start(DRIVERS[command], tmp_path)
    try:
        run = _run_folder(tmp_path / "out", driver)
        worker = _holder(run / LOCK_FILE, driver)
        assert worker != driver.pid
        _wait_for(run / "progress.json", driver)  # written after checkpoint.zip: the first checkpoint is committed
        driver.send_signal(signum)
        assert driver.wait(timeout=20) == status
    finally:
        if driver.poll() is None:
            driver.kill()
    assert _gone(worker, 10.0), f"worker {worker} outlived its driver"
    err = driver.stderr.read().strip().splitlines()
    if signum != signal.SIGKILL:
        assert err == [f"dr-bench: {'terminated' if signum == signal.SIGTERM else 'interrupted'}"]
        assert not (run / LOCK_FILE).exists() and not (tmp_path / "out" / LOCK_FILE).exists()
    names = {p.name for p in run.iterdir()}
    # Resumes from there: a committed checkpoint (the kill may land between a checkpoint and its progress.json).
    assert {"spec.json", "progress.json"} <= names and names & {"checkpoint.zip", "checkpoint.previous.zip"}
