"""``dr-bench collect``: a valid transitions file on every engine; bad input is one line, exit 2, no file."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from dr_bench.cli import main
from dr_bench.diagnosis.suite import observation_only
from dr_bench.rollout.sensor_noise import add_sensor_noise
from dr_bench.transitions.npz import read_transitions


def run_cli(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse usage errors
        return int(exc.code)


def test_collect_writes_a_valid_file(tmp_path, backend, capsys):
    out = tmp_path / "real.npz"
    rc = run_cli(["collect", "--backend", backend, "--domain", "target", "--policy", "smooth", "--episodes", "2",
                  "--seed", "3", "--out", str(out), "--quiet"])
    assert rc == 0
    summary = capsys.readouterr().out.strip().splitlines()
    assert len(summary) == 1 and "2 episodes" in summary[0] and str(out) in summary[0]
    data = read_transitions(out)
    assert data.has_state and len(data.episode_bounds()) == 2
    assert data.meta["backend"] == backend and data.meta["policy"] == "smooth" and data.meta["seed"] == 3
    assert data.meta["command"].startswith("dr-bench collect --backend " + backend)
    assert data.meta["domain"]["torso_mass"] == pytest.approx(3.53429174)


def test_no_termination_runs_every_episode_to_its_time_limit(tmp_path, backend):
    out = tmp_path / "long.npz"
    assert run_cli(["collect", "--backend", backend, "--policy", "random", "--episodes", "2", "--max-episode-steps",
                    "150", "--no-termination", "--out", str(out), "--quiet"]) == 0
    data = read_transitions(out)
    assert [b - a for a, b in data.episode_bounds()] == [150, 150]
    assert data.meta["terminate_when_unhealthy"] is False and "--no-termination" in data.meta["command"]
    assert data.qpos[:, 1].min() < 0.7  # the random hopper fell and the episode ran on (healthy z > 0.7)


def test_domain_file_and_effects_reach_meta_and_change_the_data(tmp_path):
    domain = tmp_path / "domain.json"
    domain.write_text(json.dumps({"parameters": {"preset": "source", "foot_mass": 5.5}}))
    base, changed = tmp_path / "base.npz", tmp_path / "changed.npz"
    common = ["collect", "--domain", str(domain), "--policy", "smooth", "--episodes", "2", "--seed", "0", "--quiet"]
    assert run_cli([*common, "--out", str(base)]) == 0
    assert run_cli([*common, "--effect", "joint_armature=2.0", "--effect", "actuator_gain=0.8", "--out", str(changed)]) == 0
    a, b = read_transitions(base), read_transitions(changed)
    assert a.meta["effects"] == {} and a.meta["domain"]["foot_mass"] == 5.5 and a.meta["domain"]["torso_mass"] == pytest.approx(2.53429174)
    assert b.meta["effects"] == {"joint_armature": 2.0, "actuator_gain": 0.8}
    assert b.meta["domain"]["joint_armature"] == 2.0 and b.meta["domain"]["actuator_gain"] == 0.8
    np.testing.assert_array_equal(a.observations[0], b.observations[0])  # same reset (same seed)
    assert np.abs(a.next_observations[0] - b.next_observations[0]).max() > 1e-4  # different dynamics


def test_model_policy_deterministic_and_stochastic(tmp_path):
    import gymnasium as gym

    from dr_bench.agents import make_agent

    env = gym.make("dr_bench/Hopper-v0", backend="mujoco")
    model = tmp_path / "model.drb"
    make_agent("reinforce", env, seed=0).save(model)
    env.close()
    outs = {}
    for flag in ([], ["--stochastic"]):
        out = tmp_path / f"r{len(flag)}.npz"
        assert run_cli(["collect", "--policy", str(model), "--episodes", "1", "--max-episode-steps", "20", "--out", str(out),
                        "--quiet", *flag]) == 0
        outs[bool(flag)] = read_transitions(out)
    assert outs[False].meta["deterministic"] is True and outs[True].meta["deterministic"] is False
    assert not np.allclose(outs[False].actions[:3], outs[True].actions[:3])


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--episodes", "0"], "--episodes must be >= 1"),
        (["--domain", "moon"], "unknown domain 'moon'"),
        (["--domain", "missing.json"], "domain file missing.json does not exist"),
        (["--effect", "joint_armature"], "an effect is NAME=VALUE"),
        (["--effect", "gravity=2"], "unknown effect 'gravity'"),
        (["--effect", "joint_armature=-1"], "must be in"),
        (["--policy", "no_such_model.zip"], "neither a model file"),
        (["--stochastic"], "--stochastic applies to a model policy"),
        (["--backend", "bullet"], "invalid choice"),
        (["--max-episode-steps", "0"], "--max-episode-steps must be >= 1"),
        (["--backend", "pybullet", "--backend-option", "gravity=0"], "unknown --backend-option gravity for pybullet"),
        (["--sensor-noise", "-0.01"], "--sensor-noise: sensor noise must be a fraction of each signal's spread in [0, 1), got -0.01"),
        (["--sensor-noise", "nan"], "in [0, 1), got nan"),
        (["--sensor-noise", "1.5"], "in [0, 1), got 1.5"),
        (["--sensor-noise", "lots"], "invalid float value: 'lots'"),
    ],
)
def test_bad_input_one_line_exit_2_no_file(tmp_path, capsys, extra, expected):
    out = tmp_path / "real.npz"
    rc = run_cli(["collect", "--policy", "smooth", "--episodes", "1", "--out", str(out), "--quiet", *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("dr-bench: error:") and expected in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_sensor_noise_is_one_draw_per_recorded_state(tmp_path, backend):
    from dr_bench.envs.hopper import state_to_observation

    outs = {}
    for level in ("0", "0.02"):
        out = tmp_path / f"n{level}.npz"
        assert run_cli(["collect", "--backend", backend, "--policy", "smooth", "--episodes", "4", "--seed", "2",
                        "--sensor-noise", level, "--out", str(out), "--quiet"]) == 0
        outs[level] = read_transitions(out)
    clean, noisy = outs["0"], outs["0.02"]
    np.testing.assert_array_equal(clean.actions, noisy.actions)  # the same episodes, then the noise
    assert noisy.meta["sensor_noise"] == 0.02 and "--sensor-noise 0.02" in noisy.meta["command"]
    assert "sensor_noise" not in clean.meta
    spread = np.vstack([clean.qvel, clean.next_qvel]).std(axis=0)
    ratio = (noisy.qvel - clean.qvel).std(axis=0) / spread
    assert np.all((ratio > 0.012) & (ratio < 0.03)), ratio  # 0.02 of each signal's spread
    # a sensor reads each state once: row t's next state is row t+1's state, noise included
    for a, b in noisy.episode_bounds():
        np.testing.assert_array_equal(noisy.next_qpos[a:b - 1], noisy.qpos[a + 1:b])
    np.testing.assert_allclose(noisy.observations, state_to_observation(noisy.qpos, noisy.qvel), atol=1e-12)
    with pytest.raises(ValueError, match="these transitions have none"):
        add_sensor_noise(observation_only(clean), 0.02, np.random.default_rng(0))


def test_backend_options_reach_the_engine_and_the_meta(tmp_path):
    """PyBullet's solver iterations change its physics; the file records the option and the command."""
    outs = {}
    for iterations in (20, 100):
        out = tmp_path / f"it{iterations}.npz"
        assert run_cli(["collect", "--backend", "pybullet", "--backend-option", f"solver_iterations={iterations}",
                        "--policy", "smooth", "--episodes", "1", "--max-episode-steps", "40", "--out", str(out),
                        "--quiet"]) == 0
        outs[iterations] = read_transitions(out)
    meta = outs[100].meta
    assert meta["backend_options"] == {"solver_iterations": 100}
    assert "--backend-option solver_iterations=100" in meta["command"]
    np.testing.assert_array_equal(outs[20].actions[:10], outs[100].actions[:10])  # the same actions...
    assert not np.allclose(outs[20].next_observations[:10], outs[100].next_observations[:10])  # ...other physics


def test_out_must_be_npz(tmp_path, capsys):
    rc = run_cli(["collect", "--policy", "smooth", "--out", str(tmp_path / "real.txt"), "--quiet"])
    assert rc == 2 and "must name a .npz file" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_collect_rerun_records_the_same_episodes(backend, tmp_path):
    from dr_bench.cli import main
    from dr_bench.recording import read_recording
    from dr_bench.transitions.npz import read_transitions
    from dr_bench.transitions.recordings import export_transitions

    npz, rrd = tmp_path / "real.npz", tmp_path / "real.rrd"
    assert main(["collect", "--backend", backend, "--episodes", "3", "--effect", "joint_damping=2",
                 "--out", str(npz), "--rerun", str(rrd), "--quiet"]) == 0
    data = read_transitions(npz)
    episodes = read_recording(rrd)
    assert [e.length for e in episodes] == [b - a for a, b in data.episode_bounds()]
    assert episodes[0].effects == {"joint_damping": 2.0}
    assert set(episodes[0].reward_terms) == {"reward_forward", "reward_ctrl", "reward_survive"}
    export_transitions(rrd, tmp_path / "again.npz")
    again = read_transitions(tmp_path / "again.npz")
    for key in ("observations", "actions", "next_observations", "rewards", "qpos", "next_qvel"):
        np.testing.assert_allclose(getattr(again, key), getattr(data, key), rtol=0, atol=1e-9, err_msg=key)


def test_collect_from_a_gymnasium_env_with_its_full_state(tmp_path, capsys):
    from dr_bench.envs.hopper import state_to_observation

    out = tmp_path / "gym.npz"
    assert run_cli(["collect", "--gym-env", "Hopper-v5", "--policy", "smooth", "--episodes", "3", "--seed", "1",
                    "--out", str(out), "--quiet"]) == 0
    assert "from Hopper-v5 (full state" in capsys.readouterr().out
    data = read_transitions(out)
    assert data.has_state and len(data.episode_bounds()) == 3 and data.meta["source"] == "gymnasium:Hopper-v5"
    # the recorded state is the one Gymnasium observed: its observation is Hopper-v5's of that state
    np.testing.assert_allclose(data.observations, state_to_observation(data.qpos, data.qvel), atol=1e-12)
    np.testing.assert_allclose(data.next_observations, state_to_observation(data.next_qpos, data.next_qvel),
                               atol=1e-12)


def test_a_model_file_here_that_gymnasium_looks_for_in_its_assets(tmp_path, capsys, monkeypatch):
    import gymnasium

    monkeypatch.chdir(tmp_path)
    xml = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / "hopper.xml"
    (tmp_path / "my_hopper.xml").write_text(xml.read_text())
    args = ["collect", "--gym-env", "Hopper-v5", "--policy", "smooth", "--episodes", "1", "--quiet"]
    assert run_cli([*args, "--gym-kwargs", '{"xml_file": "my_hopper.xml"}', "--out", "a.npz"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "write ./my_hopper.xml or an absolute path" in err[0], err
    assert not (tmp_path / "a.npz").exists()
    assert run_cli([*args, "--gym-kwargs", '{"xml_file": "./my_hopper.xml"}', "--out", "b.npz"]) == 0


def test_sensor_noise_on_a_gymnasium_env(tmp_path):
    out = tmp_path / "gym.npz"
    argv = ["collect", "--gym-env", "Hopper-v5", "--policy", "smooth", "--episodes", "2", "--seed", "1",
            "--max-episode-steps", "50", "--sensor-noise", "0.05", "--out", str(out), "--quiet"]
    assert run_cli(argv) == 0
    data = read_transitions(out)
    assert data.meta["sensor_noise"] == 0.05
    assert data.meta["command"] == shlex.join(["dr-bench", *argv])  # the command as given


@pytest.mark.parametrize("extra, expected", [
    (["--gym-env", "CartPole-v1"], "Hopper's are (11,) and (3,)"),
    (["--gym-env", "Nosuch-v0"], "cannot make Gymnasium env 'Nosuch-v0'"),
    (["--gym-env", "Hopper-v5", "--gym-kwargs", "[1]"], "--gym-kwargs must be a JSON object"),
    (["--gym-env", "Hopper-v5", "--effect", "joint_armature=2"], "--effect do not apply to --gym-env"),
    (["--gym-env", "Hopper-v5", "--no-termination"], "--no-termination do not apply to --gym-env"),
    (["--gym-env", "Hopper-v5", "--max-episode-steps", "0"], "--max-episode-steps must be >= 1"),
])
def test_bad_gymnasium_input_one_line_exit_2_no_file(tmp_path, capsys, extra, expected):
    out = tmp_path / "gym.npz"
    assert run_cli(["collect", *extra, "--episodes", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0]
    assert not out.exists() and not list(tmp_path.iterdir())


def test_the_recorded_command_is_the_one_given_with_paths_relative_to_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "sub" / "real.npz"
    assert run_cli(["collect", "--policy", "smooth", "--episodes", "1", "--max-episode-steps", "20",
                    "--out", str(out), "--quiet"]) == 0
    assert read_transitions(out).meta["command"] == ("dr-bench collect --policy smooth --episodes 1 "
                                                     "--max-episode-steps 20 --out sub/real.npz --quiet")
