"""Rerun recordings: write then read back exactly, link poses against MuJoCo, bad files, the commands.

No viewer, no network: ``rr.spawn`` and the servers are replaced by functions that fail the test.
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest
import rerun as rr

from backends.registry import make_backend
from dr_bench.cli import main
from dr_bench.perf.recording_speed import benchmark_overhead
from dr_bench.recording import (
    EpisodeBuffer, EpisodeLog, RecordingObserver, RerunRecorder, compare_recordings, link_capsules, link_poses,
    read_recording,
)
from dr_bench.rollout.evaluation import EpisodeObserver, Evaluator
from dr_bench.transitions.npz import read_transitions
from dr_bench.transitions.recordings import export_transitions


@pytest.fixture(autouse=True)
def _nothing_spawned(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a test tried to start a viewer or a server")

    for name in ("spawn", "serve_grpc", "serve_web_viewer", "connect_grpc"):
        if hasattr(rr, name):
            monkeypatch.setattr(rr, name, refuse)
        if hasattr(rr.RecordingStream, name):
            monkeypatch.setattr(rr.RecordingStream, name, refuse)


def _rollout(env, episode: int, steps: int = 40, effects=None) -> EpisodeLog:
    rng = np.random.default_rng(episode)
    obs, _ = env.reset(seed=episode)
    buffer = EpisodeBuffer.for_env(env, episode=episode, effects=effects, meta={"policy": "random"})
    buffer.start(*env.unwrapped.state(), observation=obs)
    terminated = truncated = False
    for _ in range(steps):
        action = rng.uniform(-1, 1, 3)
        obs, reward, terminated, truncated, info = env.step(action)
        buffer.add(action, reward, *env.unwrapped.state(), observation=obs, info=info)
        if terminated or truncated:
            break
    return buffer.finish(terminated, truncated)


def _assert_same(got: EpisodeLog, want: EpisodeLog) -> None:
    for name in ("qpos", "qvel", "actions", "rewards", "observations"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-9, err_msg=name)
    assert set(got.reward_terms) == set(want.reward_terms) == {"reward_forward", "reward_ctrl", "reward_survive"}
    for term, values in want.reward_terms.items():
        np.testing.assert_allclose(got.reward_terms[term], values, rtol=0, atol=1e-9)
    assert (got.terminated, got.truncated, got.episode, got.dt) == (want.terminated, want.truncated, want.episode, want.dt)
    assert got.domain == want.domain and got.effects == want.effects
    assert got.episode_return == pytest.approx(want.episode_return, abs=1e-9)


def test_write_then_read_gives_the_same_trajectories(backend, make_env, tmp_path):
    env = make_env(domain="source")
    logs = [_rollout(env, k, effects={"joint_armature": 2.0} if k else None) for k in range(3)]
    path = tmp_path / "run.rrd"
    with RerunRecorder(path) as recorder:
        for log in logs:
            recorder.log_episode(log, root="real")
        recorder.log_episode(logs[1], root="sim_after")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]  # no temporary file left
    episodes = read_recording(path)
    assert [(e.root, e.episode) for e in episodes] == [("real", 0), ("real", 1), ("real", 2), ("sim_after", 1)]
    for got in episodes:
        _assert_same(got, logs[got.episode])
        assert got.meta == {"backend": backend, "policy": "random"}
    assert episodes[0].domain["torso_mass"] == pytest.approx(2.53429174)
    # episode k of every root shares its place on the step timeline
    assert episodes[1].step_offset == episodes[3].step_offset == logs[0].length + 1


def test_link_poses_match_mujoco_bodies():
    sim = make_backend("mujoco")
    rng = np.random.default_rng(0)
    qpos = rng.uniform(-1.0, 1.0, size=(25, 6)) + np.array([0.0, 1.25, 0, 0, 0, 0])
    poses = link_poses(qpos)
    for i, state in enumerate(qpos):
        sim.set_state(state, np.zeros(6))
        for name, (pos, quat) in poses.items():
            body = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, name)
            np.testing.assert_allclose(pos[i], sim.data.xpos[body], atol=1e-12)
            sign = np.sign(quat[i] @ sim.data.xquat[body])  # q and -q are the same rotation
            np.testing.assert_allclose(sign * quat[i], sim.data.xquat[body], atol=1e-12)
    for name, capsule in link_capsules().items():  # the drawn capsule is the asset's geom
        geom = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, f"{name}_geom")
        radius, half = sim.model.geom_size[geom][:2]
        assert (capsule["radius"], capsule["length"]) == pytest.approx((radius, 2 * half))
        centre = capsule["start"] + _rotate(capsule["quat"], np.array([0, 0, half]))
        np.testing.assert_allclose(centre, sim.model.geom_pos[geom], atol=1e-12)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q)
    return out.reshape(3, 3) @ v


class _CountingObserver(EpisodeObserver):
    """Counts what an evaluation shows, and in which order."""

    def __init__(self) -> None:
        self.resets: list[tuple[int, int]] = []  # (episode, reset seed)
        self.steps: dict[int, int] = {}
        self.rewards: dict[int, float] = {}
        self.ends: list[int] = []
        self.order: list[int] = []  # episodes of the on_step calls, in call order

    def on_reset(self, episode, env, observation, reset_seed):
        assert episode not in self.steps, "an episode was reset twice"
        self.resets.append((episode, reset_seed))
        self.steps[episode], self.rewards[episode] = 0, 0.0

    def on_step(self, episode, env, action, observation, reward, terminated, truncated, info):
        assert episode not in self.ends, "a step after the episode's end"
        self.steps[episode] += 1
        self.rewards[episode] += reward
        self.order.append(episode)

    def on_end(self, episode, env, terminated, truncated):
        assert terminated or truncated
        self.ends.append(episode)


def _policy(obs: np.ndarray) -> np.ndarray:
    """A fixed, state-dependent policy: episodes differ in length."""
    return np.tanh(obs[:, [2, 3, 4]] * 3.0)


def test_an_observer_sees_exactly_the_evaluations_episodes(backend):
    evaluator = Evaluator(backend, "target", pool_size=3)
    try:
        plain = evaluator.evaluate(_policy, 7, seed=11)
        counter = _CountingObserver()
        observed = evaluator.evaluate(_policy, 7, seed=11, observer=counter)
    finally:
        evaluator.close()
    np.testing.assert_array_equal(observed.returns, plain.returns)  # watching changes nothing
    np.testing.assert_array_equal(observed.lengths, plain.lengths)
    assert counter.resets == [(k, 11 + k) for k in range(7)]
    assert [counter.steps[k] for k in range(7)] == plain.lengths.tolist()
    assert sorted(counter.ends) == list(range(7))
    assert np.array_equal([counter.rewards[k] for k in range(7)], plain.returns)
    assert len(counter.order) == plain.lengths.sum()
    # within a step the running episodes are served in the order they started
    assert counter.order[:3] == [0, 1, 2]


def test_recording_observer_records_what_the_evaluation_returns(tmp_path):
    evaluator = Evaluator("mujoco", "target", pool_size=2)
    try:
        with RerunRecorder(tmp_path / "eval.rrd") as recorder:
            result = evaluator.evaluate(_policy, 5, seed=3,
                                        observer=RecordingObserver(recorder, root="eval", meta={"policy": "tanh"}))
    finally:
        evaluator.close()
    episodes = read_recording(tmp_path / "eval.rrd")
    assert [(e.root, e.episode) for e in episodes] == [("eval", k) for k in range(5)]
    assert [e.length for e in episodes] == result.lengths.tolist()
    assert [sum(e.rewards.tolist()) for e in episodes] == result.returns.tolist()  # summed in step order
    assert [e.meta for e in episodes] == [{"backend": "mujoco", "reset_seed": 3 + k, "policy": "tanh"}
                                          for k in range(5)]
    assert all(e.terminated or e.truncated for e in episodes)


@pytest.fixture
def recording(tmp_path) -> Path:
    env_free = EpisodeLog(qpos=np.zeros((3, 6)), qvel=np.ones((3, 6)), actions=np.zeros((2, 3)),
                          rewards=np.array([1.0, 2.0]), episode=0)
    path = tmp_path / "good.rrd"
    with RerunRecorder(path) as recorder:
        recorder.log_episode(env_free)
    return path


def test_truncated_foreign_and_missing_files_give_one_clear_line(recording, tmp_path, capsys):
    data = recording.read_bytes()
    truncated = tmp_path / "cut.rrd"
    truncated.write_bytes(data[: len(data) // 2])
    foreign = tmp_path / "notes.rrd"
    foreign.write_text("just some text, not a recording\n")
    empty = tmp_path / "empty.rrd"
    empty.write_bytes(b"")
    cases = {truncated: "truncated", foreign: "not a Rerun .rrd file", empty: "empty or truncated",
             tmp_path / "missing.rrd": "does not exist"}
    for path, problem in cases.items():
        with pytest.raises(ValueError, match=problem) as caught:
            read_recording(path)
        assert str(path) in str(caught.value) and "\n" not in str(caught.value)
        out = tmp_path / "out.npz"
        capsys.readouterr()
        assert main(["inspect", str(path), "--export", str(out)]) == 2
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.count("\n") == 1 and problem in captured.err
        assert not out.exists()


def test_an_error_while_recording_leaves_no_file(tmp_path):
    path = tmp_path / "killed.rrd"
    with pytest.raises(RuntimeError):
        with RerunRecorder(path) as recorder:
            recorder.log_episode(EpisodeLog(np.zeros((1, 6)), np.zeros((1, 6)), np.zeros((0, 3)), np.zeros(0)))
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="already"):
        with RerunRecorder(path) as recorder:
            log = EpisodeLog(np.zeros((1, 6)), np.zeros((1, 6)), np.zeros((0, 3)), np.zeros(0))
            recorder.log_episode(log)
            recorder.log_episode(log)
    assert list(tmp_path.iterdir()) == []


def test_compare_reports_per_signal_differences(recording, tmp_path):
    same = compare_recordings(recording, recording)
    assert same["identical"] and same["pairs"] == 1
    moved = EpisodeLog(qpos=np.full((3, 6), 0.5), qvel=np.ones((3, 6)), actions=np.zeros((2, 3)),
                       rewards=np.array([1.0, 2.5]), episode=0)
    other = tmp_path / "other.rrd"
    with RerunRecorder(other) as recorder:
        recorder.log_episode(moved, root="sim")
    report = compare_recordings(recording, other)  # one root each: paired by episode number
    assert not report["identical"]
    assert report["signals"]["qpos.thigh"]["max_abs"] == pytest.approx(0.5)
    assert report["signals"]["reward"] == {"max_abs": 0.5, "mean_abs": 0.25, "samples": 2}
    assert report["signals"]["qvel.foot"]["max_abs"] == 0.0


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny") / "run"
    assert main(["train", "--algo", "reinforce", "--episodes", "2", "--eval-every", "1", "--eval-episodes", "1",
                 "--out", str(out), "--quiet", "--rerun", str(out / "final_eval.rrd")]) == 0
    return out


def test_train_records_its_final_evaluation(tiny_run):
    episodes = read_recording(tiny_run / "final_eval.rrd")
    metrics = json.loads((tiny_run / "metrics.json").read_text())
    assert [(e.root, e.episode) for e in episodes] == [("eval", 0)]
    assert episodes[0].episode_return == pytest.approx(metrics["final_eval_mean"], abs=1e-9)
    assert episodes[0].domain["torso_mass"] == pytest.approx(3.53429174)  # the evaluation (target) domain


def test_evaluate_rerun_then_inspect_and_export(tiny_run, tmp_path, capsys):
    rrd, npz = tmp_path / "eval.rrd", tmp_path / "eval.npz"
    assert main(["evaluate", str(tiny_run / "model.zip"), "--episodes", "3", "--out", str(tmp_path / "e.json"),
                 "--rerun", str(rrd)]) == 0
    result = json.loads((tmp_path / "e.json").read_text())
    episodes = read_recording(rrd)
    assert [e.episode for e in episodes] == [0, 1, 2]
    assert np.mean([e.episode_return for e in episodes]) == pytest.approx(result["return_mean"], abs=1e-9)
    assert all(e.terminated or e.truncated for e in episodes)
    for e in episodes:  # the recorded observations are the env's observations of the recorded states
        np.testing.assert_allclose(e.observations[:, :5], e.qpos[:, 1:], atol=0)

    capsys.readouterr()
    assert main(["inspect", str(rrd)]) == 0
    summary = capsys.readouterr().out
    assert "eval: 3 episodes" in summary and "torso_mass=3.53429" in summary and "return" in summary

    assert main(["inspect", str(rrd), "--export", str(npz)]) == 0
    transitions = read_transitions(npz)
    assert len(transitions) == sum(e.length for e in episodes)
    assert [b - a for a, b in transitions.episode_bounds()] == [e.length for e in episodes]
    np.testing.assert_array_equal(transitions.qpos[: episodes[0].length], episodes[0].qpos[:-1])
    np.testing.assert_array_equal(transitions.rewards[: episodes[0].length], episodes[0].rewards)
    assert transitions.meta["root"] == "eval" and transitions.meta["domain"]["torso_mass"] == pytest.approx(3.53429174)

    assert main(["inspect", str(rrd), "--compare", str(rrd)]) == 0
    assert "identical trajectories" in capsys.readouterr().out


def test_export_of_several_roots_needs_a_root(tmp_path):
    log = EpisodeLog(qpos=np.zeros((3, 6)), qvel=np.zeros((3, 6)), actions=np.zeros((2, 3)), rewards=np.ones(2),
                     terminated=True)
    path = tmp_path / "gap.rrd"
    with RerunRecorder(path) as recorder:
        for root in ("real", "sim_before", "sim_after"):
            recorder.log_episode(log, root=root)
    with pytest.raises(ValueError, match="several roots"):
        export_transitions(path, tmp_path / "x.npz")
    meta = export_transitions(path, tmp_path / "x.npz", root="real")
    assert meta["root"] == "real" and read_transitions(tmp_path / "x.npz").terminals.tolist() == [False, True]


def test_perf_recording_writes_its_figures(tiny_run, tmp_path):
    out = tmp_path / "recording.json"
    assert main(["perf", "recording", str(tiny_run / "model.zip"), "--episodes", "2", "--repeats", "1",
                 "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["ratio"] > 0 and result["bytes_per_1000_steps"] > 0 and "perf recording" in result["command"]


#: the keys of results/recording.json before the measurement moved to dr_bench.perf.recording_speed
RECORDING_JSON_KEYS = {
    "model", "backend", "episodes", "repeats", "steps_per_evaluation", "mean_episode_length",
    "seconds_without_rerun", "seconds_with_rerun", "ratio", "cpu_seconds_without_rerun", "cpu_seconds_with_rerun",
    "cpu_ratio", "overhead_cpu_seconds", "all_seconds_without", "all_seconds_with", "all_cpu_seconds_without",
    "all_cpu_seconds_with", "rerun_import_seconds", "recording_bytes", "bytes_per_1000_steps", "rerun_sdk",
}


def test_recording_overhead_keeps_its_result_shape(tiny_run, tmp_path):
    result = benchmark_overhead(tiny_run / "model.zip", episodes=1, repeats=2, workdir=tmp_path)
    assert RECORDING_JSON_KEYS <= set(result)
    for key in ("all_seconds_without", "all_seconds_with", "all_cpu_seconds_without", "all_cpu_seconds_with"):
        assert len(result[key]) == 2 and all(v > 0 for v in result[key])
    assert set(result["steps_per_wall_second"]) == {"without_rerun", "with_rerun"}
    assert result["steps_per_evaluation"] >= 1 and result["recording_bytes"] > 0
    assert result["rerun_sdk"] == rr.__version__ and result["rerun_import_seconds"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["warmup.rrd"]  # the timed recordings are removed


def test_export_then_diagnose(tmp_path):
    """A robot's own Rerun log, exported, is diagnosed like any transitions file (here: target data, source simulator)."""
    env = gymnasium.make("dr_bench/Hopper-v0", backend="mujoco", domain="target")
    rrd, npz, report = tmp_path / "robot.rrd", tmp_path / "robot.npz", tmp_path / "report.json"
    with RerunRecorder(rrd) as recorder:
        for episode in range(30):
            recorder.log_episode(_rollout(env, episode, steps=60), root="robot")
    env.close()
    assert main(["inspect", str(rrd), "--export", str(npz)]) == 0
    assert main(["diagnose", str(npz), "--backend", "mujoco", "--domain", "source", "--out", str(report)]) == 0
    from dr_bench.diagnosis import validate_report

    result = json.loads(report.read_text())
    validate_report(result)
    assert result["candidates"][0]["effects"] == ["torso_mass"]


def test_a_recording_with_flipped_bytes_that_still_decode_is_refused_naming_the_file(make_env, tmp_path, capsys):
    env = make_env()
    logs = [_rollout(env, k) for k in range(2)]
    path = tmp_path / "good.rrd"
    with RerunRecorder(path) as recorder:
        for log in logs:
            recorder.log_episode(log, root="eval")
    data = path.read_bytes()
    at = data.find(np.concatenate([log.observations for log in logs]).tobytes())  # the stored observations
    assert at > 0
    bad = bytearray(data)
    for i in range(at + 400, at + 464):  # 64 bytes of them: the file still decodes, to other numbers
        bad[i] ^= 0x5A
    damaged = tmp_path / "damaged.rrd"
    damaged.write_bytes(bytes(bad))
    with pytest.raises(ValueError, match=rf"recording {damaged}: episode 0 of root 'eval' does not match the "
                                         "checksum recorded with it"):
        read_recording(damaged)
    for argv in (["inspect", str(damaged)], ["inspect", str(damaged), "--export", str(tmp_path / "x.npz")]):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"recording {damaged}: episode 0" in err[0], err
    assert not (tmp_path / "x.npz").exists()
    assert [e.length for e in read_recording(path)] == [log.length for log in logs]  # the good one reads
