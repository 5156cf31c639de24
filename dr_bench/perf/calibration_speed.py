"""Replay mode's speed (``dr-bench calibrate --bench``): batched replay against the seam's plain loop.

Each round evaluates ``candidates`` parameter sets (one DROID iteration with central differences on
four parameters has 9) on every real transition, batched and looped, in interleaved rounds
(:func:`dr_bench.perf.timer.interleaved_rounds`); the figures are medians.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from dr_bench.calibration import CalibrationSettings, ReplayObjective
from dr_bench.domain.parameters import SOURCE
from dr_bench.envs.hopper import FRAME_SKIP
from dr_bench.perf.timer import interleaved_rounds, machine, medians
from dr_bench.rollout.collection import collect
from dr_bench.transitions.npz import Transitions

RATIO_TARGET = 1.5  # batched replay should beat the plain loop by this much


def bench_transitions(n: int) -> Transitions:
    """The first ``n`` transitions of the smooth random policy in MuJoCo's target domain (seed 0);
    the cut ends an episode at the last row."""
    data = collect("mujoco", "target", "smooth", episodes=max(1, n // 15), seed=0)
    while len(data) < n:
        data = collect("mujoco", "target", "smooth", episodes=2 * len(data.episode_bounds()), seed=0)
    picked = data.select(np.arange(n))
    picked.timeouts = picked.timeouts.copy()
    picked.timeouts[-1] = True
    return picked


def replay_speed(real: Transitions, backend: str = "mujoco", candidates: int = 9, repeats: int = 3,
                 threads: int | None = None, progress: bool = False) -> dict[str, Any]:
    """Replay mode's physics steps per second, batched against a plain Python loop over the engine
    (per wall second and per CPU second of this process), and the largest difference of their predictions."""
    probes = [SOURCE.replace(torso_mass=SOURCE.torso_mass + 0.01 * i) for i in range(candidates)]
    cpu_rates: dict[str, list[float]] = {"batched": [], "loop": []}  # per CPU-second of this process
    predictions: dict[str, list[np.ndarray]] = {}
    load_before = os.getloadavg()
    objectives = {
        label: ReplayObjective(real, backend, CalibrationSettings(batched=(label == "batched"), threads=threads))
        for label in cpu_rates
    }

    def measure(label: str) -> float:
        objective = objectives[label]
        before = objective.sim_steps
        t0, c0 = time.perf_counter(), time.process_time()
        predictions[label] = objective.predict(probes)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        steps = objective.sim_steps - before
        cpu_rates[label].append(steps / max(cpu, 1e-9))
        return steps / wall

    try:
        objectives["batched"].predict(probes[:1])  # build the models and the thread pool once
        rates = interleaved_rounds({label: lambda label=label: measure(label) for label in objectives}, repeats,
                                   desc="replay rounds", progress=progress)
        max_diff = max(float(np.max(np.abs(a - b))) for a, b in zip(predictions["batched"], predictions["loop"]))
    finally:
        for objective in objectives.values():
            objective.close()
    median = medians(rates)
    return {
        "backend": backend, "transitions": len(real), "candidates": candidates, "repeats": repeats,
        "physics_steps_per_round": candidates * len(real) * FRAME_SKIP,
        "threads": threads or min(os.cpu_count() or 1, 8), "cpu_count": os.cpu_count(),
        "steps_per_s": {"batched": median["batched"], "loop": median["loop"]},
        "rounds": rates, "ratio": median["batched"] / median["loop"], "target": RATIO_TARGET,
        "steps_per_cpu_s": medians(cpu_rates),
        "load_average_1min": {"before": load_before[0], "after": os.getloadavg()[0]},
        "max_abs_difference": max_diff,
        "machine": machine(),
    }
