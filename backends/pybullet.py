"""PyBullet backend: the multibody is built from the shared MJCF asset by hand
(:mod:`backends.pybullet_multibody`: ``loadMJCF`` mis-builds the Hopper, bullet3 issues 1916, 1485).

Engine quirks handled here and nowhere else:
- Armature: Bullet has no such setting. With ``emulate_armature`` each actuated hinge gets a light rotor
  link on its parent, tied to the hinge by a JOINT_GEAR constraint of ratio -1/N and given inertia
  armature/N^2, so the inertia it reflects onto the hinge is the armature (as a geared motor's rotor
  does). Without it the joints respond about ten times faster than MuJoCo's. The constraint holds a rotor
  only to the solver's tolerance, so the rotors' drift from N x hinge is hidden state that a replay from
  (qpos, qvel) would miss: each control step re-syncs the rotors, which makes such a replay exact.
- Bullet's default motors are disabled (VELOCITY_CONTROL, force 0), TORQUE_CONTROL is re-applied before
  every ``stepSimulation`` (it lasts one call), and the multibody's default linear/angular damping
  (0.04) and joint velocity cap (100) are removed.
- ``changeDynamics(mass=...)`` recomputes inertia with a box approximation, so the scaled inertia
  diagonal is passed with it. linearDamping, angularDamping and maxJointVelocity always act on the
  whole multibody, so they get their own call.
- Bullet multiplies the two bodies' friction coefficients (capped at 10) where MuJoCo takes the larger:
  the floor gets friction 1 and each link the larger of its own and the floor's, which gives MuJoCo's
  combined value.
- Joint damping is applied once per ``stepSimulation`` call, so physics steps are taken one at a time
  (never ``numSubSteps``).
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

import numpy as np

from backends import mjcf
from backends.base import HOPPER_ASSET, Camera, LoopBatch, PhysicalParameters, PhysicsBackend, RobotBatch
from backends.base import _check_batch_size, check_render_size
from backends.parallel import ProcessBatch
from backends.pybullet_multibody import ROTOR_MASS, build_floor, build_robot, link_list
from backends.pybullet_import import pybullet  # pybullet without its C banner on stderr

GRAVITY = -9.81  # m/s^2, MuJoCo's default
CONTACT_DISTANCE = 0.001  # m; a contact within the asset's geom margin counts as touching, as in MuJoCo
NO_VELOCITY_CAP = 1.0e4  # rad/s; replaces Bullet's default cap of 100
GEAR_CONSTRAINT_MAX_FORCE = 1.0e6  # N m; never the binding limit
RENDER_NEAR, RENDER_FAR = 0.02, 100.0  # m, the clip planes of rendered images (MuJoCo's znear is 0.02)


class PyBulletBackend(PhysicsBackend):
    """The robot in PyBullet (DIRECT mode, one physics client per instance)."""

    name = "pybullet"

    def __init__(
        self,
        asset: str | Path = HOPPER_ASSET,
        emulate_armature: bool = True,
        rotor_gear_ratio: float = 50.0,
        solver_iterations: int = 20,
    ) -> None:
        # 20 solver iterations instead of Bullet's 50: the same agreement with MuJoCo over the first 10 steps
        # at a lower cost per step (results/README.md, "Do the engines agree?").
        if rotor_gear_ratio <= 1.0:
            raise ValueError(f"rotor_gear_ratio must be > 1, got {rotor_gear_ratio}")
        self.model = mjcf.load(asset)
        self.emulate_armature = emulate_armature
        self.rotor_gear_ratio = float(rotor_gear_ratio)
        self._client = pybullet.connect(pybullet.DIRECT)
        cid = self._client
        pybullet.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
        pybullet.setTimeStep(self.model.timestep, physicsClientId=cid)
        pybullet.setPhysicsEngineParameter(numSolverIterations=solver_iterations, deterministicOverlappingPairs=1,
                                           physicsClientId=cid)
        self._floor_friction = max((g.friction for g in self.model.world_geoms), default=1.0)
        self._floor = build_floor(cid)
        self._links = link_list(self.model, cid, self._floor_friction, emulate_armature)
        self._robot = build_robot(self._links, cid)
        self._setup_dynamics()
        # A snapshot of a freshly built world: restoring it before placing the robot clears Bullet's
        # cached contact points, so the same state always gives the same next step.
        self._clean_state = pybullet.saveState(physicsClientId=cid)

    # ----------------------------------------------------------------------------------- building
    def _setup_dynamics(self) -> None:
        self._map_links()
        self._configure_links()
        self._gear_rotors()
        actuator = self.model.actuators[0] if self.model.actuators else None
        self._gear = actuator.gear if actuator else 1.0
        self._damping = 0.0
        self._armature = 0.0
        self._friction_scale = 1.0
        hinges = [j for j in self.model.joints if j.name in self._actuated]
        # createMultiBody derives inertia from the collision shape's bounding box: set the asset's.
        self.set_parameters(
            PhysicalParameters(
                body_masses={b.name: b.mass for b in self.model.bodies},
                hinge_damping=hinges[0].damping if hinges else 0.0,
                hinge_armature=hinges[0].armature if hinges else 0.0,
            )
        )

    def _map_links(self) -> None:
        """Where each joint, actuator, body and rotor sits among the Bullet links."""
        links = self._links
        index = {link.name: i for i, link in enumerate(links)}
        self._joint_index = [index[j.name] for j in self.model.joints]
        self._joint_ref = np.array([j.ref for j in self.model.joints])
        self._actuated = tuple(a.joint for a in self.model.actuators)
        self._actuated_index = [index[name] for name in self._actuated]
        self._ctrl_range = [tuple(map(float, a.ctrl_range)) for a in self.model.actuators]
        self._carrier = {link.body: i for i, link in enumerate(links) if link.body}
        self._rotor_index = [index.get(f"{name}:rotor") for name in self._actuated]
        geared = [(self._joint_index.index(i), r) for i, r in zip(self._actuated_index, self._rotor_index) if r is not None]
        self._rotor_rows, self._rotors = [row for row, _ in geared], [rotor for _, rotor in geared]  # hinge row, rotor
        self._joints: tuple[list[float], list[float]] | None = None  # Bullet's joint read after the last step
        self._nominal = {b.name: (b.mass, b.inertia_diagonal.copy()) for b in self.model.bodies}

    def _configure_links(self) -> None:
        """Free joints (no velocity motors, no damping of Bullet's own), the links' friction, the joint limits."""
        cid, robot, links = self._client, self._robot, self._links
        every_link = list(range(len(links)))
        pybullet.setJointMotorControlArray(robot, every_link, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(links),
                                           physicsClientId=cid)
        pybullet.changeDynamics(robot, -1, linearDamping=0.0, angularDamping=0.0, maxJointVelocity=NO_VELOCITY_CAP,
                                physicsClientId=cid)
        for i, link in enumerate(links):
            pybullet.changeDynamics(robot, i, jointDamping=0.0, lateralFriction=link.friction,
                                    physicsClientId=cid)
        for joint, link_index in zip(self.model.joints, self._joint_index):
            if joint.range is not None:
                pybullet.changeDynamics(
                    robot, link_index, jointLowerLimit=joint.range[0] - joint.ref,
                    jointUpperLimit=joint.range[1] - joint.ref, physicsClientId=cid,
                )

    def _gear_rotors(self) -> None:
        """Tie each armature rotor to its hinge by a gear constraint."""
        cid, robot = self._client, self._robot
        for hinge, rotor in zip(self._actuated_index, self._rotor_index):
            if rotor is None:
                continue
            constraint = pybullet.createConstraint(
                robot, hinge, robot, rotor, pybullet.JOINT_GEAR, [0.0, 1.0, 0.0], [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0], physicsClientId=cid,
            )
            pybullet.changeConstraint(
                constraint, gearRatio=-1.0 / self.rotor_gear_ratio, maxForce=GEAR_CONSTRAINT_MAX_FORCE,
                physicsClientId=cid,
            )

    # ------------------------------------------------------------------------------- interface
    @classmethod
    def version(cls) -> str:
        return metadata.version("pybullet")

    @property
    def dt(self) -> float:
        return self.model.timestep

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.model.joints)

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        return self._actuated

    @property
    def body_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.model.bodies)

    @property
    def nominal_masses(self) -> dict[str, float]:
        return {name: mass for name, (mass, _) in self._nominal.items()}

    def set_parameters(self, params: PhysicalParameters) -> None:
        cid, robot = self._client, self._robot
        for body, mass in params.body_masses.items():
            link = self._carrier_of(body)
            nominal_mass, nominal_inertia = self._nominal[body]
            pybullet.changeDynamics(
                robot, link, mass=mass, localInertiaDiagonal=(nominal_inertia * (mass / nominal_mass)).tolist(),
                physicsClientId=cid,
            )
        if params.hinge_damping is not None:
            self._damping = float(params.hinge_damping)
            for i in self._actuated_index:
                pybullet.changeDynamics(robot, i, jointDamping=self._damping, physicsClientId=cid)
        if params.hinge_armature is not None:
            self._armature = float(params.hinge_armature)
            # Reflected inertia N^2 * I_rotor equals the armature; a tiny floor keeps the rotor's
            # articulated inertia positive when the armature is zero.
            rotor_inertia = max(self._armature, 1e-9) / self.rotor_gear_ratio**2
            for rotor in self._rotor_index:
                if rotor is not None:
                    pybullet.changeDynamics(robot, rotor, mass=ROTOR_MASS,
                                            localInertiaDiagonal=[rotor_inertia] * 3, physicsClientId=cid)
        if params.friction_scale is not None:
            self._friction_scale = float(params.friction_scale)
            for i, link in enumerate(self._links):
                if link.collision >= 0:
                    pybullet.changeDynamics(robot, i, lateralFriction=link.friction * self._friction_scale,
                                            physicsClientId=cid)
        if params.gear is not None:
            self._gear = float(params.gear)

    def get_parameters(self) -> PhysicalParameters:
        cid, robot = self._client, self._robot
        masses = {body: pybullet.getDynamicsInfo(robot, link, physicsClientId=cid)[0]
                  for body, link in self._carrier.items()}
        armature = (pybullet.getDynamicsInfo(robot, self._rotor_index[0], physicsClientId=cid)[2][0]
                    * self.rotor_gear_ratio**2 if self.emulate_armature else 0.0)
        friction = next(pybullet.getDynamicsInfo(robot, i, physicsClientId=cid)[1] / link.friction
                        for i, link in enumerate(self._links) if link.collision >= 0)
        # getJointInfo keeps reporting the damping the link was created with, not the one
        # changeDynamics set (the damping itself does act: see the tests), so report what was applied.
        return PhysicalParameters(body_masses=masses, hinge_damping=float(self._damping),
                                  hinge_armature=float(armature), friction_scale=float(friction), gear=self._gear)

    def body_inertia(self, body: str) -> np.ndarray:
        info = pybullet.getDynamicsInfo(self._robot, self._carrier_of(body), physicsClientId=self._client)
        return np.array(info[2])

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        cid = self._client
        pybullet.restoreState(self._clean_state, physicsClientId=cid)
        positions = (np.asarray(qpos, dtype=float) - self._joint_ref).tolist()
        velocities = np.asarray(qvel, dtype=float).tolist()
        pybullet.resetJointStatesMultiDof(self._robot, self._joint_index, [[q] for q in positions],
                                          [[v] for v in velocities], physicsClientId=cid)
        self._sync_rotors()
        # Contact points are otherwise those of the last stepSimulation, i.e. of the old pose.
        pybullet.performCollisionDetection(physicsClientId=cid)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        angle, qvel = self._read_joints()
        return np.array(angle) + self._joint_ref, np.array(qvel)

    def _read_joints(self) -> tuple[list[float], list[float]]:
        if self._joints is None:  # one read serves a step's rotor sync and the get_state after it
            states = pybullet.getJointStates(self._robot, self._joint_index, physicsClientId=self._client)
            self._joints = [s[0] for s in states], [s[1] for s in states]
        return self._joints

    def step(self, ctrl: np.ndarray, n_steps: int = 1) -> None:
        # Clipped in Python floats: the same IEEE results as np.clip, at half the cost on 3 values.
        torques = [min(max(c, low), high) * self._gear
                   for c, (low, high) in zip(np.asarray(ctrl, dtype=float).tolist(), self._ctrl_range)]
        self.step_engine(torques, n_steps)
        self._sync_rotors()

    def step_engine(self, torques: list[float], n_steps: int = 1) -> None:
        """Bullet's part of :meth:`step`: ``n_steps`` steps with these joint torques (N m), set before each
        one. Alone (a raw physics rate times it) it is no step of the model: the rotors drift."""
        cid, robot, joints = self._client, self._robot, self._actuated_index
        torque_control, set_motors, step = pybullet.TORQUE_CONTROL, pybullet.setJointMotorControlArray, pybullet.stepSimulation
        for _ in range(n_steps):
            set_motors(robot, joints, torque_control, forces=torques, physicsClientId=cid)
            step(physicsClientId=cid)
        self._joints = None

    def _sync_rotors(self) -> None:
        """Put each rotor at exactly N x its hinge (module docstring: then (qpos, qvel) is the state)."""
        self._joints = None  # the joints moved: read them again
        if not self._rotors:
            return
        (angle, qvel), n = self._read_joints(), self.rotor_gear_ratio
        pybullet.resetJointStatesMultiDof(self._robot, self._rotors, [[n * angle[row]] for row in self._rotor_rows],
                                          [[n * qvel[row]] for row in self._rotor_rows], physicsClientId=self._client)

    def in_contact(self, body: str) -> bool:
        points = pybullet.getContactPoints(self._robot, self._floor, self._carrier_of(body), -1,
                                           physicsClientId=self._client)
        return any(point[8] < CONTACT_DISTANCE for point in points)

    def render(self, width: int = 480, height: int = 480, camera: Camera | None = None) -> np.ndarray:
        width, height = check_render_size(width, height)
        camera = camera or Camera()
        cid = self._client
        link = pybullet.getLinkState(self._robot, self._carrier_of(camera.body), computeForwardKinematics=True,
                                     physicsClientId=cid)
        target = np.array([link[4][0], camera.lookat_y, camera.lookat_z])
        view = pybullet.computeViewMatrix(camera.eye(target).tolist(), target.tolist(), [0.0, 0.0, 1.0],
                                          physicsClientId=cid)
        projection = pybullet.computeProjectionMatrixFOV(camera.fovy, width / height, RENDER_NEAR, RENDER_FAR,
                                                         physicsClientId=cid)
        # TinyRenderer: Bullet's software renderer, no OpenGL and no display needed (DIRECT mode).
        _, _, rgba, _, _ = pybullet.getCameraImage(width, height, view, projection,
                                                   renderer=pybullet.ER_TINY_RENDERER, physicsClientId=cid)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()

    @classmethod
    def make_batch(cls, n: int, asset: str | Path = HOPPER_ASSET, threads: int | None = None,
                   **options: object) -> RobotBatch:
        """One physics client per robot (5,000 env steps/s for one robot against 4,100-4,800 per robot with
        16 or 64 in one world, collisions filtered). PyBullet holds the GIL, so ``threads`` > 1 spreads the
        robots over this process and ``threads - 1`` workers (:class:`backends.parallel.ProcessBatch`)."""
        _check_batch_size(n, threads)
        if (threads or 1) > 1 and n > 1:
            return ProcessBatch(cls, n, int(threads), asset, **options)
        return LoopBatch([cls(asset, **options) for _ in range(n)])

    def close(self) -> None:
        if self._client is not None and pybullet.isConnected(self._client):
            pybullet.disconnect(self._client)
        self._client = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may be gone already
            pass

    def _carrier_of(self, body: str) -> int:
        try:
            return self._carrier[body]
        except KeyError:
            raise ValueError(f"unknown body {body!r}; bodies: {', '.join(self._carrier)}") from None
