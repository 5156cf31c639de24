"""PPO's settings (:class:`PPOConfig`): presets, and rl-zoo3 entries turned into Stable-Baselines3 arguments.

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
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from torch import nn

from dr_bench.agents.sb3_files import ZooLinearSchedule
from dr_bench.names import PPO_PRESETS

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
    """Settings of :class:`~dr_bench.agents.ppo.PPOAgent`: the preset (an entry of the kit's ppo.yml) and what to
    change in it."""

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
