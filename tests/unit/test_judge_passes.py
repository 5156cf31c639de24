"""Judge.passes and Judge.no_gap on made-up scores. The sampling error a candidate claims for the gap it leaves
is capped at a few noise floors; the nominal gap counts beyond the larger of its two SEs.

Suite case 192 at 4378ff5 (zero-noise PyBullet data, 643 transitions, a leg mass withheld): a stand-in left
97 floors of held-out gap and passed on its own wide SE (a few contact rows it misses by much)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.data import N_SIGNALS
from dr_bench.diagnosis.scoring import Judge, Scored, Stats

FLOOR = 1e-5  # total noise floor, 1e-5 of the nominal gap, as on zero-noise PyBullet data


def scored(total: float, se_total: float, explained: float) -> Scored:
    excess = np.full(N_SIGNALS, total / N_SIGNALS)
    stats = Stats(excess=excess, se=np.full(N_SIGNALS, se_total), total=total, se_total=se_total, raw=excess,
                  raw_total=total, by_phase={}, raw_by_phase={}, explained=explained,
                  explained_by_signal=np.full(N_SIGNALS, explained))
    return Scored(None, np.zeros((10, N_SIGNALS)), np.zeros((10, N_SIGNALS)), stats=stats)


def judge() -> Judge:
    one_episode = np.zeros(10, dtype=int)
    data = SimpleNamespace(episode=one_episode, block=one_episode, unit=one_episode)
    ctx = SimpleNamespace(cfg=DiagnosisConfig(), data=data, held=np.arange(10))
    return Judge(ctx, SimpleNamespace(signal=np.full(N_SIGNALS, FLOOR / N_SIGNALS)))


NOMINAL = scored(1.0, 0.01, 0.0)


def test_a_candidate_leaving_many_floors_does_not_pass_on_its_own_wide_se():
    stand_in = scored(100 * FLOOR, 4e-4, 1 - 100 * FLOOR)  # 3 SE = 1.2e-3 would cover the 1e-3 it leaves
    ok, reasons = judge().passes(stand_in, NOMINAL)
    assert not ok and reasons == ["leaves 0.1% of the held-out gap"]


def test_a_candidate_leaving_a_couple_of_floors_within_its_se_passes():
    cause = scored(2 * FLOOR, 4e-4, 1 - 2 * FLOOR)
    assert judge().passes(cause, NOMINAL) == (True, [])


def test_the_cap_is_on_the_floor_not_on_the_paired_regime():
    # in the paired regime the gap hides in the floor's uncertainty: the SE is the only allowance there
    j = judge()
    j.regime = "paired"
    assert j.passes(scored(100 * FLOOR, 4e-4, 1 - 100 * FLOOR), NOMINAL) == (True, [])


def test_the_nominal_gap_counts_beyond_the_larger_of_its_episode_and_block_ses():
    # floor 1e-5: 0.15 of it is the floor's tolerance; a gap of 1e-3 is 10 SE by episode, 1 SE by blocks
    j = judge()
    j.floor.total = FLOOR
    shown = scored(1e-3, 1e-4, 0.0)
    assert not j.no_gap(shown)
    shown.stats.se_total_blocks = 1e-3
    assert j.no_gap(shown)
    shown.stats.se_total, shown.stats.se_total_blocks = 1e-3, 1e-4  # the larger one either way
    assert j.no_gap(shown)
