"""Replaying recorded transitions in a simulator: reset to recorded states, apply recorded actions.

The kit's one replay stack: calibration's objectives (:mod:`dr_bench.calibration.objectives`) and the
gap diagnosis (:mod:`dr_bench.diagnosis`) simulate through :class:`Replayer`. It takes the start states
and commands of a transitions file (the recorded full state, or the state an observation shows when
the file has none), applies each domain's ``action_delay`` to the commands, and runs one-step
predictions or multi-step open-loop rollouts under one candidate domain or many in one call, through
the engine seam (:meth:`backends.base.PhysicsBackend.rollout` and ``rollout_variants``).

Whether a simulation is batched is decided in one place, :func:`batches`: the engine's
``batched_rollout`` attribute (MuJoCo's ``mujoco.rollout``). Elsewhere, or when batching is turned off,
the seam's reference loop (``set_state``, ``step``, ``get_state``) runs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from backends.base import PhysicsBackend
from backends.registry import backend_class, backend_settings, make_backend
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import FRAME_SKIP, observation_to_state, state_to_observation
from dr_bench.transitions.npz import Transitions


def batches(backend: PhysicsBackend | type[PhysicsBackend] | str) -> bool:
    """Whether the engine runs many rollouts at once: its ``batched_rollout`` attribute, the one place
    the kit decides between batched and per-row algorithms."""
    engine = backend_class(backend) if isinstance(backend, str) else backend
    return bool(engine.batched_rollout)


def make_simulator(backend: str, options: Mapping[str, Any] | None = None, threads: int | None = None
                   ) -> PhysicsBackend:
    """The engine called ``backend`` with its ``options``, and ``threads`` for an engine that takes a
    thread count (an explicit ``threads`` option wins)."""
    options = dict(options or {})
    if threads is not None and "threads" in backend_settings(backend):
        options.setdefault("threads", threads)
    return make_backend(backend, **options)


def recorded_states(real: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """Every row's start state: the recorded full state, or the state its observation shows (rootx = 0,
    velocities past the observation's clip lost) in an observation-only file."""
    if real.has_state:
        return real.qpos.copy(), real.qvel.copy()
    return observation_to_state(real.observations)


def delayed_actions(actions: np.ndarray, step_in_episode: np.ndarray, steps: int) -> np.ndarray:
    """The action the motors apply at each row under a delay of ``steps`` control steps: the command
    ``steps`` rows earlier in the same episode, zeros in an episode's first ``steps`` rows."""
    if steps == 0:
        return actions
    out = np.zeros_like(actions)
    rows = np.flatnonzero(step_in_episode >= steps)
    out[rows] = actions[rows - steps]
    return out


def engine_values(domain: DomainParameters) -> tuple[float, ...]:
    """The domain's values the engine sees (what :meth:`Replayer.set_domain` puts into it)."""
    return tuple(getattr(domain, n) for n in DomainParameters.physical_names())


def replayed_key(domain: DomainParameters) -> tuple[float, ...]:
    """What a replay of ``domain`` depends on: the engine's values and the action delay (not the sensor noise)."""
    return (*engine_values(domain), domain.action_delay)


class Replayer:
    """Replays recorded rows (start states ``qpos``, ``qvel`` and commands ``actions``) in ``sim``.

    ``step_in_episode`` (each row's step within its episode) places the delayed commands; without it
    the rows count as one episode. ``batched=False`` runs the reference loop even
    on an engine that batches. Counts the control steps simulated (``control_steps``) and the seconds
    spent in the engine (``sim_seconds``). Without recorded rows it still runs :meth:`rollout` and
    :meth:`rollout_many` from given states. It takes itself to be the only one setting the engine's
    parameters: it skips setting values it set last.
    """

    def __init__(self, sim: PhysicsBackend, qpos: np.ndarray | None = None, qvel: np.ndarray | None = None,
                 actions: np.ndarray | None = None, step_in_episode: np.ndarray | None = None,
                 batched: bool = True) -> None:
        self.sim = sim
        self.qpos, self.qvel, self.actions = qpos, qvel, actions
        if step_in_episode is None and actions is not None:  # the rows as one episode
            step_in_episode = np.arange(len(actions))
        self.step_in_episode = step_in_episode
        #: whether this replayer batches: the engine's attribute, unless batching is turned off
        self.batched = bool(batched) and batches(sim)
        self.control_steps = 0
        #: called with each replay's control steps (a progress bar's update), when set
        self.on_steps: Callable[[int], None] | None = None
        self.sim_seconds = 0.0
        self._physical: tuple[float, ...] | None = None
        self._delayed: dict[int, np.ndarray] = {}

    @classmethod
    def from_transitions(cls, sim: PhysicsBackend, real: Transitions, batched: bool = True) -> Replayer:
        """A replayer of every row of a transitions file."""
        qpos, qvel = recorded_states(real)
        starts = np.array([a for a, _ in real.episode_bounds()])
        step_in_episode = np.arange(len(real)) - starts[real.episode_index()]
        return cls(sim, qpos, qvel, real.actions, step_in_episode, batched)

    @contextmanager
    def timed(self) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.sim_seconds += time.perf_counter() - start

    def set_domain(self, domain: DomainParameters) -> None:
        """Put the domain's physical values into the engine (only when they changed)."""
        key = engine_values(domain)
        if key != self._physical:
            with self.timed():
                self.sim.set_parameters(domain.to_physical())
            self._physical = key

    def applied_actions(self, delay: int) -> np.ndarray:
        """Every row's command as the motors apply it under ``delay`` (cached)."""
        if delay not in self._delayed:
            self._delayed[delay] = delayed_actions(self.actions, self.step_in_episode, delay)
        return self._delayed[delay]

    def _rollout(self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with self.timed():
            if self.batched:
                return self.sim.rollout(qpos, qvel, ctrl, FRAME_SKIP)
            return PhysicsBackend.rollout(self.sim, qpos, qvel, ctrl, FRAME_SKIP)

    def predict(self, domain: DomainParameters, rows: np.ndarray, qpos: np.ndarray | None = None,
                qvel: np.ndarray | None = None) -> np.ndarray:
        """Predicted next observations [len(rows), 11] from the rows' start states (or the given ones)."""
        self.set_domain(domain)
        ctrl = self.applied_actions(domain.action_delay)[rows]
        qpos = self.qpos[rows] if qpos is None else qpos
        qvel = self.qvel[rows] if qvel is None else qvel
        out_qpos, out_qvel = self._rollout(qpos, qvel, ctrl)
        self._count(len(rows))
        return state_to_observation(out_qpos[:, 0], out_qvel[:, 0])

    def _count(self, steps: int) -> None:
        self.control_steps += steps
        if self.on_steps is not None:
            self.on_steps(steps)

    def predict_many(self, domains: Sequence[DomainParameters], rows: np.ndarray) -> list[np.ndarray]:
        """:meth:`predict` for each domain; batched, all domains go to one ``rollout_variants`` call (on
        MuJoCo one ``mujoco.rollout`` over a list of models)."""
        if not self.batched:
            return [self.predict(domain, rows) for domain in domains]
        k, n = len(domains), len(rows)
        ctrl = np.concatenate([self.applied_actions(d.action_delay)[rows] for d in domains])
        qpos, qvel = self.rollout_many(domains, np.repeat(np.arange(k), n), np.tile(self.qpos[rows], (k, 1)),
                                       np.tile(self.qvel[rows], (k, 1)), ctrl[:, None, :])
        return [state_to_observation(qpos[j * n : (j + 1) * n, -1], qvel[j * n : (j + 1) * n, -1]) for j in range(k)]

    def rollout(self, domain: DomainParameters, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop rollouts (qpos, qvel [N, T, 6]) under ``domain``; ``ctrl`` [N, T, 3] as the motors
        apply it (or [N, 3] for one step)."""
        self.set_domain(domain)
        out = self._rollout(qpos, qvel, ctrl)
        self._count(out[0].shape[0] * out[0].shape[1])
        return out

    def rollout_many(self, domains: Sequence[DomainParameters], domain_of_row: np.ndarray, qpos: np.ndarray,
                     qvel: np.ndarray, ctrl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`rollout` with row ``i`` under ``domains[domain_of_row[i]]``: one ``rollout_variants``
        call when batched (the engine's parameters stay as they were), else domain by domain. ``ctrl``
        is [N, T, 3]."""
        if not self.batched:
            out_qpos = np.empty((len(qpos), ctrl.shape[1], qpos.shape[1]))
            out_qvel = np.empty_like(out_qpos)
            for j, domain in enumerate(domains):
                picked = domain_of_row == j
                if picked.any():
                    out_qpos[picked], out_qvel[picked] = self.rollout(domain, qpos[picked], qvel[picked], ctrl[picked])
            return out_qpos, out_qvel
        with self.timed():
            out = self.sim.rollout_variants([d.to_physical() for d in domains], domain_of_row, qpos, qvel, ctrl,
                                            FRAME_SKIP)
        self._count(out[0].shape[0] * out[0].shape[1])
        return out
