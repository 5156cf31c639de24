"""The Hopper's Bullet multibody, built by hand from the MJCF model (:mod:`backends.mjcf`).

Why by hand: ``loadMJCF`` mis-builds the Hopper and drops armature, damping, gear, timestep and
contact settings (bullet3 issues 1916, 1485). ``createMultiBody`` gets a fixed, massless base at the
world origin, then one link per joint (a body with several joints gets massless links for all but its
last joint), so MuJoCo's planar root ``rootx, rootz, rooty`` becomes prismatic x, prismatic z, revolute y.
With armature emulation each actuated hinge also gets a light rotor link on its parent
(:mod:`backends.pybullet` ties it to the hinge by a gear constraint).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backends import mjcf
from backends.pybullet_import import pybullet  # pybullet without its C banner on stderr

ROTOR_MASS = 1.0e-6  # kg; the rotor only carries rotational inertia


@dataclass
class Link:
    """One Bullet link as handed to createMultiBody."""

    name: str  # joint name, or "<joint>:rotor"
    parent: int  # Bullet link index of the parent; -1 for the base
    joint_type: int
    axis: np.ndarray
    position: np.ndarray  # link frame in the parent's link frame
    mass: float = 0.0
    inertial_position: np.ndarray = None  # type: ignore[assignment]
    inertial_orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    inertia_diagonal: np.ndarray = None  # type: ignore[assignment]
    collision: int = -1
    body: str | None = None  # the MJCF body this link carries
    friction: float = 1.0


def build_floor(cid: int) -> int:
    """The ground plane (friction 1: Bullet multiplies the two bodies' coefficients)."""
    shape = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=cid)
    floor = pybullet.createMultiBody(0.0, shape, physicsClientId=cid)
    pybullet.changeDynamics(floor, -1, lateralFriction=1.0, physicsClientId=cid)
    return floor


def link_list(model: mjcf.Model, cid: int, floor_friction: float, emulate_armature: bool) -> list[Link]:
    """Links in Bullet's own depth-first order, so that createMultiBody keeps our indices."""
    builder = _LinkBuilder(model, cid, floor_friction, emulate_armature)
    for body in model.bodies:
        if body.parent is None:
            builder.add_body(body)
    return builder.links


class _LinkBuilder:
    """Walks the MJCF body tree depth-first, one link per joint, each rotor after its parent's subtree."""

    def __init__(self, model: mjcf.Model, cid: int, floor_friction: float, emulate_armature: bool) -> None:
        self.model, self.cid, self.floor_friction, self.emulate_armature = model, cid, floor_friction, emulate_armature
        self.world_pos: dict[str, np.ndarray] = {}  # body name -> world position of its origin at the reference pose
        # body name -> world position of its Bullet link frame (its last joint's anchor)
        self.frame_pos: dict[str, np.ndarray] = {}
        self.carrier: dict[str, int] = {}  # body name -> Bullet index of the link that carries it
        self.links: list[Link] = []
        self.rotors_of: dict[int, list[Link]] = {}  # parent link -> rotor links to place after its subtree
        self.actuated = {a.joint for a in model.actuators}

    def add_body(self, body: mjcf.Body) -> None:
        anchor = self._place(body)
        self._add_joint_links(body, anchor)
        hinge = body.joints[-1]
        if self.emulate_armature and hinge.type == "hinge" and hinge.name in self.actuated:
            self._add_rotor(body, hinge)
        for child in self.model.bodies:
            if child.parent == body.name:
                self.add_body(child)
        # Bullet orders links depth-first, visiting a link's children in index order; a rotor is
        # the last child of its parent, so it comes right after the parent's whole subtree.
        self.links.extend(self.rotors_of.pop(self.carrier[body.name], []))

    def _place(self, body: mjcf.Body) -> np.ndarray:
        """Record the body's origin and link frame in the world; returns its joints' shared anchor."""
        parent_world = self.world_pos[body.parent] if body.parent else np.zeros(3)
        self.world_pos[body.name] = parent_world + body.pos
        if not body.joints:
            raise mjcf.MJCFError(f"body {body.name!r} has no joint; welded bodies are not supported")
        anchor = body.joints[-1].pos
        for joint in body.joints[:-1]:
            if joint.type == "hinge" and not np.allclose(joint.pos, anchor):
                raise mjcf.MJCFError(f"body {body.name!r}: stacked hinges need one anchor")
        self.frame_pos[body.name] = self.world_pos[body.name] + anchor
        return anchor

    def _add_joint_links(self, body: mjcf.Body, anchor: np.ndarray) -> None:
        """One link per joint of the body, chained; the last carries the body's mass and shape."""
        parent_index = self.carrier[body.parent] if body.parent else -1
        parent_frame = self.frame_pos[body.parent] if body.parent else np.zeros(3)
        for k, joint in enumerate(body.joints):
            link = Link(
                name=joint.name,
                parent=parent_index,
                joint_type=pybullet.JOINT_REVOLUTE if joint.type == "hinge" else pybullet.JOINT_PRISMATIC,
                axis=joint.axis,
                position=(self.frame_pos[body.name] - parent_frame) if k == 0 else np.zeros(3),
                inertial_position=np.zeros(3),
                inertia_diagonal=np.zeros(3),
            )
            if k == len(body.joints) - 1:
                _dress_carrier(link, body, anchor, self.cid, self.floor_friction)
            self.links.append(link)
            parent_index = len(self.links) - 1
        self.carrier[body.name] = parent_index

    def _add_rotor(self, body: mjcf.Body, hinge: mjcf.Joint) -> None:
        """A light rotor on the parent's link at the hinge, placed once the parent's subtree is built."""
        parent_link = self.carrier[body.parent] if body.parent else -1
        rotor = Link(
            name=f"{hinge.name}:rotor",
            parent=parent_link,
            joint_type=pybullet.JOINT_REVOLUTE,
            axis=hinge.axis,
            position=self.links[self.carrier[body.name]].position.copy(),
            mass=ROTOR_MASS,
            inertial_position=np.zeros(3),
            inertia_diagonal=np.zeros(3),
        )
        self.rotors_of.setdefault(parent_link, []).append(rotor)


def _dress_carrier(link: Link, body: mjcf.Body, anchor: np.ndarray, cid: int, floor_friction: float) -> None:
    """Give the link that carries a body its mass, inertia, collision shape and friction."""
    link.body = body.name
    link.mass = body.mass
    link.inertial_position = body.com - anchor
    w, x, y, z = body.inertia_quat
    link.inertial_orientation = (x, y, z, w)
    link.inertia_diagonal = body.inertia_diagonal.copy()
    geoms = [g for g in body.geoms if g.type == "capsule"]
    if geoms:
        geom = geoms[0]
        gw, gx, gy, gz = geom.quat
        link.collision = pybullet.createCollisionShape(
            pybullet.GEOM_CAPSULE,
            radius=geom.size[0],
            height=2.0 * geom.size[1],
            collisionFramePosition=(geom.pos - anchor).tolist(),
            collisionFrameOrientation=(gx, gy, gz, gw),
            physicsClientId=cid,
        )
        # Bullet multiplies the coefficients where MuJoCo takes the larger: with the floor at 1 this
        # gives MuJoCo's combined value
        link.friction = max(geom.friction, floor_friction)


def build_robot(links: list[Link], cid: int) -> int:
    """The multibody of ``links``; RuntimeError if Bullet did not keep their order."""
    robot = pybullet.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=-1,
        basePosition=[0.0, 0.0, 0.0],
        linkMasses=[link.mass for link in links],
        linkCollisionShapeIndices=[link.collision for link in links],
        linkVisualShapeIndices=[-1] * len(links),
        linkPositions=[link.position.tolist() for link in links],
        linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * len(links),
        linkInertialFramePositions=[link.inertial_position.tolist() for link in links],
        linkInertialFrameOrientations=[list(link.inertial_orientation) for link in links],
        linkParentIndices=[link.parent + 1 for link in links],  # Bullet counts the base as 0 here
        linkJointTypes=[link.joint_type for link in links],
        linkJointAxis=[link.axis.tolist() for link in links],
        physicsClientId=cid,
    )
    if robot < 0:
        raise RuntimeError("PyBullet could not create the multibody")
    for index, link in enumerate(links):
        info = pybullet.getJointInfo(robot, index, physicsClientId=cid)
        # Bullet names joints "joint1", "joint2", ... in the order it keeps them.
        if info[16] != link.parent or info[1].decode() != f"joint{index + 1}":
            raise RuntimeError(f"PyBullet reordered link {link.name!r}; the link map is wrong")
    return robot
