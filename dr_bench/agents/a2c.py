"""Advantage actor-critic (Mnih et al. 2016, "Asynchronous methods for deep reinforcement
learning", ICML), synchronous, single environment, one-step TD advantage.

Per transition (s, a, r, s', terminated), with the critic V (Mnih et al. 2016, Sec. 4):

    td_target = r + gamma * V(s') * (1 - terminated)      # truncation still bootstraps
    advantage = td_target - V(s)
    loss      = -log pi(a|s) * advantage.detach()
                + critic_coef * (td_target.detach() - V(s))^2
                - entropy_coef * H(pi(.|s))

averaged over every ``batch_size`` consecutive transitions (batches span episodes).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

from dr_bench.agents.agent import Agent, check_loss, tensor_from_bytes, tensor_to_bytes
from dr_bench.agents.budget import Budget, EpisodeCallback
from dr_bench.agents.networks import GaussianMLPPolicy, mlp


@dataclass(frozen=True)
class A2CConfig:
    """Hyperparameters of :class:`A2CAgent` (defaults: the seed report's values)."""

    learning_rate: float = 1e-3  #: Adam step size (one optimizer over actor and critic)
    gamma: float = 0.99  #: discount factor in the TD target
    hidden_size: int = 64  #: width of the two hidden layers of actor and critic MLPs
    batch_size: int = 32  #: transitions per update
    critic_coef: float = 0.5  #: weight of the squared TD error in the loss
    entropy_coef: float = 0.25  #: weight of the entropy bonus in the loss
    log_std_init: float = 0.0  #: initial log standard deviation of the Gaussian policy

    def __post_init__(self) -> None:
        if self.hidden_size < 1 or self.batch_size < 1:
            raise ValueError("hidden_size and batch_size must be positive")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        if self.learning_rate <= 0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate}")


def td_target(rewards: torch.Tensor, next_values: torch.Tensor, terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """r + gamma * V(s') * (1 - terminated): no bootstrap only on true termination."""
    return rewards + gamma * next_values * (1.0 - terminated)


class _Transitions:
    """Transitions collected since the last update (kept in checkpoints for exact resume)."""

    FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")

    def __init__(self) -> None:
        self.data: dict[str, list[np.ndarray]] = {k: [] for k in self.FIELDS}

    def __len__(self) -> int:
        return len(self.data["rewards"])

    def add(self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool) -> None:
        self.data["obs"].append(np.asarray(obs, dtype=np.float32).reshape(-1))
        self.data["actions"].append(np.asarray(action, dtype=np.float32))
        self.data["rewards"].append(np.float64(reward))
        self.data["next_obs"].append(np.asarray(next_obs, dtype=np.float32).reshape(-1))
        self.data["terminated"].append(np.float64(terminated))

    def tensors(self) -> dict[str, torch.Tensor]:
        return {k: torch.as_tensor(np.stack(v)) for k, v in self.data.items()}

    def clear(self) -> None:
        for v in self.data.values():
            v.clear()


class A2CAgent(Agent):
    """One-step advantage actor-critic: Gaussian MLP actor, separate MLP state-value critic."""

    algo = "a2c"
    config_class = A2CConfig
    config: A2CConfig

    def _build(self) -> None:
        cfg = self.config
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
            torch.manual_seed(self.seed)
            self.actor = GaussianMLPPolicy(self.obs_dim, self.act_dim, cfg.hidden_size, cfg.log_std_init)
            self.critic = mlp(self.obs_dim, 1, cfg.hidden_size)
        params = [*self.actor.parameters(), *self.critic.parameters()]
        self.optimizer = torch.optim.Adam(params, lr=cfg.learning_rate)
        self.buffer = _Transitions()

    def _sample(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            obs_t = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
            return self.actor.sample(obs_t, self._generator)[0].numpy()

    def _learn(self, budget: Budget, callback: EpisodeCallback | None) -> None:
        assert self.env is not None
        while not budget.reached(self.episodes, self.timesteps):
            obs = self._reset_env()
            episode_return, episode_length = 0.0, 0
            while True:
                # 1. Act, step, store the transition (terminated, not truncated, stops bootstrapping).
                action = self._sample(obs)
                next_obs, reward, terminated, truncated, _ = self.env.step(self._env_action(action))
                self.buffer.add(obs, action, float(reward), next_obs, bool(terminated))
                self._timesteps += 1
                episode_return += float(reward)
                episode_length += 1

                # 2. Update every `batch_size` transitions.
                if len(self.buffer) >= self.config.batch_size:
                    self._update()

                obs = next_obs
                if terminated or truncated or budget.reached(self.episodes, self.timesteps):
                    break  # a timesteps budget ends the episode here, like a truncation
            self._episodes += 1
            if self.log is not None:
                self.log.episode(self.episodes, self.timesteps, episode_return, episode_length)
            if not self._report(callback, episode_return, episode_length):
                break

    def _update(self) -> None:
        """One Adam step on the batch's mean A2C loss (Mnih et al. 2016)."""
        cfg = self.config
        b = self.buffer.tensors()
        values = self.critic(b["obs"]).squeeze(-1)
        with torch.no_grad():
            next_values = self.critic(b["next_obs"]).squeeze(-1)
        target = td_target(b["rewards"].float(), next_values, b["terminated"].float(), cfg.gamma)
        advantage = target - values
        logp = self.actor.log_prob(b["obs"], b["actions"])
        entropy = self.actor.entropy(b["obs"])
        policy_loss = -(logp * advantage.detach())
        value_loss = (target.detach() - values) ** 2
        loss = (policy_loss + cfg.critic_coef * value_loss - cfg.entropy_coef * entropy).mean()
        check_loss(loss, self.timesteps)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        self.buffer.clear()
        if self.log is not None:  # SB3's A2C names and signs (entropy_loss = -mean entropy)
            self.log.record("train/policy_loss", policy_loss.mean().item())
            self.log.record("train/value_loss", value_loss.mean().item())
            self.log.record("train/entropy_loss", -entropy.mean().item())
            self.log.record("train/loss", loss.item())
            self.log.record("train/std", self.actor.log_std.exp().mean().item())

    def value(self, obs: np.ndarray) -> np.ndarray:
        """Critic estimate V(s) for one observation or a batch."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim))
        with torch.no_grad():
            v = self.critic(x).squeeze(-1).numpy()
        return v[0] if np.ndim(obs) == 1 else v

    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        if deterministic:
            return self.actor.mean(obs_t).numpy()
        return self.actor.sample(obs_t, self._generator).numpy()

    def _payload(self) -> dict[str, bytes]:
        pending = {k: [torch.from_numpy(np.asarray(x)) for x in v] for k, v in self.buffer.data.items()}
        state = {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "pending": pending,
        }
        return {"state.pt": tensor_to_bytes(state)}

    def _restore(self, files: Mapping[str, bytes], trust_model: bool = False) -> None:
        state = tensor_from_bytes(files["state.pt"])
        self._build()
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.optimizer.load_state_dict(state["optimizer"])
        for k in _Transitions.FIELDS:
            self.buffer.data[k] = [t.numpy() for t in state["pending"][k]]
