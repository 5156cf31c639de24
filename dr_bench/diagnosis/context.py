"""What every step of a diagnosis works on: the data, its split, the replayer and the contact phase.

The phase of a row (stance: the foot touches the ground; flight otherwise) is read from the simulator
under diagnosis, :meth:`backends.base.PhysicsBackend.contacts` at the recorded state: contact is
geometric, so each engine's own collision detection says it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from backends.base import PhysicsBackend
from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.data import Dataset, prepare, sample_units, split_episodes
from dr_bench.domain.parameters import DomainParameters
from dr_bench.rollout.replay import Replayer
from dr_bench.transitions.npz import Transitions

CONTACT_BODY = "foot"  # stance: this body touches the ground


@dataclass
class Context:
    """A diagnosis' data and simulator: what the fitting, the scores, plots and recordings share."""

    real: Transitions
    data: Dataset
    fit_rows: np.ndarray  # rows of the fitting episodes (usable ones)
    held: np.ndarray  # rows of the held-out episodes (usable ones)
    domain: DomainParameters  # the simulator's domain as given
    names: list[str]  # the candidate library
    cfg: DiagnosisConfig
    seed: int
    replayer: Replayer
    stance: np.ndarray  # [N] bool, every row's phase
    held_stance: np.ndarray  # [len(held)] bool, the held-out rows' phase
    phase_seconds: float  # time spent reading the phases (simulation time)
    heldout_total: int = 0  # usable held-out rows before :data:`DiagnosisConfig.heldout_rows_max` sampled them

    @property
    def sim(self) -> PhysicsBackend:
        return self.replayer.sim

    @classmethod
    def build(cls, real: Transitions, sim: PhysicsBackend, domain: DomainParameters, names: list[str],
              cfg: DiagnosisConfig, seed: int) -> Context:
        """Prepare and split the data, and read every row's phase in ``sim``."""
        data = prepare(real, cfg.data)
        fit_rows, every_held = split_episodes(data, seed, cfg.heldout_fraction)
        held = sample_units(data, every_held, cfg.heldout_rows_max, seed)
        replayer = Replayer(sim, data.qpos, data.qvel, data.actions, data.t)
        start = time.perf_counter()
        stance = np.asarray(sim.contacts(data.qpos, data.qvel, CONTACT_BODY), dtype=bool)
        phase_seconds = time.perf_counter() - start
        return cls(real, data, fit_rows, held, domain, names, cfg, seed, replayer, stance, stance[held], phase_seconds,
                   len(every_held))
