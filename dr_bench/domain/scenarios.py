"""Named sim-to-real scenarios: the simulator (``source``) and the system standing in for the real robot
(``target``), each a domain as :func:`dr_bench.domain.parameters.resolve_domain` takes it.

| scenario | simulator | real system |
|---|---|---|
| ``seed`` | the seed report's source (torso 2.534 kg) | the seed report's target (torso 3.534 kg) |
| ``multi`` | the same source | the seed's target with motors at 0.7 of their gear, hinge damping 3 (x3), and one control step of action delay |

In ``multi`` the gap is made of effects that masses cannot stand in for, beside the seed's torso: a
calibration of the link masses alone (DROID) cannot close it, while a diagnosis over the effect library can
name it. Their sizes: results/benchmark_multi_1m/README.md says how they were chosen and what they cost a
policy trained in the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dr_bench.domain.parameters import resolve_domain


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str | dict[str, Any]  # the simulator's domain
    target: str | dict[str, Any]  # the real system's domain

    def __post_init__(self) -> None:
        resolve_domain(self.source)
        resolve_domain(self.target)


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("seed", "the seed report's gap: the real torso is 1 kg heavier", "source", "target"),
    Scenario("multi", "the seed's torso, motors at 0.7 of their gear, hinge damping x3 and one step of action delay",
             "source", {"preset": "target", "actuator_gain": 0.7, "joint_damping": 3.0, "action_delay": 1}),
)}


def get_scenario(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; scenarios: {', '.join(SCENARIOS)}") from None


__all__ = ["SCENARIOS", "Scenario", "get_scenario"]
