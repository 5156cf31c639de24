"""How the one-step gap grows over a horizon: open-loop rollouts from held-out states, before and after.

From a seeded sample of held-out rows, the simulator replays the recorded actions open loop for
1, 2, 4, ... control steps (as far as the row's episode goes); the error after k steps is the RMS of
the standardized observation difference over the starts that reach k.
"""

from __future__ import annotations

import numpy as np

from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import with_values
from dr_bench.diagnosis.report import HorizonPoint
from dr_bench.diagnosis.scoring import Scored
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import state_to_observation


class _Starts:
    """The sampled starts, grouped by how many steps their episode has left."""

    def __init__(self, ctx: Context) -> None:
        cfg, data, held = ctx.cfg, ctx.data, ctx.held
        stops = np.array([data.bounds[e][1] for e in data.episode[held]])
        remaining = stops - held
        k_max = int(min(max(cfg.horizon_steps), remaining.max()))
        self.steps = [k for k in cfg.horizon_steps if k <= k_max]
        rng = np.random.default_rng(ctx.seed + 1)
        pick = np.sort(rng.choice(len(held), min(cfg.horizon_starts, len(held)), replace=False))
        self.rows, self.remaining = held[pick], np.minimum(remaining[pick], k_max)
        # Starts grouped by how many steps their episode has left, so short tails are not simulated
        # to the full horizon: bucket b holds remaining lengths in [2^b, 2^(b+1)).
        rem = self.remaining
        buckets = [np.flatnonzero((rem >= 2**b) & (rem < 2 ** (b + 1))) for b in range(int(np.log2(k_max)) + 1)]
        self.buckets = [b for b in buckets if len(b)]


def _errors(ctx: Context, starts: _Starts, domain: DomainParameters) -> np.ndarray:
    """RMS standardized observation error after each of ``starts.steps`` open-loop steps."""
    data, replayer = ctx.data, ctx.replayer
    steps, rem = starts.steps, starts.remaining
    applied = replayer.applied_actions(domain.action_delay)
    sums, counts = np.zeros(len(steps)), np.zeros(len(steps))
    for bucket in starts.buckets:
        horizon = int(rem[bucket].max())
        offsets = np.arange(horizon)
        index = np.minimum(starts.rows[bucket, None] + offsets, len(data) - 1)
        inside = offsets[None, :] < rem[bucket, None]
        ctrl = np.where(inside[..., None], applied[index], 0.0)
        qpos, qvel = replayer.rollout(domain, data.qpos[starts.rows[bucket]], data.qvel[starts.rows[bucket]], ctrl)
        z2 = (((state_to_observation(qpos, qvel) - data.target[index]) / data.scale) ** 2).mean(axis=2)
        for i, k in enumerate(steps):
            if k <= horizon:
                mask = inside[:, k - 1]
                sums[i] += z2[mask, k - 1].sum()
                counts[i] += mask.sum()
    return np.sqrt(sums / np.maximum(counts, 1))


def horizon(ctx: Context, after: Scored | None) -> list[HorizonPoint]:
    """The error over the horizon in the simulator as given and with ``after``'s physical effects
    (observation noise is not replayed; without physical effects ``after`` equals ``before``)."""
    starts = _Starts(ctx)
    before = _errors(ctx, starts, ctx.domain)
    physical_after = None
    if after is not None and after.fit is not None:
        values = {k: v for k, v in after.fit.values.items() if k != "observation_noise"}
        physical_after = with_values(ctx.domain, values) if values else None
    after_err = _errors(ctx, starts, physical_after) if physical_after is not None else before
    counts = [int((starts.remaining >= k).sum()) for k in starts.steps]
    return [HorizonPoint(k, float(b), float(a), c)
            for k, b, a, c in zip(starts.steps, before, after_err, counts) if c > 0]
