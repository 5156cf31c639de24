"""The benchmark grid: outputs, re-runs, crashes, both executors, the tables' statistics, tune, bad input.

Every training here is tiny (REINFORCE, 2 episodes); a run on the local pool or Ray is a fresh process
(a few seconds of imports), so the grids are kept to one or two runs.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
from pathlib import Path

import pytest
from scipy import stats

from dr_bench.cli import main
from dr_bench.experiments.benchmark import _StatusFile, run_benchmark
from dr_bench.experiments.executors import LocalExecutor, ray_available
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.scenarios import SCENARIOS
from dr_bench.experiments.grid import (
    DroidSetup, Grid, RunKey, calibration_of, calibration_path, read_domain_file, run_folder,
)
from dr_bench.experiments.benchmark_report import CURVE_COLUMNS, write_reports
from dr_bench.experiments.tasks import SMALL_FILES
from dr_bench.experiments.quickstart import committed_benchmark
from dr_bench.experiments.tune import run_tune
from dr_bench.experiments.tune_spec import TuneSpec
from dr_bench.perf.pool_speed import bench_pool

REPO = Path(__file__).resolve().parents[2]
TINY = dict(algos=("reinforce",), backends=("mujoco",), seeds=(0,), episodes=2, eval_every=2, eval_episodes=2)


def _curve_points(folder: Path) -> list[tuple[str, ...]]:
    with open(folder / "curve.csv") as handle:
        return [(r["episodes"], r["timesteps"], r["eval_mean"], r["eval_std"]) for r in csv.DictReader(handle)]


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    """lower + droid on the local pool, with droid's run folder corrupted so that it crashes the first time."""
    root = tmp_path_factory.mktemp("grid")
    params = root / "params.json"
    params.write_text(json.dumps({"parameters": {"preset": "source", "torso_mass": 3.3}}))
    grid = Grid(configs=("lower", "droid"), **TINY)
    droid = RunKey("droid", "mujoco", "reinforce", 0)
    broken = run_folder(root / "out", droid)
    broken.mkdir(parents=True)
    (broken / "spec.json").write_text(json.dumps(grid.run_spec(droid, read_domain_file(params)).as_dict()))
    (broken / "checkpoint.zip").write_bytes(b"not a checkpoint")
    (broken / "progress.json").write_text("{}")
    first = run_benchmark(grid, root / "out", workers=2, progress=False, droid_params={"mujoco": params})
    return root, grid, params, first


def test_a_crashed_run_is_reported_and_the_others_finish(local_grid):
    root, _, _, first = local_grid
    assert first.ran == ["lower_mujoco_reinforce_s0"]
    assert list(first.failed) == ["droid_mujoco_reinforce_s0"] and "corrupt" in first.failed["droid_mujoco_reinforce_s0"]
    out = root / "out"
    status = json.loads((out / "benchmark.json").read_text())["runs"]
    assert status["lower_mujoco_reinforce_s0"]["status"] == "ok" and status["droid_mujoco_reinforce_s0"]["status"] == "failed"
    assert "corrupt" in (out / "runs" / "droid_mujoco_reinforce_s0" / "error.txt").read_text()
    assert [r["config"] for r in first.summary if r["score"] == "late"] == ["lower"]  # the tables hold what finished


def test_grid_writes_curves_table_plot_and_reruns_only_what_is_missing(local_grid):
    root, grid, params, _ = local_grid
    out = root / "out"
    broken = out / "runs" / "droid_mujoco_reinforce_s0"
    for name in ("checkpoint.zip", "progress.json"):
        (broken / name).unlink()  # the cause of the crash is gone: the same command retries it
    second = run_benchmark(grid, out, workers=2, progress=False, droid_params={"mujoco": params})
    assert second.ran == ["droid_mujoco_reinforce_s0"] and second.skipped == ["lower_mujoco_reinforce_s0"]
    assert not second.failed and not (broken / "error.txt").exists()
    third = run_benchmark(grid, out, workers=2, progress=False)
    assert third.ran == [] and sorted(third.skipped) == sorted(k.name for k in grid.runs())

    with open(out / "curves.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == CURVE_COLUMNS
    assert {(r["config"], r["episodes"]) for r in rows} == {("lower", "0"), ("lower", "2"), ("droid", "0"), ("droid", "2")}
    summary = {r["config"]: r for r in third.summary}
    assert set(summary) == {"lower", "droid"}
    assert summary["lower"]["cross_backend"] == "pybullet" and math.isfinite(summary["lower"]["cross_mean"])
    cross = json.loads((out / "runs" / "lower_mujoco_reinforce_s0" / "cross.json").read_text())
    assert cross["pybullet"]["episodes"] == 2
    assert (out / "curves_reinforce.png").stat().st_size > 10_000
    assert "| reinforce | mujoco | droid |" in (out / "summary.md").read_text()
    spec = json.loads((broken / "spec.json").read_text())
    assert spec["train_domain"] == {"preset": "source", "torso_mass": 3.3} and spec["eval_domain"] == "target"
    cached = json.loads((out / "calibration" / "mujoco.json").read_text())
    assert cached["domain"] == {"preset": "source", "torso_mass": 3.3}


def test_a_runs_record_is_enough_and_a_missing_run_is_pending_again(local_grid, tmp_path):
    """A clean clone holds each finished run's record (the small files, committed) but no model or checkpoint:
    those runs count as done, and a run whose folder is gone is pending until it has run again."""
    root, grid, _, _ = local_grid
    out = tmp_path / "out"
    shutil.copytree(root / "out", out)
    for folder in (out / "runs").iterdir():
        for path in folder.iterdir():
            if path.name not in SMALL_FILES:
                shutil.rmtree(path) if path.is_dir() else path.unlink()
    shutil.rmtree(out / "runs" / "lower_mujoco_reinforce_s0")
    status = _StatusFile(out, grid, {}, grid.runs(), ["droid_mujoco_reinforce_s0"])
    assert status.runs["lower_mujoco_reinforce_s0"] == {"status": "pending"}
    assert "final_eval_mean" in status.runs["droid_mujoco_reinforce_s0"]  # an ok run keeps its figure
    again = run_benchmark(grid, out, workers=1, progress=False)
    assert again.ran == ["lower_mujoco_reinforce_s0"] and again.skipped == ["droid_mujoco_reinforce_s0"]
    runs = json.loads((out / "benchmark.json").read_text())["runs"]
    assert {name: r["status"] for name, r in runs.items()} == {k.name: "ok" for k in grid.runs()}
    assert {r["config"] for r in again.summary} == {"lower", "droid"}


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_git_keeps_a_runs_record_and_ignores_its_model():
    """results/ commits each finished run's small files (a grid spans sessions that share only git)."""
    folder = "results/benchmark_1m/runs/lower_mujoco_ppo_s0"
    paths = [f"{folder}/{name}" for name in SMALL_FILES] + [f"{folder}/model.zip", f"{folder}/checkpoint.zip",
                                                             f"{folder}/progress.json", f"{folder}/zoo/x.yml"]
    done = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=REPO, capture_output=True, text=True)
    assert set(done.stdout.split()) == set(paths[len(SMALL_FILES):])


@pytest.mark.skipif(not ray_available(), reason="ray is not installed (pip install 'dr-bench[ray]')")
def test_ray_executor_gives_the_local_pool_results(local_grid, tmp_path):
    root, _, _, _ = local_grid
    grid = Grid(configs=("lower",), **TINY)
    report = run_benchmark(grid, tmp_path / "ray", executor="ray", workers=2, progress=False)
    assert report.ran == ["lower_mujoco_reinforce_s0"] and not report.failed
    name = "runs/lower_mujoco_reinforce_s0"
    assert _curve_points(tmp_path / "ray" / name) == _curve_points(root / "out" / name)
    assert json.loads((tmp_path / "ray" / name / "cross.json").read_text()) == \
        json.loads((root / "out" / name / "cross.json").read_text())


def test_local_pool_reports_a_dead_worker_and_an_exception_and_goes_on():
    with LocalExecutor(2) as ex:
        ex.submit("dies", "os:_exit", 3)
        ex.submit("raises", "math:sqrt", -1.0)
        ex.submit("works", "math:sqrt", 4.0)
        outcomes = dict(ex.results())
    assert not outcomes["dies"].ok and "exit code 3" in outcomes["dies"].error
    assert not outcomes["raises"].ok and outcomes["raises"].error == "ValueError: math domain error"
    assert outcomes["works"].ok and outcomes["works"].value == 2.0


def test_pool_speed_alternates_rounds_and_reports_the_median_ratio(tmp_path):
    out = tmp_path / "pool.json"
    result = bench_pool(runs=2, timesteps=64, algo="reinforce", workers=2, rounds=2, out=out, echo=lambda _: None)
    assert json.loads(out.read_text()) == result
    assert len(result["per_round"]) == 2 and len(result["ratios"]) == 2
    for row in result["per_round"]:
        assert len(row["pool"]["cpu_per_run"]) == 2 and row["sequential"]["seconds"] > 0
        assert row["ratio"] == pytest.approx(row["pool"]["seconds"] / row["sequential"]["seconds"], abs=1e-3)
    assert min(result["ratios"]) <= result["ratio"] <= max(result["ratios"])
    assert result["best_possible_ratio"] == pytest.approx(result["cpu_inflation"] / 2, abs=1e-3)


def test_summary_is_mean_and_t_interval_over_seeds(tmp_path):
    grid = Grid(configs=("udr",), backends=("pybullet",), algos=("a2c",), seeds=(0, 1, 2), episodes=10)
    finals, crosses = [100.0, 130.0, 190.0], [50.0, 60.0, 40.0]
    for seed, final, other in zip(grid.seeds, finals, crosses):
        folder = run_folder(tmp_path, RunKey("udr", "pybullet", "a2c", seed))
        folder.mkdir(parents=True)
        (folder / "spec.json").write_text(json.dumps(grid.run_spec(RunKey("udr", "pybullet", "a2c", seed)).as_dict()))
        (folder / "metrics.json").write_text(json.dumps({"final_eval_mean": final, "timesteps": 500, "episodes": 10}))
        (folder / "curve.csv").write_text("episodes,timesteps,wall_seconds,eval_mean,eval_std\n"
                                          f"0,0,0.1,10,1\n10,500,1.0,{final},2\n")
        (folder / "cross.json").write_text(json.dumps({"mujoco": {"return_mean": other}}))
    write_reports(tmp_path, grid)
    with open(tmp_path / "summary.csv") as handle:
        (row,) = [r for r in csv.DictReader(handle) if r["score"] == "final"]
    mean, sem = sum(finals) / 3, stats.sem(finals)
    half = stats.t.ppf(0.975, 2) * sem
    assert float(row["target_mean"]) == pytest.approx(mean, abs=1e-3)
    assert float(row["target_ci_low"]) == pytest.approx(mean - half, abs=1e-3)
    assert float(row["target_ci_high"]) == pytest.approx(mean + half, abs=1e-3)
    assert row["cross_backend"] == "mujoco" and float(row["cross_mean"]) == pytest.approx(50.0)
    assert row["of_upper"] == ""  # no upper bound in this folder
    assert (tmp_path / "curves_a2c.png").is_file()


def test_summary_gives_each_configurations_share_of_the_upper_bound(tmp_path):
    grid = Grid(configs=("lower", "upper"), backends=("mujoco",), algos=("a2c",), seeds=(0, 1, 2), episodes=10)
    finals = {"lower": [1000.0, 1200.0, 800.0], "upper": [2000.0, 2200.0, 1800.0]}
    for key in grid.runs():
        folder = run_folder(tmp_path, key)
        folder.mkdir(parents=True)
        final = finals[key.config][key.seed]
        (folder / "spec.json").write_text(json.dumps(grid.run_spec(key).as_dict()))
        (folder / "metrics.json").write_text(json.dumps({"final_eval_mean": final, "timesteps": 500, "episodes": 10}))
        (folder / "curve.csv").write_text(f"episodes,timesteps,wall_seconds,eval_mean,eval_std\n10,500,1.0,{final},2\n")
        (folder / "cross.json").write_text(json.dumps({"pybullet": {"return_mean": 10.0}}))
    write_reports(tmp_path, grid)
    with open(tmp_path / "summary.csv") as handle:
        rows = {r["config"]: r for r in csv.DictReader(handle) if r["score"] == "final"}
    assert float(rows["lower"]["of_upper"]) == pytest.approx(0.5)
    assert float(rows["lower"]["of_upper_ci_low"]) <= 0.5 <= float(rows["lower"]["of_upper_ci_high"])
    assert rows["upper"]["of_upper"] == ""
    assert "| a2c | mujoco | lower | 0.50 |" in (tmp_path / "summary.md").read_text()
    with open(tmp_path / "improvement.csv") as handle:
        pairs = {(r["config"], r["over"]): float(r["p"]) for r in csv.DictReader(handle) if r["score"] == "final"}
    assert pairs == {("upper", "lower"): 1.0, ("lower", "upper"): 0.0}  # every upper run beats every lower run


def test_tune_grid_and_optuna_report_the_best_setting(tmp_path):
    base = dict(algos=("reinforce",), seeds=(0,), episodes=2, eval_every=2, eval_episodes=1)
    tune = TuneSpec(stages=({"learning_rate": (1e-3, 1e-2)}, {"phi": (0.25,)}), **base)
    report = run_tune(tune, tmp_path / "grid", executor="inline", progress=False)
    assert report.ran == 3 and not report.failed
    lr_rows = [r for r in report.trials if r["stage"] == 0]
    best_lr = max(lr_rows, key=lambda r: r["mean"])["setting"]["learning_rate"]
    assert report.best["reinforce"]["setting"]["learning_rate"] == best_lr
    assert [r["setting"] for r in report.trials if r["stage"] == 1] == [{"learning_rate": best_lr, "phi": 0.25}]
    phi_run = next((tmp_path / "grid" / "runs" / "reinforce").glob("*phi=0.25*_s0"))
    spec = json.loads((phi_run / "spec.json").read_text())
    assert spec["randomizer"]["spreads"]["thigh_mass"] == 0.25 and spec["eval_domain"] == "target"
    assert "| reinforce |" in (tmp_path / "grid" / "tune.md").read_text()
    assert run_tune(tune, tmp_path / "grid", executor="inline", progress=False).ran == 0  # resumes, runs nothing

    optuna_tune = TuneSpec(stages=({"learning_rate": (1e-3, 1e-2)},), search="optuna", trials=2, **base)
    report = run_tune(optuna_tune, tmp_path / "optuna", executor="inline", progress=False)
    assert len(report.trials) == 2 and report.best["reinforce"]["n"] == 1


def _one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dr-bench: error:"), lines
    return lines[0]


@pytest.mark.parametrize(
    "args, message",
    [
        (["benchmark", "--configs", "lower,best", "--episodes", "2"], "unknown configuration 'best'"),
        (["benchmark", "--phi", "1.5", "--episodes", "2"], "must be a number in (0, 1)"),
        (["benchmark", "--phi", "0", "--episodes", "2"], "must be a number in (0, 1)"),
        (["benchmark", "--episodes", "0"], "--episodes must be a positive integer"),
        (["benchmark", "--timesteps", "-5"], "--timesteps must be a positive integer"),
        (["benchmark"], "give exactly one budget"),
        (["benchmark", "--backends", "mujoco,ode", "--episodes", "2"], "unknown backend 'ode'"),
        (["benchmark", "--episodes", "2", "--eval-every", "0"], "--eval-every must be a positive integer"),
        (["benchmark", "--episodes", "2", "--ray-address", "auto"], "--ray-address needs --executor ray"),
        (["benchmark", "--episodes", "2", "--droid-params", "mujoco={tmp}/none.json"], "does not exist"),
        (["benchmark", "--episodes", "2", "--calib-set", "iterations=0"], "iterations must be a positive integer"),
        (["benchmark", "--configs", "droid", "--episodes", "2", "--calib-policy", "bogus"],
         "calibration policy 'bogus' is neither random nor smooth nor a model file"),
        (["tune", "--algos", "ppo", "--param", "phi=0.5,1.2", "--episodes", "2"], "must be a number in (0, 1)"),
        (["tune", "--param", "wingspan=1,2", "--episodes", "2"], "unknown a2c config key(s) wingspan"),
        (["tune", "--algos", "sac", "--episodes", "2"], "unknown algorithm 'sac'"),
        (["quickstart", "--seeds", "0,-1"], "--seeds: seeds must be integers from 0"),
        (["quickstart", "--backends", "mujoco,bullet"], "unknown backend 'bullet'"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args] + ["--out", str(out), "--quiet"]
    assert main(argv) == 2
    assert message in _one_error_line(capsys)
    assert not out.exists()


def test_a_folder_with_other_settings_is_refused(local_grid, capsys):
    root, _, _, _ = local_grid
    assert main(["benchmark", "--configs", "lower", "--backends", "mujoco", "--algos", "reinforce", "--seeds", "0",
                 "--episodes", "4", "--eval-every", "2", "--eval-episodes", "2", "--out", str(root / "out"),
                 "--quiet"]) == 2
    assert "holds a benchmark with other settings (episodes 2 there, 4 here" in _one_error_line(capsys)


def test_benchmark_rerun_leaves_one_recording_per_run(tmp_path):
    from dr_bench.recording import read_recording

    grid = Grid(configs=("lower", "upper"), **TINY)
    report = run_benchmark(grid, tmp_path / "out", workers=2, progress=False, rerun=True)
    assert not report.failed
    for key in grid.runs():
        episodes = read_recording(run_folder(tmp_path / "out", key) / "eval.rrd")
        assert [e.root for e in episodes] == ["eval"] * grid.eval_episodes


def test_droid_rollout_is_the_seed_reports_procedure_with_its_own_cache(tmp_path):
    grid = Grid(configs=("droid", "droid-rollout"), backends=("mujoco",), timesteps=1000)
    assert calibration_of(grid, "droid").mode == "replay"
    assert calibration_of(grid, "droid-rollout").mode == "rollout"
    assert calibration_path(tmp_path, "mujoco", "droid").name == "mujoco.json"
    assert calibration_path(tmp_path, "mujoco", "droid-rollout").name == "mujoco_rollout.json"
    spec = grid.run_spec(grid.runs()[1], {"preset": "source", "torso_mass": 3.4})
    assert spec.train_domain == {"preset": "source", "torso_mass": 3.4}


def test_a_calibration_policy_may_be_an_rl_zoo3_folder(tmp_path):
    assert DroidSetup(policy=str(tmp_path)).policy == str(tmp_path)  # a folder is a model (load_agent reads it)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Grid(episodes=0), "episodes must be a positive integer"),
        (lambda: Grid(episodes=2, eval_every=0), "eval_every must be a positive integer"),
        (lambda: Grid(), "give exactly one budget: timesteps or episodes"),
        (lambda: TuneSpec(episodes=2, trials=0), "trials must be a positive integer"),
        (lambda: bench_pool(rounds=0, out=None), "rounds must be a positive integer"),
    ],
)
def test_library_errors_name_parameters_not_options(make, message):
    with pytest.raises(ValueError) as raised:
        make()
    assert str(raised.value).startswith(message) and "--" not in str(raised.value)


def test_old_task_targets_still_resolve():
    from dr_bench.experiments import tasks
    from dr_bench.experiments.executors import resolve

    assert resolve("dr_bench.experiments.benchmark:execute_run") is tasks.execute_run
    assert resolve("dr_bench.experiments.benchmark:execute_calibration") is tasks.execute_calibration
    assert resolve(tasks.RUN_TASK) is tasks.execute_run


@pytest.mark.parametrize("command, cls", [("benchmark", Grid), ("tune", TuneSpec)])
def test_options_come_from_the_configuration_fields(command, cls):
    import argparse
    import dataclasses

    from dr_bench.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    options = {a.dest: a for a in sub.choices[command]._actions}
    for f in dataclasses.fields(cls):
        if f.name in ("algo_config", "calibration", "stages"):
            continue
        option = options[f.name]
        default = f.default
        assert option.default == (",".join(map(str, default)) if isinstance(default, tuple) else default), f.name
        assert option.help == f.metadata["help"].replace("%", "%%")


def test_a_folder_gains_the_settings_of_configurations_that_join_it(tmp_path):
    from dr_bench.experiments.grid import Grid, check_folder
    from dr_bench.io import atomic_write_json

    bounds = Grid(configs=("lower", "upper"), backends=("mujoco",), timesteps=1000)
    assert "phi" not in bounds.settings() and "calibration" not in bounds.settings()
    atomic_write_json(tmp_path / "benchmark.json", {"settings": bounds.settings()})
    udr = Grid(configs=("udr",), backends=("mujoco",), timesteps=1000, phi=0.25)
    merged = check_folder(tmp_path, "benchmark", udr.settings(), "benchmark.json", merge=True)
    assert merged["phi"] == 0.25
    atomic_write_json(tmp_path / "benchmark.json", {"settings": merged})
    with pytest.raises(ValueError, match="phi 0.25 there, 0.75 here"):
        check_folder(tmp_path, "benchmark", Grid(configs=("udr",), backends=("mujoco",), timesteps=1000,
                                                 phi=0.75).settings(), "benchmark.json", merge=True)
    with pytest.raises(ValueError, match="timesteps"):
        check_folder(tmp_path, "benchmark", Grid(configs=("lower",), backends=("mujoco",), timesteps=2000).settings(),
                     "benchmark.json", merge=True)
    # benchmark.json's grid says what the folder holds: each call's lists join those before
    _StatusFile(tmp_path, bounds, bounds.settings(), bounds.runs(), []).save()
    later = Grid(configs=("udr", "lower"), backends=("pybullet",), seeds=(0, 3), timesteps=1000, phi=0.25)
    _StatusFile(tmp_path, later, merged, later.runs(), []).save()
    grid = json.loads((tmp_path / "benchmark.json").read_text())["grid"]
    assert (grid["configs"], grid["backends"], grid["seeds"]) == (["lower", "upper", "udr"], ["mujoco", "pybullet"],
                                                                  [0, 1, 2, 3])


def test_udr_torso_scores_tuning_record_and_resolved_hyperparameters(tmp_path):
    """udr-torso randomizes all four masses; every score is in the tables; a named tuning is checked and its
    seeds' overlap stated; a run trained with other resolved hyperparameters makes the folder refuse."""
    tune_dir = tmp_path / "tune"
    tune_dir.mkdir()
    (tune_dir / "tune.json").write_text(json.dumps({"tune": {"seeds": [0, 100], "backend": "mujoco"},
                                                    "best": {"reinforce": {"setting": {"phi": 0.25}}}}))
    grid = Grid(configs=("udr-torso",), phi=0.25, eval_every_timesteps=20, **TINY)
    out = tmp_path / "out"
    report = run_benchmark(grid, out, executor="inline", progress=False, tuned_in=[tune_dir])
    assert not report.failed
    spec = json.loads((run_folder(out, RunKey("udr-torso", "mujoco", "reinforce", 0)) / "spec.json").read_text())
    assert set(spec["randomizer"]["spreads"]) == {"torso_mass", "thigh_mass", "leg_mass", "foot_mass"}
    assert spec["eval_every_timesteps"] == 20
    with open(out / "summary.csv") as handle:
        assert [r["score"] for r in csv.DictReader(handle)] == ["late", "final"]
    summary = (out / "summary.md").read_text()
    assert "## Primary score `late`" in summary and "its seeds [0] are also reported here" in summary
    with pytest.raises(ValueError, match="chose phi 0.5, but the grid's phi is 0.25"):
        (tune_dir / "tune.json").write_text(json.dumps({"tune": {"seeds": [100]},
                                                        "best": {"reinforce": {"setting": {"phi": 0.5}}}}))
        run_benchmark(grid, out, executor="inline", progress=False, tuned_in=[tune_dir])
    metrics_path = run_folder(out, RunKey("udr-torso", "mujoco", "reinforce", 0)) / "metrics.json"
    metrics = json.loads(metrics_path.read_text())
    assert metrics["hyperparameters"] == grid.hyperparameters()["reinforce"]
    metrics["hyperparameters"]["learning_rate"] = 0.5
    metrics_path.write_text(json.dumps(metrics))
    with pytest.raises(ValueError, match="records other reinforce hyperparameters .*learning_rate differ"):
        run_benchmark(grid, out, executor="inline", progress=False)


def test_quickstart_calibrates_with_its_spread_and_shows_the_committed_table(tmp_path, capsys):
    assert main(["quickstart", "--backends", "mujoco", "--seeds", "0,1", "--no-diagnosis", "--out",
                 str(tmp_path / "qs")]) == 0
    out = capsys.readouterr().out
    assert "trains no policy" in out and "torso" in out and "over 2 data seeds" in out
    record = json.loads((tmp_path / "qs" / "quickstart.json").read_text())
    torso = record["calibration"]["mujoco"]["torso_mass"]
    assert len(torso["per_seed"]) == 2 and torso["std"] > 0
    assert abs(torso["mean"] / torso["truth"] - 1) < 0.05  # DROID finds the seed report's torso
    markdown = (tmp_path / "qs" / "quickstart.md").read_text()  # all it printed, as Markdown
    assert "trains no policy" in markdown and "- mujoco: torso" in markdown and "3. " in markdown
    table = committed_benchmark(REPO / "results")
    assert table is not None and "IQM [95 % CI]" in table[1][0] and len(table[1]) > 2


def test_multi_scenario_diagnosed_configurations_train_on_the_diagnosis_fix(tmp_path):
    """On the multi scenario the diagnosed runs train on the fix the diagnosis wrote (beside its report and
    data), diagnosed-dr randomizes over the widened intervals, and every run is evaluated on the scenario's
    target."""
    grid = Grid(configs=("lower", "diagnosed", "diagnosed-dr"), scenario="multi", dr_widen=2.0,
                calibration=DroidSetup(episodes=40), **TINY)
    out = tmp_path / "out"
    report = run_benchmark(grid, out, executor="inline", progress=False)
    assert not report.failed, report.failed
    fix = json.loads((out / "diagnosis" / "mujoco_fix.json").read_text())
    assert (out / "diagnosis" / "mujoco_report.json").is_file() and (out / "diagnosis" / "mujoco_real.npz").is_file()
    target = resolve_domain(SCENARIOS["multi"].target)
    spec = lambda config: json.loads((run_folder(out, RunKey(config, "mujoco", "reinforce", 0)) / "spec.json").read_text())  # noqa: E731
    assert spec("lower")["eval_domain"] == SCENARIOS["multi"].target and spec("lower")["train_domain"] == "source"
    assert spec("diagnosed")["train_domain"] == fix["domain"] and spec("diagnosed").get("randomizer") is None
    named = set(fix["effects"])
    assert {"actuator_gain", "action_delay"} <= named  # the diagnosis names effects no mass stands in for
    assert abs(fix["domain"]["actuator_gain"] - target.actuator_gain) < 0.05 and fix["domain"]["action_delay"] == 1
    bounds = spec("diagnosed-dr")["randomizer"]["bounds"]
    for name, (low, high) in fix["intervals"].items():
        value = fix["domain"][name]
        assert bounds[name][0] <= low <= value <= high <= bounds[name][1]
    assert json.loads((out / "benchmark.json").read_text())["settings"]["scenario"] == "multi"
