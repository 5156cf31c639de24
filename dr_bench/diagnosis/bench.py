"""The speed and memory benchmark, and the two real-world-shaped cases (seed-report gap, engine gap)."""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.domain.effects import EFFECTS
from dr_bench.rollout.transitions import Transitions


def collect_transitions(n: int, backend: str = "mujoco", domain: Any = "target", seed: int = 0,
                        backend_options: dict[str, Any] | None = None, policy: str = "smooth") -> Transitions:
    """About ``n`` transitions (whole episodes, at most ``n``) of the smooth random policy."""
    from dr_bench.rollout.collection import collect

    parts, total, k = [], 0, 0
    while total < n:
        batch = collect(backend, domain, policy, episodes=max(5, int((n - total) / 15) + 5), seed=seed + 10_000 * k,
                        backend_options=backend_options)
        parts.append(batch)
        total += len(batch)
        k += 1
    arrays = {key: np.concatenate([getattr(p, key) for p in parts]) for key in (
        "observations", "actions", "next_observations", "rewards", "terminals", "timeouts", "qpos", "qvel",
        "next_qpos", "next_qvel")}
    real = Transitions(**arrays, meta=dict(parts[0].meta))
    ends = [b for _, b in real.episode_bounds() if b <= n]
    return real.select(np.arange(ends[-1]))


def _physics_rate() -> float:
    """MuJoCo physics steps per second right now (one thread): a yardstick for the machine's load."""
    import mujoco

    from backends.base import HOPPER_ASSET

    model = mujoco.MjModel.from_xml_path(str(HOPPER_ASSET))
    data = mujoco.MjData(model)
    start = time.perf_counter()
    mujoco.mj_step(model, data, nstep=20_000)
    return 20_000 / (time.perf_counter() - start)


def run_bench(transitions: int = 10_000, backend: str = "mujoco", seed: int = 0) -> dict[str, Any]:
    """Diagnose ``transitions`` of target-domain data against the source domain, full library; then a
    harder case of the same size (actuator gain 0.75 withheld from the library, so that no single
    effect explains the gap and pairs are fitted)."""
    from dr_bench.diagnosis.core import diagnose

    load = os.getloadavg()
    rate_before = _physics_rate()
    runs = []
    for label, domain, effects, exclude in (
        ("seed gap (real = target, simulator = source), full library", "source", None, None),
        ("actuator gain 0.75 withheld (pairs fitted), library less actuator_gain", "target", ["actuator_gain=0.75"],
         ["actuator_gain"]),
    ):
        real = collect_transitions(transitions, backend, "target", seed) if effects is None else \
            _with_effects(transitions, backend, seed, effects)
        start = time.perf_counter()
        report = diagnose(real, backend, domain, exclude=exclude, seed=seed)
        wall = time.perf_counter() - start
        runs.append({"case": label, "transitions": len(real), "timing": {**report["timing"], "wall_s": wall},
                     "verdict": report["verdict"], "pairs_fitted": report["pairs_fitted"],
                     "peak_rss_mib_so_far": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    main = runs[0]
    return {
        "command": f"dr-bench diagnose-bench --transitions {transitions} --backend {backend} --seed {seed}",
        "what": main["case"],
        "transitions": main["transitions"],
        "library": list(EFFECTS),
        "timing": main["timing"],
        "verdict": main["verdict"],
        "peak_rss_mib": peak,
        "goals": {"total_s_max": 60, "peak_rss_mib_max": 2048},
        "met": {"time": all(r["timing"]["total_s"] <= 60 for r in runs), "memory": peak < 2048},
        "runs": runs,
        "load_average": list(load),
        "cpus": os.cpu_count(),
        "mujoco_physics_steps_per_s_single_thread": rate_before,
        "note": "the machine is shared: the load average at the start and MuJoCo's single-thread step rate "
                "measured just before say how loaded it was (about 58,000 steps/s when idle)",
    }


def _with_effects(n: int, backend: str, seed: int, effects: list[str]) -> Transitions:
    from dr_bench.domain.effects import apply_effects
    from dr_bench.domain.parameters import TARGET

    return collect_transitions(n, backend, apply_effects(TARGET, effects), seed)


def real_world_cases(out: Path, transitions: int, seed: int, run_diagnosis: Callable[..., dict[str, Any]]
                     ) -> list[tuple[str, dict[str, Any]]]:
    """(a) real = target, simulator = source; (b) the engine gap, both ways: real = MuJoCo (target),
    simulator = PyBullet without armature emulation; and real = PyBullet without armature emulation,
    simulator = MuJoCo."""
    out = Path(out)
    no_arm = {"emulate_armature": False}
    cases = [
        ("seed_gap", "real = MuJoCo target domain, simulator = MuJoCo source domain (torso 1 kg lighter)",
         dict(backend="mujoco", domain="target", options={}), dict(backend="mujoco", domain="source", options={})),
        ("engine_gap", "real = MuJoCo target domain, simulator = PyBullet target domain, armature emulation off",
         dict(backend="mujoco", domain="target", options={}), dict(backend="pybullet", domain="target", options=no_arm)),
        ("engine_gap_reverse", "real = PyBullet target domain with armature emulation off, simulator = MuJoCo target",
         dict(backend="pybullet", domain="target", options=no_arm), dict(backend="mujoco", domain="target", options={})),
    ]
    done = []
    for name, what, real_spec, sim_spec in cases:
        real = collect_transitions(transitions, real_spec["backend"], real_spec["domain"], seed,
                                   real_spec["options"])
        opts = " ".join(f"--backend-option {k}={str(v).lower()}" for k, v in sim_spec["options"].items())
        command = (f"dr-bench diagnose-cases --transitions {transitions} --seed {seed} --out {out}  "
                   f"(case {name}: real from {real_spec['backend']} {real_spec['domain']}"
                   f"{' ' + str(real_spec['options']) if real_spec['options'] else ''}; equivalent to "
                   f"dr-bench diagnose REAL.npz --backend {sim_spec['backend']} --domain {sim_spec['domain']} "
                   f"{opts} --out {out / (name + '.json')})")
        report = run_diagnosis(real, sim_spec["backend"], sim_spec["domain"], out / f"{name}.json",
                               backend_options=sim_spec["options"], seed=seed, command=command)
        report["case"] = what
        done.append((name, report))
    return done
