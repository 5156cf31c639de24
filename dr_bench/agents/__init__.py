"""dr-bench agents: REINFORCE and A2C (own PyTorch code) and PPO (Stable-Baselines3 + rl-zoo3).

    from dr_bench.agents import Budget, make_agent, load_agent
    agent = make_agent("reinforce", env, {"baseline": "whitened"}, seed=0)
    agent.learn(Budget(episodes=100), callback=lambda p: print(p.episode_return))
    agent.save("model.drb")
    agent = load_agent("model.drb", env)   # continues training exactly where it stopped

A PPO model in plain Stable-Baselines3, with the observation normalization it was trained with
(:func:`load_sb3_model`; plain ``PPO.load`` alone would score it on raw observations)::

    model, venv = load_sb3_model("RUN/model.zip", gymnasium.make("dr_bench/Hopper-v0", domain="target"))
    mean, std = stable_baselines3.common.evaluation.evaluate_policy(model, venv, n_eval_episodes=10)
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
from gymnasium.vector import VectorEnv
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

from dr_bench.agents.a2c import A2CAgent, A2CConfig
from dr_bench.agents.agent import META_FILE, Agent, UntrustedModelError
from dr_bench.agents.budget import Budget, EpisodeCallback, TrainingProgress
from dr_bench.agents.networks import GaussianMLPPolicy, seed_everything
from dr_bench.agents.ppo import PPOAgent
from dr_bench.agents.ppo_settings import PPOConfig
from dr_bench.agents.reinforce import ReinforceAgent, ReinforceConfig, reinforce_weights
from dr_bench.agents.sb3_policy import SB3PolicyAgent, load_sb3_policy
from dr_bench.agents.vec_env import SB3VecEnv
from dr_bench.errors import SettingError
from dr_bench.names import ALGORITHMS, MANY_ENV_DEFAULT, PPO_PRESETS

#: algorithm name -> Agent class, in name order (the names the command line offers before it loads an agent)
AGENTS: dict[str, type[Agent]] = {name: Agent.registry[name] for name in ALGORITHMS}


def agent_class(name: str) -> type[Agent]:
    """The Agent class registered under ``name``; ValueError for an unknown name."""
    if name not in AGENTS:
        raise ValueError(f"unknown algorithm {name!r}; valid: {', '.join(AGENTS)}")
    return AGENTS[name]


def with_env_count(algo: str, config: Mapping[str, Any], n_envs: int | None = None,
                   preset: str | None = None) -> dict[str, Any]:
    """``config`` (the algorithm's overrides) to train in ``n_envs`` envs at once with PPO's ``preset``: a preset
    named is kept; more than one env without one takes the many-env default (:data:`dr_bench.names.MANY_ENV_DEFAULT`;
    rl-zoo3's one-env entry is PPO's own default). SettingError, naming ``n_envs`` or ``preset``, where they do
    not apply."""
    klass = agent_class(algo)
    if n_envs is not None and n_envs < 1:
        raise SettingError("n_envs", f"n_envs must be >= 1, got {n_envs}")
    if preset is not None and not klass.vector_env:
        raise SettingError("preset", f"preset is for ppo; {algo} has no presets")
    if preset is not None and preset not in PPO_PRESETS:
        raise SettingError("preset", f"unknown preset {preset!r}; valid: {', '.join(PPO_PRESETS)}")
    if n_envs is not None and n_envs > 1 and not klass.vector_env:
        valid = ", ".join(name for name, other in AGENTS.items() if other.vector_env)
        raise SettingError("n_envs", f"n_envs {n_envs} needs an algorithm that trains in many envs at once: {valid} "
                                     f"({algo} trains in one)")
    config = dict(config)
    if klass.vector_env:
        if preset is not None:
            config["preset"] = preset
        elif n_envs is not None and n_envs > 1:
            config.setdefault("preset", MANY_ENV_DEFAULT)
        if n_envs is not None:
            config["n_envs"] = n_envs
    return config


def make_agent(name: str, env: gym.Env | VectorEnv, config: Any = None, seed: int = 0, threads: int = 1) -> Agent:
    """A fresh agent of algorithm ``name`` for ``env`` (a vector env for agents that take one).

    ``config``: None (defaults), the algorithm's config dataclass, or a dict of its fields. ``threads``:
    torch threads.
    """
    return agent_class(name)(env, config, seed, threads)


def load_agent(path: str | os.PathLike[str], env: gym.Env | VectorEnv | None = None, threads: int = 1,
               trust_model: bool = False) -> Agent:
    """Load any dr-bench model file (:meth:`Agent.load`), or, to act with it, a plain SB3 PPO zip or an
    rl-zoo3 model folder (:func:`load_sb3_policy`). Nothing is unpickled unless ``trust_model``: a file
    that only unpickling reads raises :class:`UntrustedModelError`."""
    if os.path.isdir(path) or _is_plain_sb3_zip(path):
        return load_sb3_policy(path, env, trust_model)
    return Agent.load(path, env, threads, trust_model)


def load_sb3_model(path: str | os.PathLike[str], env: gym.Env | VectorEnv | None = None,
                   trust_model: bool = False) -> tuple[PPO, VecEnv | None]:
    """A PPO model (the kit's ``model.zip`` or ``checkpoint.zip``, a plain SB3 zip or an rl-zoo3 folder) as
    plain Stable-Baselines3 objects: the ``PPO`` model, and for ``env`` (a Gymnasium env, or a vector env
    with same-step autoreset) an SB3 ``VecEnv`` over it that normalizes observations with the model's own
    VecNormalize statistics, frozen (not updated, rewards left as they are), as the kit evaluates. Hand both
    to ``evaluate_policy`` or ``model.predict``. A model that does not normalize gets the env as it is
    (Monitor-wrapped); without ``env``, the VecEnv is None. Read as :func:`load_agent` reads it."""
    agent = load_agent(path, trust_model=trust_model)
    if not isinstance(agent, PPOAgent):
        raise ValueError(f"'{os.fspath(path)}' is a {agent.algo} model; only PPO models are Stable-Baselines3 models "
                         "(dr_bench.agents.load_agent loads it)")
    if env is None:
        return agent.model, None
    venv: VecEnv = SB3VecEnv(env) if isinstance(env, VectorEnv) else DummyVecEnv([lambda: Monitor(env)])
    if agent.vec_normalize is not None:
        normalize: VecNormalize = agent.vec_normalize  # read without an env: this call's own
        normalize.set_venv(venv)
        normalize.training, normalize.norm_reward = False, False
        venv = normalize
    return agent.model, venv


def _is_plain_sb3_zip(path: str | os.PathLike[str]) -> bool:
    """A readable zip with SB3's ``data`` and without the kit's meta.json."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
    except (zipfile.BadZipFile, OSError):
        return False  # Agent.load says what is wrong with it
    return "data" in names and META_FILE not in names


__all__ = [
    "AGENTS",
    "A2CAgent",
    "A2CConfig",
    "Agent",
    "Budget",
    "EpisodeCallback",
    "GaussianMLPPolicy",
    "PPOAgent",
    "PPOConfig",
    "ReinforceAgent",
    "ReinforceConfig",
    "SB3PolicyAgent",
    "TrainingProgress",
    "UntrustedModelError",
    "agent_class",
    "load_agent",
    "load_sb3_model",
    "make_agent",
    "reinforce_weights",
    "seed_everything",
    "with_env_count",
]
