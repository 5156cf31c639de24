"""The Hopper task on any physics backend, with Gymnasium Hopper-v5's observation, reward and rules.

The env never calls an engine: it talks to a :class:`backends.base.PhysicsBackend` picked by name.
Domain parameters set with :meth:`HopperEnv.set_domain` take effect at the next reset (as in
SimuRLacra), so an episode always runs in one domain. Two domain parameters act in the env rather
than the engine: ``action_delay`` (the motors apply the command of that many control steps ago;
zeros before the first) and ``observation_noise`` (Gaussian noise on the returned observation, drawn
from the env's seeded generator; the state and the reward are not affected).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from backends.base import HOPPER_ASSET, Camera, PhysicsBackend, check_render_size
from backends.registry import make_backend
from dr_bench.domain.effects import apply_effects
from dr_bench.domain.parameters import DomainParameters, resolve_domain

#: Names of the 11 observation entries, in order (qpos[1:], then clipped qvel).
OBSERVATION_NAMES: tuple[str, ...] = (
    "rootz", "rooty", "thigh", "leg", "foot", "vx", "vz", "vrooty", "vthigh", "vleg", "vfoot",
)
FRAME_SKIP = 4  # physics steps per control step, Gymnasium's Hopper
CONTROL_DT = 0.008  # s per control step: the asset's 0.002 s timestep times FRAME_SKIP
INIT_QPOS = np.array([0.0, 1.25, 0.0, 0.0, 0.0, 0.0])  # Hopper-v5's init_qpos (rootz = torso height)
VELOCITY_CLIP = 10.0  # Hopper-v5 clips qvel to +-10 in the observation
RENDER_MODES = ("rgb_array",)  # frames as arrays; no window


@dataclass(frozen=True)
class HopperTask:
    """The task's settings, shared by the single env and the vector env: their constructor keywords take
    their defaults from here, so each default is written once."""

    frame_skip: int = FRAME_SKIP
    forward_reward_weight: float = 1.0
    ctrl_cost_weight: float = 1e-3
    healthy_reward: float = 1.0
    terminate_when_unhealthy: bool = True
    healthy_state_range: tuple[float, float] = (-100.0, 100.0)
    healthy_z_range: tuple[float, float] = (0.7, float("inf"))
    healthy_angle_range: tuple[float, float] = (-0.2, 0.2)
    reset_noise_scale: float = 5e-3

    def __post_init__(self) -> None:
        if self.frame_skip < 1:
            raise ValueError(f"frame_skip must be >= 1, got {self.frame_skip}")
        object.__setattr__(self, "frame_skip", int(self.frame_skip))

    @classmethod
    def of(cls, settings: Mapping[str, Any]) -> HopperTask:
        """The task from keyword settings; a TypeError names any that is not one."""
        unknown = sorted(set(settings) - {f.name for f in fields(cls)})
        if unknown:
            raise TypeError(f"unknown task settings {', '.join(unknown)}; they are: "
                            + ", ".join(f.name for f in fields(cls)))
        return cls(**settings)

    def healthy(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Hopper-v5's rule on a batch of states [N, 6]: qpos[2:] and qvel within the state range, torso
        high and upright (bool [N])."""
        low, high = self.healthy_state_range
        state = np.concatenate((qpos[:, 2:], qvel), axis=1)
        healthy = ((low < state) & (state < high)).all(axis=1)  # methods, not np.all: this runs every step
        z, angle = qpos[:, 1], qpos[:, 2]
        healthy &= (self.healthy_z_range[0] < z) & (z < self.healthy_z_range[1])
        healthy &= (self.healthy_angle_range[0] < angle) & (angle < self.healthy_angle_range[1])
        return healthy


def state_to_observation(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Hopper-v5's observation of a state (works on one state or a batch on the last axis)."""
    return np.concatenate((qpos[..., 1:], np.clip(qvel, -VELOCITY_CLIP, VELOCITY_CLIP)), axis=-1)


def observation_to_state(obs: np.ndarray, rootx: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The state an observation shows: rootx is not observed (it does not matter on flat ground) and
    velocities beyond the clip are lost."""
    obs = np.asarray(obs, dtype=np.float64)
    qpos = np.concatenate((np.full(obs.shape[:-1] + (1,), rootx), obs[..., :5]), axis=-1)
    return qpos, obs[..., 5:].copy()


class HopperEnv(gym.Env):
    """One-legged planar hopper: reward healthy + forward - control cost, as Gymnasium's Hopper-v5.

    Every setting is a constructor keyword; ``backend_options`` go to the engine (for PyBullet, e.g.
    ``{"emulate_armature": False}``); ``effects`` (see :mod:`dr_bench.domain.effects`) are applied on top of
    ``domain``.

    ``render_mode="rgb_array"``: :meth:`render` returns a (height, width, 3) uint8 image of the robot
    from ``camera`` (a :class:`backends.base.Camera` or a dict of its fields; default: from the side,
    following the torso); MuJoCo needs an OpenGL backend for it (MUJOCO_GL, see README), PyBullet none.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": round(1.0 / CONTROL_DT)}

    def __init__(
        self,
        backend: str = "mujoco",
        domain: str | Mapping[str, float] | DomainParameters | None = "target",
        effects: Any = None,
        backend_options: Mapping[str, Any] | None = None,
        frame_skip: int = HopperTask.frame_skip,
        forward_reward_weight: float = HopperTask.forward_reward_weight,
        ctrl_cost_weight: float = HopperTask.ctrl_cost_weight,
        healthy_reward: float = HopperTask.healthy_reward,
        terminate_when_unhealthy: bool = HopperTask.terminate_when_unhealthy,
        healthy_state_range: tuple[float, float] = HopperTask.healthy_state_range,
        healthy_z_range: tuple[float, float] = HopperTask.healthy_z_range,
        healthy_angle_range: tuple[float, float] = HopperTask.healthy_angle_range,
        reset_noise_scale: float = HopperTask.reset_noise_scale,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        camera: Camera | Mapping[str, Any] | None = None,
    ) -> None:
        self.render_mode, self.render_size, self.camera = render_settings(render_mode, width, height, camera)
        self.task = HopperTask(frame_skip, forward_reward_weight, ctrl_cost_weight, healthy_reward,
                               terminate_when_unhealthy, healthy_state_range, healthy_z_range, healthy_angle_range,
                               reset_noise_scale)
        self.backend_name = backend
        self.sim: PhysicsBackend = make_backend(backend, HOPPER_ASSET, **dict(backend_options or {}))
        self.dt = self.sim.dt * self.task.frame_skip
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}  # one frame per control step

        n_act = len(self.sim.actuated_joints)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        n_obs = 2 * len(self.sim.joint_names) - 1
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n_obs,), dtype=np.float64)

        self._domain = resolve_domain(domain)
        if effects:
            self._domain = apply_effects(self._domain, effects)
        self._pending_actions: list[np.ndarray] = []
        self._pending_domain: DomainParameters | None = None
        self.sim.set_parameters(self._domain.to_physical())
        self._qpos, self._qvel = INIT_QPOS.copy(), np.zeros(len(self.sim.joint_names))
        self.sim.set_state(self._qpos, self._qvel)

    # ---------------------------------------------------------------------------------- domain
    @property
    def domain(self) -> DomainParameters:
        """The parameters of the episode now running."""
        return self._domain

    def set_domain(self, domain: str | Mapping[str, float] | DomainParameters) -> None:
        """Use these domain parameters from the next reset on (a mapping overrides the current domain)."""
        self._pending_domain = resolve_domain(domain, base=self._pending_domain or self._domain)

    # ------------------------------------------------------------------------------------- API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self._pending_domain is not None:
            self._domain, self._pending_domain = self._pending_domain, None
            self.sim.set_parameters(self._domain.to_physical())
        noise = self.task.reset_noise_scale
        qpos = INIT_QPOS + self.np_random.uniform(-noise, noise, size=INIT_QPOS.size)
        qvel = self.np_random.uniform(-noise, noise, size=INIT_QPOS.size)
        self.sim.set_state(qpos, qvel)
        self._qpos, self._qvel = self.sim.get_state()
        self._pending_actions = [np.zeros(self.action_space.shape)] * self._domain.action_delay
        return self._observation(), {
            "x_position": self._qpos[0],
            "z_distance_from_origin": self._qpos[1] - INIT_QPOS[1],
        }

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action shape {action.shape} does not match the action space {self.action_space.shape}")
        x_before = self._qpos[0]
        applied = action
        if self._domain.action_delay:
            self._pending_actions.append(action)
            applied = self._pending_actions.pop(0)
        self.sim.step(applied, self.task.frame_skip)
        self._qpos, self._qvel = self.sim.get_state()
        qpos = self._qpos
        x_velocity = (qpos[0] - x_before) / self.dt
        healthy = self.is_healthy
        forward = self.task.forward_reward_weight * x_velocity
        survive = self.task.healthy_reward * healthy
        ctrl_cost = self.task.ctrl_cost_weight * float(action @ action)
        info = {
            "x_position": qpos[0],
            "z_distance_from_origin": qpos[1] - INIT_QPOS[1],
            "x_velocity": x_velocity,
            "reward_forward": forward,
            "reward_ctrl": -ctrl_cost,
            "reward_survive": survive,
        }
        terminated = self.task.terminate_when_unhealthy and not healthy
        return self._observation(), forward + survive - ctrl_cost, terminated, False, info

    # --------------------------------------------------------------------------------- helpers
    @property
    def is_healthy(self) -> bool:
        """Hopper-v5's rule: qpos[2:] and qvel within the state range, torso high and upright."""
        return bool(self.task.healthy(self._qpos[None], self._qvel[None])[0])

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the full simulator state (qpos, qvel), MuJoCo's convention."""
        return self._qpos.copy(), self._qvel.copy()

    def foot_in_contact(self) -> bool:
        """Whether the foot touches the ground: the stance phase of the hop."""
        return self.sim.in_contact("foot")

    def _observation(self) -> np.ndarray:
        obs = state_to_observation(self._qpos, self._qvel)
        if self._domain.observation_noise:
            obs = obs + self.np_random.normal(0.0, self._domain.observation_noise, size=obs.shape)
        return obs

    def render(self) -> np.ndarray | None:
        """The robot now, as (height, width, 3) uint8 RGB (render_mode ``rgb_array``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        return self.sim.render(*self.render_size, camera=self.camera)

    def close(self) -> None:
        self.sim.close()


def render_settings(render_mode: str | None, width: int, height: int,
                    camera: Camera | Mapping[str, Any] | None) -> tuple[str | None, tuple[int, int], Camera]:
    """The render keywords of the single and the vector env, checked: the mode, the frame size, the camera."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"unknown render_mode {render_mode!r}; valid: {', '.join(RENDER_MODES)}")
    return render_mode, check_render_size(width, height), _camera(camera)


def _camera(camera: Camera | Mapping[str, Any] | None) -> Camera:
    if camera is None or isinstance(camera, Camera):
        return camera or Camera()
    if not isinstance(camera, Mapping):
        raise ValueError(f"camera must be a Camera or a dict of its fields, got {type(camera).__name__}")
    valid = [f.name for f in fields(Camera)]
    unknown = sorted(set(camera) - set(valid))
    if unknown:
        raise ValueError(f"unknown camera field(s) {', '.join(unknown)}; valid: {', '.join(valid)}")
    return Camera(**camera)
