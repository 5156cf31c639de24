"""The library of unmodelled effects: small named changes to a domain that real data may show.

An effect is a view of one domain parameter of :data:`~dr_bench.domain.parameters.PARAMETERS`, under
that parameter's name, with the range a fit searches. Its value is a plain number in the parameter's unit,
absolute (``torso_mass=3.53`` sets the torso to 3.53 kg), so the same effect means the same thing whatever
domain it is added to. Effects that touch physics act through :class:`dr_bench.domain.DomainParameters`
and so behave identically on every engine; the two env-level ones (``action_delay``,
``observation_noise``) are domain parameters the env applies.

Use them on an env (``gymnasium.make("dr_bench/Hopper-v0", effects={"joint_armature": 2.0})`` or
``effects=["joint_armature=2.0"]``), on ``dr-bench collect --effect joint_armature=2.0``, or in the diagnosis.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Union

from dr_bench.domain.parameters import (
    MAX_ACTION_DELAY,
    PARAMETERS,
    DomainParameter,
    DomainParameters,
    is_finite_number,
)


@dataclass(frozen=True)
class Effect:
    """An effect: one domain parameter, under its name; a fit searches ``bounds``, which lie within the
    parameter's own."""

    parameter: DomainParameter
    bounds: tuple[float, float]  # the range a fit searches (and collection accepts)

    def __post_init__(self) -> None:
        if not all(self.parameter.contains(end) for end in self.bounds):
            raise ValueError(f"effect {self.name}: its bounds {self.bounds} leave the parameter's "
                             f"{self.parameter.interval()}")

    @property
    def name(self) -> str:
        return self.parameter.name

    @property
    def unit(self) -> str:
        return self.parameter.unit

    @property
    def integer(self) -> bool:
        return self.parameter.integer

    @property
    def physical(self) -> bool:
        """False: the env applies it, the engine never sees it."""
        return self.parameter.applied_by == "engine"

    def check(self, value: Any) -> float:
        """The value as this effect takes it, or a ValueError naming the effect."""
        if not is_finite_number(value):
            raise ValueError(f"effect {self.name} must be a finite number, got {value!r}")
        low, high = self.bounds
        if not low <= value <= high:
            raise ValueError(f"effect {self.name} must be in [{low}, {high}] {self.unit}, got {value}")
        if self.integer:
            if value != int(value):
                raise ValueError(f"effect {self.name} must be an integer, got {value}")
            return int(value)
        return float(value)

    def apply(self, domain: DomainParameters, value: float) -> DomainParameters:
        return domain.replace(**{self.name: self.check(value)})

    def value_in(self, domain: DomainParameters) -> float:
        """This effect's parameter as the domain has it (the nominal value a fit starts from)."""
        return getattr(domain, self.name)


MASS_SEARCH = (0.3, 15.0)  # kg, every link
#: The library, in the order reports list it: a link's absolute mass, damping and armature on the three
#: hinges, a factor on the motors' gear, a factor on every contact's sliding friction, and the two the
#: env applies (the motors act on the command of ``steps`` control steps ago; observation noise of this std).
EFFECTS: dict[str, Effect] = {effect.name: effect for effect in (
    Effect(PARAMETERS["torso_mass"], MASS_SEARCH),
    Effect(PARAMETERS["thigh_mass"], MASS_SEARCH),
    Effect(PARAMETERS["leg_mass"], MASS_SEARCH),
    Effect(PARAMETERS["foot_mass"], MASS_SEARCH),
    Effect(PARAMETERS["joint_damping"], (0.0, 20.0)),
    Effect(PARAMETERS["joint_armature"], (0.0, 10.0)),
    Effect(PARAMETERS["actuator_gain"], (0.1, 3.0)),
    Effect(PARAMETERS["ground_friction"], (0.05, 5.0)),
    Effect(PARAMETERS["action_delay"], (0, MAX_ACTION_DELAY)),
    Effect(PARAMETERS["observation_noise"], (0.0, 1.0)),
)}

#: Effects a diagnosis also fits together as one candidate: a change that moves all of them at once (a
#: model compiled with other densities makes every link heavier) is found as a whole, where adding the
#: masses one by one lets an early one compensate for the others.
EFFECT_GROUPS: dict[str, tuple[str, ...]] = {
    "link_masses": ("torso_mass", "thigh_mass", "leg_mass", "foot_mass"),
}

#: {"joint_armature": 2.0}: what a report, a collection or an env takes.
EffectValues = dict[str, float]
EffectsArg = Union[Mapping[str, Any], Iterable[str], None]


def get_effect(name: str) -> Effect:
    try:
        return EFFECTS[name]
    except KeyError:
        raise ValueError(f"unknown effect {name!r}; effects: {', '.join(EFFECTS)}") from None


def parse_effect(text: str) -> tuple[str, float]:
    """``"joint_armature=2.0"`` -> ``("joint_armature", 2.0)``."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise ValueError(f"an effect is NAME=VALUE (e.g. joint_armature=2.0), got {text!r}")
    effect = get_effect(name.strip())
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"effect {effect.name} must be a number, got {value!r}") from None
    return effect.name, effect.check(number)


def normalize_effects(effects: EffectsArg) -> EffectValues:
    """Effects as ``{name: value}``, from that form or ``["name=value", ...]``, each value checked."""
    if effects is None:
        return {}
    if isinstance(effects, Mapping):
        return {name: get_effect(name).check(value) for name, value in effects.items()}
    if isinstance(effects, str):
        effects = [effects]
    return dict(parse_effect(text) for text in effects)


def apply_effects(domain: DomainParameters, effects: EffectsArg) -> DomainParameters:
    """The domain with the effects added."""
    for name, value in normalize_effects(effects).items():
        domain = EFFECTS[name].apply(domain, value)
    return domain
