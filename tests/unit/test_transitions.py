"""Transitions files: round trip, and every check of the reader names the problem it found."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dr_bench.rollout.collection import collect
from dr_bench.transitions.npz import REQUIRED, STATE_KEYS, read_transitions, validate, write_transitions


@pytest.fixture(scope="module")
def data():
    return collect("mujoco", "target", "smooth", episodes=3, seed=0)


def _raw(data) -> dict[str, np.ndarray]:
    return {**{k: v.copy() for k, v in data.arrays().items()}, "meta": np.array(json.dumps(data.meta))}


def _save(path, arrays) -> None:
    with open(path, "wb") as handle:  # bypasses the writer's checks on purpose
        np.savez(handle, **arrays)


def test_round_trip(tmp_path, data):
    path = tmp_path / "real.npz"
    write_transitions(path, data, meta={"note": "round trip"})
    back = read_transitions(path)
    for key, value in data.arrays().items():
        np.testing.assert_array_equal(back.arrays()[key], value, err_msg=key)
    assert back.meta["note"] == "round trip" and back.meta["policy"] == "smooth"
    assert back.episode_bounds() == data.episode_bounds() and len(back.episode_bounds()) == 3
    with np.load(path) as npz:  # D4RL's key names, readable without dr-bench
        assert set(REQUIRED) <= set(npz.files) and set(STATE_KEYS) <= set(npz.files) and "meta" in npz.files
        assert npz["terminals"].dtype == bool and npz["observations"].shape == (len(data), 11)


def test_observation_only_file_reads(tmp_path, data):
    arrays = {k: v for k, v in _raw(data).items() if k not in STATE_KEYS}
    _save(tmp_path / "obs.npz", arrays)
    back = read_transitions(tmp_path / "obs.npz")
    assert not back.has_state and back.qpos is None and len(back) == len(data)


def _corrupt(kind: str, arrays: dict[str, np.ndarray], data) -> None:
    if kind == "missing key":
        del arrays["next_observations"]
    elif kind == "wrong shape":
        arrays["actions"] = arrays["actions"][:, :2]
    elif kind == "NaN":
        arrays["rewards"][5] = np.nan
    elif kind == "out of order":
        a, b = data.episode_bounds()[0]
        for key in arrays:
            if key != "meta" and arrays[key].ndim:
                arrays[key][[a + 2, a + 3]] = arrays[key][[a + 3, a + 2]]
    elif kind == "last row open":
        arrays["terminals"][-1] = False
        arrays["timeouts"][-1] = False
    elif kind == "partial state":
        del arrays["infos/next_qvel"]
    elif kind == "bad meta":
        arrays["meta"] = np.array("{not json")


@pytest.mark.parametrize(
    "kind, expected",
    [
        ("missing key", "missing key 'next_observations'"),
        ("wrong shape", "'actions' has shape"),
        ("NaN", "'rewards' has a non-finite value (NaN or inf) at row 5"),
        ("out of order", "episode out of order at row"),
        ("last row open", "the last row ends no episode"),
        ("partial state", "give all four state keys or none"),
        ("bad meta", "'meta' is not a JSON string"),
    ],
)
def test_reader_names_the_problem(tmp_path, data, kind, expected):
    arrays = _raw(data)
    _corrupt(kind, arrays, data)
    path = tmp_path / "bad.npz"
    _save(path, arrays)
    with pytest.raises(ValueError) as info:
        read_transitions(path)
    message = str(info.value)
    assert expected in message and str(path) in message and "\n" not in message


def test_not_a_file_or_not_npz(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_transitions(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable .npz"):
        read_transitions(tmp_path / "junk.npz")


def test_writer_refuses_bad_data_and_writes_nothing(tmp_path, data):
    arrays = _raw(data)
    arrays["observations"][0, 0] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        write_transitions(tmp_path / "x.npz", arrays)
    assert list(tmp_path.iterdir()) == []


def test_episode_ends_and_select(data):
    bounds = data.episode_bounds()
    assert bounds[0][0] == 0 and bounds[-1][1] == len(data)
    a, b = bounds[1]
    one = data.select(np.arange(a, b))
    validate({**one.arrays()})  # a whole episode is a valid file on its own
    assert len(one) == b - a and one.episode_bounds() == [(0, b - a)]


# ------------------------------------------------------------------------------------ replay
def test_replayer_batches_where_the_engine_says_and_gives_the_loop_s_numbers(backend, data):
    from backends.registry import backend_class, make_backend
    from dr_bench.domain.parameters import SOURCE, TARGET
    from dr_bench.rollout.replay import Replayer, batches

    assert batches(backend) == backend_class(backend).batched_rollout
    sims = [make_backend(backend), make_backend(backend)]  # a replayer caches its engine's parameters: one each
    try:
        batched, loop = Replayer.from_transitions(sims[0], data), Replayer.from_transitions(sims[1], data, batched=False)
        assert batched.batched == backend_class(backend).batched_rollout and not loop.batched
        rows = np.arange(0, len(data), 3)
        domains = [TARGET, SOURCE, TARGET.replace(action_delay=2)]
        for a, b in zip(batched.predict_many(domains, rows), loop.predict_many(domains, rows)):
            np.testing.assert_allclose(a, b, atol=1e-9)
        assert batched.control_steps == loop.control_steps == 3 * len(rows)
        # the delay: the command two rows earlier in the episode, zeros at the episode's start
        a, b = data.episode_bounds()[1]
        delayed = batched.applied_actions(2)
        np.testing.assert_array_equal(delayed[a:a + 2], 0.0)
        np.testing.assert_array_equal(delayed[a + 2:b], data.actions[a:b - 2])
        owner = np.arange(len(rows)) % 2
        ctrl = np.stack([data.actions[rows], data.actions[rows]], axis=1)
        qpos, qvel = batched.rollout_many(domains[:2], owner, batched.qpos[rows], batched.qvel[rows], ctrl)
        loop_qpos, loop_qvel = loop.rollout_many(domains[:2], owner, loop.qpos[rows], loop.qvel[rows], ctrl)
        np.testing.assert_allclose(qpos, loop_qpos, atol=1e-9)
        np.testing.assert_allclose(qvel, loop_qvel, atol=1e-9)
    finally:
        for sim in sims:
            sim.close()
