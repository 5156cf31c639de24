"""A training run's logs/: SB3's progress.csv (and TensorBoard), a Monitor CSV of the training episodes,
and both continued, not repeated, by a resumed run."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from conftest import train_killed_after

from dr_bench.run_logs import LOGS_FOLDER, MONITOR_CSV, PROGRESS_CSV, tensorboard_available
from dr_bench.training import RunSpec, train

TINY = dict(episodes=6, eval_every=2, eval_episodes=2)
MANY_ENV = {"preset": "many-env", "n_envs": 4, "n_steps": 16, "batch_size": 32, "n_epochs": 1}
KIT_COLUMNS = {"rollout/ep_rew_mean", "rollout/ep_len_mean", "time/episodes", "time/total_timesteps",
               "train/policy_loss"}
A2C_COLUMNS = KIT_COLUMNS | {"train/value_loss", "train/entropy_loss", "train/loss"}
PPO_COLUMNS = {"rollout/ep_rew_mean", "time/total_timesteps", "train/policy_gradient_loss", "train/value_loss",
               "train/entropy_loss", "train/approx_kl", "train/clip_fraction"}


def progress_rows(run: Path) -> list[dict[str, str]]:
    with open(run / LOGS_FOLDER / PROGRESS_CSV, newline="") as handle:
        return list(csv.DictReader(handle))


def monitor_rows(run: Path) -> tuple[dict, list[dict[str, float]]]:
    """Read SB3's monitor format: '#{json header}', then the r,l,t table."""
    lines = (run / LOGS_FOLDER / MONITOR_CSV).read_text().splitlines()
    assert lines[0].startswith("#") and lines[1] == "r,l,t"
    return json.loads(lines[0][1:]), [{k: float(v) for k, v in row.items()} for row in csv.DictReader(lines[1:])]


@pytest.mark.parametrize("algo, columns", [("reinforce", KIT_COLUMNS), ("a2c", A2C_COLUMNS)])
def test_kit_agents_log_sb3_scalars_and_every_episode(algo, columns, tmp_path):
    metrics = train(RunSpec(algo=algo, backend="pybullet", seed=1, **TINY), tmp_path / "run", progress=False)
    rows = progress_rows(tmp_path / "run")
    assert columns <= set(rows[0])
    assert [int(r["time/episodes"]) for r in rows] == list(range(1, 7))  # one row per training episode
    assert int(rows[-1]["time/total_timesteps"]) == metrics["timesteps"]
    header, episodes = monitor_rows(tmp_path / "run")
    assert header["env_id"] == "dr_bench/Hopper-v0"
    assert len(episodes) == metrics["episodes"] == 6
    assert sum(e["l"] for e in episodes) == metrics["timesteps"]  # every step belongs to a logged episode
    assert [e["t"] for e in episodes] == sorted(e["t"] for e in episodes)
    if tensorboard_available():
        assert list((tmp_path / "run" / LOGS_FOLDER).glob("events.out.tfevents.*"))


@pytest.mark.parametrize("config", [{"n_steps": 64, "batch_size": 32, "n_epochs": 1}, MANY_ENV],
                         ids=["one-env", "many-env"])
def test_ppo_writes_sb3s_logger_output_and_a_monitor(config, tmp_path):
    spec = RunSpec(algo="ppo", backend="mujoco", timesteps=256, eval_every=50, eval_episodes=1, config=config)
    metrics = train(spec, tmp_path / "run", progress=False, threads=1)
    rows = progress_rows(tmp_path / "run")
    assert PPO_COLUMNS <= set(rows[0])
    assert int(rows[-1]["time/total_timesteps"]) == metrics["timesteps"] == 256
    _, episodes = monitor_rows(tmp_path / "run")
    assert len(episodes) == metrics["episodes"] > 0
    assert all(e["l"] >= 1 for e in episodes) and sum(e["l"] for e in episodes) <= metrics["timesteps"]


def test_a_resumed_run_continues_its_logs_without_repeating_rows(tmp_path, monkeypatch):
    spec = RunSpec(algo="a2c", backend="mujoco", seed=2, **TINY)
    train(spec, tmp_path / "whole", progress=False)
    train_killed_after(monkeypatch, spec, tmp_path / "killed", points=3)  # checkpoint at episode 4
    train(spec, tmp_path / "killed", progress=False)

    whole, again = progress_rows(tmp_path / "whole"), progress_rows(tmp_path / "killed")
    assert [r["time/episodes"] for r in again] == [r["time/episodes"] for r in whole]
    # Training is exact across the resume, and so are its losses.
    for column in ("time/total_timesteps", "train/policy_loss", "train/value_loss"):
        assert [r[column] for r in again] == [r[column] for r in whole]
    assert [(e["r"], e["l"]) for e in monitor_rows(tmp_path / "killed")[1]] == \
        [(e["r"], e["l"]) for e in monitor_rows(tmp_path / "whole")[1]]


def test_a_run_that_fails_on_bad_settings_leaves_no_logs(tmp_path, monkeypatch):
    from dr_bench import training

    def diverges(agent, spec, run):
        raise ValueError("bad settings")

    monkeypatch.setattr(training, "_learn", diverges)
    with pytest.raises(ValueError, match="bad settings"):
        train(RunSpec(algo="reinforce", backend="mujoco", **TINY), tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / LOGS_FOLDER).exists()
