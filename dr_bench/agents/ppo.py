"""PPO (Schulman et al. 2017, "Proximal policy optimization algorithms", arXiv:1707.06347)
from Stable-Baselines3, with the hyperparameters of an rl-zoo3 ``hyperparams/ppo.yml`` entry.

SB3 maximizes the clipped surrogate (Schulman et al. 2017, eq. 7)

    L^CLIP = E_t[ min(r_t A_t, clip(r_t, 1 - eps, 1 + eps) A_t) ],  r_t = pi(a_t|s_t) / pi_old(a_t|s_t)

with GAE advantages, a value loss and an entropy bonus (eq. 9).

Its settings (the presets, rl-zoo3 entries processed as rl-zoo3 does) are :mod:`dr_bench.agents.ppo_settings`.

A PPO model file is a plain SB3 zip (``PPO.load`` opens it) with the kit's entries beside SB3's:
``meta.json`` and ``rng.pt`` (:class:`dr_bench.agents.agent.Agent`) and ``vecnormalize.npz`` (the
VecNormalize statistics as arrays). The kit reads it without unpickling (``sb3_files``, ``vecnormalize_files``);
``sb3_policy.load_sb3_policy`` reads plain SB3 zips and rl-zoo3 model folders, to act.
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import json
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from gymnasium.vector import VectorEnv
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize

from dr_bench.agents.agent import RNG_FILE, Agent
from dr_bench.agents.budget import Budget, EpisodeCallback
from dr_bench.agents.ppo_settings import PPOConfig, ZooSetup, process_zoo_hyperparams
from dr_bench.agents.sb3_files import UntrustedModelError, load_sb3_zip
from dr_bench.agents.values import check_value_type
from dr_bench.agents.vec_env import SB3VecEnv
from dr_bench.agents.vecnormalize_files import (
    VECNORMALIZE_NPZ, VECNORMALIZE_PKL, vecnormalize_from_npz, vecnormalize_from_pickle, vecnormalize_to_npz,
)
from dr_bench.archives import zip_bytes

#: zoo keys handled here rather than passed to the PPO constructor
_ZOO_KEYS = ("normalize", "n_envs", "n_timesteps", "policy", "policy_kwargs")


class _StoppablePPO(PPO):
    """SB3 PPO whose learn loop can be ended at a rollout boundary by the callback, and that runs its
    gradient steps on ``_dr_threads`` torch threads and its rollouts on one: the policy's small forward
    passes gain nothing from more, and idle OpenMP threads spin against the engine's own threads."""

    _dr_stop = False
    _dr_threads = 1

    def collect_rollouts(self, *args: Any, **kwargs: Any) -> bool:
        if self._dr_stop:
            return False
        torch.set_num_threads(1)
        return super().collect_rollouts(*args, **kwargs)

    def train(self) -> None:
        torch.set_num_threads(self._dr_threads)
        try:
            super().train()
        finally:
            torch.set_num_threads(1)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_dr_stop", "_dr_threads"]


class _EpisodeAdapter(BaseCallback):
    """Counts finished episodes (Monitor infos), calls the user callback, enforces the budget.

    Stopping mid-rollout drops the partial rollout; when the stop falls on a rollout's last
    step, that rollout is still trained on before learning ends.
    """

    def __init__(self, agent: PPOAgent, budget: Budget, callback: EpisodeCallback | None) -> None:
        super().__init__(verbose=0)
        self.agent, self.budget, self.user_callback = agent, budget, callback

    def _on_step(self) -> bool:
        stop = False
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done:
                self.agent._episodes += 1
                episode = info.get("episode", {"r": float("nan"), "l": 0})
                if not self.agent._report(self.user_callback, float(episode["r"]), int(episode["l"])):
                    stop = True
        if stop or self.budget.reached(self.agent.episodes, self.model.num_timesteps):
            if self.locals["n_steps"] + 1 >= self.locals["n_rollout_steps"]:
                self.model._dr_stop = True  # rollout complete: let SB3 train on it, then stop
                return True
            return False
        return True


class PPOAgent(Agent):
    """SB3 PPO + VecNormalize configured from rl-zoo3, behind the dr-bench Agent API."""

    algo = "ppo"
    config_class = PPOConfig
    file_kind = "a Stable-Baselines3 PPO file (PPO.load opens it) with dr-bench's entries beside SB3's"
    vector_env = True
    config: PPOConfig
    model: _StoppablePPO
    vec_normalize: VecNormalize | None

    @classmethod
    def config_from(cls, config: Any) -> PPOConfig:
        """As :meth:`Agent.config_from`; keys that are not PPOConfig fields are zoo keys and go into
        ``overrides`` (``--set n_steps=256`` as rl-zoo3's ``--hyperparams n_steps:256``)."""
        if isinstance(config, Mapping):
            check_value_type("ppo hyperparameter overrides", config.get("overrides"), dict[str, Any] | None)
            fields = {f.name for f in dataclasses.fields(PPOConfig)}
            zoo_keys = {k: v for k, v in config.items() if k not in fields}
            if zoo_keys:
                config = {k: v for k, v in config.items() if k in fields}
                config["overrides"] = {**dict(config.get("overrides") or {}), **zoo_keys}
        config = super().config_from(config)
        arguments = inspect.signature(PPO.__init__).parameters
        for key, value in config.overrides.items():  # SB3 would fail on them later, after files are written
            if key in arguments and key not in _ZOO_KEYS:
                check_value_type(f"ppo hyperparameter {key}", value, arguments[key].annotation)
        process_zoo_hyperparams(config.entry())  # unknown or misspelled zoo keys: refused now
        return config

    @classmethod
    def env_count(cls, config: Any = None) -> int:
        return process_zoo_hyperparams(cls.config_from(config).entry()).n_envs

    @classmethod
    def hyperparameters(cls, config: Any = None) -> dict[str, Any]:
        """The preset's entry with the overrides applied: what the run trains with (the spec names only the preset)."""
        return json.loads(json.dumps(cls.config_from(config).entry()))

    def _zoo_setup(self) -> ZooSetup:
        setup = process_zoo_hyperparams(self.config.entry())
        given = self.env.num_envs if isinstance(self.env, VectorEnv) else 1
        if self.env is not None and setup.n_envs != given:
            raise ValueError(f"the PPO settings ask for n_envs={setup.n_envs} but the env given has {given}; "
                             "make the env with that many sub-envs (dr_bench.envs.vector.HopperVectorEnv)")
        return setup

    def _make_venv(self) -> VecEnv:
        assert self.env is not None
        env = self.env
        if isinstance(env, VectorEnv):
            return SB3VecEnv(env)  # it records episodes as VecMonitor would
        return DummyVecEnv([lambda: Monitor(env)])

    def _build(self) -> None:
        setup = self._zoo_setup()
        self.zoo_n_timesteps = setup.n_timesteps  # the zoo entry's training length, for reference
        venv: VecEnv = self._make_venv()
        self.vec_normalize = None
        if setup.normalize_kwargs is not None:
            venv = self.vec_normalize = VecNormalize(venv, **setup.normalize_kwargs)
        self.model = _StoppablePPO(env=venv, seed=self.seed, verbose=0, device="cpu", **setup.ppo_kwargs)
        self.model._dr_threads = self.threads

    @property
    def timesteps(self) -> int:
        return int(self.model.num_timesteps)

    def _learn(self, budget: Budget, callback: EpisodeCallback | None) -> None:
        # Seed SB3's global RNGs and the env's next reset from the agent's own RNG.
        self.model.set_random_seed(int(self._rng.integers(2**31 - 1)))
        self.model._dr_stop = False
        remaining = budget.timesteps - self.timesteps if budget.timesteps is not None else 2**62
        try:
            self.model.learn(
                total_timesteps=remaining,
                callback=_EpisodeAdapter(self, budget, callback),
                reset_num_timesteps=False,
                progress_bar=False,
            )
        finally:
            self.model._dr_stop = False
            # The next learn() starts fresh episodes, exactly as after load().
            self.model._last_obs = None  # type: ignore[assignment]

    def set_logger(self, logger: Logger | None) -> None:
        super().set_logger(logger)
        # SB3's own logger; one with no outputs when None (SB3 would otherwise configure one at learn()).
        self.model.set_logger(logger if logger is not None else Logger(folder=None, output_formats=[]))

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        if self.vec_normalize is not None:
            obs = self.vec_normalize.normalize_obs(obs)
        obs_t = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        dist = self.model.policy.get_distribution(obs_t)
        if deterministic:
            return dist.mode().numpy()
        normal = dist.distribution
        if isinstance(normal, torch.distributions.Normal):
            noise = torch.randn(normal.mean.shape, generator=self._generator, dtype=normal.mean.dtype)
            return (normal.mean + normal.stddev * noise).numpy()
        return dist.sample().numpy()  # other distributions (e.g. gSDE) use torch's global RNG

    def _payload(self) -> dict[str, bytes]:
        buffer = io.BytesIO()
        self.model.save(buffer)
        with zipfile.ZipFile(buffer) as archive:  # SB3's own entries, at the top of the kit's zip
            files = {name: archive.read(name) for name in archive.namelist()}
        if self.vec_normalize is not None:
            files[VECNORMALIZE_NPZ] = vecnormalize_to_npz(self.vec_normalize)
        return files

    def _restore(self, files: Mapping[str, bytes], trust_model: bool = False) -> None:
        n_envs = self.env_count(self.config)
        if n_envs > 1 and self.env is not None and not isinstance(self.env, VectorEnv):
            self.env = None  # a many-env model loaded beside one env: it acts (evaluation), it does not train
        setup = self._zoo_setup()
        self.zoo_n_timesteps = setup.n_timesteps
        if LEGACY_SB3_FILE in files:  # the kit's files before SB3-native models: SB3's zip nested, stats pickled
            sb3_zip = files[LEGACY_SB3_FILE]
        else:
            sb3_zip = zip_bytes({n: c for n, c in files.items() if n not in (RNG_FILE, VECNORMALIZE_NPZ)})
        stats = [name for name in (VECNORMALIZE_NPZ, VECNORMALIZE_PKL) if name in files]
        if setup.normalize_kwargs is not None and not stats:
            # Without its statistics the policy would see raw observations and act differently.
            raise ValueError("its settings normalize observations but it holds no VecNormalize statistics "
                             f"({VECNORMALIZE_NPZ})")
        if VECNORMALIZE_PKL in stats and not trust_model:
            raise UntrustedModelError(f"holds its VecNormalize statistics as {VECNORMALIZE_PKL}")
        venv: VecEnv | None = self._make_venv() if self.env is not None else None
        self.vec_normalize = None
        if stats:
            content = files[stats[0]]
            self.vec_normalize = (vecnormalize_from_npz(content, self.observation_space, self.action_space, venv)
                                  if stats[0] == VECNORMALIZE_NPZ else vecnormalize_from_pickle(content, venv))
            venv = self.vec_normalize if venv is not None else None
        self.model = load_sb3_zip(_StoppablePPO, sb3_zip, venv, trust_model, act_only=False,
                                  spaces={"observation_space": self.observation_space,
                                       "action_space": self.action_space})
        self.model._dr_threads = self.threads
        if self.model.num_timesteps != self._timesteps:
            raise ValueError(f"counter mismatch: meta says {self._timesteps} timesteps, SB3 model {self.model.num_timesteps}")


#: the SB3 zip inside the kit's PPO files of format 1 before SB3-native models
LEGACY_SB3_FILE = "sb3_model.zip"
