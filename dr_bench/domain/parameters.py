"""Domain parameters of the Hopper: engine-neutral, SI units, with the seed report's presets.

:data:`PARAMETERS` is the one table of them, one :class:`DomainParameter` per name (as SimuRLacra's
``DomainParam``): unit, target and source values, the values a domain may hold, whether it is an
integer, whether the engine or the env applies it. :class:`DomainParameters` (one domain), the effects
(:mod:`dr_bench.domain.effects`) and the randomizers (:mod:`dr_bench.domain.randomization`) take their
names, checks and error messages from it.

The rule for masses (identical on every engine): setting a link's mass scales that link's inertia
tensor by the same factor, relative to the mass the asset's geometry gives; the link's geometry and
centre of mass stay where the asset puts them. The asset's own masses (MuJoCo >= 2.1.1 integrates the
capsules exactly: torso 3.665 kg, ...) differ from the seed report's (3.534 kg, ..., what older MuJoCo
computed), so the presets always set all four masses explicitly.

Upper bounds refuse values no Hopper could have (a 1e308 kg torso) with a message naming the parameter;
each lies well past every value the kit uses (the effects' search ranges, calibration's clip at 10).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from backends.base import PhysicalParameters

NOMINAL_GEAR = 200.0  # N m per unit control, Gymnasium's Hopper


def is_finite_number(value: Any) -> bool:
    """Whether the value is a finite int or float (a boolean is not a number)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


@dataclass(frozen=True)
class DomainParameter:
    """One named physical parameter of the Hopper and the values a domain may give it."""

    name: str
    unit: str
    target: float  # the seed report's real system (the ``target`` preset)
    source: float  # the seed report's simulator (the ``source`` preset)
    bounds: tuple[float, float]  # (low, high): the values a domain may hold, both included unless low_excluded
    doc: str
    low_excluded: bool = False  # True: the value must be > low (a mass); False: >= low (a damping may be 0)
    integer: bool = False
    applied_by: Literal["engine", "env"] = "engine"  # env: the env applies it, the engine never sees it
    link: str | None = None  # a mass parameter's link in the asset

    def contains(self, value: float) -> bool:
        low, high = self.bounds
        return (low < value if self.low_excluded else low <= value) and value <= high

    def interval(self) -> str:
        """The bounds as text: ``(0, 100] kg``."""
        low, high = self.bounds
        return f"{'(' if self.low_excluded else '['}{low:g}, {high:g}] {self.unit}"

    def check_number(self, value: Any) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"domain parameter {self.name} must be a number, got {value!r}")
        if not is_finite_number(value):
            raise ValueError(f"domain parameter {self.name} must be finite, got {value}")

    def check_range(self, value: float) -> float:
        """The value as a domain holds it (an int for an integer parameter), or a ValueError."""
        low, high = self.bounds
        if self.integer:
            if not self.contains(value) or value != int(value):
                raise ValueError(f"domain parameter {self.name} must be an integer in [{low}, {high}], got {value}")
            return int(value)
        if not (low < value if self.low_excluded else low <= value):
            if self.link is not None:
                raise ValueError(f"domain parameter {self.name} must be a positive mass in {self.unit}, got {value}")
            raise ValueError(f"domain parameter {self.name} must be {'>' if self.low_excluded else '>='} {low:g}, "
                             f"got {value}")
        if value > high:
            raise ValueError(f"domain parameter {self.name} must be at most {high:g} {self.unit}, got {value}")
        return value

    def parse(self, value: Any) -> float:
        """A number, or a string that reads as one, as a float (a boolean is not a number)."""
        if not isinstance(value, (bool, np.bool_)):
            try:
                return float(value)
            except (TypeError, ValueError, OverflowError):
                pass
        raise ValueError(f"domain parameter {self.name} must be a number, got {value!r}")


def _mass(name: str, link: str, target: float, source: float | None = None) -> DomainParameter:
    # Upper bound 100 kg: over six times the whole Hopper (about 15 kg); the effects search up to 15 kg.
    return DomainParameter(name, "kg", target, target if source is None else source, (0.0, 100.0),
                           f"the {link}'s mass (its inertia scales with it)", low_excluded=True, link=link)


#: The Hopper's domain parameters, in the order of :class:`DomainParameters`' fields.
PARAMETERS: dict[str, DomainParameter] = {p.name: p for p in (
    # The seed report's simulator has a torso 1 kg lighter than the real system.
    _mass("torso_mass", "torso", 3.53429174, source=2.53429174),
    _mass("thigh_mass", "thigh", 3.92699082),
    _mass("leg_mass", "leg", 2.71433605),
    _mass("foot_mass", "foot", 5.0893801),
    # Upper bound: at 100 N m s/rad a full-gear motor (200 N m) turns its hinge at 2 rad/s at most.
    DomainParameter("joint_damping", "N m s/rad", 1.0, 1.0, (0.0, 100.0),
                    "viscous damping on the three actuated hinges"),
    # Upper bound: over 300 times a link's own inertia about its hinge (at most 0.3 kg m^2).
    DomainParameter("joint_armature", "kg m^2", 1.0, 1.0, (0.0, 100.0),
                    "reflected rotor inertia on the three actuated hinges"),
    # Upper bound: a coefficient of 100 on the floor's 1, where real materials stay below about 2.
    DomainParameter("ground_friction", "factor", 1.0, 1.0, (0.0, 100.0),
                    "a factor on the asset's sliding friction of every contact", low_excluded=True),
    # Upper bound: 20 kN m per unit control, a hundred times the Hopper's motors.
    DomainParameter("actuator_gain", "factor", 1.0, 1.0, (0.0, 100.0),
                    f"a factor on the motors' gear (1 = {NOMINAL_GEAR:g} N m per unit control)", low_excluded=True),
    # Upper bound: 50 control steps (0.4 s); more is not a plausible actuator.
    DomainParameter("action_delay", "control steps", 0, 0, (0, 50),
                    "control steps between a command and its effect on the motors", integer=True, applied_by="env"),
    # Upper bound: 10 is the observation's velocity clip; noise of that std hides every entry.
    DomainParameter("observation_noise", "obs units", 0.0, 0.0, (0.0, 10.0),
                    "std of Gaussian noise added to every observation entry", applied_by="env"),
)}

#: Link name in the asset for each mass parameter.
MASS_PARAMETERS: dict[str, str] = {p.name: p.link for p in PARAMETERS.values() if p.link is not None}
MAX_ACTION_DELAY = PARAMETERS["action_delay"].bounds[1]  # control steps


def _fields_from_table(cls: type) -> type:
    """One field per entry of :data:`PARAMETERS` (its target value the default), for ``@dataclass``."""
    cls.__annotations__ = {p.name: "int" if p.integer else "float" for p in PARAMETERS.values()}
    for parameter in PARAMETERS.values():
        setattr(cls, parameter.name, parameter.target)
    return cls


@dataclass(frozen=True)
@_fields_from_table
class DomainParameters:
    """Physical parameters of one Hopper domain: a field per entry of :data:`PARAMETERS`, whose target
    values are the defaults. ``action_delay`` and ``observation_noise`` are effects outside the physics
    engine kept as ordinary domain parameters (as SimuRLacra does): the env applies them."""

    def __post_init__(self) -> None:
        for parameter in PARAMETERS.values():  # every value a finite number before any range is checked
            parameter.check_number(getattr(self, parameter.name))
        for parameter in PARAMETERS.values():
            object.__setattr__(self, parameter.name, parameter.check_range(getattr(self, parameter.name)))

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
        return dataclasses.replace(self, **{key: PARAMETERS[key].parse(value) for key, value in overrides.items()})

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def physical_names(cls) -> tuple[str, ...]:
        """The parameters the engine sees (all but the env-level effects)."""
        return tuple(p.name for p in PARAMETERS.values() if p.applied_by == "engine")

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
SOURCE = DomainParameters(**{p.name: p.source for p in PARAMETERS.values()})
PRESETS: dict[str, DomainParameters] = {"target": TARGET, "source": SOURCE}


def load_domain_file(path: str | Path) -> dict[str, Any]:
    """Domain parameters from a JSON file: a mapping as :func:`resolve_domain` takes it, or a file that
    holds one under ``"parameters"`` or ``"domain"`` (what ``dr-bench calibrate`` writes). Checked."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"domain file {path} does not exist")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:  # bad JSON, bytes, deep nesting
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
