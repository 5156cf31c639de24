"""Training logs of the agents: an SB3 ``Logger`` set with ``set_logger``. The kit's own agents (REINFORCE,
A2C) write SB3's scalar names to it, one row per finished training episode (SB3's PPO: one per rollout)."""

from __future__ import annotations

from collections import deque

import numpy as np
from stable_baselines3.common.logger import Logger

STATS_WINDOW = 100  # episodes behind rollout/ep_rew_mean and ep_len_mean (SB3's stats_window_size)


class TrainingLog:
    """Training scalars averaged over the updates of an episode, dumped with SB3's rollout statistics."""

    def __init__(self, logger: Logger) -> None:
        self.logger = logger
        self.recent: deque[tuple[float, int]] = deque(maxlen=STATS_WINDOW)

    def record(self, key: str, value: float) -> None:
        """A training scalar (e.g. train/policy_loss), averaged until the next dump."""
        self.logger.record_mean(key, float(value))

    def episode(self, episodes: int, timesteps: int, episode_return: float, episode_length: int) -> None:
        """Dump one row for the episode just finished (``episodes`` and ``timesteps``: the agent's totals)."""
        self.recent.append((float(episode_return), int(episode_length)))
        returns, lengths = zip(*self.recent, strict=True)
        self.logger.record("rollout/ep_rew_mean", float(np.mean(returns)))
        self.logger.record("rollout/ep_len_mean", float(np.mean(lengths)))
        self.logger.record("time/episodes", int(episodes))
        self.logger.record("time/total_timesteps", int(timesteps), exclude="tensorboard")  # as SB3's PPO does
        self.logger.dump(step=int(timesteps))


class LogsTraining:
    """What every agent has for logs: ``set_logger``, and ``log`` for the kit's agents to write to."""

    log: TrainingLog | None = None

    def set_logger(self, logger: Logger | None) -> None:
        """Write training scalars to this SB3 Logger (None: none); the logger is not saved with the agent."""
        self.log = TrainingLog(logger) if logger is not None else None
