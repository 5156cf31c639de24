"""The return gap: a policy's mean return in the simulator, before and after the effects, against the data's."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from dr_bench import HOPPER_ENV_ID
from dr_bench.agents import Agent, load_agent
from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.fit import with_values
from dr_bench.diagnosis.report import ReturnGap
from dr_bench.domain.parameters import DomainParameters
from dr_bench.rollout.evaluation import Evaluator
from dr_bench.transitions.npz import Transitions


def _env_options(backend_options: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in backend_options.items() if k != "threads"}


def load_policy(policy: str | os.PathLike[str], backend: str, domain: DomainParameters,
                backend_options: Mapping[str, Any], trust_model: bool = False) -> Agent:
    """The model ``policy`` (a dr-bench or SB3 model), checked against the env: loaded before the
    diagnosis, so a file that does not fit (or that only unpickling reads) is refused at once."""
    env = gym.make(HOPPER_ENV_ID, backend=backend, domain=domain, backend_options=_env_options(backend_options))
    try:
        return load_agent(policy, env, trust_model=trust_model)
    finally:
        env.close()


def return_gap(real: Transitions, agent: Agent, backend: str, domain: DomainParameters,
               values: Mapping[str, float], backend_options: Mapping[str, Any], cfg: DiagnosisConfig,
               seed: int = 0) -> ReturnGap:
    """The policy's mean return in the simulator, before and after the effects ``values``, against
    the mean episode return of the data (``cfg.return_episodes`` deterministic episodes each)."""
    episodes_returns = [float(real.rewards[a:b].sum()) for a, b in real.episode_bounds()]
    real_mean = float(np.mean(episodes_returns))
    options = _env_options(backend_options)
    after_domain = with_values(domain, dict(values))
    if "observation_noise" in values:
        after_domain = after_domain.replace(observation_noise=float(values["observation_noise"]))
    returns = {}
    for label, dom in (("before", domain), ("after", after_domain)):
        evaluator = Evaluator(backend, dom, options, pool_size=min(cfg.return_episodes, 10))
        try:
            result = evaluator.evaluate(lambda obs: agent.act(obs, deterministic=True), cfg.return_episodes, seed=seed)
        finally:
            evaluator.close()
        returns[label] = float(result.returns.mean())
    return ReturnGap(real=real_mean, episodes=cfg.return_episodes,
                     sim_before=returns["before"], before=float(abs(returns["before"] - real_mean)),
                     sim_after=returns["after"], after=float(abs(returns["after"] - real_mean)))
