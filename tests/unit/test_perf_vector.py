"""The vector-env speed benchmark's candidates run and measure something (rates are not checked here:
speed is measured by ``dr-bench perf vector``, side by side, not by timed tests)."""

import math

from dr_bench.perf.vector_speed import env_candidates


def test_every_env_candidate_of_the_vector_benchmark_returns_a_rate():
    candidates = env_candidates((2,), steps=8, threads=1, seed=0, with_processes=False)
    assert {"mj_step_one_core", "pybullet_step_one_core", "mujoco_batch_bare_n2", "kit_mujoco_n2",
            "kit_pybullet_n2", "gymnasium_sync_hopper_v5_n2"} <= set(candidates)
    for name, measure in candidates.items():
        rate = measure()
        assert math.isfinite(rate) and rate > 0, name
