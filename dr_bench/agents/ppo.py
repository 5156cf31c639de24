"""PPO (Schulman et al. 2017, "Proximal policy optimization algorithms", arXiv:1707.06347)
from Stable-Baselines3, with the hyperparameters of an rl-zoo3 ``hyperparams/ppo.yml`` entry.

SB3 maximizes the clipped surrogate (Schulman et al. 2017, eq. 7)

    L^CLIP = E_t[ min(r_t A_t, clip(r_t, 1 - eps, 1 + eps) A_t) ],  r_t = pi(a_t|s_t) / pi_old(a_t|s_t)

with GAE advantages, a value loss and an entropy bonus (eq. 9).

Presets are entries of the kit's own rl-zoo3-style ``hyperparams/ppo.yml`` (shipped in the package):
``zoo`` is rl-zoo3's Hopper entry unchanged, one env (the faithful default); ``many-env`` steps many
Hoppers per policy call (:class:`dr_bench.envs.vector.HopperVectorEnv`) with few, large minibatches,
as rl_games' EnvPool configs do; ``many-env-lin`` is that entry with rl-zoo3's linear learning-rate
decay (what a run of many envs gets unless it names a preset: :data:`dr_bench.names.MANY_ENV_DEFAULT`), and
``many-env-lin-64`` that one with 64 envs x 32 steps and 8 epochs: faster, less sure to hop
(results/ppo_many_env_64x32_e8_1m/).
``zoo_env_id`` reads an entry of the installed rl_zoo3's own file instead. Entries are processed the way rl-zoo3's ``ExperimentManager`` does (``policy_kwargs``/``normalize`` strings evaluated with ``nn`` in
scope, ``lin_<x>`` schedules, ``normalize`` -> ``VecNormalize`` with the algorithm's gamma).
``rl_zoo3`` itself is not imported: importing it monkeypatches ``gymnasium.wrappers.TimeLimit``
process-wide (``rl_zoo3/gym_patches.py``). Its ``SimpleLinearSchedule`` is reproduced in
``sb3_files.ZooLinearSchedule``.

A PPO model file is a plain SB3 zip (``PPO.load`` opens it) with the kit's entries beside SB3's:
``meta.json`` and ``rng.pt`` (:class:`dr_bench.agents.base.Agent`) and ``vecnormalize.npz`` (the
VecNormalize statistics as arrays). The kit reads it without unpickling (``sb3_files``, ``vecnormalize_files``);
``sb3_policy.load_sb3_policy`` reads plain SB3 zips and rl-zoo3 model folders, to act.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import inspect
import io
import json
import math
import os
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from gymnasium.vector import VectorEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize
from torch import nn

from dr_bench.agents.base import RNG_FILE, Agent
from dr_bench.agents.budget import Budget, EpisodeCallback
from dr_bench.agents.sb3_files import UntrustedModelError, ZooLinearSchedule, load_sb3_zip
from dr_bench.agents.values import check_value_type
from dr_bench.agents.vec_env import SB3VecEnv
from dr_bench.agents.vecnormalize_files import (
    VECNORMALIZE_NPZ, VECNORMALIZE_PKL, vecnormalize_from_npz, vecnormalize_from_pickle, vecnormalize_to_npz,
)
from dr_bench.archives import zip_bytes
from dr_bench.names import PPO_PRESETS

#: zoo keys handled here rather than passed to the PPO constructor
_ZOO_KEYS = ("normalize", "n_envs", "n_timesteps", "policy", "policy_kwargs")
#: zoo keys this wrapper does not support
_UNSUPPORTED_ZOO_KEYS = (
    "env_wrapper", "vec_env_wrapper", "frame_stack", "callback", "monitor_kwargs", "env_kwargs", "normalize_kwargs"
)
_SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
#: the kit's rl-zoo3-style hyperparameter file and the entry of each preset in it
HYPERPARAMS_FILE = os.path.join(os.path.dirname(__file__), "hyperparams", "ppo.yml")
PRESETS = PPO_PRESETS


@dataclass(frozen=True)
class PPOConfig:
    """Settings of :class:`PPOAgent`: the preset (an entry of the kit's ppo.yml) and what to change in it."""

    #: a constant learning rate, or rl-zoo3's linear schedule ``"lin_<initial>"`` (to 0 at the end of the
    #: budget); None keeps the entry's value or schedule
    learning_rate: float | str | None = None
    preset: str = "zoo"  #: "zoo" (rl-zoo3's Hopper entry, one env), "many-env", "many-env-lin", ... (see PRESETS)
    n_envs: int | None = None  #: envs stepped per policy call; None: the preset's
    zoo_env_id: str | None = None  #: an entry of the installed rl_zoo3's ppo.yml instead (e.g. "Hopper-v4")
    overrides: dict[str, Any] = field(default_factory=dict)  #: other zoo keys, yml syntax (e.g. {"n_steps": 256})

    def __post_init__(self) -> None:
        if isinstance(self.learning_rate, str):
            process_zoo_hyperparams({"learning_rate": self.learning_rate})  # a schedule the zoo knows, > 0
        elif self.learning_rate is not None and not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate}")
        if self.preset not in PRESETS:
            raise ValueError(f"unknown PPO preset {self.preset!r}; valid: {', '.join(PRESETS)}")
        if self.n_envs is not None and (isinstance(self.n_envs, bool) or not isinstance(self.n_envs, int)
                                        or self.n_envs < 1):
            raise ValueError(f"n_envs must be a positive integer, got {self.n_envs!r}")
        if "learning_rate" in self.overrides:
            raise ValueError("set the PPO learning rate with PPOConfig.learning_rate, not overrides")
        if "n_envs" in self.overrides:
            raise ValueError("set the number of envs with PPOConfig.n_envs, not overrides")
        bad = sorted(set(self.overrides) & set(_UNSUPPORTED_ZOO_KEYS))
        if bad:
            raise ValueError(f"zoo key(s) {', '.join(bad)} not supported by dr-bench's PPO")
        try:
            json.dumps(self.overrides)
        except TypeError as exc:
            raise ValueError(f"PPO overrides must be plain yml-style values (saved as JSON): {exc}") from exc

    def entry(self) -> dict[str, Any]:
        """The raw hyperparameter entry with the overrides, learning rate and n_envs applied."""
        hp = zoo_hyperparams(self.zoo_env_id) if self.zoo_env_id else kit_hyperparams(PRESETS[self.preset])
        hp.update(self.overrides)
        if self.learning_rate is not None:
            hp["learning_rate"] = (self.learning_rate if isinstance(self.learning_rate, str)
                                   else float(self.learning_rate))
        if self.n_envs is not None:
            hp["n_envs"] = self.n_envs
        return hp


def zoo_hyperparams_path() -> str:
    """Path of the installed rl_zoo3's hyperparams/ppo.yml (found without importing rl_zoo3)."""
    spec = importlib.util.find_spec("rl_zoo3")
    if spec is None or not spec.submodule_search_locations:
        raise ValueError("rl_zoo3 is not installed; dr-bench's PPO reads its hyperparams/ppo.yml")
    return os.path.join(list(spec.submodule_search_locations)[0], "hyperparams", "ppo.yml")


def _yml_entry(path: str, env_id: str, whose: str) -> dict[str, Any]:
    with open(path) as handle:
        entries = yaml.safe_load(handle)
    if env_id not in entries:
        raise ValueError(f"{whose} ppo.yml has no entry {env_id!r}; entries: {', '.join(entries)}")
    return dict(entries[env_id])


def zoo_hyperparams(env_id: str = "Hopper-v4") -> dict[str, Any]:
    """The raw entry for ``env_id`` in rl_zoo3's hyperparams/ppo.yml."""
    return _yml_entry(zoo_hyperparams_path(), env_id, "rl_zoo3's")


def kit_hyperparams(env_id: str = PRESETS["zoo"]) -> dict[str, Any]:
    """The raw entry for ``env_id`` in the kit's own hyperparams/ppo.yml (rl-zoo3's format)."""
    return _yml_entry(HYPERPARAMS_FILE, env_id, "dr-bench's")


@dataclass
class ZooSetup:
    """A zoo entry turned into constructor arguments (as rl-zoo3's ExperimentManager does)."""

    ppo_kwargs: dict[str, Any]  #: keyword arguments for stable_baselines3.PPO (policy included)
    normalize_kwargs: dict[str, Any] | None  #: VecNormalize kwargs, None when the entry does not normalize
    n_envs: int  #: number of parallel envs the entry asks for
    n_timesteps: int  #: the entry's training length


def _zoo_eval(text: str) -> Any:
    return eval(text, {"nn": nn, "th": torch, "np": np, "dict": dict})  # noqa: S307 - the zoo does the same


def process_zoo_hyperparams(hyperparams: Mapping[str, Any]) -> ZooSetup:
    """Mirror rl-zoo3's ExperimentManager._preprocess_hyperparams for the keys PPO uses."""
    hp = dict(hyperparams)
    for key in _SCHEDULE_KEYS:  # ExperimentManager._preprocess_schedules
        value = hp.get(key)
        if isinstance(value, str):
            schedule, _, initial = value.partition("_")
            try:
                initial_value = float(initial)
            except ValueError:
                initial_value = None
            if schedule != "lin" or initial_value is None:
                raise ValueError(f"unsupported schedule {value!r} for {key}; the zoo knows 'lin_<value>'")
            hp[key] = ZooLinearSchedule(initial_value)
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            hp[key] = float(value)
    normalize_kwargs: dict[str, Any] | None = None
    normalize = hp.pop("normalize", False)  # ExperimentManager._preprocess_normalization
    if isinstance(normalize, str):
        normalize = _zoo_eval(normalize)
    if isinstance(normalize, dict):
        normalize_kwargs = dict(normalize)
    elif normalize:
        normalize_kwargs = {}
    if normalize_kwargs is not None and "gamma" in hp:
        normalize_kwargs["gamma"] = hp["gamma"]
    if isinstance(hp.get("policy_kwargs"), str):
        hp["policy_kwargs"] = _zoo_eval(hp["policy_kwargs"])
    n_envs = int(hp.pop("n_envs", 1))
    n_timesteps = int(hp.pop("n_timesteps", 0))
    hp.setdefault("policy", "MlpPolicy")
    valid = set(inspect.signature(PPO.__init__).parameters) - {"self", "env", "seed", "verbose", "device", "_init_setup_model"}
    unknown = sorted(set(hp) - valid)
    if unknown:
        raise ValueError(f"zoo key(s) {', '.join(unknown)} are not PPO arguments")
    _check_ranges(hp, n_envs)
    return ZooSetup(hp, normalize_kwargs, n_envs, n_timesteps)


#: PPO arguments and the values SB3 accepts (it asserts on some, trains silently on others: n_epochs=0)
_RANGES: dict[str, tuple[str, Callable[[float], bool]]] = {
    "n_steps": ("a positive integer", lambda v: v >= 1 and float(v).is_integer()),
    "batch_size": ("an integer >= 2", lambda v: v >= 2 and float(v).is_integer()),  # SB3 issue #440
    "n_epochs": ("a positive integer", lambda v: v >= 1 and float(v).is_integer()),
    "learning_rate": ("positive", lambda v: v > 0),
    "gamma": ("in (0, 1]", lambda v: 0 < v <= 1),
    "gae_lambda": ("in [0, 1]", lambda v: 0 <= v <= 1),
    "clip_range": ("positive", lambda v: v > 0),
    "clip_range_vf": ("positive", lambda v: v > 0),
    "ent_coef": ("non-negative", lambda v: v >= 0),
    "vf_coef": ("non-negative", lambda v: v >= 0),
    "max_grad_norm": ("positive", lambda v: v > 0),
    "target_kl": ("positive", lambda v: v > 0),
}


def _check_ranges(hp: Mapping[str, Any], n_envs: int) -> None:
    """Refuse values SB3 would assert on (a traceback) or silently train with; one line naming the key."""
    for key, (wanted, accepts) in _RANGES.items():
        value = hp.get(key)
        if isinstance(value, ZooLinearSchedule):
            value = value.initial_value
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            continue  # absent, or a type check's business (check_value_type)
        if not (math.isfinite(value) and accepts(value)):
            raise ValueError(f"ppo hyperparameter {key} must be {wanted}, got {value!r}")
    if n_envs < 1:
        raise ValueError(f"ppo hyperparameter n_envs must be a positive integer, got {n_envs!r}")
    if "n_steps" in hp and hp["n_steps"] * n_envs < 2:
        raise ValueError(f"ppo hyperparameters n_steps * n_envs must be at least 2, got {hp['n_steps']} * {n_envs}")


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
    def _coerce_config(cls, config: Any) -> PPOConfig:
        """As :meth:`Agent._coerce_config`; keys that are not PPOConfig fields are zoo keys and go into
        ``overrides`` (``--set n_steps=256`` as rl-zoo3's ``--hyperparams n_steps:256``)."""
        if isinstance(config, Mapping):
            check_value_type("ppo hyperparameter overrides", config.get("overrides"), dict[str, Any] | None)
            fields = {f.name for f in dataclasses.fields(PPOConfig)}
            zoo_keys = {k: v for k, v in config.items() if k not in fields}
            if zoo_keys:
                config = {k: v for k, v in config.items() if k in fields}
                config["overrides"] = {**dict(config.get("overrides") or {}), **zoo_keys}
        config = super()._coerce_config(config)
        arguments = inspect.signature(PPO.__init__).parameters
        for key, value in config.overrides.items():  # SB3 would fail on them later, after files are written
            if key in arguments and key not in _ZOO_KEYS:
                check_value_type(f"ppo hyperparameter {key}", value, arguments[key].annotation)
        process_zoo_hyperparams(config.entry())  # unknown or misspelled zoo keys: refused now
        return config

    @classmethod
    def env_count(cls, config: Any = None) -> int:
        return process_zoo_hyperparams(cls._coerce_config(config).entry()).n_envs

    @classmethod
    def hyperparameters(cls, config: Any = None) -> dict[str, Any]:
        """The preset's entry with the overrides applied: what the run trains with (the spec names only the preset)."""
        return json.loads(json.dumps(cls._coerce_config(config).entry()))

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
