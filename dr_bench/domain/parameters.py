"""Domain parameters of the Hopper: engine-neutral, SI units, with the seed report's presets.

The rule for masses (identical on every engine): setting a link's mass scales that link's inertia
tensor by the same factor, relative to the mass the asset's geometry gives; the link's geometry and
centre of mass stay where the asset puts them. The asset's own masses (MuJoCo >= 2.1.1 integrates the
capsules exactly: torso 3.665 kg, ...) differ from the seed report's (3.534 kg, ..., what older MuJoCo
computed), so the presets always set all four masses explicitly.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from dataclasses import dataclass, fields

from backends.base import PhysicalParameters

#: Link name in the asset for each mass parameter.
MASS_PARAMETERS: dict[str, str] = {
    "torso_mass": "torso",
    "thigh_mass": "thigh",
    "leg_mass": "leg",
    "foot_mass": "foot",
}

NOMINAL_GEAR = 200.0  # N m per unit control, Gymnasium's Hopper
MAX_ACTION_DELAY = 50  # control steps (0.4 s); more is not a plausible actuator


@dataclass(frozen=True)
class DomainParameters:
    """Physical parameters of one Hopper domain. Defaults are the ``target`` domain."""

    torso_mass: float = 3.53429174  # kg
    thigh_mass: float = 3.92699082  # kg
    leg_mass: float = 2.71433605  # kg
    foot_mass: float = 5.0893801  # kg
    joint_damping: float = 1.0  # N m s / rad, on the three actuated hinges
    joint_armature: float = 1.0  # kg m^2, reflected rotor inertia on the three actuated hinges
    ground_friction: float = 1.0  # factor on the asset's sliding friction of every contact
    actuator_gain: float = 1.0  # factor on the motors' gear (1 = 200 N m per unit control)
    # Effects outside the physics engine, kept as ordinary domain parameters (as SimuRLacra does);
    # the env applies them, the engine never sees them.
    action_delay: int = 0  # control steps between a command and its effect on the motors
    observation_noise: float = 0.0  # std of Gaussian noise added to every observation entry

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"domain parameter {f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"domain parameter {f.name} must be finite, got {value}")
        for name in MASS_PARAMETERS:
            if getattr(self, name) <= 0:
                raise ValueError(f"domain parameter {name} must be a positive mass in kg, got {getattr(self, name)}")
        for name in ("joint_damping", "joint_armature"):
            if getattr(self, name) < 0:
                raise ValueError(f"domain parameter {name} must be >= 0, got {getattr(self, name)}")
        for name in ("ground_friction", "actuator_gain"):
            if getattr(self, name) <= 0:
                raise ValueError(f"domain parameter {name} must be > 0, got {getattr(self, name)}")
        if self.observation_noise < 0:
            raise ValueError(f"domain parameter observation_noise must be >= 0, got {self.observation_noise}")
        delay = self.action_delay
        if delay < 0 or delay != int(delay) or delay > MAX_ACTION_DELAY:
            raise ValueError(f"domain parameter action_delay must be an integer in [0, {MAX_ACTION_DELAY}], got {delay}")
        object.__setattr__(self, "action_delay", int(delay))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def replace(self, **overrides: float) -> DomainParameters:
        """A copy with some parameters changed; unknown names are refused."""
        unknown = sorted(set(overrides) - set(self.names()))
        if unknown:
            raise ValueError(
                f"unknown domain parameter {unknown[0]!r}; valid parameters: {', '.join(self.names())}"
            )
        values = {}
        for key, value in overrides.items():
            try:
                values[key] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"domain parameter {key} must be a number, got {value!r}") from None
        return dataclasses.replace(self, **values)

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def physical_names(cls) -> tuple[str, ...]:
        """The parameters the engine sees (all but the env-level effects)."""
        return tuple(n for n in cls.names() if n not in ("action_delay", "observation_noise"))

    def to_physical(self) -> PhysicalParameters:
        """The values the engine seam takes."""
        return PhysicalParameters(
            body_masses={link: getattr(self, name) for name, link in MASS_PARAMETERS.items()},
            hinge_damping=self.joint_damping,
            hinge_armature=self.joint_armature,
            friction_scale=self.ground_friction,
            gear=NOMINAL_GEAR * self.actuator_gain,
        )


TARGET = DomainParameters()
SOURCE = TARGET.replace(torso_mass=2.53429174)  # the simulator of the seed report: torso 1 kg lighter
PRESETS: dict[str, DomainParameters] = {"target": TARGET, "source": SOURCE}


def load_domain_file(path: str | Path) -> dict[str, Any]:
    """Domain parameters from a JSON file: a mapping as :func:`resolve_domain` takes it, or a file that
    holds one under ``"parameters"`` or ``"domain"`` (what ``dr-bench calibrate`` writes). Checked."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"domain file {path} does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"domain file {path} is not valid JSON: {exc}") from None
    for key in ("parameters", "domain"):
        if isinstance(data, dict) and isinstance(data.get(key), dict):
            data = data[key]
            break
    if not isinstance(data, dict):
        raise ValueError(f"domain file {path} holds no mapping of parameters")
    try:
        resolve_domain(data)
    except ValueError as exc:
        raise ValueError(f"domain file {path}: {exc}") from None
    return dict(data)


def resolve_domain(
    domain: str | Mapping[str, float] | DomainParameters | None = None,
    base: str | DomainParameters = "target",
) -> DomainParameters:
    """Turn a preset name, an override mapping (on top of ``base``) or parameters into parameters.

    A mapping may name a preset under the key ``"preset"``: ``{"preset": "source", "foot_mass": 6}``.
    """
    if domain is None:
        domain = base
    if isinstance(domain, DomainParameters):
        return domain
    if isinstance(domain, str):
        try:
            return PRESETS[domain]
        except KeyError:
            raise ValueError(f"unknown domain {domain!r}; presets: {', '.join(PRESETS)}") from None
    if isinstance(domain, Mapping):
        overrides = dict(domain)
        start = resolve_domain(overrides.pop("preset", base))
        return start.replace(**overrides)
    raise ValueError(f"a domain is a preset name, a mapping of parameters or DomainParameters, got {domain!r}")
