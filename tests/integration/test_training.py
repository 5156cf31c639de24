"""Training runs: curve and files, resume after a kill, evaluation, bad input at the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import train_killed_after

from dr_bench import training
from dr_bench.cli import main
from dr_bench.learning_curve import CURVE_FIELDS, read_curve
from dr_bench.training import RunSpec, train

TINY = dict(episodes=6, eval_every=2, eval_episodes=2)


def test_run_writes_curve_metrics_and_model(backend, tmp_path):
    spec = RunSpec(algo="reinforce", backend=backend, seed=1, **TINY)
    metrics = train(spec, tmp_path / "run", progress=False)
    rows = read_curve(tmp_path / "run" / "curve.csv")
    assert [r["episodes"] for r in rows] == [0, 2, 4, 6]
    assert list(rows[0]) == list(CURVE_FIELDS)
    assert metrics["episodes"] == 6 and metrics["final_eval_mean"] == rows[-1]["eval_mean"]
    assert (tmp_path / "run" / "model.zip").exists()
    assert train(spec, tmp_path / "run", progress=False) == metrics  # complete: nothing is re-run


#: curve.csv of a fixed-seed REINFORCE run (TINY, seed 1) with the clock stopped (wall_seconds 0.0): the
#: bytes training writes; changes to how the run folder is handled must leave them as they are
GOLDEN_CURVES = {
    "mujoco": "episodes,timesteps,wall_seconds,eval_mean,eval_std\n"
              "0,0,0.0,28.821421640678086,0.14837907486940694\n"
              "2,24,0.0,21.189454107962646,0.15074417166389154\n"
              "4,61,0.0,15.327199293311864,0.07432409967067688\n"
              "6,94,0.0,15.960291330885504,0.005677024536370645\n",
    "pybullet": "episodes,timesteps,wall_seconds,eval_mean,eval_std\n"
                "0,0,0.0,27.996623692274788,0.13967427333408544\n"
                "2,23,0.0,17.116157120252822,0.2622259508714162\n"
                "4,60,0.0,11.949428401343951,0.008409796486207988\n"
                "6,95,0.0,9.669266723745668,0.18680118629858544\n",
}


def test_a_fixed_seed_run_writes_the_same_curve_byte_for_byte(backend, tmp_path, monkeypatch):
    monkeypatch.setattr(training.time, "perf_counter", lambda: 0.0)
    train(RunSpec(algo="reinforce", backend=backend, seed=1, **TINY), tmp_path / "run", progress=False)
    assert (tmp_path / "run" / "curve.csv").read_bytes() == GOLDEN_CURVES[backend].encode()


@pytest.mark.parametrize("algo", ["reinforce", "a2c"])
def test_killed_run_resumes_without_losing_or_repeating_points(backend, algo, tmp_path, monkeypatch):
    spec = RunSpec(algo=algo, backend=backend, seed=2, **TINY)
    reference = train(spec, tmp_path / "whole", progress=False)

    train_killed_after(monkeypatch, spec, tmp_path / "killed", points=3)
    resumed = train(spec, tmp_path / "killed", progress=False)

    assert resumed["resumed_from_episode"] == 4
    whole = read_curve(tmp_path / "whole" / "curve.csv")
    again = read_curve(tmp_path / "killed" / "curve.csv")
    assert [r["episodes"] for r in again] == [r["episodes"] for r in whole] == [0, 2, 4, 6]
    # Resume is exact for the kit's own agents: the same evaluations and the same final budget.
    assert [(r["timesteps"], r["eval_mean"]) for r in again] == [(r["timesteps"], r["eval_mean"]) for r in whole]
    assert resumed["timesteps"] == reference["timesteps"]


def test_ppo_resumes_to_the_same_budget(tmp_path, monkeypatch):
    config = {"overrides": {"n_steps": 64, "batch_size": 32, "n_epochs": 1}}
    spec = RunSpec(algo="ppo", backend="mujoco", timesteps=600, eval_every=5, eval_episodes=1, config=config)
    train_killed_after(monkeypatch, spec, tmp_path / "ppo", points=2)
    metrics = train(spec, tmp_path / "ppo", progress=False)
    rows = read_curve(tmp_path / "ppo" / "curve.csv")
    assert metrics["timesteps"] == 600 and rows[-1]["timesteps"] == 600
    episodes = [r["episodes"] for r in rows]
    assert episodes == sorted(set(episodes))  # no point repeated
    assert metrics["resumed_from_episode"] == 5


def test_other_run_in_same_folder_is_refused(tmp_path):
    train(RunSpec(algo="reinforce", episodes=2, eval_every=2, eval_episodes=1), tmp_path / "r", progress=False)
    with pytest.raises(ValueError, match="holds a different run"):
        train(RunSpec(algo="reinforce", episodes=4, eval_every=2, eval_episodes=1), tmp_path / "r", progress=False)


def test_cli_train_then_evaluate_on_the_other_engine(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "a2c", "--backend", "pybullet", "--episodes", "3", "--eval-every", "3",
                 "--eval-episodes", "2", "--out", str(out), "--quiet", "--set", "hidden_size=32"]) == 0
    assert json.loads((out / "spec.json").read_text())["config"] == {"hidden_size": 32}
    report = tmp_path / "eval.json"
    assert main(["evaluate", str(out / "model.zip"), "--backend", "mujoco", "--episodes", "3",
                 "--out", str(report)]) == 0
    result = json.loads(report.read_text())
    assert result["episodes"] == 3 and result["backend"] == "mujoco"
    assert {"return_mean", "return_std", "return_min", "return_max", "length_mean"} <= set(result)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dr_bench.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--algo", "sac", "--episodes", "2", "--out", "{tmp}/a"], "invalid choice: 'sac'"),
        (["train", "--algo", "a2c", "--episodes", "0", "--out", "{tmp}/a"], "--episodes must be a positive integer"),
        (["train", "--algo", "a2c", "--timesteps", "-5", "--out", "{tmp}/a"], "--timesteps must be a positive integer"),
        (["train", "--algo", "a2c", "--out", "{tmp}/a"], "give exactly one budget"),
        (["train", "--algo", "a2c", "--episodes", "2", "--train-domain", "mars", "--out", "{tmp}/a"], "unknown domain 'mars'"),
        (["evaluate", "{tmp}/missing.zip", "--out", "{tmp}/e.json"], "no such file"),
        (["evaluate", "{tmp}/corrupt.zip", "--out", "{tmp}/e.json"], "is not a dr-bench model file or is corrupt"),
    ],
)
def test_bad_input_one_line_nonzero_no_output(tmp_path, args, message):
    (tmp_path / "corrupt.zip").write_bytes(b"not a zip at all")
    result = _cli(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dr-bench: error:") and message in lines[0], result.stderr
    assert not (tmp_path / "a").exists() and not (tmp_path / "e.json").exists()


def test_model_that_does_not_fit_the_env_is_refused(tmp_path):
    import gymnasium as gym
    import numpy as np

    from dr_bench.agents import make_agent

    class Wide(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (5,), np.float64)
        action_space = gym.spaces.Box(-1, 1, (2,), np.float32)

    make_agent("reinforce", Wide()).save(tmp_path / "wide.zip")
    result = _cli("evaluate", str(tmp_path / "wide.zip"), "--out", str(tmp_path / "e.json"))
    assert result.returncode == 2 and "observation shape (5,)" in result.stderr
    assert not Path(tmp_path / "e.json").exists()
