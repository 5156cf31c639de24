"""The engine seam: one interface that every physics engine implements; :mod:`backends.registry` names them.

A backend builds a planar articulated robot from the shared MJCF asset and steps it. It takes plain
named values (body masses in kg, hinge damping and armature, a friction factor, a gear) and knows
nothing of rewards, episodes or domains: that is the environment's business (dr_bench), which only
ever talks to this interface. Engine quirks stay inside each engine's module.

State convention (MuJoCo's): ``qpos`` and ``qvel`` hold one value per joint in the asset's depth-first
joint order, for the Hopper ``rootx, rootz, rooty, thigh_joint, leg_joint, foot_joint``. Slide joints are
in m and m/s (``rootz`` is the torso's height, because its ``ref`` equals the torso's modelled height),
hinges in rad and rad/s.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ASSET_DIR = Path(__file__).resolve().parent / "assets"
HOPPER_ASSET = ASSET_DIR / "hopper.xml"
MAX_RENDER_SIZE = 4096  # pixels a side


class RenderError(ValueError):
    """An engine cannot draw images here (no OpenGL backend, a bad image size); its message is one line."""


@dataclass(frozen=True)
class Camera:
    """A camera that follows a body along x, as MuJoCo's free camera is set: it looks at (body x,
    ``lookat_y``, ``lookat_z``) from ``distance`` m, ``azimuth`` degrees about z (90: from -y, the side
    of the planar robot) and ``elevation`` degrees (negative: from above); ``fovy`` is the vertical
    field of view in degrees (MuJoCo's default 45)."""

    body: str = "torso"
    distance: float = 3.0
    azimuth: float = 90.0
    elevation: float = -10.0
    lookat_y: float = 0.0
    lookat_z: float = 1.0
    fovy: float = 45.0

    def eye(self, target: np.ndarray) -> np.ndarray:
        """The camera position for a look-at point: MuJoCo's free-camera convention."""
        azimuth, elevation = np.radians(self.azimuth), np.radians(self.elevation)
        forward = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                            np.sin(elevation)])
        return np.asarray(target, dtype=np.float64) - self.distance * forward


def check_render_size(width: int, height: int) -> tuple[int, int]:
    """Image width and height as ints; RenderError when not 1..MAX_RENDER_SIZE."""
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= MAX_RENDER_SIZE:
            raise RenderError(f"image {name} must be an integer in 1..{MAX_RENDER_SIZE}, got {value!r}")
    return int(width), int(height)


@dataclass(frozen=True)
class PhysicalParameters:
    """Values a backend can change on a built model; ``None`` leaves a value as it is.

    Masses are absolute and per body: a body's inertia tensor is scaled by the same factor as its mass
    (relative to the mass the asset's geometry gives), and its geometry and centre of mass stay put.
    Damping and armature apply to every actuated hinge; ``friction_scale`` multiplies the sliding
    friction of every contact as the asset defines it; ``gear`` is the motors' torque per unit control.
    """

    body_masses: Mapping[str, float] = field(default_factory=dict)  # kg
    hinge_damping: float | None = None  # N m s / rad
    hinge_armature: float | None = None  # kg m^2
    friction_scale: float | None = None  # factor on the asset's contact friction
    gear: float | None = None  # N m per unit of control

    def updated(self, other: PhysicalParameters) -> PhysicalParameters:
        """These values with ``other``'s set ones (masses merged body by body) on top."""
        return PhysicalParameters(
            body_masses={**self.body_masses, **other.body_masses},
            **{name: getattr(self, name) if getattr(other, name) is None else getattr(other, name)
               for name in ("hinge_damping", "hinge_armature", "friction_scale", "gear")},
        )


class RobotLayout(ABC):
    """What one robot's state and controls look like, for a lone engine and a batch alike."""

    @property
    @abstractmethod
    def dt(self) -> float:
        """Seconds simulated by one physics step."""

    @property
    @abstractmethod
    def joint_names(self) -> tuple[str, ...]:
        """Joints in qpos order."""

    @property
    @abstractmethod
    def actuated_joints(self) -> tuple[str, ...]:
        """Joints driven by the controls, in control order."""


class PhysicsBackend(RobotLayout):
    """One physics engine running one robot built from an MJCF asset."""

    #: registry name, e.g. "mujoco"
    name: str = ""
    #: whether :meth:`rollout` and :meth:`rollout_variants` run many states at once (faster than stepping
    #: them one by one through this interface); callers pick batched or per-episode algorithms by it
    batched_rollout: bool = False

    @classmethod
    @abstractmethod
    def version(cls) -> str:
        """The engine's version string."""

    @property
    @abstractmethod
    def body_names(self) -> tuple[str, ...]:
        """Bodies of the robot, parents first."""

    @property
    @abstractmethod
    def nominal_masses(self) -> dict[str, float]:
        """Body masses in kg as the asset's geometry gives them (the reference for inertia scaling)."""

    @abstractmethod
    def set_parameters(self, params: PhysicalParameters) -> None:
        """Change physical values; takes effect from the next step."""

    @abstractmethod
    def get_parameters(self) -> PhysicalParameters:
        """The physical values as read back from the engine (all fields filled)."""

    @abstractmethod
    def body_inertia(self, body: str) -> np.ndarray:
        """Principal moments of inertia of a body as the engine holds them, kg m^2."""

    @abstractmethod
    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Place the robot; also clears any solver or contact warm-start so replays are repeatable."""

    @abstractmethod
    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (qpos, qvel)."""

    @abstractmethod
    def step(self, ctrl: np.ndarray, n_steps: int = 1) -> None:
        """Hold the controls (clipped to the actuators' range) for ``n_steps`` physics steps."""

    @abstractmethod
    def in_contact(self, body: str) -> bool:
        """Whether the body touches the ground (world geometry) now."""

    def rollout(
        self, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, n_substeps: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop rollouts from many states, with the current parameters.

        From each start ``(qpos[i], qvel[i])`` (warm start cleared, as :meth:`set_state`), apply
        ``ctrl[i, t]`` for ``n_substeps`` physics steps, for t = 0..T-1; return the states after each
        control, ``qpos`` and ``qvel`` of shape [N, T, n]. ``ctrl`` is [N, T, n_controls] (or
        [N, n_controls] for T = 1). This plain loop is the reference; engines may batch it. The
        engine is left in the last rollout's final state.
        """
        qpos, qvel, ctrl = _rollout_inputs(qpos, qvel, ctrl, len(self.joint_names), len(self.actuated_joints))
        n, horizon = ctrl.shape[:2]
        out_qpos = np.empty((n, horizon, qpos.shape[1]))
        out_qvel = np.empty((n, horizon, qvel.shape[1]))
        for i in range(n):
            self.set_state(qpos[i], qvel[i])
            for t in range(horizon):
                self.step(ctrl[i, t], n_substeps)
                out_qpos[i, t], out_qvel[i, t] = self.get_state()
        return out_qpos, out_qvel

    def rollout_variants(
        self, variants: Sequence[PhysicalParameters], variant_of_row: np.ndarray, qpos: np.ndarray,
        qvel: np.ndarray, ctrl: np.ndarray, n_substeps: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`rollout` with row ``i`` simulated under ``variants[variant_of_row[i]]``.

        Each variant is applied on top of the current parameters (its unset values keep them), and the
        current parameters are in place again afterwards. One call simulates many candidate parameter
        sets, as a calibration needs. This loop sets each variant in turn; engines may batch it.
        """
        qpos, qvel, ctrl = _rollout_inputs(qpos, qvel, ctrl, len(self.joint_names), len(self.actuated_joints))
        rows = _variant_rows(variants, variant_of_row, len(qpos))
        out_qpos = np.empty((len(qpos), ctrl.shape[1], qpos.shape[1]))
        out_qvel = np.empty_like(out_qpos)
        current = self.get_parameters()
        try:
            for j, variant in enumerate(variants):
                picked = rows == j
                if picked.any():
                    self.set_parameters(current.updated(variant))
                    out_qpos[picked], out_qvel[picked] = self.rollout(qpos[picked], qvel[picked], ctrl[picked],
                                                                      n_substeps)
        finally:
            self.set_parameters(current)
        return out_qpos, out_qvel

    def contacts(self, qpos: np.ndarray, qvel: np.ndarray, body: str) -> np.ndarray:
        """Whether ``body`` touches the ground in each of the states [N, n] (bool [N])."""
        flags = np.empty(len(qpos), dtype=bool)
        for i in range(len(qpos)):
            self.set_state(qpos[i], qvel[i])
            flags[i] = self.in_contact(body)
        return flags

    @abstractmethod
    def render(self, width: int = 480, height: int = 480, camera: Camera | None = None) -> np.ndarray:
        """An image of the robot in its current state: (height, width, 3) uint8 RGB. Drawing changes no
        physics state. RenderError (one line) when the engine cannot draw here."""

    def close(self) -> None:
        """Release engine resources."""

    @classmethod
    def make_batch(cls, n: int, asset: str | Path = HOPPER_ASSET, threads: int | None = None,
                   **options: object) -> RobotBatch:
        """``n`` independent copies of the robot, stepped together (see :class:`RobotBatch`).

        ``threads``: how many cores the batch may use (None: one). This default is the reference: a
        :class:`LoopBatch` of ``n`` engine instances, one core whatever ``threads`` says; engines
        override it with faster paths that give the same numbers bit for bit.
        """
        _check_batch_size(n, threads)
        return LoopBatch([cls(asset, **options) for _ in range(n)])


class RobotBatch(RobotLayout):
    """``n`` independent copies of one robot, stepped together.

    Each robot (a row) has its own state, solver warm start and physical parameters; stepping row ``i``
    gives bit for bit what stepping a lone :class:`PhysicsBackend` with row ``i``'s parameters, placed
    with :meth:`PhysicsBackend.set_state` at the same moments, gives (the :class:`LoopBatch` reference).
    Rows are numbered 0..n-1; ``rows`` arguments take integer indices (None: every row).
    """

    @property
    @abstractmethod
    def n(self) -> int:
        """Number of robots."""

    @abstractmethod
    def set_parameters(self, params: PhysicalParameters, rows: Sequence[int] | np.ndarray | None = None) -> None:
        """Change these rows' physical values (unset values stay); takes effect from their next step."""

    @abstractmethod
    def set_state(self, rows: Sequence[int] | np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Place these robots (``qpos``, ``qvel`` of shape [len(rows), n]); clears their warm start."""

    @abstractmethod
    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of every robot's (qpos, qvel), shape [n, nq] each."""

    @abstractmethod
    def step(self, ctrl: np.ndarray, n_steps: int = 1) -> None:
        """Hold each row's controls ``ctrl[i]`` ([n, n_controls], clipped to the range) for ``n_steps``."""

    def close(self) -> None:
        """Release engine resources."""

    def __enter__(self) -> RobotBatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LoopBatch(RobotBatch):
    """The reference batch: one engine instance per robot, stepped one after the other."""

    def __init__(self, sims: Sequence[PhysicsBackend]) -> None:
        self.sims = list(sims)

    @property
    def n(self) -> int:
        return len(self.sims)

    @property
    def dt(self) -> float:
        return self.sims[0].dt

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.sims[0].joint_names

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        return self.sims[0].actuated_joints

    def set_parameters(self, params: PhysicalParameters, rows: Sequence[int] | np.ndarray | None = None) -> None:
        for i in batch_rows(rows, self.n):
            self.sims[i].set_parameters(params)

    def set_state(self, rows: Sequence[int] | np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        rows = batch_rows(rows, self.n)
        qpos, qvel = _state_rows(rows, qpos, qvel)
        for k, i in enumerate(rows):
            self.sims[i].set_state(qpos[k], qvel[k])

    def get_state(self, rows: Sequence[int] | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every robot's (qpos, qvel), or only these rows' (in their order)."""
        sims = self.sims if rows is None else [self.sims[i] for i in batch_rows(rows, self.n)]
        states = [sim.get_state() for sim in sims]
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def step(self, ctrl: np.ndarray, n_steps: int = 1) -> None:
        ctrl = batch_controls(ctrl, self.n, len(self.actuated_joints))
        for sim, row in zip(self.sims, ctrl):
            sim.step(row, n_steps)

    def close(self) -> None:
        for sim in self.sims:
            sim.close()


def batch_rows(rows: Sequence[int] | np.ndarray | None, n: int) -> np.ndarray:
    """Row indices of a batch call as an int array; all rows for None. Out-of-range rows are refused."""
    if rows is None:
        return np.arange(n)
    out = np.asarray(rows)
    if out.dtype == bool:
        raise ValueError("batch rows are integer indices, not a mask")
    out = out.astype(np.int64, casting="same_kind").reshape(-1)
    if out.size and (out.min() < 0 or out.max() >= n):
        raise ValueError(f"batch rows must lie in [0, {n}); got {out.min()}..{out.max()}")
    return out


def batch_controls(ctrl: np.ndarray, n: int, nu: int) -> np.ndarray:
    """A batch step's controls as float64 [n, nu]; another shape is refused."""
    ctrl = np.asarray(ctrl, dtype=np.float64)
    if ctrl.shape != (n, nu):
        raise ValueError(f"batch step takes ctrl [{n}, {nu}]; got {list(ctrl.shape)}")
    return ctrl


def _state_rows(rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    qpos = np.asarray(qpos, dtype=np.float64)
    qvel = np.asarray(qvel, dtype=np.float64)
    if qpos.ndim != 2 or len(qpos) != len(rows) or qvel.shape[0] != len(rows):
        raise ValueError(f"set_state of {len(rows)} rows takes qpos and qvel [{len(rows)}, n]; got {qpos.shape}, {qvel.shape}")
    return qpos, qvel


def _check_batch_size(n: int, threads: int | None) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"a batch needs at least one robot, got n={n!r}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1):
        raise ValueError(f"threads must be a positive integer, got {threads!r}")


def _rollout_inputs(
    qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray, nq: int, nu: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    qpos, qvel, ctrl = (np.asarray(a, dtype=np.float64) for a in (qpos, qvel, ctrl))
    if ctrl.ndim == 2:
        ctrl = ctrl[:, None, :]
    n = len(qpos)
    if qpos.shape != (n, nq) or qvel.shape != (n, nq) or ctrl.ndim != 3 or ctrl.shape[0] != n or ctrl.shape[2] != nu:
        raise ValueError(
            f"rollout takes qpos and qvel [N, {nq}] and ctrl [N, T, {nu}]; got {qpos.shape}, {qvel.shape}, {ctrl.shape}"
        )
    return qpos, qvel, ctrl


def _variant_rows(variants: Sequence[PhysicalParameters], variant_of_row: np.ndarray, n: int) -> np.ndarray:
    rows = np.asarray(variant_of_row)
    if rows.shape != (n,) or not np.issubdtype(rows.dtype, np.integer):
        raise ValueError(f"rollout_variants takes one integer variant index per row [{n}]; got {rows.dtype} {rows.shape}")
    if n and (rows.min() < 0 or rows.max() >= len(variants)):
        raise ValueError(f"variant indices must lie in [0, {len(variants)}); got {rows.min()}..{rows.max()}")
    return rows
