"""Many Hoppers in one engine call: the kit's Gymnasium vector env and its adapter to SB3's VecEnv.

``gymnasium.make_vec("dr_bench/Hopper-v0", num_envs=N, vectorization_mode="vector_entry_point", ...)``
builds :class:`HopperVectorEnv`: N independent Hoppers stepped together through one
:class:`backends.base.RobotBatch` (MuJoCo: ``mujoco.batch.Batch`` on threads; PyBullet: one client per
robot, spread over worker processes when ``threads`` > 1). Each sub-env has the single env's semantics
exactly: the same observation, reward and reward terms, termination, truncation at
``max_episode_steps``, reset noise, ``action_delay`` and ``observation_noise``, and a domain of its own
that changes at its next reset. ``reset(seed=s)`` seeds sub-env i with s + i, as Gymnasium's vector
envs do; sub-env i then gives bit for bit the trajectory of ``gymnasium.make("dr_bench/Hopper-v0",
...)`` reset with seed s + i under the same actions (tests check it on both engines).

Autoreset (``autoreset_mode``, Gymnasium's :class:`~gymnasium.vector.AutoresetMode`):

- ``next_step`` (default, as Gymnasium's own vector envs): the step after a sub-env ends resets it,
  ignoring its action, and returns its first observation with reward 0 and both flags False.
- ``same_step``: a sub-env that ends is reset within the same step; its last observation is in
  ``info["final_obs"]`` and its step info in ``info["final_info"]`` (what SB3's VecEnv needs).
- ``disabled``: ended sub-envs wait for ``reset(options={"reset_mask": mask})``.

``domain_sampler`` (optional) is called before every reset of every sub-env (autoresets included) and
returns the domain that episode runs in: per-env domain randomization, as brax's
``DomainRandomizationVmapWrapper`` (see :class:`dr_bench.domain.randomization.DomainSampler`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import logger, spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from backends.base import HOPPER_ASSET, Camera, PhysicsBackend, RobotBatch
from backends.registry import make_backend, make_batch
from dr_bench.domain.effects import apply_effects
from dr_bench.domain.parameters import DomainParameters, resolve_domain
from dr_bench.envs.hopper import INIT_QPOS, RENDER_MODES, HopperTask, render_settings, state_to_observation
from dr_bench.names import MAX_EPISODE_STEPS

DomainArg = str | Mapping[str, float] | DomainParameters
_MODES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP,
          "disabled": AutoresetMode.DISABLED}


def _check_sizes(num_envs: Any, max_episode_steps: int | None) -> None:
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    if max_episode_steps is not None and max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps}")


def _autoreset_mode(mode: str | AutoresetMode) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    if mode not in _MODES:
        raise ValueError(f"unknown autoreset_mode {mode!r}; valid: {', '.join(_MODES)}")
    return _MODES[mode]


class HopperVectorEnv(VectorEnv):
    """``num_envs`` Hoppers stepped together; each behaves exactly as :class:`dr_bench.envs.HopperEnv`.

    Spaces (per sub-env, as the single env; batched spaces add a leading ``num_envs`` axis):

    ==================  ==================================================================
    observation         Box(-inf, inf, (11,), float64): qpos[1:] then qvel clipped to ±10
    action              Box(-1, 1, (3,), float32): torque = gear · action on the 3 hinges
    ==================  ==================================================================

    Arguments (all keywords; those shared with :class:`~dr_bench.envs.HopperEnv` mean the same):

    ======================  ============================================================================
    num_envs                number of sub-envs (>= 1)
    backend                 engine name ("mujoco", "pybullet")
    domain                  every sub-env's first domain: preset, mapping or DomainParameters
    effects                 effects added on top of ``domain`` (:mod:`dr_bench.domain.effects`)
    backend_options         the engine's own settings
    threads                 cores the engine may use (None: one); MuJoCo threads, PyBullet processes
    max_episode_steps       truncation (the registered env's 1,000)
    autoreset_mode          "next_step" (default), "same_step" or "disabled"
    domain_sampler          callable () -> domain, called before every sub-env reset; None: none
    frame_skip ... reset_noise_scale  the single env's task settings (:class:`.hopper.HopperTask`)
    render_mode             None or "rgb_array": :meth:`render` returns one frame per sub-env
    width, height, camera   the frames' size and view, as the single env's
    ======================  ============================================================================

    ``info`` holds the single env's keys as arrays over sub-envs (``x_position``, ``x_velocity``,
    ``reward_forward``, ``reward_ctrl``, ``reward_survive``, ...), each with its ``_key`` mask.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": list(RENDER_MODES)}

    def __init__(
        self,
        num_envs: int = 1,
        backend: str = "mujoco",
        domain: DomainArg | None = "target",
        effects: Any = None,
        backend_options: Mapping[str, Any] | None = None,
        threads: int | None = None,
        max_episode_steps: int | None = MAX_EPISODE_STEPS,
        autoreset_mode: str | AutoresetMode = "next_step",
        domain_sampler: Callable[[], DomainArg] | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
        camera: Camera | Mapping[str, Any] | None = None,
        **task_settings: Any,
    ) -> None:
        self.render_mode, self.render_size, self.camera = render_settings(render_mode, width, height, camera)
        # the batch does not draw: one lone robot, made at the first render, is posed as each sub-env in turn
        self._renderer: PhysicsBackend | None = None
        self._backend_options = dict(backend_options or {})
        _check_sizes(num_envs, max_episode_steps)
        self.task = HopperTask.of(task_settings)
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        first = resolve_domain(domain)
        if effects:
            first = apply_effects(first, effects)
        self.num_envs = int(num_envs)
        self.backend_name = backend
        self.sim: RobotBatch = make_batch(backend, self.num_envs, HOPPER_ASSET, threads=threads,
                                          **dict(backend_options or {}))
        self.threads = threads
        self.max_episode_steps = max_episode_steps
        self.domain_sampler = domain_sampler
        self.dt = self.sim.dt * self.task.frame_skip
        self.metadata["render_fps"] = round(1.0 / self.dt)  # one frame per control step, as the single env
        self._init_state(first)

    def _init_state(self, first: DomainParameters) -> None:
        """The spaces, and every sub-env in ``first`` at the initial pose, not yet reset."""
        n, nq, nu = self.num_envs, len(self.sim.joint_names), len(self.sim.actuated_joints)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(nu,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(2 * nq - 1,), dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)

        self._domains = [first] * n
        self._pending: list[DomainParameters | None] = [None] * n
        self._rngs: list[np.random.Generator | None] = [None] * n
        self.sim.set_parameters(first.to_physical())
        self._qpos = np.tile(INIT_QPOS, (n, 1))
        self._qvel = np.zeros((n, nq))
        self.sim.set_state(np.arange(n), self._qpos, self._qvel)
        self._delays = np.zeros(n, dtype=np.int64)
        self._observation_noise = np.full(n, float(first.observation_noise))
        self._history = np.zeros((n, 1, nu))  # row i, lag k: the command of k steps ago (k = 0: now)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._needs_reset = np.zeros(n, dtype=bool)  # next_step / disabled: ended, not yet reset
        self._obs = np.zeros((n, 2 * nq - 1))

    # ---------------------------------------------------------------------------------- domain
    @property
    def domains(self) -> tuple[DomainParameters, ...]:
        """Each sub-env's domain for the episode now running."""
        return tuple(self._domains)

    def set_domain(self, domain: DomainArg, envs: Sequence[int] | int | None = None) -> None:
        """Use this domain in these sub-envs (None: all) from their next reset on; a mapping overrides
        each sub-env's current (or already pending) domain."""
        for i in self._env_indices(envs):
            self._pending[i] = resolve_domain(domain, base=self._pending[i] or self._domains[i])

    def _env_indices(self, envs: Sequence[int] | int | None) -> list[int]:
        if envs is None:
            return list(range(self.num_envs))
        indices = [envs] if isinstance(envs, (int, np.integer)) else list(envs)
        for i in indices:
            if not 0 <= int(i) < self.num_envs:
                raise ValueError(f"sub-env index {i} out of range [0, {self.num_envs})")
        return [int(i) for i in indices]

    # ------------------------------------------------------------------------------------- API
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env (or those in ``options["reset_mask"]``); ``seed=s`` seeds sub-env i with
        s + i, a list seeds each sub-env with its own entry (None: leave its generator as it is)."""
        if isinstance(seed, (int, np.integer)):
            seeds: list[int | None] = [int(seed) + i for i in range(self.num_envs)]
        elif seed is None:
            seeds = [None] * self.num_envs
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset takes one seed per sub-env ({self.num_envs}), got {len(seeds)}")
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
        rows = np.flatnonzero(mask)
        for i in rows:
            if seeds[i] is not None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        info = self._reset_rows(rows)
        return self._obs.copy(), info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions shape {actions.shape} does not match the action space {self.action_space.shape}")
        waiting = self._needs_reset.copy()
        if waiting.any() and self.autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError(f"sub-env(s) {np.flatnonzero(waiting).tolist()} ended; reset them with "
                             "reset(options={'reset_mask': mask}) before stepping (autoreset_mode disabled)")
        x_velocity = self._advance(actions, waiting)
        rewards, terminated, truncated, step_info = self._score(actions, x_velocity, waiting)
        live = ~waiting
        info = {**step_info, **{f"_{key}": live.copy() for key in step_info}}
        info = self._autoreset(info, step_info, live & (terminated | truncated), waiting)
        return self._obs.copy(), rewards, terminated, truncated, info

    def _advance(self, actions: np.ndarray, waiting: np.ndarray) -> np.ndarray:
        """Step the engine with each sub-env's applied (delayed) command; the rows that wait for their reset
        stay where they are (their step is never seen). Returns the forward velocity."""
        restarting = bool(waiting.any())
        applied = self._delayed(actions)
        if restarting:  # a new array: not the caller's
            applied = np.where(waiting[:, None], 0.0, applied)
        x_before = self._qpos[:, 0].copy()
        self.sim.step(applied, self.task.frame_skip)
        qpos, qvel = self.sim.get_state()  # fresh copies
        if restarting:
            live = ~waiting
            self._qpos[live], self._qvel[live] = qpos[live], qvel[live]
        else:
            self._qpos, self._qvel = qpos, qvel
        return (self._qpos[:, 0] - x_before) / self.dt

    def _score(self, actions: np.ndarray, x_velocity: np.ndarray, waiting: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """The step's rewards, ends, reward terms and new observations; rows that wait for their reset score
        nothing and end nothing."""
        n = self.num_envs
        healthy = self.task.healthy(self._qpos, self._qvel)
        forward = self.task.forward_reward_weight * x_velocity
        survive = self.task.healthy_reward * healthy
        ctrl_cost = self.task.ctrl_cost_weight * (actions * actions).sum(axis=1)
        terminated = ~healthy if self.task.terminate_when_unhealthy else np.zeros(n, dtype=bool)
        self._elapsed += 1
        truncated = (np.zeros(n, dtype=bool) if self.max_episode_steps is None
                     else self._elapsed >= self.max_episode_steps)
        if waiting.any():
            forward[waiting], survive[waiting], ctrl_cost[waiting] = 0.0, 0.0, 0.0
            terminated[waiting], truncated[waiting] = False, False
            self._obs[~waiting] = self._observations(np.flatnonzero(~waiting))
        else:
            self._obs = self._observations(None)
        rewards = forward + survive - ctrl_cost
        step_info = {
            "x_position": self._qpos[:, 0].copy(),
            "z_distance_from_origin": self._qpos[:, 1] - INIT_QPOS[1],
            "x_velocity": x_velocity,
            "reward_forward": forward,
            "reward_ctrl": -ctrl_cost,
            "reward_survive": survive,
        }
        return rewards, terminated, truncated, step_info

    def _autoreset(self, info: dict[str, Any], step_info: dict[str, np.ndarray], ended: np.ndarray,
                   waiting: np.ndarray) -> dict[str, Any]:
        """Gymnasium's autoreset modes: same_step resets the sub-envs that ended now, with their last observation
        and info in ``final_obs``/``final_info``; next_step resets those that ended at the step before."""
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            if ended.any():  # as Gymnasium's SyncVectorEnv: the step's last observation and info, then reset
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(ended):
                    final_obs[i] = self._obs[i].copy()
                final_info = {**step_info, **{f"_{key}": ended.copy() for key in step_info}}
                info = self._merge_reset_info(info, self._reset_rows(np.flatnonzero(ended)))
                info.update(final_obs=final_obs, _final_obs=ended.copy(), final_info=final_info,
                            _final_info=ended.copy())
        else:
            if waiting.any():  # next_step: the sub-envs that ended last step start again now
                info = self._merge_reset_info(info, self._reset_rows(np.flatnonzero(waiting)))
            self._needs_reset = ended
        return info

    @staticmethod
    def _merge_reset_info(info: dict[str, Any], reset_info: dict[str, Any]) -> dict[str, Any]:
        """Step info with the reset sub-envs' reset info in place of theirs (as Gymnasium's vector envs)."""
        merged = dict(info)
        for key, value in reset_info.items():
            if not key.startswith("_"):
                mask = reset_info[f"_{key}"]
                merged[key] = np.where(mask, value, info[key])
                merged[f"_{key}"] = info[f"_{key}"] | mask
        return merged

    # --------------------------------------------------------------------------------- helpers
    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:  # as gymnasium.Env.np_random: a random seed on first use
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    def _reset_rows(self, rows: np.ndarray) -> dict[str, Any]:
        """Start new episodes in these sub-envs, as HopperEnv.reset does (same draws, same order)."""
        rows = np.asarray(rows, dtype=np.int64)
        if self.domain_sampler is not None:
            for i in rows:
                self.set_domain(self.domain_sampler(), int(i))
        for i in rows:
            pending = self._pending[i]
            if pending is not None:
                self._domains[i], self._pending[i] = pending, None
                self.sim.set_parameters(pending.to_physical(), [int(i)])
        noise = self.task.reset_noise_scale
        qpos = np.empty((len(rows), self._qpos.shape[1]))
        qvel = np.empty_like(qpos)
        for k, i in enumerate(rows):
            rng = self._rng(int(i))
            qpos[k] = INIT_QPOS + rng.uniform(-noise, noise, size=INIT_QPOS.size)
            qvel[k] = rng.uniform(-noise, noise, size=INIT_QPOS.size)
        self.sim.set_state(rows, qpos, qvel)
        state_qpos, state_qvel = self.sim.get_state()
        self._qpos[rows], self._qvel[rows] = state_qpos[rows], state_qvel[rows]
        self._delays[rows] = [self._domains[i].action_delay for i in rows]
        self._observation_noise[rows] = [self._domains[i].observation_noise for i in rows]
        if self._delays.max() + 1 > self._history.shape[1]:
            grown = np.zeros((self.num_envs, int(self._delays.max()) + 1, self._history.shape[2]))
            grown[:, : self._history.shape[1]] = self._history
            self._history = grown
        self._history[rows] = 0.0
        self._elapsed[rows] = 0
        self._needs_reset[rows] = False
        self._obs[rows] = self._observations(rows)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[rows] = True
        x = np.where(mask, self._qpos[:, 0], 0.0)
        z = np.where(mask, self._qpos[:, 1] - INIT_QPOS[1], 0.0)
        return {"x_position": x, "_x_position": mask, "z_distance_from_origin": z, "_z_distance_from_origin": mask.copy()}

    def _delayed(self, actions: np.ndarray) -> np.ndarray:
        """The commands the motors apply: each sub-env's of ``action_delay`` steps ago (zeros at first)."""
        if self._history.shape[1] == 1:
            return actions
        self._history = np.roll(self._history, 1, axis=1)
        self._history[:, 0] = actions
        return self._history[np.arange(self.num_envs), self._delays]

    def _observations(self, rows: np.ndarray | None) -> np.ndarray:
        """Observations of these sub-envs (None: all), with each one's observation noise drawn from its
        generator."""
        qpos, qvel = (self._qpos, self._qvel) if rows is None else (self._qpos[rows], self._qvel[rows])
        obs = state_to_observation(qpos, qvel)
        stds = self._observation_noise if rows is None else self._observation_noise[rows]
        for k in np.flatnonzero(stds):
            i = k if rows is None else rows[k]
            obs[k] = obs[k] + self._rng(int(i)).normal(0.0, stds[k], size=obs.shape[1])
        return obs

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of every sub-env's simulator state (qpos, qvel) [num_envs, 6], MuJoCo's convention."""
        return self._qpos.copy(), self._qvel.copy()

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Every sub-env's robot now, one (height, width, 3) uint8 RGB frame each, as the single env in the same
        state draws it (render_mode ``rgb_array``; as Gymnasium's vector envs, a tuple)."""
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = make_backend(self.backend_name, HOPPER_ASSET, **self._backend_options)
        frames = []
        for i in range(self.num_envs):
            self._renderer.set_state(self._qpos[i], self._qvel[i])
            frames.append(self._renderer.render(*self.render_size, camera=self.camera))
        return tuple(frames)

    def close_extras(self, **kwargs: Any) -> None:
        self.sim.close()
        if self._renderer is not None:
            self._renderer.close()


def make_vector_env(num_envs: int = 1, max_episode_steps: int | None = 1000, **kwargs: Any) -> HopperVectorEnv:
    """The vector entry point of ``dr_bench/Hopper-v0`` (what ``gymnasium.make_vec`` calls)."""
    return HopperVectorEnv(num_envs=num_envs, max_episode_steps=max_episode_steps, **kwargs)
