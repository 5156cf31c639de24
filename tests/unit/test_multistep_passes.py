"""The multi-step test's pass rule (:func:`dr_bench.diagnosis.multistep.horizon_passes` with the default
settings) on made-up horizons: what a candidate may leave over its simulated floor, and of the simulator's
excess."""

from __future__ import annotations

from dataclasses import replace

from hypothesis import given
from hypothesis import strategies as st

from dr_bench.diagnosis import DiagnosisConfig
from dr_bench.diagnosis.multistep import MultiStep, horizon_passes

CONFIG = DiagnosisConfig()  # z 3, floor tolerance 0.35, fit share 1e-4, leave 0.25


def horizon(excesses: list[float], floor: float = 1.0, se: float = 0.01) -> list[MultiStep]:
    return [MultiStep(4 * 2**i, floor + e, floor, se, 100) for i, e in enumerate(excesses)]


def candidate_passes(candidate: list[MultiStep], simulator: list[MultiStep]) -> bool:
    return horizon_passes({(): simulator, ("candidate",): candidate}, ("candidate",), CONFIG)


def test_an_excess_within_the_floor_s_tolerance_passes_and_beyond_it_fails():
    simulator = horizon([5.0, 10.0, 20.0])
    assert candidate_passes(horizon([0.0, 0.3, 0.0]), simulator)
    assert not candidate_passes(horizon([0.0, 0.5, 0.0]), simulator)  # 0.5 > 0.35 floor + 3 SE + 1e-4 of 10


def test_a_sliver_of_a_large_gap_is_not_within_tolerance():
    # 2 % of a gap 100 floors large is 2 floors: a stand-in's leftover, not a fitted value's error
    simulator = horizon([100.0, 100.0, 100.0])
    assert not candidate_passes(horizon([2.0, 2.0, 2.0]), simulator)
    assert candidate_passes(horizon([0.01, 0.01, 0.01]), simulator)


def test_a_weakly_seen_gap_must_be_mostly_removed_at_some_horizon_that_shows_it():
    simulator = horizon([0.3, 0.3, 0.3], se=0.05)  # seen at 6 SE, but within the candidate's floor tolerance
    assert not candidate_passes(horizon([0.28, 0.28, 0.28], se=0.05), simulator)  # removes a little
    # removes 97 % at the last horizon and 65 % at the first (suite case 196)
    assert candidate_passes(horizon([0.105, 0.2, 0.01], se=0.05), simulator)


def test_a_horizon_where_the_simulator_shows_nothing_does_not_count_for_the_leave_rule():
    simulator = horizon([0.3, 0.3, 0.02], se=0.05)  # the last horizon: 0.4 SE, not seen
    assert not candidate_passes(horizon([0.25, 0.25, 0.0], se=0.05), simulator)


@given(st.lists(st.floats(0.0, 50.0), min_size=1, max_size=4), st.floats(0.0, 1.0))
def test_removing_more_at_every_horizon_never_fails_a_candidate_that_passed(excess, keep):
    simulator = horizon([e + 1.0 for e in excess])
    candidate = horizon([0.5 * e for e in excess])
    better = horizon([keep * 0.5 * e for e in excess])
    assert not candidate_passes(candidate, simulator) or candidate_passes(better, simulator)


def test_the_simulator_shows_a_gap_only_beyond_the_larger_of_its_two_ses_and_a_candidate_by_episodes():
    # 4 long episodes: an episode-clustered SE of 0.1 from 4 clusters, 0.4 by blocks
    shown = horizon([1.0, 1.0, 1.0], se=0.1)
    assert not horizon_passes({(): shown}, (), CONFIG)  # 1.0 > 0.5 floor + 3 x 0.1
    either = [replace(p, se_blocks=0.4) for p in shown]
    assert horizon_passes({(): either}, (), CONFIG)  # 1.0 < 0.5 + 3 x 0.4: no gap
    simulator = horizon([5.0, 10.0, 20.0])
    leaves = [replace(p, se=0.01, se_blocks=1.0) for p in horizon([0.0, 0.5, 0.0])]
    assert not candidate_passes(leaves, simulator)  # a candidate is held to its episode-clustered SE
