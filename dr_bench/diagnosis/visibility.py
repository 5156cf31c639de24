"""How much of a case's data each of its true effects moves: the measure of a case's difficulty that the
suite's tables need beside the effect's size.

The same effect size is not equally visible on both engines: a change of ground friction, for one,
moves PyBullet's data far less than MuJoCo's, since Bullet's friction acts only while the foot slides and
MuJoCo's soft contact on every contact row (figures: results/diagnosis/thresholds.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from backends.base import PhysicsBackend
from dr_bench.diagnosis.data import prepare
from dr_bench.diagnosis.fit import with_values
from dr_bench.domain.parameters import DomainParameters
from dr_bench.rollout.replay import Replayer, make_simulator
from dr_bench.transitions.npz import Transitions


def one_step_visibility(real: Transitions, sim: PhysicsBackend, base: DomainParameters,
                        effects: dict[str, float]) -> dict[str, float]:
    """For each replayed effect in ``effects`` (name -> true value, applied to ``base``): the mean over the
    data's usable rows of the squared change in the one-step prediction, each signal divided by its spread
    in the data, when that effect alone goes back to ``base``'s value and the others keep theirs."""
    data = prepare(real)
    replayed = {n: v for n, v in effects.items() if n != "observation_noise"}  # on the recording, not replayed
    replayer = Replayer.from_transitions(sim, real)
    rows = np.flatnonzero(data.valid)

    # the truth and each effect left out, in one batched replay where the engine batches
    domains = [with_values(base, replayed),
               *(with_values(base, {n: v for n, v in replayed.items() if n != name}) for name in replayed)]
    truth, *without = replayer.predict_many(domains, rows)
    return {name: float(((((truth - moved) / data.scale) ** 2).sum(axis=1)).mean())
            for name, moved in zip(replayed, without)}


def floor_shares(real: Transitions, backend: str, options: Mapping[str, Any], base: DomainParameters,
                 effects: dict[str, float], floor: float) -> dict[str, float | None]:
    """:func:`one_step_visibility` in a fresh ``backend`` simulator, as shares of a diagnosis' noise
    ``floor`` (None where the floor is nil: every effect is then above it)."""
    sim = make_simulator(backend, options)
    try:
        moved = one_step_visibility(real, sim, base, effects)
    finally:
        sim.close()
    return {n: v / floor if floor > 0 else None for n, v in moved.items()}
