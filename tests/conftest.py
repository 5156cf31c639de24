"""Shared fixtures: every test that touches physics runs on both engines through ``backend``.

``tests/unit`` holds fast tests of one part; ``tests/integration`` trains, runs commands and pools, and is
marked ``slow``, but for one fast test per feature (:data:`SMOKE`). ``python -m pytest -q`` runs the unit tests
and those (the default tier: pyproject's ``-m "not slow"``); ``python -m pytest -q -m slow`` runs the rest; CI
runs both."""

from __future__ import annotations

from pathlib import Path

import ctypes.util

import gymnasium as gym
import pytest

import dr_bench  # noqa: F401  (registers dr_bench/Hopper-v0)
from backends.registry import BACKENDS

ENGINES = sorted(BACKENDS)
#: Gymnasium's TimeLimit, which every test's single env truncates with (importing rl_zoo3 replaces it)
GYM_TIME_LIMIT = gym.wrappers.common.TimeLimit


@pytest.fixture(autouse=True)
def gymnasium_time_limit_kept():
    """Fail the test that replaced Gymnasium's TimeLimit and put it back: rl_zoo3's import swaps in one that
    does not truncate an episode terminating on its last step (rl_zoo3/gym_patches.py), which would change
    every later test's single env in this process."""
    yield
    used = (gym.wrappers.TimeLimit, gym.wrappers.common.TimeLimit)  # gym.make wraps with the first
    if any(cls is not GYM_TIME_LIMIT for cls in used):
        gym.wrappers.TimeLimit = gym.wrappers.common.TimeLimit = GYM_TIME_LIMIT
        names = sorted({f"{cls.__module__}.{cls.__qualname__}" for cls in used if cls is not GYM_TIME_LIMIT})
        pytest.fail(f"the test replaced gymnasium's TimeLimit with {', '.join(names)}")


@pytest.fixture(params=ENGINES)
def backend(request: pytest.FixtureRequest) -> str:
    """The name of a physics engine; tests using it run once per engine."""
    return request.param


@pytest.fixture
def make_env(backend: str):
    """Factory for the kit's Hopper on the fixture's engine; closes what it made."""
    made: list[gym.Env] = []

    def factory(**kwargs) -> gym.Env:
        env = gym.make("dr_bench/Hopper-v0", backend=backend, **kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


def no_gl_for(backend: str) -> bool:
    """Whether ``backend`` cannot draw here for want of a library: MuJoCo without libEGL or libOSMesa
    (PyBullet's TinyRenderer needs none). Rendering tests skip only then, and fail otherwise."""
    return backend == "mujoco" and not (ctypes.util.find_library("EGL") or ctypes.util.find_library("OSMesa"))


class RunKilled(BaseException):
    """Raised in place of a kill signal by :func:`train_killed_after`."""


def train_killed_after(monkeypatch: pytest.MonkeyPatch, spec, out, points: int) -> None:
    """Run ``train(spec, out)`` as if the process were killed right after its ``points``-th checkpoint."""
    from dr_bench import training

    original = training._Run.evaluate_point
    calls = {"n": 0}

    def dies_after_point(self, agent):
        original(self, agent)
        calls["n"] += 1
        if calls["n"] == points:
            raise RunKilled

    monkeypatch.setattr(training._Run, "evaluate_point", dies_after_point)
    try:
        with pytest.raises(RunKilled):
            training.train(spec, out, progress=False)
    finally:
        monkeypatch.setattr(training._Run, "evaluate_point", original)


def train_killed_between_writes(monkeypatch: pytest.MonkeyPatch, spec, out, points: int) -> None:
    """Run ``train(spec, out)`` as if killed after the ``points``-th checkpoint.zip was written but before the
    progress.json that commits it."""
    from dr_bench import training

    original = training.atomic_write_json
    calls = {"n": 0}

    def dies_before_progress(path, data):
        if Path(path).name == training.PROGRESS:
            calls["n"] += 1
            if calls["n"] == points:
                raise RunKilled
        return original(path, data)

    monkeypatch.setattr(training, "atomic_write_json", dies_before_progress)
    try:
        with pytest.raises(RunKilled):
            training.train(spec, out, progress=False)
    finally:
        monkeypatch.setattr(training, "atomic_write_json", original)


#: integration file -> its fast test in the default tier (every other integration test is ``slow``)
SMOKE = {
    "test_agents.py": "test_train_save_load_act",
    "test_benchmark.py": "test_summary_is_mean_and_t_interval_over_seeds",
    "test_calibration.py": "test_droid_counts_its_simulations",
    "test_cli.py": "test_command_line_values_read_numbers_as_numbers",
    "test_collect.py": "test_collect_writes_a_valid_file",
    "test_diagnosis.py": "test_split_keeps_whole_episodes_and_delays_actions",
    "test_fit.py": "test_an_effect_held_at_the_base_value_is_the_same_replay",
    "test_hostile_archives.py": "test_reading_a_hostile_file_costs_under_200_mb_and_names_it",
    "test_hostile_inputs.py": "test_a_corrupt_progress_file_is_named",
    "test_hostile_outputs.py": "test_a_lock_link_planted_in_a_run_folder_overwrites_nothing",
    "test_integrity.py": "test_a_finished_run_records_its_model_s_checksum",
    "test_many_env.py": "test_many_env_preset_asks_for_many_envs",
    "test_minari.py": "test_round_trip_keeps_every_array_and_the_meta",
    "test_quiet_stderr.py": "test_pybullet_imports_without_its_banner",
    "test_recording.py": "test_write_then_read_gives_the_same_trajectories",
    "test_run_logs.py": "test_kit_agents_log_sb3_scalars_and_every_episode",
    "test_sb3_models.py": "test_the_kits_ppo_files_open_with_plain_sb3_load",
    "test_training.py": "test_a_fixed_seed_run_writes_the_same_curve_byte_for_byte",
    "test_video.py": "test_a_failed_evaluation_leaves_no_video",
    "test_visibility.py": "test_each_effect_s_share_of_the_data",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if "integration" in item.path.parts and SMOKE.get(item.path.name) != item.originalname:
            item.add_marker(pytest.mark.slow)
