"""Engine parity: the same start state and the same actions on two engines, compared step by step.

What remains after armature emulation (contact models and integrators differ: MuJoCo's soft contacts
and RK4 against Bullet's LCP contacts and semi-implicit Euler) is a real engine gap; it is measured
here, not hidden, because the gap diagnosis is later tested on it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dr_bench.domain.parameters import DomainParameters, resolve_domain
from dr_bench.envs.hopper import HopperEnv

#: The engines compared: label -> (backend name, backend options). The first is the reference.
ENGINES: dict[str, tuple[str, dict[str, Any]]] = {
    "mujoco": ("mujoco", {}),
    "pybullet": ("pybullet", {"emulate_armature": True}),
    "pybullet_no_armature": ("pybullet", {"emulate_armature": False}),
}


def action_sequences(steps: int = 100, seed: int = 0) -> dict[str, np.ndarray]:
    """Named action sequences, each [steps, 3]: constant, random (uniform, seeded) and zero."""
    rng = np.random.default_rng(seed)
    return {
        "constant_half": np.tile([0.5, 0.5, 0.5], (steps, 1)),
        "constant_mixed": np.tile([-1.0, 1.0, -1.0], (steps, 1)),
        "random_0": rng.uniform(-1.0, 1.0, (steps, 3)),
        "random_1": rng.uniform(-1.0, 1.0, (steps, 3)),
        "zero": np.zeros((steps, 3)),
    }


@dataclass
class Rollout:
    """One engine driven open-loop by one action sequence from the exact initial state."""

    qpos: np.ndarray  # [steps, 6], after each env step
    qvel: np.ndarray  # [steps, 6]
    first_unhealthy: int | None  # 1-based env step at which Hopper-v5's health rule first fails
    foot_contact: np.ndarray  # [steps] bool


def open_loop_rollout(env: HopperEnv, actions: np.ndarray) -> Rollout:
    """Drive ``env`` from its noise-free initial state with ``actions``, ignoring termination."""
    env.reset(seed=0)
    qpos, qvel, contact = [], [], []
    first_unhealthy = None
    for t, action in enumerate(actions, start=1):
        env.step(action)
        q, v = env.state()
        qpos.append(q)
        qvel.append(v)
        contact.append(env.foot_in_contact())
        if first_unhealthy is None and not env.is_healthy:
            first_unhealthy = t
    return Rollout(np.array(qpos), np.array(qvel), first_unhealthy, np.array(contact))


@dataclass
class ParityReport:
    steps: int
    domain: dict[str, float]
    engines: dict[str, dict[str, Any]]
    sequences: dict[str, dict[str, Any]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"steps": self.steps, "domain": self.domain, "engines": self.engines, "sequences": self.sequences}


def compare_engines(
    steps: int = 100,
    seed: int = 0,
    domain: str | Mapping[str, float] | DomainParameters = "target",
    engines: Mapping[str, tuple[str, dict[str, Any]]] = ENGINES,
    checkpoints: Sequence[int] = (1, 5, 10, 20, 50, 100),
) -> ParityReport:
    """Per-step state difference of every engine against the first one, for every action sequence.

    The difference at a step is the largest absolute difference over the six qpos entries (m or rad)
    and, separately, over the six qvel entries; ``first_unhealthy`` is per engine.
    """
    params = resolve_domain(domain)
    labels = list(engines)
    envs = {
        label: HopperEnv(backend=name, domain=params, backend_options=options, reset_noise_scale=0.0,
                         terminate_when_unhealthy=False)
        for label, (name, options) in engines.items()
    }
    report = ParityReport(
        steps=steps,
        domain=params.as_dict(),
        engines={label: {"backend": name, "options": options, "version": envs[label].sim.version()}
                 for label, (name, options) in engines.items()},
    )
    try:
        for seq_name, actions in action_sequences(steps, seed).items():
            rollouts = {label: open_loop_rollout(env, actions) for label, env in envs.items()}
            reference = rollouts[labels[0]]
            entry: dict[str, Any] = {
                "first_unhealthy": {label: r.first_unhealthy for label, r in rollouts.items()},
                "foot_contact_steps": {label: int(r.foot_contact.sum()) for label, r in rollouts.items()},
                "difference": {},
            }
            for label in labels[1:]:
                dq = np.abs(rollouts[label].qpos - reference.qpos).max(axis=1)
                dv = np.abs(rollouts[label].qvel - reference.qvel).max(axis=1)
                entry["difference"][label] = {
                    "qpos_max_per_step": dq.tolist(),
                    "qvel_max_per_step": dv.tolist(),
                    "qpos_at": {str(c): float(dq[c - 1]) for c in checkpoints if c <= steps},
                    "qvel_at": {str(c): float(dv[c - 1]) for c in checkpoints if c <= steps},
                    "qpos_max_first_10": float(dq[: min(10, steps)].max()),
                }
            report.sequences[seq_name] = entry
    finally:
        for env in envs.values():
            env.close()
    return report
