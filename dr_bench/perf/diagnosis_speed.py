"""The diagnosis' speed and memory (``dr-bench perf diagnosis``): two diagnoses of one data size.

The seed gap (real = target domain, simulator = source domain, the full library), then a harder case
of the same size (actuator gain 0.75 withheld from the library, so that no single effect explains the
gap and pairs are fitted). Each is one candidate of one round of
:func:`dr_bench.perf.timer.interleaved_rounds`; its rate is transitions diagnosed per second.
"""

from __future__ import annotations

import os
import resource
import time
from typing import Any

import mujoco

from backends.base import HOPPER_ASSET
from dr_bench.diagnosis.core import diagnose
from dr_bench.diagnosis.real_world_cases import collect_transitions
from dr_bench.domain.effects import EFFECTS, apply_effects
from dr_bench.domain.parameters import TARGET
from dr_bench.perf.timer import interleaved_rounds, machine
from dr_bench.transitions.npz import Transitions

#: the speed goal: 10,000 transitions with the full library and forward selection in at most 20 s on a 2-core host,
#: in less than 2 GiB
GOALS = {"total_s_max": 20, "peak_rss_mib_max": 2048}
#: label, the simulator's domain, effects added to the real (target) data, effects left out of the library
BENCH_CASES = (
    ("seed gap (real = target, simulator = source), full library", "source", None, None),
    ("actuator gain 0.75 withheld (pairs fitted), library less actuator_gain", "target", ["actuator_gain=0.75"],
     ["actuator_gain"]),
)


def _physics_rate() -> float:
    """MuJoCo physics steps per second right now (one thread): a yardstick for the machine's load."""
    model = mujoco.MjModel.from_xml_path(str(HOPPER_ASSET))
    data = mujoco.MjData(model)
    start = time.perf_counter()
    mujoco.mj_step(model, data, nstep=20_000)
    return 20_000 / (time.perf_counter() - start)


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _case_data(transitions: int, backend: str, seed: int, effects: list[str] | None) -> Transitions:
    domain = "target" if effects is None else apply_effects(TARGET, effects)
    return collect_transitions(transitions, backend, domain, seed)


def run_bench(transitions: int = 10_000, backend: str = "mujoco", seed: int = 0) -> dict[str, Any]:
    """Diagnose ``transitions`` of target-domain data in each case of :data:`BENCH_CASES`; the time,
    the verdict and the peak memory of each."""
    load = os.getloadavg()
    rate_before = _physics_rate()
    runs: list[dict[str, Any]] = []

    def measure(label: str, domain: str, effects: list[str] | None, exclude: list[str] | None) -> float:
        real = _case_data(transitions, backend, seed, effects)
        start = time.perf_counter()
        report = diagnose(real, backend, domain, exclude=exclude, seed=seed)
        wall = time.perf_counter() - start
        runs.append({"case": label, "transitions": len(real), "timing": {**report["timing"], "wall_s": wall},
                     "verdict": report["verdict"], "sets_fitted": report["sets_fitted"],
                     "peak_rss_mib_so_far": _peak_rss_mib()})
        return len(real) / wall

    rates = interleaved_rounds({case[0]: lambda case=case: measure(*case) for case in BENCH_CASES}, 1,
                               desc="perf diagnosis", progress=False)
    peak = _peak_rss_mib()
    main = runs[0]
    return {
        "what": main["case"],
        "transitions": main["transitions"],
        "library": list(EFFECTS),
        "timing": main["timing"],
        "verdict": main["verdict"],
        "peak_rss_mib": peak,
        "goals": dict(GOALS),
        "met": {"time": all(r["timing"]["total_s"] <= GOALS["total_s_max"] for r in runs),
                "memory": peak < GOALS["peak_rss_mib_max"]},
        "runs": runs,
        "load_average": list(load),
        "cpus": os.cpu_count(),
        "mujoco_physics_steps_per_s_single_thread": rate_before,
        "note": "the machine is shared: the load average at the start and MuJoCo's single-thread step rate "
                "measured just before say how loaded it was (about 58,000 steps/s when idle)",
        "transitions_per_s": {label: values[0] for label, values in rates.items()},
        "machine": machine(),
    }
