"""The engine seam's batched step: many robots at once, each with its own parameters, bit for bit the
reference loop of one engine instance per robot (backends.base.LoopBatch)."""

from __future__ import annotations

import numpy as np
import pytest

from backends.base import LoopBatch, PhysicalParameters
from backends.registry import make_backend, make_batch

INIT_QPOS = np.array([0.0, 1.25, 0.0, 0.0, 0.0, 0.0])


def _parameters(i: int) -> PhysicalParameters:
    return PhysicalParameters(body_masses={"torso": 2.5 + 0.4 * i, "foot": 5.0 + 0.2 * i}, hinge_damping=0.5 + 0.3 * i,
                              hinge_armature=0.8 + 0.2 * i, friction_scale=0.7 + 0.1 * i, gear=180.0 + 5.0 * i)


def _run(batch, ctrls: np.ndarray, replace_at: int) -> list[tuple[np.ndarray, np.ndarray]]:
    n = batch.n
    for i in range(n):
        batch.set_parameters(_parameters(i), [i])
    start = np.tile(INIT_QPOS, (n, 1))
    start[:, 2] = np.linspace(-0.05, 0.05, n)
    batch.set_state(np.arange(n), start, np.zeros((n, 6)))
    states = []
    for t, ctrl in enumerate(ctrls):
        batch.step(ctrl, 4)
        states.append(batch.get_state())
        if t == replace_at:  # a mid-run reset of some rows, with new parameters for one of them
            batch.set_parameters(PhysicalParameters(body_masses={"torso": 4.0}), [0])
            batch.set_state([0, n - 1], start[:2] + 0.01, np.full((2, 6), 0.1))
    return states


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_batched_step_is_the_loop_bit_for_bit(backend, threads):
    n, steps = 5, 120
    ctrls = np.random.default_rng(0).uniform(-1.2, 1.2, (steps, n, 3))  # beyond the range: clipped alike
    with make_batch(backend, n, threads=threads) as fast, LoopBatch([make_backend(backend) for _ in range(n)]) as ref:
        assert type(fast) is not LoopBatch or (backend == "pybullet" and threads == 1)
        got, want = _run(fast, ctrls, replace_at=60), _run(ref, ctrls, replace_at=60)
    for (q, v), (q_ref, v_ref) in zip(got, want):
        np.testing.assert_array_equal(q, q_ref)
        np.testing.assert_array_equal(v, v_ref)
    # the rows really differ from each other (each has its own parameters)
    assert np.abs(got[-1][0][1] - got[-1][0][2]).max() > 1e-3


def test_batch_row_is_a_lone_backend(backend):
    """Row i of a batch steps as a lone engine given row i's parameters."""
    ctrls = np.random.default_rng(1).uniform(-1, 1, (50, 3, 3))
    with make_batch(backend, 3, threads=2) as batch:
        states = _run(batch, ctrls, replace_at=10**6)
    lone = make_backend(backend)
    lone.set_parameters(_parameters(2))
    start = INIT_QPOS.copy()
    start[2] = 0.05
    lone.set_state(start, np.zeros(6))
    for t in range(50):
        lone.step(ctrls[t, 2], 4)
        q, v = lone.get_state()
        np.testing.assert_array_equal(states[t][0][2], q)
        np.testing.assert_array_equal(states[t][1][2], v)
    lone.close()


def test_the_loop_reads_some_rows_as_it_reads_them_all(backend):
    """LoopBatch.get_state(rows): those rows of get_state(), in the order asked (a reset reads back only these)."""
    with LoopBatch([make_backend(backend) for _ in range(3)]) as batch:
        _run(batch, np.random.default_rng(2).uniform(-1, 1, (5, 3, 3)), replace_at=10**6)
        q_all, v_all = batch.get_state()
        q, v = batch.get_state([2, 0])
    np.testing.assert_array_equal(q, q_all[[2, 0]])
    np.testing.assert_array_equal(v, v_all[[2, 0]])
    assert not np.array_equal(q[0], q[1])


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_a_batch_needs_a_positive_integer_size(backend, bad):
    with pytest.raises(ValueError, match="at least one robot"):
        make_batch(backend, bad)


@pytest.mark.parametrize("bad", [0, -1, 1.5])
def test_a_batch_needs_a_positive_thread_count(backend, bad):
    with pytest.raises(ValueError, match="threads must be a positive integer"):
        make_batch(backend, 2, threads=bad)


def test_batch_refuses_wrong_shapes_and_rows(backend):
    with make_batch(backend, 3, threads=2) as batch:
        with pytest.raises(ValueError, match="ctrl"):
            batch.step(np.zeros((2, 3)))
        with pytest.raises(ValueError, match=r"rows must lie in \[0, 3\)"):
            batch.set_state([3], np.zeros((1, 6)), np.zeros((1, 6)))
        with pytest.raises(ValueError, match="set_state of 2 rows"):
            batch.set_state([0, 1], np.zeros((1, 6)), np.zeros((1, 6)))


def test_an_unknown_engine_setting_is_refused_by_the_batch(backend):
    with pytest.raises(ValueError, match="unknown setting"):
        make_batch(backend, 2, no_such_setting=1)


def test_process_batch_workers_end_with_the_batch():
    import os

    batch = make_batch("pybullet", 4, threads=3)
    pids = [p.pid for p in batch._processes]
    assert len(pids) == 2  # this process computes a share too
    batch.close()
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
