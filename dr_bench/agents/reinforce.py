"""REINFORCE (Williams 1992, "Simple statistical gradient-following algorithms for
connectionist reinforcement learning", Machine Learning 8) with three return weightings.

Policy gradient estimate per episode (Williams 1992, eq. for the episodic REINFORCE rule):

    grad J ~= sum_t grad log pi(a_t | s_t) * w_t,     G_t = sum_k gamma^k r_{t+k}

with w_t = G_t ("none"), G_t - b ("constant"), or (G_t - mean G) / (std G + eps)
("whitened", over the episode's time steps).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from dr_bench.agents.agent import Agent, check_loss, tensor_from_bytes, tensor_to_bytes
from dr_bench.agents.budget import Budget, EpisodeCallback
from dr_bench.agents.networks import GaussianMLPPolicy

BASELINES = ("none", "constant", "whitened")


@dataclass(frozen=True)
class ReinforceConfig:
    """Hyperparameters of :class:`ReinforceAgent`."""

    hidden_size: int = 64  #: width of the policy MLP's two hidden layers
    learning_rate: float = 1e-3  #: Adam step size
    gamma: float = 0.99  #: discount factor of the return G_t
    baseline: str = "none"  #: return weighting: "none" (G_t), "constant" (G_t - b), "whitened" (standardized G_t)
    constant_baseline: float = 20.0  #: b, subtracted from G_t when baseline is "constant"
    batch_episodes: int = 1  #: episodes collected per policy update
    log_std_init: float = 0.0  #: initial log standard deviation of the Gaussian policy

    def __post_init__(self) -> None:
        if self.baseline not in BASELINES:
            raise ValueError(f"unknown REINFORCE baseline {self.baseline!r}; valid: {', '.join(BASELINES)}")
        if self.hidden_size < 1 or self.batch_episodes < 1:
            raise ValueError("hidden_size and batch_episodes must be positive")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if self.learning_rate <= 0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate}")


def discounted_returns(rewards: Sequence[float] | np.ndarray, gamma: float) -> np.ndarray:
    """G_t = sum_k gamma^k r_{t+k} for every step of one episode (float64)."""
    r = np.asarray(rewards, dtype=np.float64)
    returns = np.zeros_like(r)
    running = 0.0
    for t in range(len(r) - 1, -1, -1):
        running = r[t] + gamma * running
        returns[t] = running
    return returns


def reinforce_weights(
    rewards: Sequence[float] | np.ndarray,
    gamma: float,
    baseline: str,
    constant: float = 20.0,
    eps: float = 1e-8,
) -> np.ndarray:
    """Per-step weights w_t multiplying grad log pi(a_t|s_t) for one episode (Williams 1992).

    ``baseline``: "none" -> G_t; "constant" -> G_t - constant; "whitened" ->
    (G_t - mean_t G) / (std_t G + eps), population std over the episode.
    """
    returns = discounted_returns(rewards, gamma)
    if baseline == "none":
        return returns
    if baseline == "constant":
        return returns - constant
    if baseline == "whitened":
        return (returns - returns.mean()) / (returns.std() + eps)
    raise ValueError(f"unknown REINFORCE baseline {baseline!r}; valid: {', '.join(BASELINES)}")


@dataclass
class _Episode:
    """One finished episode kept until the next update."""

    obs: np.ndarray  # (T, obs_dim) float32
    actions: np.ndarray  # (T, act_dim) float32, raw (unclipped) samples
    rewards: np.ndarray  # (T,) float64


class ReinforceAgent(Agent):
    """Monte Carlo policy gradient with a Gaussian MLP policy; one update per batch of episodes."""

    algo = "reinforce"
    config_class = ReinforceConfig
    config: ReinforceConfig

    def _build(self) -> None:
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
            torch.manual_seed(self.seed)
            self.policy = GaussianMLPPolicy(self.obs_dim, self.act_dim, self.config.hidden_size, self.config.log_std_init)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=self.config.learning_rate)
        self._pending: list[_Episode] = []  # finished episodes not yet used by an update

    def _sample(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            obs_t = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
            return self.policy.sample(obs_t, self._generator)[0].numpy()

    def _learn(self, budget: Budget, callback: EpisodeCallback | None) -> None:
        assert self.env is not None
        cfg = self.config
        while not budget.reached(self.episodes, self.timesteps):
            # 1. Roll out one episode with the current stochastic policy.
            obs = self._reset_env()
            ep_obs, ep_actions, ep_rewards = [], [], []
            while True:
                action = self._sample(obs)
                next_obs, reward, terminated, truncated, _ = self.env.step(self._env_action(action))
                ep_obs.append(np.asarray(obs, dtype=np.float32).reshape(-1))
                ep_actions.append(action)
                ep_rewards.append(float(reward))
                self._timesteps += 1
                obs = next_obs
                if terminated or truncated or budget.reached(self.episodes, self.timesteps):
                    break  # a timesteps budget ends the episode here, like a truncation
            self._episodes += 1
            self._pending.append(_Episode(np.stack(ep_obs), np.stack(ep_actions), np.asarray(ep_rewards)))

            # 2. Policy-gradient step once every `batch_episodes` episodes.
            if len(self._pending) >= cfg.batch_episodes:
                self._update()

            # 3. Log and report the episode; the callback may stop training.
            if self.log is not None:
                self.log.episode(self.episodes, self.timesteps, sum(ep_rewards), len(ep_rewards))
            if not self._report(callback, sum(ep_rewards), len(ep_rewards)):
                break

    def _update(self) -> None:
        """One Adam step on -(1/N) sum_episodes sum_t log pi(a_t|s_t) w_t (Williams 1992)."""
        cfg = self.config
        losses = []
        for ep in self._pending:
            weights = reinforce_weights(ep.rewards, cfg.gamma, cfg.baseline, cfg.constant_baseline)
            logp = self.policy.log_prob(torch.as_tensor(ep.obs), torch.as_tensor(ep.actions))
            losses.append(-(logp * torch.as_tensor(weights, dtype=torch.float32)).sum())
        loss = torch.stack(losses).mean()
        check_loss(loss, self.timesteps)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        self._pending.clear()
        if self.log is not None:
            self.log.record("train/policy_loss", loss.item())
            self.log.record("train/std", self.policy.log_std.exp().mean().item())

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        if deterministic:
            return self.policy.mean(obs_t).numpy()
        return self.policy.sample(obs_t, self._generator).numpy()

    def _payload(self) -> dict[str, bytes]:
        pending = [
            {"obs": torch.from_numpy(e.obs), "actions": torch.from_numpy(e.actions), "rewards": torch.from_numpy(e.rewards)}
            for e in self._pending
        ]
        state = {"policy": self.policy.state_dict(), "optimizer": self.optimizer.state_dict(), "pending": pending}
        return {"state.pt": tensor_to_bytes(state)}

    def _restore(self, files: Mapping[str, bytes], trust_model: bool = False) -> None:
        state = tensor_from_bytes(files["state.pt"])
        self._build()
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._pending = [
            _Episode(p["obs"].numpy(), p["actions"].numpy(), p["rewards"].numpy()) for p in state["pending"]
        ]
