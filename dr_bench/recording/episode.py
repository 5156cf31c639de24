"""One episode's arrays (:class:`EpisodeLog`), the same read back (:class:`RecordedEpisode`), and the
buffer that collects an episode step by step (:class:`EpisodeBuffer`)."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dr_bench.envs.hopper import CONTROL_DT, OBSERVATION_NAMES

QPOS_NAMES = ("rootx", "rootz", "rooty", "thigh", "leg", "foot")
QVEL_NAMES = tuple(f"v{name}" for name in QPOS_NAMES)
ACTION_NAMES = ("thigh", "leg", "foot")
REWARD_TERMS = ("reward_forward", "reward_ctrl", "reward_survive")  # the env's info keys


@dataclass
class EpisodeLog:
    """One episode's arrays. T steps: states ``[T+1, 6]``, actions ``[T, 3]``, rewards ``[T]``."""

    qpos: np.ndarray  # [T+1, 6] MuJoCo's order: rootx, rootz, rooty, thigh, leg, foot
    qvel: np.ndarray  # [T+1, 6]
    actions: np.ndarray  # [T, 3]
    rewards: np.ndarray  # [T]
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)  # name -> [T]
    observations: np.ndarray | None = None  # [T+1, 11]
    domain: dict[str, Any] = field(default_factory=dict)  # domain parameters (static over the episode)
    effects: dict[str, Any] = field(default_factory=dict)  # unmodelled effects, {name: value}
    episode: int = 0
    dt: float = CONTROL_DT  # control step, s
    terminated: bool = False
    truncated: bool = False
    meta: dict[str, Any] = field(default_factory=dict)  # provenance (backend, policy, ...), JSON-able

    def __post_init__(self) -> None:
        self.qpos = np.asarray(self.qpos, dtype=np.float64)
        self.qvel = np.asarray(self.qvel, dtype=np.float64)
        self.actions = np.asarray(self.actions, dtype=np.float64).reshape(-1, len(ACTION_NAMES))
        self.rewards = np.asarray(self.rewards, dtype=np.float64).reshape(-1)
        self.reward_terms = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in self.reward_terms.items()}
        if self.observations is not None:
            self.observations = np.asarray(self.observations, dtype=np.float64)
        t = len(self.actions)
        expected = {"qpos": (self.qpos, (t + 1, 6)), "qvel": (self.qvel, (t + 1, 6)), "rewards": (self.rewards, (t,))}
        if self.observations is not None:
            expected["observations"] = (self.observations, (t + 1, len(OBSERVATION_NAMES)))
        expected.update({f"reward_terms[{k!r}]": (v, (t,)) for k, v in self.reward_terms.items()})
        for name, (value, shape) in expected.items():
            if value.shape != shape:
                raise ValueError(f"episode {self.episode}: {name} has shape {value.shape}, expected {shape} "
                                 f"for {t} steps")
        self.episode, self.dt = int(self.episode), float(self.dt)
        self.terminated, self.truncated = bool(self.terminated), bool(self.truncated)

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())

    def sha256(self, stored_json: Sequence[str], with_observations: bool = True) -> str:
        """SHA-256 of what a recording holds of the episode and reads back: its arrays (float64; the
        observations with ``with_observations``, as recorded), step count, dt and end, and the JSON texts
        it stores of the domain, effects and meta (``stored_json``). A recording stores it with the
        episode, and reading checks it: damage that still decodes shows."""
        digest = hashlib.sha256()
        terms = [self.reward_terms[k] for k in sorted(self.reward_terms)]
        observations = [self.observations] if with_observations and self.observations is not None else []
        for array in (self.qpos, self.qvel, self.actions, self.rewards, *terms, *observations):
            digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
        texts = (f"{self.length},{self.dt!r},{self.terminated},{self.truncated},{','.join(sorted(self.reward_terms))}",
                 *stored_json)
        digest.update("\0".join(texts).encode())
        return digest.hexdigest()


@dataclass(kw_only=True)
class RecordedEpisode(EpisodeLog):
    """An episode read back from a recording, with where it was found."""

    root: str
    recording_id: str = ""
    application_id: str = ""
    step_offset: int = 0

    @property
    def key(self) -> tuple[str, int]:
        return self.root, self.episode


class EpisodeBuffer:
    """Collects one episode step by step (cheap list appends); :meth:`finish` gives the EpisodeLog."""

    def __init__(self, episode: int = 0, domain: Mapping[str, Any] | None = None,
                 effects: Mapping[str, Any] | None = None, dt: float = CONTROL_DT,
                 meta: Mapping[str, Any] | None = None) -> None:
        self.episode, self.dt = int(episode), float(dt)
        self.domain, self.effects, self.meta = dict(domain or {}), dict(effects or {}), dict(meta or {})
        self._qpos: list[np.ndarray] = []
        self._qvel: list[np.ndarray] = []
        self._obs: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._infos: list[Mapping[str, Any]] = []

    @classmethod
    def for_env(cls, env: Any, episode: int = 0, effects: Mapping[str, Any] | None = None,
                meta: Mapping[str, Any] | None = None) -> EpisodeBuffer:
        """A buffer for the episode now starting in ``env`` (domain and control step read from it)."""
        base = env.unwrapped
        info = {"backend": getattr(base, "backend_name", None), **dict(meta or {})}
        return cls(episode, base.domain.as_dict(), effects, base.dt, info)

    def start(self, qpos: np.ndarray, qvel: np.ndarray, observation: np.ndarray | None = None) -> None:
        """The state after the reset."""
        if self._qpos:
            raise ValueError("EpisodeBuffer.start called twice; make one buffer per episode")
        self._qpos.append(np.array(qpos, dtype=np.float64))
        self._qvel.append(np.array(qvel, dtype=np.float64))
        if observation is not None:
            self._obs.append(np.array(observation, dtype=np.float64))

    def add(self, action: np.ndarray, reward: float, qpos: np.ndarray, qvel: np.ndarray,
            observation: np.ndarray | None = None, info: Mapping[str, Any] | None = None) -> None:
        """One step: the action applied, the reward received and the state (observation) after it.

        The arrays are kept as given, not copied (``finish`` stacks them): pass arrays that are not
        changed afterwards (``env.unwrapped.state()`` and ``env.step`` return fresh ones)."""
        self._actions.append(action)
        self._rewards.append(reward)
        self._qpos.append(qpos)
        self._qvel.append(qvel)
        if observation is not None:
            self._obs.append(observation)
        if info is not None:
            self._infos.append(info)  # reward terms are picked out at finish

    def __len__(self) -> int:
        return len(self._actions)

    def finish(self, terminated: bool = False, truncated: bool = False) -> EpisodeLog:
        if not self._qpos:
            raise ValueError("EpisodeBuffer.finish before start: no initial state")
        n = len(self._actions)
        infos = self._infos if len(self._infos) == n else []
        terms = {k: np.array([info[k] for info in infos], dtype=np.float64)
                 for k in REWARD_TERMS if infos and all(k in info for info in infos)}
        obs = np.array(self._obs, dtype=np.float64) if self._obs and len(self._obs) == n + 1 else None
        return EpisodeLog(
            qpos=np.array(self._qpos, dtype=np.float64), qvel=np.array(self._qvel, dtype=np.float64),
            actions=np.array(self._actions, dtype=np.float64) if n else np.zeros((0, len(ACTION_NAMES))),
            rewards=np.array(self._rewards, dtype=np.float64), reward_terms=terms, observations=obs,
            domain=self.domain, effects=self.effects, episode=self.episode, dt=self.dt,
            terminated=terminated, truncated=truncated, meta=self.meta,
        )
