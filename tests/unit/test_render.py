"""Images of the robot on both engines: the engine seam's render(), the env's rgb_array mode, SB3's make_vec_env."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from conftest import no_gl_for
from stable_baselines3.common.env_util import make_vec_env

from backends.base import Camera, RenderError
from backends.registry import make_backend
from dr_bench import HOPPER_ENV_ID
from dr_bench.agents.vec_env import SB3VecEnv
from dr_bench.envs.vector import HopperVectorEnv

KICK = np.array([1.0, -1.0, 1.0])


def render_or_skip(sim, width: int, height: int, camera: Camera | None = None) -> np.ndarray:
    """sim.render(); MuJoCo is skipped only where no OpenGL library for offscreen drawing is installed."""
    try:
        return sim.render(width, height, camera=camera)
    except RenderError as exc:
        if no_gl_for(sim.name):
            pytest.skip(f"no OpenGL library (libEGL or libOSMesa) for MuJoCo's offscreen renderer: {exc}")
        raise


def test_frames_have_the_shape_asked_and_change_as_the_robot_moves(backend):
    sim = make_backend(backend)
    try:
        first = render_or_skip(sim, 96, 64)
        assert first.shape == (64, 96, 3) and first.dtype == np.uint8
        assert first.std() > 0  # an image, not a blank
        assert np.array_equal(render_or_skip(sim, 96, 64), first)  # the same state, the same image
        sim.step(KICK, 60)
        moved = render_or_skip(sim, 96, 64)
        assert np.abs(moved.astype(int) - first).mean() > 0.5
    finally:
        sim.close()


def test_drawing_changes_no_physics(backend):
    drawn, plain = make_backend(backend), make_backend(backend)
    try:
        for _ in range(5):
            render_or_skip(drawn, 32, 32)
            drawn.step(KICK, 8)
            plain.step(KICK, 8)
        for a, b in zip(drawn.get_state(), plain.get_state(), strict=True):
            assert np.array_equal(a, b)
    finally:
        drawn.close()
        plain.close()


def test_env_renders_rgb_array_with_its_camera(backend):
    env = gym.make(HOPPER_ENV_ID, backend=backend, render_mode="rgb_array", width=80, height=60,
                   camera={"distance": 4.0, "elevation": -20.0})
    try:
        env.reset(seed=0)
        frame = render_or_skip(env.unwrapped.sim, 80, 60, env.unwrapped.camera)
        assert np.array_equal(env.render(), frame) and frame.shape == (60, 80, 3)
        assert env.metadata["render_fps"] == 125  # one frame per 0.008 s control step
    finally:
        env.close()


def test_vector_env_renders_one_frame_per_sub_env_as_its_single_env(backend):
    size = {"render_mode": "rgb_array", "width": 40, "height": 30, "camera": {"distance": 3.0}}
    venv = gym.make_vec(HOPPER_ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", backend=backend,
                        autoreset_mode="same_step", **size)
    singles = [gym.make(HOPPER_ENV_ID, backend=backend, **size) for _ in range(2)]
    try:
        assert venv.render_mode == "rgb_array" and venv.metadata["render_fps"] == 125
        venv.reset(seed=3)
        for i, env in enumerate(singles):
            env.reset(seed=3 + i)
        for _ in range(10):  # gentle enough that no episode ends (an ended sub-env restarts, its single env not)
            ended = venv.step(np.tile(0.3 * KICK, (2, 1)))[2]
            assert not ended.any()
            for env in singles:
                env.step(0.3 * KICK)
        try:
            frames = venv.render()
        except RenderError:
            if no_gl_for(backend):
                pytest.skip("MuJoCo draws with EGL or OSMesa, and neither library is installed")
            raise
        assert isinstance(frames, tuple) and len(frames) == 2
        for frame, env in zip(frames, singles):
            assert frame.shape == (30, 40, 3) and frame.dtype == np.uint8 and np.array_equal(frame, env.render())
        images = SB3VecEnv(venv).get_images()
        assert len(images) == 2 and all(np.array_equal(a, b) for a, b in zip(images, frames))
    finally:
        venv.close()
        for env in singles:
            env.close()


def test_a_vector_env_without_render_mode_draws_nothing():
    venv = HopperVectorEnv(num_envs=2, backend="pybullet")
    try:
        with pytest.warns(UserWarning, match="without a render_mode"):
            assert venv.render_mode is None and venv.render() is None
    finally:
        venv.close()
    with pytest.raises(ValueError, match="unknown render_mode 'human'"):
        HopperVectorEnv(num_envs=2, backend="pybullet", render_mode="human")


@pytest.mark.parametrize("kwargs, message", [
    ({"render_mode": "depth_array"}, "unknown render_mode 'depth_array'"),
    ({"render_mode": "rgb_array", "width": 0}, "image width must be an integer"),
    ({"render_mode": "rgb_array", "camera": {"zoom": 2}}, "unknown camera field"),
])
@pytest.mark.filterwarnings("ignore:.*render_mode")  # Gymnasium's own warning before the env refuses the mode
def test_bad_render_settings_are_refused_in_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(HOPPER_ENV_ID, backend="pybullet", **kwargs)


def test_sb3_make_vec_env_makes_the_env_without_warnings(backend):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 asks for render_mode="rgb_array"; it used to warn per env
        venv = make_vec_env(HOPPER_ENV_ID, n_envs=2, env_kwargs={"backend": backend})
    try:
        assert venv.render_mode == "rgb_array"
    finally:
        venv.close()
