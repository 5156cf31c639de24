"""dr-bench agents: REINFORCE and A2C (own PyTorch code) and PPO (Stable-Baselines3 + rl-zoo3).

    from dr_bench.agents import Budget, make_agent, load_agent
    agent = make_agent("reinforce", env, {"baseline": "whitened"}, seed=0)
    agent.learn(Budget(episodes=100), callback=lambda p: print(p.episode_return))
    agent.save("model.drb")
    agent = load_agent("model.drb", env)   # continues training exactly where it stopped

Algorithm modules are imported on first use (PPO pulls in Stable-Baselines3).
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Iterator, Mapping
from typing import Any

import gymnasium as gym
from gymnasium.vector import VectorEnv

from dr_bench.agents.base import (
    Agent,
    Budget,
    EpisodeCallback,
    GaussianMLPPolicy,
    TrainingProgress,
    seed_everything,
)

_ENTRIES: dict[str, tuple[str, str]] = {
    "a2c": ("dr_bench.agents.a2c", "A2CAgent"),
    "ppo": ("dr_bench.agents.ppo", "PPOAgent"),
    "reinforce": ("dr_bench.agents.reinforce", "ReinforceAgent"),
}

_LAZY: dict[str, str] = {
    "ReinforceAgent": "dr_bench.agents.reinforce",
    "ReinforceConfig": "dr_bench.agents.reinforce",
    "reinforce_weights": "dr_bench.agents.reinforce",
    "A2CAgent": "dr_bench.agents.a2c",
    "A2CConfig": "dr_bench.agents.a2c",
    "PPOAgent": "dr_bench.agents.ppo",
    "PPOConfig": "dr_bench.agents.ppo",
}


class _Registry(Mapping[str, type[Agent]]):
    """Algorithm name -> Agent class, importing each module on first access."""

    def __getitem__(self, name: str) -> type[Agent]:
        if name not in _ENTRIES:
            raise KeyError(name)
        module, attr = _ENTRIES[name]
        return getattr(importlib.import_module(module), attr)

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(_ENTRIES))

    def __len__(self) -> int:
        return len(_ENTRIES)

    def __repr__(self) -> str:
        return f"AGENTS({', '.join(self)})"


AGENTS: Mapping[str, type[Agent]] = _Registry()


def agent_class(name: str) -> type[Agent]:
    """The Agent class registered under ``name``; ValueError for an unknown name."""
    if name not in _ENTRIES:
        raise ValueError(f"unknown algorithm {name!r}; valid: {', '.join(AGENTS)}")
    return AGENTS[name]


def make_agent(name: str, env: gym.Env | VectorEnv, config: Any = None, seed: int = 0, threads: int = 1) -> Agent:
    """A fresh agent of algorithm ``name`` for ``env`` (a vector env for agents that take one).

    ``config``: None (defaults), the algorithm's config dataclass, or a dict of its fields. ``threads``:
    torch threads.
    """
    return agent_class(name)(env, config, seed, threads)


def load_agent(path: str | os.PathLike[str], env: gym.Env | VectorEnv | None = None, threads: int = 1) -> Agent:
    """Load any dr-bench model file; see :meth:`Agent.load`."""
    return Agent.load(path, env, threads)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'dr_bench.agents' has no attribute {name!r}")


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
    "TrainingProgress",
    "agent_class",
    "load_agent",
    "make_agent",
    "reinforce_weights",
    "seed_everything",
]
