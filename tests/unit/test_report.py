"""Run summaries over seeds (dr-bench report) and the agents command."""

from __future__ import annotations

import csv
import json
import math

import pytest

from dr_bench.cli import main
from dr_bench.experiments.tables import interval, load_runs, summarize
from dr_bench.training import RunSpec, train


def test_interval_is_the_student_t_interval():
    row = interval([1.0, 2.0, 3.0])
    assert row["mean"] == 2.0 and row["std"] == 1.0
    # t_{0.975, 2} = 4.302653; half-width = t * s / sqrt(n)
    assert row["ci_high"] - 2.0 == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)
    assert math.isnan(interval([5.0])["std"])


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for seed in (0, 1):
        train(RunSpec(algo="reinforce", backend="mujoco", episodes=3, seed=seed, eval_every=1, eval_episodes=2),
              root / f"s{seed}", progress=False)
    (root / "unfinished").mkdir()
    return root


def test_report_groups_seeds_and_writes_every_output(two_runs, tmp_path, capsys):
    records = load_runs(sorted(two_runs.iterdir()))
    assert len(records) == 2  # the unfinished folder is skipped
    rows = summarize(records, ["algo", "backend"])
    assert len(rows) == 1 and rows[0]["n"] == 2 and rows[0]["seeds"] == [0, 1]
    assert rows[0]["mean"] == pytest.approx(sum(r.metrics["final_eval_mean"] for r in records) / 2)
    prefix = tmp_path / "out" / "t"
    assert main(["report", *map(str, sorted(two_runs.iterdir())), "--by", "algo,backend", "--out", str(prefix)]) == 0
    for suffix in (".md", ".json", "_curves.csv", ".png"):
        assert prefix.with_name("t" + suffix).stat().st_size > 0
    curve_rows = list(csv.DictReader(open(prefix.with_name("t_curves.csv"))))
    assert len(curve_rows) == sum(len(r.curve) for r in records)
    assert json.loads(prefix.with_name("t.json").read_text())["rows"][0]["n"] == 2


@pytest.mark.parametrize("option, value", [("--by", "algo,bogus_field"), ("--panel", "bogus"),
                                           ("--by", "config.bogus")])
def test_report_refuses_a_field_no_run_has_and_writes_nothing(two_runs, tmp_path, capsys, option, value):
    runs = [str(p) for p in sorted(two_runs.iterdir())]
    assert main(["report", *runs, option, value, "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"dr-bench: error: {option}: no run has the field {value.split(',')[-1]!r}")
    assert not list(tmp_path.iterdir())
    # a field some runs hold, even where it is null for all (an episode budget's timesteps), groups them
    assert main(["report", *runs, "--by", "algo,timesteps", "--panel", "seed", "--out", str(tmp_path / "t")]) == 0


def test_report_without_finished_runs_is_one_clear_error(tmp_path, capsys):
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "finished run" in err[0]
    assert not list(tmp_path.glob("x*"))


def test_agents_lists_every_algorithm_with_its_settings(capsys):
    assert main(["agents"]) == 0
    out = capsys.readouterr().out
    for name in ("reinforce", "a2c", "ppo", "baseline = 'none'", "entropy_coef = 0.25"):
        assert name in out


def test_agents_bench_refuses_a_budget_below_one_rollout(capsys):
    assert main(["perf", "agents", "--timesteps", "10"]) == 2
    assert "timesteps must be >= 512" in capsys.readouterr().err
