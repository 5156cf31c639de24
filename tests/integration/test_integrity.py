"""Damage that must not go unseen: a run that diverges (NaN or infinite numbers) on any engine and algorithm, a
finished run whose model went missing or whose result files were changed, and a benchmark run with a non-finite
score. Each is refused (one line naming the file or the cause) or rebuilt, never counted as a good result."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import gymnasium as gym
import pytest

from dr_bench.agents import Budget, make_agent
from dr_bench.cli import main
from dr_bench.experiments.benchmark import run_benchmark
from dr_bench.experiments.grid import Grid, is_complete
from dr_bench.rollout import evaluation
from dr_bench.training import RunSpec, train

TINY = dict(episodes=4, eval_every=2, eval_episodes=1)


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    capsys.readouterr()
    code = main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("algo", ["a2c", "reinforce"])
def test_a_diverging_run_fails_in_one_line_on_every_engine_and_leaves_no_run(backend, algo, tmp_path, capsys,
                                                                             monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its NaN warning to MUJOCO_LOG.TXT in the working directory
    out = tmp_path / "run"
    code, err = _run(["train", "--algo", algo, "--backend", backend, "--episodes", "20", "--eval-every", "5",
                      "--eval-episodes", "1", "--set", "learning_rate=1e9", "--quiet", "--out", str(out)], capsys)
    assert (code, len(err)) == (2, 1), err
    assert err[0].startswith("dr-bench: error: training diverged after ") and "lower the learning rate" in err[0]
    assert not out.exists()


def test_a_non_finite_evaluation_is_refused_as_divergence(tmp_path, monkeypatch):
    original = evaluation.Evaluator.evaluate

    def nan_returns(self, *args, **kwargs):
        result = original(self, *args, **kwargs)
        result.returns[:] = float("nan")
        return result

    monkeypatch.setattr(evaluation.Evaluator, "evaluate", nan_returns)
    with pytest.raises(ValueError, match="training diverged after 0 steps: the evaluation return is nan"):
        train(RunSpec(algo="reinforce", seed=1, **TINY), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunSpec, Path, dict]:
    spec = RunSpec(algo="reinforce", seed=1, **TINY)
    folder = tmp_path_factory.mktemp("finished") / "run"
    return spec, folder, train(spec, folder, progress=False)


def _copy(finished, tmp_path: Path) -> Path:
    shutil.copytree(finished[1], tmp_path / "run")
    return tmp_path / "run"


def test_a_finished_run_records_its_model_s_checksum(finished):
    spec, folder, metrics = finished
    assert len(metrics["model_sha256"]) == 64
    assert json.loads((folder / "metrics.json").read_text())["model_sha256"] == metrics["model_sha256"]


def test_a_finished_run_whose_model_was_deleted_is_rebuilt_from_its_last_checkpoint(finished, tmp_path, capsys):
    spec, _, metrics = finished
    folder = _copy(finished, tmp_path)
    model = (folder / "model.zip").read_bytes()
    (folder / "model.zip").unlink()
    (folder / "cross.json").write_text("{}")
    assert not is_complete(folder)  # a benchmark does not count it
    capsys.readouterr()
    assert train(spec, folder, progress=False) == metrics
    assert (folder / "model.zip").read_bytes() == model
    assert f"rebuilt {folder / 'model.zip'} from its last checkpoint" in capsys.readouterr().err
    assert is_complete(folder)
    for name in ("model.zip", "checkpoint.zip", "progress.json"):  # the record alone, as results/ commits it
        (folder / name).unlink()
    assert is_complete(folder)


@pytest.mark.parametrize("damage, named", [
    ("model", "model.zip does not match the checksum metrics.json records"),
    ("no checkpoint", "model.zip is missing and"),
])
def test_a_finished_run_with_a_changed_or_lost_model_is_refused_naming_the_file(finished, tmp_path, damage, named):
    spec = finished[0]
    folder = _copy(finished, tmp_path)
    if damage == "model":
        data = bytearray((folder / "model.zip").read_bytes())
        data[len(data) // 2] ^= 0xFF
        (folder / "model.zip").write_bytes(bytes(data))
    else:
        (folder / "model.zip").unlink()
        (folder / "checkpoint.zip").unlink()
    with pytest.raises(ValueError, match=named) as info:
        train(spec, folder, progress=False)
    assert str(folder) in str(info.value) and "\n" not in str(info.value)


def test_a_run_with_a_non_finite_score_is_neither_complete_nor_returned(finished, tmp_path):
    spec = finished[0]
    folder = _copy(finished, tmp_path)
    (folder / "cross.json").write_text("{}")
    metrics = json.loads((folder / "metrics.json").read_text())
    (folder / "metrics.json").write_text(json.dumps({**metrics, "final_eval_mean": float("nan")}))
    assert not is_complete(folder)
    with pytest.raises(ValueError, match="final_eval_mean is nan, not a finite score"):
        train(spec, folder, progress=False)


def test_a_benchmark_run_with_a_non_finite_score_is_a_failed_run_not_a_poisoned_folder(tmp_path):
    grid = Grid(configs=("lower", "upper"), algos=("reinforce",), backends=("mujoco",), seeds=(0,), episodes=2,
                eval_every=2, eval_episodes=1)
    out = tmp_path / "bench"
    first = run_benchmark(grid, out, executor="inline", progress=False)
    assert not first.failed
    metrics_path = out / "runs" / "upper_mujoco_reinforce_s0" / "metrics.json"
    metrics = json.loads(metrics_path.read_text())
    metrics_path.write_text(json.dumps({**metrics, "final_eval_mean": float("nan")}))  # what a NaN run left
    for _ in range(2):  # and again: the folder still reports
        again = run_benchmark(grid, out, executor="inline", progress=False)
        assert again.skipped == ["lower_mujoco_reinforce_s0"]
        assert "final_eval_mean is nan, not a finite score" in again.failed["upper_mujoco_reinforce_s0"]
        assert {r["config"] for r in again.summary} == {"lower"}
        assert "lower" in (out / "summary.md").read_text()


def test_report_names_a_run_folder_with_a_non_finite_score(finished, tmp_path, capsys):
    folder = _copy(finished, tmp_path)
    metrics = json.loads((folder / "metrics.json").read_text())
    (folder / "metrics.json").write_text(json.dumps({**metrics, "late_eval_mean": float("inf")}))
    code, err = _run(["report", str(folder), "--out", str(tmp_path / "table")], capsys)
    assert (code, err) == (2, [f"dr-bench: error: {folder}: late_eval_mean is inf, not a finite score (the run "
                               "diverged); leave the folder out"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_an_a2c_update_on_a_non_finite_loss_is_refused_where_the_engine_takes_nan_actions():
    env = gym.make("dr_bench/Hopper-v0", backend="pybullet")
    agent = make_agent("a2c", env, {"learning_rate": 1e9}, seed=0)
    with pytest.raises(ValueError, match=r"the training loss is nan after \d+ steps \(invalid values\)"):
        agent.learn(Budget(episodes=30))
    env.close()
