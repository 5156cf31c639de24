"""Calibration: the distance, the two collection modes, DROID and CMA-ES, the CLI and its bad input."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from dr_bench.calibration import (
    CalibrationSettings, ReplayObjective, RolloutObjective, WassersteinDistance, calibrate, wasserstein_1d,
)
from dr_bench.cli import main
from dr_bench.domain.parameters import SOURCE, TARGET, resolve_domain
from dr_bench.perf.calibration_speed import replay_speed
from dr_bench.rollout.collection import collect
from dr_bench.transitions.npz import Transitions, write_transitions

TRUE_TORSO = TARGET.torso_mass


@pytest.fixture(scope="module")
def real() -> Transitions:
    """A small 'real' dataset: the target domain on MuJoCo, smooth random actions (~90 transitions)."""
    return collect("mujoco", "target", "smooth", episodes=5, seed=0)


def run_cli(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


# ------------------------------------------------------------------------------------ distance
@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=40),
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=40),
)
def test_wasserstein_matches_scipy(u, v):
    assert wasserstein_1d(u, v) == pytest.approx(scipy.stats.wasserstein_distance(u, v), rel=1e-9, abs=1e-9)


def test_standardized_sum_matches_scipy():
    rng = np.random.default_rng(0)
    real = rng.normal([0, 5, -2], [1, 0.1, 3], size=(300, 3))
    for sim in (rng.normal([0.2, 5, -1], [1, 0.2, 3], size=(300, 3)), rng.normal(size=(117, 3))):  # equal, unequal n
        mean, std = real.mean(0), real.std(0)
        expected = sum(
            scipy.stats.wasserstein_distance((real[:, d] - mean[d]) / std[d], (sim[:, d] - mean[d]) / std[d])
            for d in range(3)
        )
        assert WassersteinDistance(real)(sim) == pytest.approx(expected, rel=1e-10)
    assert WassersteinDistance(real)(real) == 0.0


# ------------------------------------------------------------------------------------ replay
def test_replay_is_exact_at_the_truth_and_batching_changes_nothing(real):
    batched = ReplayObjective(real, "mujoco", CalibrationSettings())
    loop = ReplayObjective(real, "mujoco", CalibrationSettings(batched=False))
    probes = [TARGET, SOURCE, TARGET.replace(foot_mass=5.5)]
    try:
        d = batched(probes)
        np.testing.assert_allclose(d, loop(probes), atol=1e-9)
        for a, b in zip(batched.predict(probes), loop.predict(probes)):
            np.testing.assert_allclose(a, b, atol=1e-9)  # one mujoco.rollout over 3 models == 3 plain loops
    finally:
        batched.close()
        loop.close()
    assert d[0] < 1e-9 < 0.05 < d[1] and d[2] > 0.005
    assert batched.sim_steps == 2 * 3 * len(real) * 4  # counted in physics steps (frame skip 4)


def test_replay_on_each_engine(backend, real):
    data = real if backend == "mujoco" else collect(backend, "target", "smooth", episodes=3, seed=0)
    objective = ReplayObjective(data, backend, CalibrationSettings())
    try:
        at_truth, at_source = objective([TARGET, SOURCE])
    finally:
        objective.close()
    # Both replay exactly (PyBullet since its rotors are synced to N x hinge at each control step; before,
    # they were hidden state and rows in contact replayed off by up to ~0.3 rad/s).
    assert at_truth < 1e-9 < at_source


def test_replay_from_observations_only(real):
    obs_only = Transitions(real.observations, real.actions, real.next_observations, real.rewards, real.terminals,
                           real.timeouts, meta=dict(real.meta))
    objective = ReplayObjective(obs_only, "mujoco", CalibrationSettings())
    try:
        at_truth, at_source = objective([TARGET, SOURCE])
    finally:
        objective.close()
    assert at_truth < 0.2 * at_source  # velocities past the observation's clip are lost, so not exactly 0


# ------------------------------------------------------------------------------------ rollout
def test_rollout_common_random_numbers():
    data = collect("mujoco", "target", "smooth", episodes=20, seed=0)
    objective = RolloutObjective(data, "mujoco", CalibrationSettings(rollout_episodes=20))
    try:
        first = objective([TARGET, SOURCE])
        again = objective([TARGET, SOURCE])
    finally:
        objective.close()
    np.testing.assert_array_equal(first, again)  # same reset seeds, same policy noise
    assert first[0] < first[1]


def test_rollout_lockstep_equals_the_env_loop(real):
    lockstep = RolloutObjective(real, "mujoco", CalibrationSettings(rollout_episodes=4))
    env_loop = RolloutObjective(real, "mujoco", CalibrationSettings(rollout_episodes=4, batched=False))
    try:
        for a, b in zip(lockstep.simulate_many([TARGET, SOURCE]), env_loop.simulate_many([TARGET, SOURCE])):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, atol=1e-9)
    finally:
        lockstep.close()
        env_loop.close()
    assert lockstep.sim_steps == env_loop.sim_steps


# ------------------------------------------------------------------------------------ optimisers
@pytest.mark.parametrize(
    "method, budget",
    [("droid", {"iterations": 3, "lr": 0.5, "step": 0.05}), ("cmaes", {"iterations": 4, "transitions": 40})],
)
def test_method_moves_the_torso_toward_the_truth(real, method, budget):
    result = calibrate(real, method=method, parameters=("torso_mass",), settings=budget, seed=0)
    error0 = abs(SOURCE.torso_mass - TRUE_TORSO)
    assert abs(result.parameters["torso_mass"] - TRUE_TORSO) < 0.5 * error0
    assert result.distance < result.history[0]
    assert result.sim_steps > 0 and result.seconds > 0 and result.evaluations > 0
    record = result.as_dict()
    assert record["parameters"] == {"preset": "source", "torso_mass": result.parameters["torso_mass"]}
    assert record["cost"]["sim_steps"] == result.sim_steps and len(record["history"]) == len(result.history)


def test_droid_counts_its_simulations(real):
    result = calibrate(real, method="droid", settings={"iterations": 2, "difference": "forward"})
    # forward difference on 4 masses: nominal + 4 probes per iteration, the final iterate and the mean of the last
    # ones (the result "best" chooses among them all)
    assert result.evaluations == 2 * 5 + 2 and result.sim_steps == result.evaluations * len(real) * 4
    assert len(result.history) == 4 and len(result.trace) == 4 and result.distance == min(result.history)
    assert all(0.01 <= v <= 10 for v in result.parameters.values())


def test_droid_rollout_mode_runs(real):
    result = calibrate(real, method="droid", mode="rollout", parameters=("torso_mass",),
                       settings={"iterations": 1, "rollout_episodes": 2, "step": 0.2, "lr": 0.05})
    assert result.mode == "rollout" and len(result.history) == 3 and result.settings["policy"] == "smooth"


@pytest.mark.parametrize(
    "bad, expected",
    [
        ({"iterations": 0}, "iterations must be a positive integer"),
        ({"iterations": 2.5}, "iterations must be a positive integer"),
        ({"step": 0.0}, "step must be a positive number"),
        ({"step": -0.1}, "step must be a positive number"),
        ({"lr": 0}, "lr must be a positive number"),
        ({"lr": float("nan")}, "lr must be a positive number"),
        ({"sigma": -1}, "sigma must be a positive number"),
        ({"difference": "backward"}, "difference must be"),
        ({"popsize": 1}, "popsize must be >= 2"),
        ({"transitions": 0}, "transitions must be a positive integer"),
        ({"rollout_episodes": -3}, "rollout_episodes must be a positive integer"),
    ],
)
def test_bad_settings_refused(bad, expected):
    with pytest.raises(ValueError, match=expected):
        CalibrationSettings(**bad)


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        ({"method": "adam"}, "unknown calibration method"),
        ({"mode": "dream"}, "unknown calibration mode"),
        ({"backend": "ode"}, "unknown backend"),
        ({"parameters": ("wing_mass",)}, "cannot calibrate 'wing_mass'"),
        ({"parameters": ("action_delay",)}, "cannot calibrate 'action_delay'"),
        ({"parameters": ()}, "non-empty"),
        ({"settings": {"iterations": 0}}, "iterations must be a positive integer"),
        ({"settings": {"learning_rate": 1}}, "unknown calibration setting 'learning_rate'"),
        ({"start": "moon"}, "unknown domain"),
    ],
)
def test_bad_calibrate_arguments_refused(real, kwargs, expected):
    with pytest.raises(ValueError, match=expected):
        calibrate(real, **kwargs)


# ------------------------------------------------------------------------------------ CLI
@pytest.fixture(scope="module")
def real_file(real, tmp_path_factory):
    path = tmp_path_factory.mktemp("calib") / "real.npz"
    write_transitions(path, real)
    return path


def test_cli_writes_params_that_train_reads(real_file, tmp_path, capsys):
    from dr_bench.cli.common import domain_arg
    from dr_bench.training import RunSpec

    out = tmp_path / "params.json"
    rc = run_cli(["calibrate", "--real", str(real_file), "--method", "cmaes", "--iterations", "2",
                  "--transitions", "30", "--out", str(out), "--quiet"])
    assert rc == 0
    line = capsys.readouterr().out.strip().splitlines()
    assert len(line) == 1 and "physics steps" in line[0]
    report = json.loads(out.read_text())
    assert set(report["identified"]) == {"torso_mass", "thigh_mass", "leg_mass", "foot_mass"}
    assert report["cost"]["sim_steps"] > 0 and report["cost"]["seconds"] > 0 and report["history"]
    assert report["command"].startswith("dr-bench calibrate --real")
    domain = resolve_domain(domain_arg(str(out)))
    assert domain.torso_mass == pytest.approx(report["identified"]["torso_mass"])
    assert domain.joint_damping == SOURCE.joint_damping
    RunSpec(algo="ppo", backend="mujoco", train_domain=domain_arg(str(out)), timesteps=100)  # train accepts it


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--iterations", "0"], "iterations must be a positive integer"),
        (["--step", "-1"], "step must be a positive number"),
        (["--lr", "0"], "lr must be a positive number"),
        (["--parameters", "torso_mass,nose_mass"], "cannot calibrate 'nose_mass'"),
        (["--policy", "smooth"], "--policy applies to --mode rollout only"),
        (["--method", "adam"], "invalid choice"),
        (["--backend-option", "solver_iterations=50"], "unknown --backend-option solver_iterations for mujoco"),
        (["--backend-option", "threads"], "--backend-option takes KEY=VALUE"),
    ],
)
def test_cli_bad_input(real_file, tmp_path, capsys, extra, expected):
    out = tmp_path / "params.json"
    rc = run_cli(["calibrate", "--real", str(real_file), "--out", str(out), "--quiet", *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and expected in err[0], err
    assert not out.exists()


def test_cli_refuses_a_bad_transitions_file(real, tmp_path, capsys):
    arrays = {**real.arrays(), "meta": np.array("{}")}
    arrays["observations"] = arrays["observations"].copy()
    arrays["observations"][4, 2] = np.nan
    bad = tmp_path / "bad.npz"
    with open(bad, "wb") as handle:
        np.savez(handle, **arrays)
    out = tmp_path / "params.json"
    rc = run_cli(["calibrate", "--real", str(bad), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "non-finite value" in err[0] and "row 4" in err[0]
    assert not out.exists()
    rc = run_cli(["calibrate", "--out", str(out)])
    assert rc == 2 and "--real is required" in capsys.readouterr().err


def test_bench(real, real_file, tmp_path, capsys):
    result = replay_speed(real, repeats=1, candidates=3)
    assert result["steps_per_s"]["batched"] > 0 and result["steps_per_s"]["loop"] > 0
    assert result["max_abs_difference"] < 1e-9 and result["ratio"] > 0
    out = tmp_path / "speed.json"
    assert run_cli(["perf", "calibration", "--real", str(real_file), "--repeats", "1", "--out", str(out)]) == 0
    assert "ratio" in capsys.readouterr().out and json.loads(out.read_text())["ratio"] > 0


def _with(real: Transitions, **arrays) -> Transitions:
    return dataclasses.replace(real, **arrays)


def _first(real: Transitions, n: int) -> Transitions:
    """The first ``n`` rows, the last one ending the episode there."""
    cut = {f.name: None if getattr(real, f.name) is None else getattr(real, f.name)[:n]
           for f in dataclasses.fields(real) if f.name != "meta"}
    cut["timeouts"] = cut["timeouts"].copy()
    cut["timeouts"][-1] = not cut["terminals"][-1]
    return dataclasses.replace(real, **cut)


@pytest.mark.parametrize("make, reason", [
    (lambda r: _first(r, 2), "too few to identify anything: 2 transitions in 1 episode(s)"),
    (lambda r: _first(r, r.episode_bounds()[0][1]), "transitions in 1 episode(s)"),
    (lambda r: _with(r, qpos=np.full_like(r.qpos, 1e300)), "too wild to identify anything: qpos holds 1e+300, beyond the bound 1000 at row 0"),
    (lambda r: _with(r, next_qvel=np.where(np.arange(len(r))[:, None] == 7, np.nan, r.next_qvel)),
     "next_qvel holds a non-finite value at row 7"),
    (lambda r: _with(r, observations=r.observations * 1e6), "observations holds"),
])
def test_data_too_few_or_too_wild_are_refused_with_the_reason(real, make, reason):
    with pytest.raises(ValueError, match=re.escape(reason)):
        calibrate(make(real), settings={"iterations": 1})


def test_cli_refuses_two_transitions_in_one_line(real, tmp_path, capsys):
    write_transitions(tmp_path / "two.npz", _first(real, 2))
    capsys.readouterr()
    assert run_cli(["calibrate", "--real", str(tmp_path / "two.npz"), "--out", str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "too few to identify anything: 2 transitions" in err[0], err
    assert not (tmp_path / "p.json").exists()
