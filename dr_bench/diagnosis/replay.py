"""One-step and multi-step replay of recorded transitions in a simulator, batched and timed.

Every simulation of a diagnosis goes through :class:`Replayer`, which counts the seconds spent in the
engine (``sim_seconds``) so the report can split its time between simulation and fitting.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np

from backends.base import PhysicsBackend, make_backend
from dr_bench.diagnosis.data import FRAME_SKIP, Dataset
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import state_to_observation


class Replayer:
    """Replays rows of a :class:`Dataset` in ``backend`` under given domain parameters."""

    def __init__(self, backend: PhysicsBackend, data: Dataset) -> None:
        self.backend = backend
        self.data = data
        self.sim_seconds = 0.0
        self.replayed = 0  # transitions simulated (control steps)
        self._physical: tuple | None = None
        self._delayed: dict[int, np.ndarray] = {}
        #: whether the engine batches rollouts (MuJoCo) or loops in Python
        self.batched = type(backend).rollout is not PhysicsBackend.rollout

    @contextmanager
    def timed(self):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.sim_seconds += time.perf_counter() - start

    def set_domain(self, domain: DomainParameters) -> None:
        key = tuple(getattr(domain, n) for n in DomainParameters.physical_names())
        if key != self._physical:
            with self.timed():
                self.backend.set_parameters(domain.to_physical())
            self._physical = key

    def applied_actions(self, delay: int) -> np.ndarray:
        if delay not in self._delayed:
            self._delayed[delay] = self.data.delayed_actions(delay)
        return self._delayed[delay]

    def predict(self, domain: DomainParameters, rows: np.ndarray, qpos: np.ndarray | None = None,
                qvel: np.ndarray | None = None) -> np.ndarray:
        """Predicted next observations [len(rows), 11] from the rows' start states (or the given ones)."""
        self.set_domain(domain)
        data = self.data
        ctrl = self.applied_actions(domain.action_delay)[rows]
        qpos = data.qpos[rows] if qpos is None else qpos
        qvel = data.qvel[rows] if qvel is None else qvel
        with self.timed():
            out_qpos, out_qvel = self.backend.rollout(qpos, qvel, ctrl, FRAME_SKIP)
        self.replayed += len(rows)
        return state_to_observation(out_qpos[:, 0], out_qvel[:, 0])

    def residual(self, domain: DomainParameters, rows: np.ndarray) -> np.ndarray:
        """Standardized one-step residual (prediction - recorded next observation) / spread."""
        return (self.predict(domain, rows) - self.data.target[rows]) / self.data.scale

    def rollout(self, domain: DomainParameters, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop rollouts [N, T, 6] under ``domain`` (controls as the motors apply them)."""
        self.set_domain(domain)
        with self.timed():
            out = self.backend.rollout(qpos, qvel, ctrl, FRAME_SKIP)
        self.replayed += ctrl.shape[0] * ctrl.shape[1]
        return out


class PhaseDetector:
    """Stance (foot touches the ground) or flight at recorded states.

    Contact is geometric (the foot capsule within the contact margin of the floor), and both engines
    build the robot from the one asset, so it is read from MuJoCo's collision detection whatever the
    simulator under diagnosis: one definition of stance for both engines, so that the phase shares of
    two diagnoses are comparable. (This first worked around PyBullet's stale contacts after
    ``set_state``, since fixed in the backend; switching to each engine's own contacts would change
    the published suite figures and was left for a re-run of the suite.)
    """

    def __init__(self, backend: PhysicsBackend | None = None) -> None:
        if backend is not None and backend.name == "mujoco":
            self.backend, self._own = backend, False
        else:
            self.backend, self._own = make_backend("mujoco"), True

    def stance(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        return np.asarray(self.backend.contacts(qpos, qvel, "foot"), dtype=bool)

    def close(self) -> None:
        if self._own:
            self.backend.close()
