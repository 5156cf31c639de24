"""dr_bench.agents.sb3_files and vecnormalize_files: SB3's serialized entries rebuilt from plain JSON, VecNormalize
as arrays, rl-zoo3 folders found (and their config.yml read safely)."""

from __future__ import annotations

import collections
import io
import json

import gymnasium
import numpy as np
import pytest
import yaml
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.save_util import data_to_json
from stable_baselines3.common.utils import FloatSchedule, LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from torch import nn

from dr_bench.agents.sb3_files import UntrustedModelError, ZooLinearSchedule, locate_sb3_model, safe_custom_objects
from dr_bench.agents.vecnormalize_files import vecnormalize_from_npz, vecnormalize_to_npz


def _as_saved(**data) -> dict:
    """``data`` as SB3 writes it into a zip (data_to_json) and reads it back as plain JSON."""
    return json.loads(data_to_json(data))


def test_serialized_entries_come_back_from_their_plain_attributes():
    box = spaces.Box(-1.0, 1.0, (3,), np.float32)
    obs = spaces.Box(-np.inf, np.inf, (11,), np.float64)
    data = _as_saved(
        policy_class=ActorCriticPolicy, action_space=box, observation_space=obs,
        clip_range=FloatSchedule(0.2), lr_schedule=FloatSchedule(LinearSchedule(1e-3, 1e-4, 0.5)),
        learning_rate=ZooLinearSchedule(3e-4), _last_obs=np.zeros((1, 11)), ep_info_buffer=collections.deque([1.0]),
        policy_kwargs={"activation_fn": nn.ReLU, "net_arch": {"pi": [8], "vf": [8]}, "log_std_init": -2},
        _stats_window_size=7, n_steps=64,
    )
    objects = safe_custom_objects(data)
    assert objects["policy_class"] is ActorCriticPolicy
    assert objects["action_space"] == box and objects["observation_space"] == obs
    assert objects["clip_range"] == 0.2
    assert FloatSchedule(objects["lr_schedule"])(0.8) == FloatSchedule(LinearSchedule(1e-3, 1e-4, 0.5))(0.8)
    assert objects["learning_rate"](0.5) == ZooLinearSchedule(3e-4)(0.5)
    assert objects["_last_obs"] is None and objects["ep_info_buffer"].maxlen == 7 and not objects["ep_info_buffer"]
    assert objects["policy_kwargs"] == {"activation_fn": nn.ReLU, "net_arch": {"pi": [8], "vf": [8]}, "log_std_init": -2}
    assert "n_steps" not in objects  # plain JSON stays as SB3 reads it


class Unknown:
    pass


@pytest.mark.parametrize("data, entry", [
    (_as_saved(payload=Unknown()), "payload"),  # an entry the kit does not know
    (_as_saved(policy_kwargs={"activation_fn": collections.OrderedDict}), "policy_kwargs"),  # a class outside torch
    (_as_saved(clip_range=lambda _: 0.1), "clip_range"),  # a function: only its pickle says what it does
    (_as_saved(observation_space=spaces.Box(0.0, np.arange(2000.0), dtype=np.float64)), "observation_space"),  # "..."
])
def test_entries_only_a_pickle_describes_are_refused(data, entry):
    with pytest.raises(UntrustedModelError, match=f"'{entry}'"):
        safe_custom_objects(data)


def test_a_model_that_only_acts_may_leave_its_clipping_schedule_behind():
    objects = safe_custom_objects(_as_saved(clip_range=lambda _: 0.1), act_only=True)
    with pytest.raises(ValueError, match="clip_range was not restored"):
        objects["clip_range"](1.0)


def test_vecnormalize_statistics_round_trip_as_arrays():
    venv = VecNormalize(DummyVecEnv([lambda: gymnasium.make("Pendulum-v1")]), gamma=0.95, clip_obs=5.0)
    venv.reset()
    for _ in range(20):
        venv.step(np.array([venv.action_space.sample()]))
    content = vecnormalize_to_npz(venv)
    np.load(io.BytesIO(content), allow_pickle=False)  # arrays only
    again = vecnormalize_from_npz(content, venv.observation_space, venv.action_space, None)
    for name in ("mean", "var", "count"):
        assert np.array_equal(getattr(again.obs_rms, name), getattr(venv.obs_rms, name))
        assert np.array_equal(getattr(again.ret_rms, name), getattr(venv.ret_rms, name))
    assert (again.gamma, again.clip_obs, again.training) == (0.95, 5.0, True)
    obs = np.array([0.3, -0.2, 1.5])
    assert np.array_equal(again.normalize_obs(obs), venv.normalize_obs(obs))
    rewrapped = vecnormalize_from_npz(content, venv.observation_space, venv.action_space,
                                      DummyVecEnv([lambda: gymnasium.make("Pendulum-v1")]))
    assert rewrapped.num_envs == 1 and np.array_equal(rewrapped.returns, np.zeros(1))


def test_zoo_folders_are_found_and_their_config_read_without_running_code(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where the hostile config.yml below would touch its marker
    folder = tmp_path / "Hopper-v5_1"
    (folder / "Hopper-v5").mkdir(parents=True)
    (folder / "Hopper-v5.zip").write_bytes(b"")
    (folder / "best_model.zip").write_bytes(b"")
    config = collections.OrderedDict([("n_steps", 64), ("normalize", True)])
    (folder / "Hopper-v5" / "config.yml").write_text(yaml.dump(config))  # rl-zoo3's OrderedDict tag
    found = locate_sb3_model(str(folder))
    assert found.zip_path == str(folder / "Hopper-v5.zip") and found.stats_path is None and found.normalizes
    (folder / "Hopper-v5" / "vecnormalize.pkl").write_bytes(b"")
    assert locate_sb3_model(str(folder / "best_model.zip")).stats_path == str(folder / "Hopper-v5" / "vecnormalize.pkl")
    (folder / "Hopper-v5" / "config.yml").write_text("!!python/object/apply:os.system ['touch MARKER']\n")
    with pytest.raises(ValueError, match="config.yml' is not readable YAML"):
        locate_sb3_model(str(folder))
    assert not (tmp_path / "MARKER").exists()
