"""The calibration's objectives: the distance of candidate parameter sets to the real data.

Both simulate through the kit's one replay stack, :class:`dr_bench.rollout.replay.Replayer`.

:class:`ReplayObjective` (mode ``replay``)
    one control step from every real state with the real action, per candidate; all candidates of a
    call go to one :meth:`~dr_bench.rollout.replay.Replayer.predict_many` (on MuJoCo a single
    ``mujoco.rollout`` call over a list of models). The dimensions compared are the 11 of the one-step
    change ``next_observation - observation``, standardized by the real change's spread.
:class:`RolloutObjective` (mode ``rollout``)
    the policy's episodes in the simulator with each candidate, common random numbers; on an engine
    that batches, all episodes of all candidates step in lockstep through
    :meth:`~dr_bench.rollout.replay.Replayer.rollout_many`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from dr_bench.agents import load_agent
from dr_bench.calibration.distance import WassersteinDistance
from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import FRAME_SKIP, INIT_QPOS, HopperEnv, state_to_observation
from dr_bench.names import BUILTIN_POLICIES
from dr_bench.rollout.collection import RandomPolicy
from dr_bench.rollout.replay import Replayer, batches, make_simulator
from dr_bench.transitions.npz import Transitions

ROLLOUT_SEED_BASE = 1_000_000  # simulated episodes' reset seeds start here (collect uses seed + episode)


class Objective:
    """Distance of candidate parameter sets to the real data; counts the simulations."""

    evaluations: int = 0  # candidate parameter sets evaluated

    @property
    def sim_steps(self) -> int:
        """Physics steps simulated (one control step is ``FRAME_SKIP`` of them)."""
        raise NotImplementedError

    def __call__(self, candidates: Sequence[DomainParameters]) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        pass


class ReplayObjective(Objective):
    """Replay mode: one control step from every real state with the real action, per candidate.

    ``settings.transitions`` replays a fixed random subset of the rows (drawn with ``seed``).
    """

    def __init__(
        self, real: Transitions, backend: str, settings: CalibrationSettings, seed: int = 0,
        backend_options: Mapping[str, Any] | None = None,
    ) -> None:
        rows = np.arange(len(real))
        if settings.transitions is not None and settings.transitions < len(real):
            rows = np.sort(np.random.default_rng(seed).choice(len(real), settings.transitions, replace=False))
        self.rows = rows
        self.obs, self.actions = real.observations[rows], real.actions[rows]
        self.distance = WassersteinDistance(real.next_observations[rows] - self.obs)
        self.backend_name = backend
        self.backend_options = dict(backend_options or {})
        self.settings = settings
        self.sim = make_simulator(backend, self.backend_options, settings.threads)
        self.replayer = Replayer.from_transitions(self.sim, real, batched=settings.batched)

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def sim_steps(self) -> int:
        return self.replayer.control_steps * FRAME_SKIP

    def predict(self, candidates: Sequence[DomainParameters]) -> list[np.ndarray]:
        """Predicted next observations [N, 11] for each candidate."""
        self.evaluations += len(candidates)
        return self.replayer.predict_many(candidates, self.rows)

    def __call__(self, candidates: Sequence[DomainParameters]) -> np.ndarray:
        return np.array([self.distance(pred - self.obs) for pred in self.predict(candidates)])

    def close(self) -> None:
        self.sim.close()


class RolloutObjective(Objective):
    """Rollout mode: run the policy in the simulator with each candidate (common random numbers).

    Episode k of every candidate resets with the same seed and, for the built-in random policies, draws
    its actions from its own generator seeded ``(seed, k)``; a stochastic model policy is reseeded to
    ``seed`` before each candidate. On an engine that batches, for built-in or deterministic policies,
    all episodes of all candidates run in lockstep: one batched replay call over every live episode
    and one batched policy call per control step; elsewhere each episode runs through the env. Both
    give the same data (MuJoCo's one-step result does not depend on the solver's warm start here, see
    the replay test).
    """

    def __init__(
        self, real: Transitions, backend: str, settings: CalibrationSettings, policy: str | Path | None = None,
        seed: int = 0, backend_options: Mapping[str, Any] | None = None,
    ) -> None:
        meta = real.meta or {}
        if policy is None:
            policy = meta.get("policy")
            if policy is None:
                raise ValueError("rollout mode needs a policy: give one (the real file's meta names none)")
        self.policy = str(policy)
        self.stochastic = (not bool(meta.get("deterministic", True))) if settings.stochastic is None else settings.stochastic
        self.distance = WassersteinDistance(np.concatenate((real.observations, real.actions), axis=1))
        self.episodes = settings.rollout_episodes or len(real.episode_bounds())
        self.max_steps = settings.max_episode_steps
        self.seed = int(seed)
        self.reset_seeds = [ROLLOUT_SEED_BASE + 1000 * self.seed + k for k in range(self.episodes)]
        self.env = HopperEnv(backend=backend, domain="source", backend_options=dict(backend_options or {}))
        self.agent = None
        if self.policy not in BUILTIN_POLICIES:
            if not Path(self.policy).is_file():
                raise ValueError(f"rollout policy {self.policy!r} is neither a model file nor random or smooth")
            self.agent = load_agent(self.policy, env=self.env)
        self.builtin = self.agent is None
        self.env_control_steps = 0
        lockstep = settings.batched and batches(backend) and (self.builtin or not self.stochastic)
        self.replayer = Replayer(make_simulator(backend, backend_options, settings.threads)) if lockstep else None

    @property
    def sim_steps(self) -> int:
        lockstep = self.replayer.control_steps if self.replayer is not None else 0
        return (self.env_control_steps + lockstep) * FRAME_SKIP

    def _actors(self) -> list[RandomPolicy]:
        return [RandomPolicy(self.policy, np.random.default_rng([self.seed, k])) for k in range(self.episodes)]

    def _initial_states(self) -> tuple[np.ndarray, np.ndarray]:
        """The states the env's reset draws for the episodes' seeds (Hopper-v5's reset noise)."""
        noise = self.env.task.reset_noise_scale
        qpos, qvel = [], []
        for reset_seed in self.reset_seeds:
            rng, _ = seeding.np_random(reset_seed)
            qpos.append(INIT_QPOS + rng.uniform(-noise, noise, size=INIT_QPOS.size))
            qvel.append(rng.uniform(-noise, noise, size=INIT_QPOS.size))
        return np.array(qpos), np.array(qvel)

    def simulate(self, candidate: DomainParameters) -> np.ndarray:
        """(observation, action) rows [M, 14] of the policy's episodes in the candidate domain, via the env."""
        env = self.env
        env.set_domain(candidate)
        actors = self._actors() if self.builtin else None
        if not self.builtin and self.stochastic:
            self.agent.reseed(self.seed)  # the same policy noise for every candidate
        rows = []
        for k, reset_seed in enumerate(self.reset_seeds):
            obs, _ = env.reset(seed=reset_seed)
            for _ in range(self.max_steps):
                if actors is not None:
                    action = actors[k](obs)
                else:
                    action = self.agent.act(obs, deterministic=not self.stochastic)
                action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
                rows.append(np.concatenate((obs, action)))
                obs, _, terminated, _, _ = env.step(action)
                self.env_control_steps += 1
                if terminated:
                    break
        self.evaluations += 1
        return np.array(rows)

    def simulate_many(self, candidates: Sequence[DomainParameters]) -> list[np.ndarray]:
        """:meth:`simulate` for every candidate; in lockstep on an engine that batches."""
        if self.replayer is None:
            return [self.simulate(c) for c in candidates]
        k, e = len(candidates), self.episodes
        q0, v0 = self._initial_states()
        qpos, qvel = np.tile(q0, (k, 1)), np.tile(v0, (k, 1))
        owner = np.repeat(np.arange(k), e)  # candidate of each simulated episode
        actors = [a for _ in range(k) for a in self._actors()] if self.builtin else None
        task = self.env.task
        alive = np.ones(k * e, dtype=bool)
        chunks: list[tuple[np.ndarray, np.ndarray]] = []  # (episode ids, rows [n, 14]) per control step
        for _ in range(self.max_steps):
            idx = np.flatnonzero(alive)
            if len(idx) == 0:
                break
            obs = state_to_observation(qpos[idx], qvel[idx])
            if actors is not None:
                actions = np.array([actors[i](o) for i, o in zip(idx, obs)])
            else:
                actions = np.asarray(self.agent.act(obs, deterministic=True), dtype=np.float64)
            actions = np.clip(actions, -1.0, 1.0)
            chunks.append((idx, np.concatenate((obs, actions), axis=1)))
            q, v = self.replayer.rollout_many(candidates, owner[idx], qpos[idx], qvel[idx], actions[:, None, :])
            qpos[idx], qvel[idx] = q[:, -1], v[:, -1]
            alive[idx] = task.healthy(qpos[idx], qvel[idx])
        self.evaluations += k
        ids = np.concatenate([c[0] for c in chunks])
        rows = np.concatenate([c[1] for c in chunks])
        order = np.argsort(ids, kind="stable")  # episode by episode, each in time order
        ids, rows = ids[order], rows[order]
        return [rows[owner[ids] == j] for j in range(k)]

    def __call__(self, candidates: Sequence[DomainParameters]) -> np.ndarray:
        return np.array([self.distance(rows) for rows in self.simulate_many(candidates)])

    def close(self) -> None:
        if self.replayer is not None:
            self.replayer.sim.close()
        self.env.close()
