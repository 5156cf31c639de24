"""Recording an evaluation: the observer that buffers each episode and hands it to a recorder."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from dr_bench.recording.episode import EpisodeBuffer
from dr_bench.recording.writer import RerunRecorder
from dr_bench.rollout.evaluation import EpisodeObserver


class RecordingObserver(EpisodeObserver):
    """Fills an :class:`EpisodeBuffer` per episode of an evaluation and logs each finished episode to
    ``recorder`` under ``root``, numbered by its index in the evaluation, with its reset seed and ``meta``.

    Use as ``evaluator.evaluate(policy, n, seed, observer=RecordingObserver(recorder, "eval"))``."""

    def __init__(self, recorder: RerunRecorder, root: str = "eval", meta: Mapping[str, Any] | None = None) -> None:
        self.recorder, self.root, self.meta = recorder, root, dict(meta or {})
        self._buffers: dict[int, EpisodeBuffer] = {}
        # env.unwrapped.state of each env, looked up once: skips the wrappers at every step
        self._state: dict[gym.Env, Callable[[], tuple[np.ndarray, np.ndarray]]] = {}

    def on_reset(self, episode: int, env: gym.Env, observation: np.ndarray, reset_seed: int) -> None:
        state = self._state.get(env)
        if state is None:
            state = self._state[env] = env.unwrapped.state
        buffer = self._buffers[episode] = EpisodeBuffer.for_env(
            env, episode, meta={"reset_seed": reset_seed, **self.meta})
        buffer.start(*state(), observation=observation)

    def on_step(self, episode: int, env: gym.Env, action: np.ndarray, observation: np.ndarray, reward: float,
                terminated: bool, truncated: bool, info: Mapping[str, Any]) -> None:
        self._buffers[episode].add(action, reward, *self._state[env](), observation=observation, info=info)

    def on_end(self, episode: int, env: gym.Env, terminated: bool, truncated: bool) -> None:
        self.recorder.log_episode(self._buffers.pop(episode).finish(terminated, truncated), root=self.root)
