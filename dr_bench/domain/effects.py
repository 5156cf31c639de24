"""The library of unmodelled effects: small named changes to a domain that real data may show.

Each effect has a fixed name, one parameter with a fixed key and unit, and the domain parameter it
sets. Effects are absolute values (``torso_mass={"mass": 3.53}`` sets the torso to 3.53 kg), so the
same effect means the same thing whatever domain it is added to. Effects that touch physics act
through :class:`dr_bench.domain.DomainParameters` and so behave identically on every engine; the two
env-level ones (``action_delay``, ``observation_noise``) are domain parameters the env applies.

Use them on an env (``gymnasium.make("dr_bench/Hopper-v0", effects={"armature": {"armature": 2.0}})``
or ``effects=["armature=2.0"]``), on ``dr-bench collect --effect armature=2.0``, or in the diagnosis.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Union

from dr_bench.domain.parameters import MAX_ACTION_DELAY, DomainParameters


@dataclass(frozen=True)
class Effect:
    """An effect: one parameter (``key``, in ``unit``) that sets one domain parameter."""

    name: ClassVar[str]
    key: ClassVar[str]  # the parameter's name in {"key": value}
    unit: ClassVar[str]
    domain_field: ClassVar[str]
    bounds: ClassVar[tuple[float, float]]  # the range a fit searches (and collection accepts)
    integer: ClassVar[bool] = False
    physical: ClassVar[bool] = True  # False: the env applies it, the engine never sees it

    def check(self, value: float) -> float:
        """The value as this effect takes it, or a ValueError naming the effect."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"effect {self.name}: {self.key} must be a finite number, got {value!r}")
        low, high = self.bounds
        if not low <= value <= high:
            raise ValueError(f"effect {self.name}: {self.key} must be in [{low}, {high}] {self.unit}, got {value}")
        if self.integer:
            if value != int(value):
                raise ValueError(f"effect {self.name}: {self.key} must be an integer, got {value}")
            return int(value)
        return float(value)

    def apply(self, domain: DomainParameters, value: float) -> DomainParameters:
        return domain.replace(**{self.domain_field: self.check(value)})

    def value_in(self, domain: DomainParameters) -> float:
        """This effect's parameter as the domain has it (the nominal value a fit starts from)."""
        return getattr(domain, self.domain_field)


class LinkMass(Effect):
    """A link's absolute mass (its inertia scales with it, as the domain-parameter rule says)."""

    key, unit, bounds = "mass", "kg", (0.3, 15.0)


class TorsoMass(LinkMass):
    """The torso's absolute mass."""

    name = domain_field = "torso_mass"


class ThighMass(LinkMass):
    """The thigh's absolute mass."""

    name = domain_field = "thigh_mass"


class LegMass(LinkMass):
    """The leg's absolute mass."""

    name = domain_field = "leg_mass"


class FootMass(LinkMass):
    """The foot's absolute mass."""

    name = domain_field = "foot_mass"


class JointDamping(Effect):
    """Viscous damping on the three hinges."""

    name, key, unit, domain_field, bounds = "joint_damping", "damping", "N m s/rad", "joint_damping", (0.0, 20.0)


class Armature(Effect):
    """Reflected rotor inertia on the three hinges."""

    name, key, unit, domain_field, bounds = "armature", "armature", "kg m^2", "joint_armature", (0.0, 10.0)


class ActuatorGain(Effect):
    """A factor on the three motors' gear (1 = 200 N m per unit control)."""

    name, key, unit, domain_field, bounds = "actuator_gain", "gain", "factor", "actuator_gain", (0.1, 3.0)


class GroundFriction(Effect):
    """A factor on the sliding friction of every contact."""

    name, key, unit, domain_field, bounds = "ground_friction", "friction", "factor", "ground_friction", (0.05, 5.0)


class ActionDelay(Effect):
    """Control steps between a command and its effect on the motors."""

    name, key, unit, domain_field, bounds = "action_delay", "steps", "control steps", "action_delay", (0, MAX_ACTION_DELAY)
    integer, physical = True, False


class ObservationNoise(Effect):
    """Gaussian noise of this std on every observation entry."""

    name, key, unit, domain_field, bounds = "observation_noise", "std", "obs units", "observation_noise", (0.0, 1.0)
    physical = False


EFFECTS: dict[str, Effect] = {
    cls.name: cls()
    for cls in (TorsoMass, ThighMass, LegMass, FootMass, JointDamping, Armature, ActuatorGain, GroundFriction,
                ActionDelay, ObservationNoise)
}

#: {"armature": {"armature": 2.0}}: what a report, a collection or an env takes.
EffectValues = dict[str, dict[str, float]]
EffectsArg = Union[Mapping[str, Any], Iterable[str], None]


def get_effect(name: str) -> Effect:
    try:
        return EFFECTS[name]
    except KeyError:
        raise ValueError(f"unknown effect {name!r}; effects: {', '.join(EFFECTS)}") from None


def parse_effect(text: str) -> tuple[str, dict[str, float]]:
    """``"armature=2.0"`` (or ``"armature.armature=2.0"``) -> ``("armature", {"armature": 2.0})``."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise ValueError(f"an effect is NAME=VALUE (e.g. armature=2.0), got {text!r}")
    name, _, key = name.strip().partition(".")
    effect = get_effect(name)
    if key and key != effect.key:
        raise ValueError(f"effect {name} has the parameter {effect.key!r}, not {key!r}")
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"effect {name}: {effect.key} must be a number, got {value!r}") from None
    return name, {effect.key: effect.check(number)}


def normalize_effects(effects: EffectsArg) -> EffectValues:
    """Effects as ``{name: {key: value}}``, from that form, ``{name: value}`` or ``["name=value", ...]``."""
    if effects is None:
        return {}
    out: EffectValues = {}
    if isinstance(effects, Mapping):
        for name, params in effects.items():
            effect = get_effect(name)
            if isinstance(params, Mapping):
                unknown = set(params) - {effect.key}
                if unknown or effect.key not in params:
                    raise ValueError(f"effect {name} takes {{{effect.key!r}: value}}, got {dict(params)}")
                value = params[effect.key]
            else:
                value = params
            out[name] = {effect.key: effect.check(value)}
        return out
    if isinstance(effects, str):
        effects = [effects]
    for text in effects:
        name, params = parse_effect(text)
        out[name] = params
    return out


def apply_effects(domain: DomainParameters, effects: EffectsArg) -> DomainParameters:
    """The domain with the effects added."""
    for name, params in normalize_effects(effects).items():
        effect = EFFECTS[name]
        domain = effect.apply(domain, params[effect.key])
    return domain
