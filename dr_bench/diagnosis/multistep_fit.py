"""Fitting effects on the multi-step residual (:class:`HorizonFitter`), for the multi-step check (:mod:`.multistep`)."""

from __future__ import annotations

import numpy as np

from dr_bench.diagnosis.config import FitSettings
from dr_bench.diagnosis.data import Dataset
from dr_bench.diagnosis.fit import Fit, Fitter, with_values
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import state_to_observation
from dr_bench.rollout.replay import Replayer


class HorizonFitter(Fitter):
    """A :class:`Fitter` whose residual is the open-loop error after 2 to ``steps`` control steps from each
    start (standardized), not the one-step one.

    Why: sensor noise on the recorded start state biases a one-step fit (errors in variables: the
    noise enters the prediction and the target alike). Over a few steps the effect's own error grows
    while the start's noise does not, so the bias fades (results/diagnosis/thresholds.md)."""

    def __init__(self, replayer: Replayer, data: Dataset, base: DomainParameters, rows: np.ndarray, steps: int,
                 settings: FitSettings = FitSettings()) -> None:
        super().__init__(replayer, data, base, rows, settings)
        self.steps = steps
        self._index = rows[:, None] + np.arange(steps)

    def _replay(self, values: dict[str, float]) -> np.ndarray:
        domain = with_values(self.base, values)
        ctrl = self.replayer.applied_actions(domain.action_delay)[self._index]
        q, v = self.replayer.rollout(domain, self.data.qpos[self.rows], self.data.qvel[self.rows], ctrl)
        predicted = state_to_observation(q[:, 1:], v[:, 1:])
        return ((predicted - self.data.target[self._index[:, 1:]]) / self.data.scale).reshape(-1, self.data.scale.size)

    def polish(self, fit: Fit) -> Fit:
        """``fit``'s continuous values refitted jointly on this residual (delay and observation noise kept)."""
        values = {n: v for n, v in fit.values.items() if n != "observation_noise"}
        continuous = [n for n in values if n != "action_delay"]
        if not continuous:
            return fit
        start = self.evals
        polished = self._joint_gauss_newton(values, continuous)
        kept = {**fit.values, **polished.values}
        return Fit(fit.effects, {n: kept[n] for n in fit.effects}, polished.fit_loss, self.evals - start,
                   polished.at_bound)
