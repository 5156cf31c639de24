"""MuJoCo backend: loads the shared MJCF asset directly."""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout
from mujoco.batch import Batch

from backends.base import (
    HOPPER_ASSET,
    Camera,
    PhysicalParameters,
    PhysicsBackend,
    RenderError,
    RobotBatch,
    _check_batch_size,
    _rollout_inputs,
    _state_rows,
    _variant_rows,
    batch_controls,
    batch_rows,
    check_render_size,
)

_FULL_PHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
NO_GL_HINT = ("MuJoCo draws with OpenGL: set MUJOCO_GL=egl (headless; libEGL, e.g. apt-get install libegl1 "
              "libegl-mesa0) or MUJOCO_GL=osmesa (libosmesa6) before Python starts, or render with pybullet")


class MujocoBackend(PhysicsBackend):
    """The robot in MuJoCo, stepped with the asset's own integrator and timestep."""

    name = "mujoco"
    batched_rollout = True

    def __init__(self, asset: str | Path = HOPPER_ASSET, threads: int | None = None) -> None:
        self.threads = threads  # rollout() threads; None: one per CPU (at most 8)
        self._rollout_data: list[mujoco.MjData] = []
        self._runners: dict[int, mj_rollout.Rollout] = {}  # by thread count; their thread pools persist
        self._variants: tuple[PhysicalParameters, list[PhysicalParameters], list[mujoco.MjModel]] | None = None
        try:
            self.model = mujoco.MjModel.from_xml_path(str(asset))
        except ValueError as exc:
            raise ValueError(f"MuJoCo cannot load asset {asset}: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        model = self.model
        self._body_ids = {model.body(i).name: i for i in range(1, model.nbody)}
        self._joint_names = tuple(model.joint(i).name for i in range(model.njnt))
        if model.nq != model.njnt or model.nv != model.njnt:
            raise ValueError(f"asset {asset}: only slide and hinge joints are supported")
        self._actuated = tuple(model.joint(int(j)).name for j in model.actuator_trnid[:, 0])
        self._actuated_dofs = np.array([model.jnt_dofadr[j] for j in model.actuator_trnid[:, 0]])
        self._nominal_mass = model.body_mass.copy()
        self._nominal_inertia = model.body_inertia.copy()
        self._nominal_friction = model.geom_friction[:, 0].copy()
        world_geoms = np.flatnonzero(model.geom_bodyid == 0)
        self._world_geoms = set(int(g) for g in world_geoms)
        self._body_geoms = {
            name: frozenset(int(g) for g in np.flatnonzero(model.geom_bodyid == i))
            for name, i in self._body_ids.items()
        }
        self._friction_scale = 1.0
        self._renderer: mujoco.Renderer | None = None
        self._render_data: mujoco.MjData | None = None

    @classmethod
    def version(cls) -> str:
        return mujoco.__version__

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._joint_names

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        return self._actuated

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(self._body_ids)

    @property
    def nominal_masses(self) -> dict[str, float]:
        return {name: float(self._nominal_mass[i]) for name, i in self._body_ids.items()}

    def set_parameters(self, params: PhysicalParameters) -> None:
        self._apply(self.model, self.data, params)
        if params.friction_scale is not None:
            self._friction_scale = params.friction_scale

    def _apply(self, model: mujoco.MjModel, data: mujoco.MjData, params: PhysicalParameters) -> None:
        for body, mass in params.body_masses.items():
            i = self._body_id(body)
            model.body_mass[i] = mass
            model.body_inertia[i] = self._nominal_inertia[i] * (mass / self._nominal_mass[i])
        if params.hinge_damping is not None:
            model.dof_damping[self._actuated_dofs] = params.hinge_damping
        if params.hinge_armature is not None:
            model.dof_armature[self._actuated_dofs] = params.hinge_armature
        if params.friction_scale is not None:
            model.geom_friction[:, 0] = self._nominal_friction * params.friction_scale
        if params.gear is not None:
            model.actuator_gear[:, 0] = params.gear
        # Recompute what the compiler derived from masses and armature (body_invweight0 and friends
        # set the constraint solver's impedance), as a freshly compiled model would have them.
        mujoco.mj_setConst(model, data)

    def get_parameters(self) -> PhysicalParameters:
        model = self.model
        return PhysicalParameters(
            body_masses={name: float(model.body_mass[i]) for name, i in self._body_ids.items()},
            hinge_damping=float(model.dof_damping[self._actuated_dofs[0]]),
            hinge_armature=float(model.dof_armature[self._actuated_dofs[0]]),
            friction_scale=self._friction_scale,
            gear=float(model.actuator_gear[0, 0]),
        )

    def body_inertia(self, body: str) -> np.ndarray:
        return self.model.body_inertia[self._body_id(body)].copy()

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        # mj_resetData clears qacc_warmstart, so the same state always gives the same next step.
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.qpos.copy(), self.data.qvel.copy()

    def step(self, ctrl: np.ndarray, n_steps: int = 1) -> None:
        # MuJoCo clamps ctrl to ctrlrange itself (ctrllimited in the asset).
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=n_steps)

    def rollout(
        self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, n_substeps: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Batched with ``mujoco.rollout`` on up to ``threads`` threads (default: the CPU count)."""
        qpos, qvel, ctrl = _rollout_inputs(qpos, qvel, ctrl, self.model.nq, self.model.nu)
        if not self._plain_state():  # a model with activations or mocap bodies: plain loop
            return super().rollout(qpos, qvel, ctrl, n_substeps)
        return self._batched([self.model] * len(qpos), qpos, qvel, ctrl, n_substeps)

    def rollout_variants(
        self, variants: Sequence[PhysicalParameters], variant_of_row: np.ndarray, qpos: np.ndarray,
        qvel: np.ndarray, ctrl: np.ndarray, n_substeps: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One ``mujoco.rollout`` call over copies of the model, one per variant (rows may mix them)."""
        qpos, qvel, ctrl = _rollout_inputs(qpos, qvel, ctrl, self.model.nq, self.model.nu)
        rows = _variant_rows(variants, variant_of_row, len(qpos))
        if not self._plain_state():
            return super().rollout_variants(variants, rows, qpos, qvel, ctrl, n_substeps)
        models = self._variant_models(variants)
        return self._batched([models[j] for j in rows], qpos, qvel, ctrl, n_substeps)

    def _variant_models(self, variants: Sequence[PhysicalParameters]) -> list[mujoco.MjModel]:
        """Copies of the current model with each variant applied; kept while neither changes (a
        calibration's lockstep rollouts ask for the same candidates at every control step)."""
        current, wanted = self.get_parameters(), list(variants)
        if self._variants is not None and self._variants[0] == current and self._variants[1] == wanted:
            return self._variants[2]
        models = []
        for variant in wanted:
            model = copy.copy(self.model)
            self._apply(model, mujoco.MjData(model), variant)
            models.append(model)
        self._variants = (current, wanted, models)
        return models

    def _plain_state(self) -> bool:
        return mujoco.mj_stateSize(self.model, _FULL_PHYSICS) == 1 + self.model.nq + self.model.nv

    def _batched(self, models: list[mujoco.MjModel], qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray,
                 n_substeps: int) -> tuple[np.ndarray, np.ndarray]:
        nq, nv = self.model.nq, self.model.nv
        n = len(qpos)
        if n == 0:
            return np.empty((0, ctrl.shape[1], nq)), np.empty((0, ctrl.shape[1], nv))
        state0 = np.zeros((n, 1 + nq + nv))
        state0[:, 1 : 1 + nq] = qpos
        state0[:, 1 + nq :] = qvel
        if not self._rollout_data:
            threads = max(1, min(self.threads or os.cpu_count() or 1, 8))
            self._rollout_data = [mujoco.MjData(self.model) for _ in range(threads)]
        # a thread per 64 rollouts at most: below that, starting threads costs more than it saves
        nthread = max(1, min(len(self._rollout_data), n // 64))
        runner = self._runners.get(nthread)
        if runner is None:
            runner = self._runners[nthread] = mj_rollout.Rollout(nthread=nthread if nthread > 1 else 0)
        # MuJoCo clamps controls to ctrlrange inside mj_step, as in step().
        controls = np.repeat(ctrl, n_substeps, axis=1)
        state, _ = runner.rollout(models, self._rollout_data[:nthread], state0, controls,
                                  initial_warmstart=np.zeros((n, nv)))
        picked = state[:, n_substeps - 1 :: n_substeps]
        return picked[..., 1 : 1 + nq].copy(), picked[..., 1 + nq :].copy()

    def contacts(self, qpos: np.ndarray, qvel: np.ndarray, body: str) -> np.ndarray:
        """Whether ``body`` touches the ground in each state: kinematics and collision detection only
        (contacts depend on positions alone), the same contacts ``set_state`` + ``in_contact`` give."""
        geoms = self._body_geoms.get(body)
        if geoms is None:
            self._body_id(body)  # raises with the valid names
        qpos = np.asarray(qpos, dtype=np.float64)
        qvel = np.asarray(qvel, dtype=np.float64)
        if qpos.ndim != 2 or qpos.shape[1] != self.model.nq or qvel.shape != qpos.shape:
            raise ValueError(f"contacts takes qpos and qvel [N, {self.model.nq}]; got {qpos.shape}, {qvel.shape}")
        model, data, world = self.model, self.data, self._world_geoms
        flags = np.zeros(len(qpos), dtype=bool)
        for i in range(len(qpos)):
            data.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            for g1, g2 in data.contact.geom[: data.ncon]:
                if (g1 in geoms and g2 in world) or (g2 in geoms and g1 in world):
                    flags[i] = True
                    break
        if len(qpos):  # leave the engine in the last state, as the reference loop does
            self.set_state(qpos[-1], qvel[-1])
        return flags

    def in_contact(self, body: str) -> bool:
        geoms = self._body_geoms.get(body)
        if geoms is None:
            self._body_id(body)  # raises with the valid names
        pairs = self.data.contact.geom[: self.data.ncon]
        world = self._world_geoms
        for g1, g2 in pairs:
            if (g1 in geoms and g2 in world) or (g2 in geoms and g1 in world):
                return True
        return False

    def _body_id(self, body: str) -> int:
        try:
            return self._body_ids[body]
        except KeyError:
            raise ValueError(f"unknown body {body!r}; bodies: {', '.join(self._body_ids)}") from None

    @classmethod
    def make_batch(cls, n: int, asset: str | Path = HOPPER_ASSET, threads: int | None = None,
                   **options: object) -> RobotBatch:
        """:class:`MujocoBatch` (``mujoco.batch.Batch``) on ``threads`` threads (None: one)."""
        if options:
            raise ValueError(f"unknown setting(s) {', '.join(sorted(options))} for a MuJoCo batch; valid: threads")
        return MujocoBatch(n, asset, threads)

    def render(self, width: int = 480, height: int = 480, camera: Camera | None = None) -> np.ndarray:
        width, height = check_render_size(width, height)
        camera = camera or Camera()
        body = self._body_id(camera.body)
        renderer = self._renderer_for(width, height)
        if self._render_data is None:
            self._render_data = mujoco.MjData(self.model)
        # Draw a copy of the state, its kinematics brought up to date (after mj_step they lag one step),
        # so drawing never touches self.data and its warm start.
        view = self._render_data
        view.qpos[:], view.qvel[:] = self.data.qpos, self.data.qvel
        mujoco.mj_forward(self.model, view)
        free = mujoco.MjvCamera()
        free.type = mujoco.mjtCamera.mjCAMERA_FREE
        free.lookat[:] = (view.xpos[body][0], camera.lookat_y, camera.lookat_z)
        free.distance, free.azimuth, free.elevation = camera.distance, camera.azimuth, camera.elevation
        self.model.vis.global_.fovy = camera.fovy
        renderer.update_scene(view, camera=free)
        return np.asarray(renderer.render(), dtype=np.uint8)

    def _renderer_for(self, width: int, height: int) -> mujoco.Renderer:
        """The offscreen renderer for this size (made once; remade when the size changes)."""
        if self._renderer is not None and (self._renderer.width, self._renderer.height) == (width, height):
            return self._renderer
        self._close_renderer()
        # The offscreen buffer must hold the image (mujoco.Renderer refuses larger sizes).
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        try:
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        except Exception as exc:  # any GL failure (ImportError, mujoco.FatalError, ...) means no drawing here
            reason = " ".join(f"{type(exc).__name__}: {exc}".split())[:160]
            raise RenderError(f"MuJoCo cannot render here ({reason}); {NO_GL_HINT}") from None
        return self._renderer

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        for runner in self._runners.values():
            runner.close()
        self._runners = {}
        self._close_renderer()


class MujocoBatch(RobotBatch):
    """Many robots on ``mujoco.batch.Batch``: one state row per robot (its warm start included), model
    fields made per-robot where parameters differ, stepped on ``threads`` threads. Bit-identical to a
    loop over one MjData per robot at any thread count (mujoco/batch.py); the kit's tests check it
    against :class:`backends.base.LoopBatch` of :class:`MujocoBackend`."""

    def __init__(self, n: int, asset: str | Path = HOPPER_ASSET, threads: int | None = None) -> None:
        _check_batch_size(n, threads)
        # One lone backend holds the nominal values and the rules for applying parameters.
        self._lone = MujocoBackend(asset)
        lone = self._lone
        self.threads = int(min(threads or 1, n))
        self._batch = Batch(lone.model, n, nthread=self.threads)
        self._qpos = self._batch.bind("qpos")
        self._qvel = self._batch.bind("qvel")
        self._ctrl = self._batch.bind("ctrl")
        self._body_mass = self._batch.expand("body_mass")
        self._body_inertia = self._batch.expand("body_inertia")
        self._dof_damping = self._batch.expand("dof_damping")
        self._dof_armature = self._batch.expand("dof_armature")
        self._geom_friction = self._batch.expand("geom_friction")
        self._actuator_gear = self._batch.expand("actuator_gear")
        self._batch.set_const()
        reset = mujoco.MjData(lone.model)  # freshly made: as after mj_resetData
        self._reset_row = np.empty(self._batch.state.shape[1])
        mujoco.mj_getState(lone.model, reset, self._reset_row, mujoco.mjtState.mjSTATE_INTEGRATION)

    @property
    def n(self) -> int:
        return self._batch.nsim

    @property
    def dt(self) -> float:
        return self._lone.dt

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._lone.joint_names

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        return self._lone.actuated_joints

    def set_parameters(self, params: PhysicalParameters, rows=None) -> None:
        rows = batch_rows(rows, self.n)
        if not rows.size:
            return
        lone = self._lone
        for body, mass in params.body_masses.items():
            i = lone._body_id(body)
            self._body_mass[rows, i] = mass
            self._body_inertia[rows, i] = lone._nominal_inertia[i] * (mass / lone._nominal_mass[i])
        dofs = lone._actuated_dofs
        if params.hinge_damping is not None:
            self._dof_damping[np.ix_(rows, dofs)] = params.hinge_damping
        if params.hinge_armature is not None:
            self._dof_armature[np.ix_(rows, dofs)] = params.hinge_armature
        if params.friction_scale is not None:
            self._geom_friction[rows, :, 0] = lone._nominal_friction * params.friction_scale
        if params.gear is not None:
            self._actuator_gear[rows, :, 0] = params.gear
        # As MujocoBackend.set_parameters: recompute what the compiler derives from masses and armature.
        self._batch.set_const(rows)

    def set_state(self, rows, qpos: np.ndarray, qvel: np.ndarray) -> None:
        rows = batch_rows(rows, self.n)
        qpos, qvel = _state_rows(rows, qpos, qvel)
        if not rows.size:
            return
        # MujocoBackend.set_state is mj_resetData (clears the warm start), place, mj_forward. Here the same
        # state rows are written directly: a reset row is the model's default mjSTATE_INTEGRATION state, and
        # mj_forward changes no state, only derived fields, which no one reads from this batch. Batch.reset
        # and Batch.forward would wake the thread pool for a row or two, at several physics steps' cost.
        self._batch.state[rows] = self._reset_row
        self._qpos[rows] = qpos
        self._qvel[rows] = qvel

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self._qpos.copy(), self._qvel.copy()

    def step(self, ctrl: np.ndarray, n_steps: int = 1) -> None:
        ctrl = batch_controls(ctrl, *self._ctrl.shape)
        self._ctrl[:] = ctrl  # MuJoCo clamps to ctrlrange inside mj_step, as MujocoBackend.step
        self._batch.step(nstep=n_steps)

    def close(self) -> None:
        self._lone.close()
