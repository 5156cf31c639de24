"""Acting with PPO models the kit did not train: plain Stable-Baselines3 zips and rl-zoo3 model folders.

They are read as the kit reads its own (``sb3_files``: nothing unpickled unless the caller trusts the
file) and act through the kit's PPO agent (:class:`SB3PolicyAgent`), with the VecNormalize statistics
beside them in rl-zoo3's layout (``<env>/vecnormalize.pkl``) when there are any.
"""

from __future__ import annotations

import os

import gymnasium as gym
from gymnasium.vector import VectorEnv
from stable_baselines3 import PPO

from dr_bench.agents.agent import _check_spaces
from dr_bench.agents.budget import Budget, EpisodeCallback
from dr_bench.agents.ppo import PPOAgent
from dr_bench.agents.sb3_files import UntrustedModelError, load_sb3_zip, locate_sb3_model, untrusted
from dr_bench.agents.vecnormalize_files import VECNORMALIZE_PKL, vecnormalize_from_npz, vecnormalize_from_pickle
from dr_bench.archives import one_line


class SB3PolicyAgent(PPOAgent):
    """A PPO policy from a plain SB3 zip or an rl-zoo3 folder (:func:`load_sb3_policy`): it acts like a
    dr-bench PPO agent; it neither trains nor saves (its file holds no dr-bench settings)."""

    source: str

    def learn(self, budget: Budget, callback: EpisodeCallback | None = None) -> None:
        raise ValueError(f"'{self.source}' is a plain SB3 model: dr-bench acts with it but does not train it")

    def _payload(self) -> dict[str, bytes]:
        raise ValueError(f"'{self.source}' is a plain SB3 model: dr-bench does not save it as its own")


def load_sb3_policy(path: str | os.PathLike[str], env: gym.Env | VectorEnv | None = None,
                    trust_model: bool = False) -> SB3PolicyAgent:
    """A plain SB3 PPO zip or an rl-zoo3 model folder (``<env>.zip``, ``<env>/vecnormalize.pkl``), to act
    with. Its observation and action shapes must be ``env``'s. Pickled parts (rl-zoo3's vecnormalize.pkl,
    entries SB3 could only unpickle) raise UntrustedModelError unless ``trust_model``."""
    path = os.fspath(path)
    where = locate_sb3_model(path)
    if where.normalizes and where.stats_path is None:
        # Without its statistics the policy would see raw observations and act differently.
        raise ValueError(f"cannot load model: '{path}' normalizes observations (its config.yml) but holds "
                         f"no VecNormalize statistics ({VECNORMALIZE_PKL})")
    if where.stats_path is not None and where.stats_path.endswith(".pkl") and not trust_model:
        raise untrusted(where.stats_path, "holds VecNormalize statistics")
    try:
        with open(where.zip_path, "rb") as handle:
            content = handle.read()
        model = load_sb3_zip(PPO, content, None, trust_model, act_only=True)
    except UntrustedModelError as exc:
        raise untrusted(where.zip_path, str(exc)) from None
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot load model: '{where.zip_path}' {exc}") from None
    if env is not None:
        env_obs, env_act = _check_spaces(env)
        if env_obs.shape != model.observation_space.shape or env_act.shape != model.action_space.shape:
            raise ValueError(
                f"cannot load model '{path}' for this env: the model has observation shape "
                f"{model.observation_space.shape} and action shape {model.action_space.shape}, the env has "
                f"observation shape {env_obs.shape} and action shape {env_act.shape}")
    agent = SB3PolicyAgent.__new__(SB3PolicyAgent)
    agent._setup_common(None, None, 0, model.observation_space, model.action_space)
    agent.model, agent.source, agent.vec_normalize = model, path, None
    if where.stats_path is not None:
        with open(where.stats_path, "rb") as handle:
            stats = handle.read()
        try:
            agent.vec_normalize = (vecnormalize_from_pickle(stats, None) if where.stats_path.endswith(".pkl")
                                   else vecnormalize_from_npz(stats, model.observation_space, model.action_space, None))
        except Exception as exc:
            raise ValueError(f"cannot load model: '{where.stats_path}' is corrupt ({one_line(exc)})") from None
    return agent
