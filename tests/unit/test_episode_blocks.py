"""The blocks of a diagnosis' gap detection: whole episodes, long ones cut into blocks."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dr_bench.diagnosis.config import DataSettings
from dr_bench.diagnosis.data import blocks, sample_units, split_units

BLOCK_ROWS, MIN_EPISODES = DataSettings.block_rows, DataSettings.min_episodes


def _layout(lengths: list[int]) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    stops = np.cumsum(lengths)
    bounds = [(int(b - n), int(b)) for n, b in zip(lengths, stops)]
    episode = np.repeat(np.arange(len(lengths)), lengths)
    t = np.concatenate([np.arange(n) for n in lengths])
    return episode, t, bounds


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 700), min_size=1, max_size=12), st.sampled_from([8, 32, BLOCK_ROWS]))
def test_blocks_have_at_least_the_block_length_within_an_episode(lengths, rows):
    episode, t, bounds = _layout(lengths)
    block = blocks(episode, t, bounds, rows)
    assert block[0] == 0 and (np.diff(block) >= 0).all() and (np.diff(block) <= 1).all()  # in row order
    for c in np.unique(block):
        members = np.flatnonzero(block == c)
        assert len(np.unique(episode[members])) == 1  # never across episodes
        assert (np.diff(members) == 1).all()  # consecutive rows
        length = lengths[episode[members[0]]]
        assert len(members) >= min(rows, length) and len(members) < 2 * rows or len(members) == length
    for k, n in enumerate(lengths):  # an episode shorter than two blocks is one block; longer, n // rows
        assert len(np.unique(block[episode == k])) == max(n // rows, 1)


def test_short_episodes_are_one_block():
    episode, t, bounds = _layout([20, 17, 2 * BLOCK_ROWS - 1, 25])
    assert (blocks(episode, t, bounds, BLOCK_ROWS) == episode).all()


def test_a_file_of_too_few_episodes_is_split_by_blocks():
    episode, t, bounds = _layout([300, 500])
    block = blocks(episode, t, bounds, BLOCK_ROWS)
    assert (split_units(episode, block, len(bounds), MIN_EPISODES) == block).all()  # 2 episodes: 4 + 7 blocks
    episode, t, bounds = _layout([300, 500, 20, 20])
    assert (split_units(episode, blocks(episode, t, bounds, BLOCK_ROWS), len(bounds), MIN_EPISODES) == episode).all()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 90), min_size=2, max_size=40), st.integers(1, 1500), st.integers(0, 5))
def test_held_out_rows_are_sampled_by_whole_units_to_about_the_limit(lengths, limit, seed):
    episode, t, bounds = _layout(lengths)
    block = blocks(episode, t, bounds, BLOCK_ROWS)
    data = SimpleNamespace(unit=split_units(episode, block, len(bounds), MIN_EPISODES))
    rows = np.arange(len(episode))
    kept = sample_units(data, rows, limit, seed)
    if len(rows) <= limit:
        assert (kept == rows).all()
        return
    units = set(data.unit[kept])
    assert all((data.unit[kept] == u).sum() == (data.unit == u).sum() for u in units)  # whole units
    assert len(kept) >= limit and len(kept) - max(np.bincount(data.unit)[list(units)]) < limit  # no unit more
    assert (sample_units(data, rows, limit, seed) == kept).all()  # seeded
