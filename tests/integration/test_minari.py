"""Minari datasets in and out: the kit's transitions go to Minari and come back identical (arrays, full
state, meta, episode seeds); a dataset recorded by plain ``minari.DataCollector`` around Gymnasium's
Hopper-v5 is diagnosed as observations only; bad datasets get one line, exit 2 and nothing written.
Every test keeps Minari's datasets under tmp_path (MINARI_DATASETS_PATH), never in ~/.minari."""

from __future__ import annotations

import json

import gymnasium as gym
import minari
import numpy as np
import pytest

from dr_bench.cli import main
from dr_bench.rollout.collection import collect
from dr_bench.transitions.datasets import META_KEY, dataset_size, load_transitions, write_minari
from dr_bench.transitions.npz import read_transitions, write_transitions


@pytest.fixture(autouse=True)
def datasets_root(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def run_cli(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse usage errors
        return int(exc.code)


def assert_same(a, b) -> None:
    arrays_a, arrays_b = a.arrays(), b.arrays()
    assert arrays_a.keys() == arrays_b.keys()
    for key, value in arrays_a.items():
        assert value.dtype == arrays_b[key].dtype, key
        np.testing.assert_array_equal(value, arrays_b[key], err_msg=key)
    assert a.meta == b.meta


def test_round_trip_keeps_every_array_and_the_meta(backend, tmp_path, datasets_root):
    data = collect(backend, "target", "smooth", episodes=4, seed=7, max_episode_steps=60, effects=["joint_armature=2.0"])
    folder, dataset_id = write_minari("dr_bench/real-v0", data)
    assert dataset_id == "dr_bench/real-v0" and folder == datasets_root / "dr_bench" / "real-v0"
    for source in ("dr_bench/real-v0", folder, folder / "data"):
        back = load_transitions(source)
        assert back.has_state
        assert_same(data, back)
    # Minari's own reader sees a standard dataset: the states in infos, the reset seeds, the kit's meta
    dataset = minari.load_dataset("dr_bench/real-v0")
    bounds = data.episode_bounds()
    assert dataset.total_episodes == len(bounds) and dataset.total_steps == len(data)
    first = next(dataset.iterate_episodes())
    assert first.observations.shape == (bounds[0][1] + 1, 11) and first.infos["qpos"].shape == (bounds[0][1] + 1, 6)
    seeds = [m["seed"] for m in dataset.storage.get_episode_metadata(dataset.episode_indices)]
    assert seeds == [7 + k for k in range(len(bounds))]
    assert dataset.storage.metadata[META_KEY]["domain"]["joint_armature"] == 2.0
    # its env spec makes the collection's env again (backend, domain with the effect, time limit)
    env = dataset.recover_environment()
    assert env.spec.max_episode_steps == 60 and env.unwrapped.backend_name == backend
    obs, _ = env.reset(seed=7)
    np.testing.assert_array_equal(obs, data.observations[0])
    np.testing.assert_array_equal(env.step(data.actions[0])[0], data.next_observations[0])
    env.close()
    # and a folder path keeps its name as the dataset id; the .npz written from it is the same again
    _, folder_id = write_minari(tmp_path / "hopper-real", data)
    assert folder_id == "hopper-real-v0"
    write_transitions(tmp_path / "again.npz", load_transitions(tmp_path / "hopper-real"))
    assert_same(data, read_transitions(tmp_path / "again.npz"))


def _data_collector_dataset(dataset_id: str, episodes: int = 16) -> minari.MinariDataset:
    """Gymnasium's Hopper-v5 under uniform random actions, recorded by minari.DataCollector as it comes."""
    env = minari.DataCollector(gym.make("Hopper-v5", max_episode_steps=60))
    env.action_space.seed(0)
    for k in range(episodes):
        env.reset(seed=k)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated
    dataset = env.create_dataset(dataset_id, eval_env="Hopper-v5", algorithm_name="random", author="dr-bench tests",
                                 author_email="none", code_permalink="none", description="Hopper-v5, random")
    env.close()
    return dataset


def test_a_data_collector_dataset_is_diagnosed_as_observations_only(tmp_path, capsys):
    dataset = _data_collector_dataset("gymnasium/hopper-random-v0")
    real = load_transitions("gymnasium/hopper-random-v0")
    n = dataset.total_steps
    assert not real.has_state and len(real) == n and real.observations.shape == (n, 11) and real.actions.shape == (n, 3)
    assert len(real.episode_bounds()) == 16 and real.meta["reset_seeds"] == list(range(16))
    assert real.meta["env_id"] == "Hopper-v5" and real.meta["source"] == "minari"
    first = next(dataset.iterate_episodes())
    np.testing.assert_array_equal(real.observations[:len(first.actions)], first.observations[:-1])
    np.testing.assert_array_equal(real.next_observations[len(first.actions) - 1], first.observations[-1])
    out = tmp_path / "report.json"
    capsys.readouterr()
    assert run_cli(["diagnose", "gymnasium/hopper-random-v0", "--backend", "mujoco", "--domain", "target",
                    "--effects", "torso_mass", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["data"]["has_state"] is False and report["data"]["transitions"] == n


def test_collect_and_inspect_export_write_minari_datasets_that_calibrate_reads(tmp_path, datasets_root, capsys):
    rrd = tmp_path / "real.rrd"
    assert run_cli(["collect", "--policy", "smooth", "--episodes", "6", "--max-episode-steps", "50", "--seed", "2",
                    "--rerun", str(rrd), "--format", "minari", "--out", "real/collect-v1", "--quiet"]) == 0
    assert "wrote Minari dataset real/collect-v1" in capsys.readouterr().out
    collected = load_transitions("real/collect-v1")
    assert collected.has_state and "--format minari" in collected.meta["command"]
    assert run_cli(["inspect", str(rrd), "--export", str(tmp_path / "exported"), "--format", "minari"]) == 0
    assert run_cli(["inspect", str(rrd), "--export", str(tmp_path / "exported.npz")]) == 0
    exported = load_transitions(tmp_path / "exported")
    assert_same(read_transitions(tmp_path / "exported.npz"), exported)
    np.testing.assert_allclose(exported.next_qpos, collected.next_qpos, atol=1e-6)  # the recording's float32
    params = tmp_path / "params.json"
    assert run_cli(["calibrate", "--real", "real/collect-v1", "--method", "cmaes", "--iterations", "2",
                    "--transitions", "30", "--out", str(params), "--quiet"]) == 0
    report = json.loads(params.read_text())
    assert report["real"]["path"] == "real/collect-v1" and report["real"]["transitions"] == len(collected)


#: a backend option of each engine, other than its default, that the recovered env must have too
_OPTION = {"mujoco": "threads=1", "pybullet": "solver_iterations=30"}


def test_an_exported_recording_recovers_the_env_of_the_collection(backend, tmp_path, datasets_root):
    rrd = tmp_path / "real.rrd"
    assert run_cli(["collect", "--backend", backend, "--policy", "smooth", "--episodes", "2", "--seed", "4",
                    "--effect", "joint_armature=2.0", "--backend-option", _OPTION[backend], "--max-episode-steps", "40",
                    "--no-termination", "--rerun", str(rrd), "--format", "minari", "--out", "real/collect-v0",
                    "--quiet"]) == 0
    assert run_cli(["inspect", str(rrd), "--export", "real/exported-v0", "--format", "minari"]) == 0
    collected, exported = minari.load_dataset("real/collect-v0"), minari.load_dataset("real/exported-v0")
    assert exported.env_spec is not None and exported.env_spec == collected.env_spec
    env = exported.recover_environment()
    assert env.spec.max_episode_steps == 40 and env.unwrapped.backend_name == backend
    assert env.unwrapped.domain.joint_armature == 2.0 and not env.unwrapped.task.terminate_when_unhealthy
    first = next(collected.iterate_episodes())
    obs, _ = env.reset(seed=4)
    np.testing.assert_array_equal(obs, first.observations[0])
    np.testing.assert_array_equal(env.step(first.actions[0])[0], first.observations[1])
    env.close()


def _foreign_dataset(dataset_id: str) -> None:
    """A dataset whose spaces are not Hopper's (CartPole's shapes), written with Minari's buffer API."""
    buffer = minari.data_collector.EpisodeBuffer(
        observations=np.zeros((6, 4)), actions=np.zeros((5, 1)), rewards=np.ones(5),
        terminations=np.array([False] * 4 + [True]), truncations=np.zeros(5, dtype=bool))
    minari.create_dataset_from_buffers(
        dataset_id, [buffer], observation_space=gym.spaces.Box(-1, 1, (4,)), action_space=gym.spaces.Box(-1, 1, (1,)),
        algorithm_name="none", author="dr-bench tests", author_email="none", code_permalink="none",
        description="not a Hopper")


@pytest.mark.filterwarnings("ignore:.*(eval_env|env_spec).*:UserWarning")  # Minari's advice on metadata
@pytest.mark.parametrize("case", ["plain_folder", "unknown_id", "foreign_spaces", "broken_metadata"])
def test_bad_datasets_get_one_line_and_nothing_written(case, tmp_path, datasets_root, capsys):
    if case == "plain_folder":
        source, problem = tmp_path / "not_a_dataset", "is a folder but not a Minari dataset"
        source.mkdir()
        (source / "notes.txt").write_text("hello")
    elif case == "unknown_id":
        source, problem = "nobody/nothing-v3", f"no Minari dataset 'nobody/nothing-v3' in {datasets_root}"
    elif case == "foreign_spaces":
        _foreign_dataset("other/cartpole-v0")
        source, problem = "other/cartpole-v0", "observations (4,) and actions (1,); Hopper's are"
    else:
        source, problem = tmp_path / "broken", "not a readable Minari dataset"
        (source / "data").mkdir(parents=True)
        (source / "data" / "metadata.json").write_text("{}")
    out = tmp_path / "out" / "report.json"
    capsys.readouterr()
    for argv in (["diagnose", str(source), "--out", str(out)],
                 ["calibrate", "--real", str(source), "--out", str(tmp_path / "params.json")]):
        assert run_cli(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and problem in err, err
    assert not (tmp_path / "out").exists() and not (tmp_path / "params.json").exists()


def test_collect_refuses_a_dataset_that_exists_and_leaves_it_alone(tmp_path, datasets_root, capsys):
    common = ["collect", "--episodes", "1", "--max-episode-steps", "20", "--format", "minari", "--quiet"]
    assert run_cli([*common, "--out", "mine/data-v0"]) == 0
    before = sorted(p.relative_to(datasets_root) for p in datasets_root.rglob("*"))
    capsys.readouterr()
    for out, problem in (("mine/data-v0", "already exists"), (str(tmp_path / "f.npz" / "x"), "is a file"),
                         ("mine/data-v0", "already exists")):
        if problem == "is a file":
            (tmp_path / "f.npz").write_text("")
        assert run_cli([*common, "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and problem in err, err
    assert sorted(p.relative_to(datasets_root) for p in datasets_root.rglob("*")) == before
    assert run_cli(["inspect", "x.rrd", "--format", "minari"]) == 2
    assert "applies to --export only" in capsys.readouterr().err


@pytest.mark.parametrize("episodes", [1, 30])
def test_the_size_a_dataset_is_checked_against_is_what_it_takes_and_under_twice_that(tmp_path, episodes):
    data = collect("mujoco", "target", policy="random", episodes=episodes, seed=0)
    folder, _ = write_minari(tmp_path / "ds", data)
    taken = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    assert taken <= dataset_size(data) <= 2 * taken + (64 << 10)
