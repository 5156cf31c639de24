"""Domain randomization: randomizers over named domain parameters, and the wrapper that applies them.

A randomizer (as in SimuRLacra's ``DomainRandomizer``) draws a whole :class:`DomainParameters` from a
seeded generator: the parameters it does not randomize keep the values of its ``base`` domain.

    from dr_bench.domain.randomization import UniformRandomizer, udr
    r = udr(phi=0.5)                                   # the seed report's UDR around the source domain
    r = UniformRandomizer({"joint_damping": 0.3, "foot_mass": 0.2}, base="target")
    params = r.draw(np.random.default_rng(0))          # a DomainParameters

:class:`UniformRandomizer` draws each named parameter ``m`` from U((1 - φ)·m₀, (1 + φ)·m₀), with m₀ the
base value and φ in (0, 1). The seed report's UDR (:func:`udr`) randomizes the thigh, leg and foot
masses and keeps the torso at the base (source) value.

Training uses it through :class:`RandomizedDomain`, a Gymnasium wrapper that sets a new draw with
``env.unwrapped.set_domain`` before every reset, so every training episode runs in its own domain
whatever the agent's loop looks like (SB3's vectorized envs reset inside ``step``, before any episode
callback could act). A randomizer is described in a run's spec by a JSON-serializable dict
(:meth:`Randomizer.describe`, :func:`make_randomizer`).
"""

from __future__ import annotations

import abc
import copy
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from dr_bench.domain.parameters import PARAMETERS, DomainParameters, is_finite_number, resolve_domain

#: the seed report's UDR: these masses are randomized, the torso is not
UDR_PARAMETERS = ("thigh_mass", "leg_mass", "foot_mass")
#: the same with the torso randomized too (the benchmark's ``udr-torso``: does UDR fail because it leaves the torso out?)
UDR_TORSO_PARAMETERS = ("torso_mass", *UDR_PARAMETERS)
#: keeps the randomizer's stream apart from the agent's own (both derive from the run seed)
RANDOMIZER_STREAM = 0x0DA7


DomainArg = str | Mapping[str, float] | DomainParameters


def _base_description(base: DomainArg) -> str | dict[str, float]:
    if isinstance(base, str):
        return base
    if isinstance(base, DomainParameters):
        return base.as_dict()
    return dict(base)


class Randomizer(abc.ABC):
    """Draws domain parameters; subclasses define which and how."""

    base: DomainParameters

    @abc.abstractmethod
    def draw(self, rng: np.random.Generator) -> DomainParameters:
        """One draw: the base domain with the randomized parameters replaced."""

    @abc.abstractmethod
    def describe(self) -> dict[str, Any]:
        """A JSON-serializable description; :func:`make_randomizer` rebuilds the randomizer from it."""


class UniformRandomizer(Randomizer):
    """Each named parameter drawn independently from U((1 − φ)·m₀, (1 + φ)·m₀), m₀ its base value."""

    kind = "uniform"

    def __init__(self, spreads: Mapping[str, float], base: DomainArg = "source") -> None:
        if not isinstance(spreads, Mapping) or not spreads:
            raise ValueError("a uniform randomizer needs at least one parameter: spreads={name: phi}")
        for name, phi in spreads.items():
            if name not in PARAMETERS:
                raise ValueError(f"unknown domain parameter {name!r} to randomize; "
                                 f"valid parameters: {', '.join(PARAMETERS)}")
            if not is_finite_number(phi) or not 0 < phi < 1:
                raise ValueError(f"the spread phi of {name} must be a number in (0, 1), got {phi!r}")
        self.spreads = {name: float(phi) for name, phi in spreads.items()}
        self._base_arg = _base_description(base)
        self.base = resolve_domain(base)
        nominal = self.base.as_dict()
        self.bounds = {name: ((1 - phi) * nominal[name], (1 + phi) * nominal[name]) for name, phi in self.spreads.items()}
        for name, (low, high) in self.bounds.items():  # refused now rather than at some later draw
            parameter = PARAMETERS[name]
            if not (parameter.contains(low) and parameter.contains(high)):
                raise ValueError(f"domain parameter {name} randomized with phi {self.spreads[name]} around "
                                 f"{nominal[name]} is drawn in [{low}, {high}], outside its bounds "
                                 f"{parameter.interval()}")

    def draw(self, rng: np.random.Generator) -> DomainParameters:
        values: dict[str, float] = {}
        for name in sorted(self.spreads):  # a fixed order, so a seed gives the same draws
            low, high = self.bounds[name]
            value = float(rng.uniform(low, high))
            values[name] = round(value) if PARAMETERS[name].integer else value  # action_delay: rounded
        return self.base.replace(**values)

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "spreads": dict(self.spreads), "base": copy.deepcopy(self._base_arg)}

    def __repr__(self) -> str:
        return f"UniformRandomizer(spreads={self.spreads}, base={self._base_arg!r})"


def udr(phi: float = 0.5, base: DomainArg = "source", parameters: tuple[str, ...] = UDR_PARAMETERS) -> UniformRandomizer:
    """The seed report's uniform domain randomization: thigh, leg and foot masses within ±φ of the base's
    values, the torso fixed at the base's (source) value. The report found φ = 0.5 best of 0.25, 0.5, 0.75.
    ``parameters``: the masses randomized (:data:`UDR_TORSO_PARAMETERS`: the torso too)."""
    return UniformRandomizer({name: phi for name in parameters}, base=base)


class IntervalRandomizer(Randomizer):
    """Each named parameter drawn independently and uniformly from its own interval [low, high] (e.g. the 95 %
    interval of a fitted value, widened): the parameters it does not name keep the base domain's values."""

    kind = "interval"

    def __init__(self, bounds: Mapping[str, Any], base: DomainArg = "source") -> None:
        if not isinstance(bounds, Mapping) or not bounds:
            raise ValueError("an interval randomizer needs at least one parameter: bounds={name: [low, high]}")
        checked: dict[str, tuple[float, float]] = {}
        for name, pair in bounds.items():
            if name not in PARAMETERS:
                raise ValueError(f"unknown domain parameter {name!r} to randomize; "
                                 f"valid parameters: {', '.join(PARAMETERS)}")
            if (not isinstance(pair, (list, tuple)) or len(pair) != 2 or not all(map(is_finite_number, pair))
                    or not pair[0] <= pair[1]):
                raise ValueError(f"the interval of {name} must be [low, high] with low <= high, got {pair!r}")
            parameter = PARAMETERS[name]
            if not (parameter.contains(pair[0]) and parameter.contains(pair[1])):
                raise ValueError(f"domain parameter {name} randomized in {list(pair)} leaves its bounds "
                                 f"{parameter.interval()}")
            checked[name] = (float(pair[0]), float(pair[1]))
        self.bounds = checked
        self._base_arg = _base_description(base)
        self.base = resolve_domain(base)

    def draw(self, rng: np.random.Generator) -> DomainParameters:
        values: dict[str, float] = {}
        for name in sorted(self.bounds):  # a fixed order, so a seed gives the same draws
            low, high = self.bounds[name]
            value = float(rng.uniform(low, high))
            values[name] = round(value) if PARAMETERS[name].integer else value
        return self.base.replace(**values)

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "bounds": {k: list(v) for k, v in self.bounds.items()},
                "base": copy.deepcopy(self._base_arg)}


RANDOMIZERS: dict[str, type[Randomizer]] = {"uniform": UniformRandomizer, "interval": IntervalRandomizer}


def make_randomizer(description: Mapping[str, Any] | Randomizer) -> Randomizer:
    """A randomizer from its description (``{"kind": "uniform", "spreads": {...}, "base": "source"}``)."""
    if isinstance(description, Randomizer):
        return description
    if not isinstance(description, Mapping):
        raise ValueError(f"a randomizer description is a dict with a 'kind', got {description!r}")
    options = dict(description)
    kind = options.pop("kind", None)
    if kind not in RANDOMIZERS:
        raise ValueError(f"unknown randomizer kind {kind!r}; valid: {', '.join(RANDOMIZERS)}")
    ranges = "spreads" if kind == "uniform" else "bounds"
    unknown = sorted(set(options) - {ranges, "base"})
    if unknown:
        raise ValueError(f"unknown {kind} randomizer setting(s) {', '.join(unknown)}; valid: {ranges}, base")
    return RANDOMIZERS[kind](options.get(ranges, {}), base=options.get("base", "source"))


def randomizer_generator(seed: int) -> np.random.Generator:
    """The generator a run with this seed draws its domains from."""
    return np.random.default_rng([int(seed), RANDOMIZER_STREAM])


class DomainSampler:
    """Draws a new domain from ``randomizer`` at each call (each reset of each sub-env of a vector env,
    as brax's ``DomainRandomizationVmapWrapper`` gives every env its own parameters); ``state()`` /
    ``restore(state)`` save and restore its generator for a resumed run."""

    def __init__(self, randomizer: Randomizer | Mapping[str, Any], seed: int = 0) -> None:
        self.randomizer = make_randomizer(randomizer)
        self.rng = randomizer_generator(seed)
        self.draws = 0

    def __call__(self) -> DomainParameters:
        self.draws += 1
        return self.randomizer.draw(self.rng)

    def state(self) -> dict[str, Any]:
        return {"bit_generator": copy.deepcopy(self.rng.bit_generator.state), "draws": self.draws}

    def restore(self, state: Mapping[str, Any]) -> None:
        self.rng.bit_generator.state = copy.deepcopy(dict(state["bit_generator"]))
        self.draws = int(state["draws"])


class RandomizedDomain(gym.Wrapper):
    """Sets a new domain drawn from ``randomizer`` before every reset (takes effect at that reset).

    ``state()`` / ``restore(state)`` save and restore the generator so a resumed run draws what the
    uninterrupted run would have drawn. A reset that was never followed by a step is rewound: a
    resumed agent starts with a fresh reset, which must see the domain that episode would have had.
    """

    def __init__(self, env: gym.Env, randomizer: Randomizer | Mapping[str, Any], seed: int = 0) -> None:
        super().__init__(env)
        self.randomizer = make_randomizer(randomizer)
        self.rng = randomizer_generator(seed)
        self.draws = 0  # domains drawn so far
        self._before_last_draw: tuple[dict[str, Any], int] | None = None
        self._stepped = True

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._before_last_draw = (copy.deepcopy(self.rng.bit_generator.state), self.draws)
        self.env.unwrapped.set_domain(self.randomizer.draw(self.rng))
        self.draws += 1
        self._stepped = False
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self._stepped = True
        return self.env.step(action)

    def state(self) -> dict[str, Any]:
        """The generator state to resume from (JSON-serializable)."""
        if not self._stepped and self._before_last_draw is not None:
            rng_state, draws = self._before_last_draw
        else:
            rng_state, draws = self.rng.bit_generator.state, self.draws
        return {"bit_generator": copy.deepcopy(rng_state), "draws": draws}

    def restore(self, state: Mapping[str, Any]) -> None:
        self.rng.bit_generator.state = copy.deepcopy(dict(state["bit_generator"]))
        self.draws = int(state["draws"])
        self._before_last_draw, self._stepped = None, True


__all__ = [
    "RANDOMIZERS",
    "IntervalRandomizer",
    "UDR_PARAMETERS",
    "DomainSampler",
    "RandomizedDomain",
    "Randomizer",
    "UniformRandomizer",
    "make_randomizer",
    "randomizer_generator",
    "udr",
]
