"""A small MJCF reader for engines that cannot load the Hopper's MJCF themselves.

PyBullet's own ``loadMJCF`` mis-builds this model (torso placed twice as high, centres of mass of
``pos``-placed geoms left at the link origin) and ignores armature, damping, ``<option>`` and
``<actuator>`` (bullet3 issues 1916, 1485). This module reads the one asset that both engines share
into plain dataclasses, with each body's mass and inertia computed from its geoms exactly as MuJoCo's
compiler does (``inertiafromgeom``, density 1000 kg/m^3), so an engine can build the multibody itself.

It supports what the kit's asset uses and refuses the rest with a clear error: ``<default>`` without
nested classes, bodies placed by ``pos`` only, slide and hinge joints, capsule and plane geoms placed by
``pos``/``quat`` or ``fromto``, motors with a ``gear``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_DENSITY = 1000.0  # kg/m^3, MuJoCo's default geom density
DEFAULT_FRICTION = (1.0, 0.005, 0.0001)  # MuJoCo's default geom friction (slide, spin, roll)


@dataclass(frozen=True)
class Joint:
    name: str
    type: str  # "slide" or "hinge"
    axis: np.ndarray  # unit vector in the body frame
    pos: np.ndarray  # anchor in the body frame, m
    range: tuple[float, float] | None  # rad or m; None when unlimited
    armature: float  # kg m^2 (hinge) or kg (slide)
    damping: float  # N m s/rad (hinge) or N s/m (slide)
    ref: float  # qpos value at which the body sits at its modelled pose


@dataclass(frozen=True)
class Geom:
    name: str
    type: str  # "capsule" or "plane"
    size: tuple[float, ...]  # capsule: (radius, half-length); plane: MuJoCo's size
    pos: np.ndarray  # centre in the body frame, m
    quat: np.ndarray  # orientation in the body frame, (w, x, y, z); capsule axis is local z
    friction: float  # sliding friction coefficient
    contype: int
    conaffinity: int

    def volume(self) -> float:
        if self.type != "capsule":
            return 0.0
        radius, half_length = self.size[:2]
        return math.pi * radius**2 * (2.0 * half_length + 4.0 / 3.0 * radius)


@dataclass(frozen=True)
class Body:
    name: str
    pos: np.ndarray  # origin in the parent body's frame, m
    joints: tuple[Joint, ...]
    geoms: tuple[Geom, ...]
    parent: str | None  # None for a child of the world body
    mass: float  # kg, from the geoms
    com: np.ndarray  # centre of mass in the body frame, m
    inertia_diagonal: np.ndarray  # principal moments about the centre of mass, kg m^2
    inertia_quat: np.ndarray  # principal axes in the body frame, (w, x, y, z)


@dataclass(frozen=True)
class Actuator:
    joint: str
    gear: float
    ctrl_range: tuple[float, float]


@dataclass
class Model:
    timestep: float
    world_geoms: list[Geom] = field(default_factory=list)
    bodies: list[Body] = field(default_factory=list)  # depth-first order, parents first
    actuators: list[Actuator] = field(default_factory=list)

    def body(self, name: str) -> Body:
        for body in self.bodies:
            if body.name == name:
                return body
        raise KeyError(f"no body named {name!r}; bodies: {', '.join(b.name for b in self.bodies)}")

    @property
    def joints(self) -> list[Joint]:
        """All joints in MuJoCo's qpos order (depth-first over bodies)."""
        return [joint for body in self.bodies for joint in body.joints]


def capsule_inertia(mass: float, radius: float, half_length: float) -> np.ndarray:
    """Principal moments (x, y, z; axis along z) of a solid capsule, as MuJoCo's compiler computes them.

    The cylinder and the two hemispheres share the mass by volume; each hemisphere's moment about the
    capsule's centre uses the parallel-axis theorem with its own centre of mass 3r/8 from its flat face.
    """
    r, h = radius, half_length
    cylinder_volume = math.pi * r**2 * 2.0 * h
    sphere_volume = 4.0 / 3.0 * math.pi * r**3
    cylinder_mass = mass * cylinder_volume / (cylinder_volume + sphere_volume)
    sphere_mass = mass - cylinder_mass
    cylinder_axial = cylinder_mass * r**2 / 2.0
    cylinder_transverse = cylinder_mass * (3.0 * r**2 + (2.0 * h) ** 2) / 12.0
    sphere_axial = sphere_mass * 2.0 * r**2 / 5.0
    # Two hemispheres, each of mass sphere_mass/2 with centre at h + 3r/8 from the capsule centre.
    sphere_transverse = sphere_mass * (2.0 * r**2 / 5.0 + h**2 + 3.0 * h * r / 4.0)
    transverse = cylinder_transverse + sphere_transverse
    return np.array([transverse, transverse, cylinder_axial + sphere_axial])


def _floats(text: str | None, default: tuple[float, ...] | None = None) -> tuple[float, ...] | None:
    if text is None:
        return default
    return tuple(float(v) for v in text.split())


def _quat_from_z_to(direction: np.ndarray) -> np.ndarray:
    """The (w, x, y, z) rotation taking the local z axis onto `direction` (MuJoCo's fromto rule)."""
    z = np.array([0.0, 0.0, 1.0])
    d = direction / np.linalg.norm(direction)
    axis = np.cross(z, d)
    s = np.linalg.norm(axis)
    c = float(np.dot(z, d))
    if s < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    angle = math.atan2(s, c)
    axis = axis / s
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


class MJCFError(ValueError):
    """The asset uses an MJCF feature this reader does not support, or is malformed."""


def load(path: str | Path) -> Model:
    """Read an MJCF file into a :class:`Model`; angles in radians whatever the compiler setting."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise MJCFError(f"cannot read MJCF asset {path}: {exc}") from exc
    if root.tag != "mujoco":
        raise MJCFError(f"{path} is not an MJCF file (root element <{root.tag}>, expected <mujoco>)")
    reader = _Reader(path, _angle_scale(root), _defaults(root, path))

    option = root.find("option")
    timestep = float(option.get("timestep", "0.002")) if option is not None else 0.002
    model = Model(timestep=timestep)
    worldbody = root.find("worldbody")
    if worldbody is None:
        raise MJCFError(f"{path}: no <worldbody>")
    model.world_geoms = [reader.geom(g) for g in worldbody.findall("geom")]
    for body in worldbody.findall("body"):
        reader.body_tree(body, None, model.bodies)
    actuator = root.find("actuator")
    model.actuators = [reader.motor(m) for m in (actuator if actuator is not None else ())]
    return model


def _angle_scale(root: ET.Element) -> float:
    """Radians per unit of the asset's angles (MuJoCo's compiler default is degrees)."""
    compiler = root.find("compiler")
    degrees = compiler is None or compiler.get("angle", "degree") == "degree"
    return math.pi / 180.0 if degrees else 1.0


def _defaults(root: ET.Element, path: Path) -> dict[str, dict[str, str]]:
    """The asset's ``<default>`` attributes per element kind (joint, geom, motor, ...)."""
    defaults: dict[str, dict[str, str]] = {"joint": {}, "geom": {}, "motor": {}}
    default = root.find("default")
    if default is not None:
        for child in default:
            if child.tag == "default":
                raise MJCFError(f"{path}: nested <default> classes are not supported")
            defaults.setdefault(child.tag, {}).update(child.attrib)
    return defaults


@dataclass(frozen=True)
class _Reader:
    """Reads one asset's elements with its ``<default>`` values and its compiler's angle unit."""

    path: Path
    angle_scale: float
    defaults: dict[str, dict[str, str]]

    def attr(self, element: ET.Element, kind: str, name: str, fallback: str | None = None) -> str | None:
        return element.get(name, self.defaults.get(kind, {}).get(name, fallback))

    def joint(self, element: ET.Element) -> Joint:
        jtype = self.attr(element, "joint", "type", "hinge")
        if jtype not in ("hinge", "slide"):
            raise MJCFError(f"{self.path}: joint type {jtype!r} is not supported")
        axis = np.array(_floats(self.attr(element, "joint", "axis"), (0.0, 0.0, 1.0)))
        limited = self.attr(element, "joint", "limited", "false") == "true"
        joint_range = _floats(self.attr(element, "joint", "range"))
        scale = self.angle_scale if jtype == "hinge" else 1.0
        return Joint(
            name=element.get("name", ""),
            type=jtype,
            axis=axis / np.linalg.norm(axis),
            pos=np.array(_floats(self.attr(element, "joint", "pos"), (0.0, 0.0, 0.0))),
            range=(joint_range[0] * scale, joint_range[1] * scale) if limited and joint_range else None,
            armature=float(self.attr(element, "joint", "armature", "0")),
            damping=float(self.attr(element, "joint", "damping", "0")),
            ref=float(self.attr(element, "joint", "ref", "0")) * scale,
        )

    def geom(self, element: ET.Element) -> Geom:
        gtype = self.attr(element, "geom", "type", "sphere")
        if gtype not in ("capsule", "plane"):
            raise MJCFError(f"{self.path}: geom type {gtype!r} is not supported")
        size = _floats(self.attr(element, "geom", "size"), ())
        fromto = _floats(element.get("fromto"))
        if fromto is not None:
            start, end = np.array(fromto[:3]), np.array(fromto[3:])
            pos, quat = (start + end) / 2.0, _quat_from_z_to(end - start)
            size = (size[0], float(np.linalg.norm(end - start)) / 2.0)
        else:
            pos = np.array(_floats(self.attr(element, "geom", "pos"), (0.0, 0.0, 0.0)))
            quat = np.array(_floats(self.attr(element, "geom", "quat"), (1.0, 0.0, 0.0, 0.0)))
            quat = quat / np.linalg.norm(quat)
        friction = _floats(self.attr(element, "geom", "friction"), DEFAULT_FRICTION)
        return Geom(
            name=element.get("name", ""),
            type=gtype,
            size=size,
            pos=pos,
            quat=quat,
            friction=friction[0],
            contype=int(self.attr(element, "geom", "contype", "1")),
            conaffinity=int(self.attr(element, "geom", "conaffinity", "1")),
        )

    def body_tree(self, element: ET.Element, parent: str | None, bodies: list[Body]) -> None:
        """Append the body and then its descendants, depth-first (MuJoCo's order), to ``bodies``."""
        if element.get("quat") or element.get("euler") or element.get("axisangle"):
            raise MJCFError(f"{self.path}: body {element.get('name')!r} is rotated; only pos is supported")
        geoms = tuple(self.geom(g) for g in element.findall("geom"))
        mass, com, inertia, inertia_quat = _body_inertia(geoms, element.get("name", ""))
        body = Body(
            name=element.get("name", ""),
            pos=np.array(_floats(element.get("pos"), (0.0, 0.0, 0.0))),
            joints=tuple(self.joint(j) for j in element.findall("joint")),
            geoms=geoms,
            parent=parent,
            mass=mass,
            com=com,
            inertia_diagonal=inertia,
            inertia_quat=inertia_quat,
        )
        bodies.append(body)
        for child in element.findall("body"):
            self.body_tree(child, body.name, bodies)

    def motor(self, element: ET.Element) -> Actuator:
        if element.tag != "motor":
            raise MJCFError(f"{self.path}: actuator <{element.tag}> is not supported")
        ctrl = _floats(self.attr(element, "motor", "ctrlrange"), (-1.0, 1.0))
        return Actuator(joint=element.get("joint", ""), gear=float(_floats(element.get("gear"), (1.0,))[0]),
                        ctrl_range=(ctrl[0], ctrl[1]))


def _body_inertia(geoms: tuple[Geom, ...], name: str) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Mass, centre of mass, principal moments and principal axes of a body made of one capsule."""
    solids = [g for g in geoms if g.type == "capsule"]
    if not solids:
        return 0.0, np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    if len(solids) > 1:
        raise MJCFError(f"body {name!r} has {len(solids)} geoms; one geom per body is supported")
    geom = solids[0]
    mass = DEFAULT_DENSITY * geom.volume()
    return mass, geom.pos.copy(), capsule_inertia(mass, *geom.size[:2]), geom.quat.copy()
