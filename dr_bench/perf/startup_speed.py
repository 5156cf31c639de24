"""How fast the command line answers: the CPU seconds of ``dr-bench --help``, ``--version`` and every
``dr-bench CMD --help``, each in a fresh process, against the goals (at most 1 s of CPU for a help, 0.5 s for
the version). CPU, not wall: on a busy machine the wall time says more about the neighbours than about the
kit. Beside each figure, the heavy packages the process imported (none, when the parsers load nothing heavy).
"""

from __future__ import annotations

import resource
import subprocess
import sys
import time
from collections.abc import Sequence
from typing import Any

from dr_bench.perf.timer import interleaved_rounds, machine, medians, split_rates

GOALS = {"help_cpu_s_max": 1.0, "version_cpu_s_max": 0.5}
#: packages whose import alone costs a large share of a second; a help that loads one is doing needless work
HEAVY = ("torch", "scipy", "rerun", "pandas", "stable_baselines3", "mujoco", "pybullet", "matplotlib", "cma",
         "statsmodels", "minari")


def _command(argv: Sequence[str], importtime: bool = False) -> list[str]:
    return [sys.executable, *(["-X", "importtime"] if importtime else []), "-m", "dr_bench", *argv]


def child_seconds(argv: Sequence[str]) -> dict[str, float]:
    """CPU (user + system) and wall seconds of one ``python -m dr_bench ARGV`` from start to exit."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = subprocess.run(_command(argv), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if result.returncode != 0:
        raise RuntimeError(f"dr-bench {' '.join(argv)} failed ({result.returncode}): {result.stderr.strip()[-300:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"cpu": cpu, "wall": wall}


def heavy_imports(argv: Sequence[str]) -> list[str]:
    """The :data:`HEAVY` packages that ``python -m dr_bench ARGV`` imports (read from ``-X importtime``)."""
    result = subprocess.run(_command(argv, importtime=True), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    names = {line.rpartition("|")[2].strip().split(".")[0] for line in result.stderr.splitlines()
             if line.startswith("import time:")}
    return sorted(names & set(HEAVY))


def run_cli_benchmark(commands: Sequence[Sequence[str]], repeats: int = 3, progress: bool = True) -> dict[str, Any]:
    """``--help``, ``--version`` and ``CMD --help`` for each command path in ``commands`` (``("perf", "engines")``,
    ...): median CPU and wall seconds over ``repeats`` interleaved rounds, and whether each meets its goal."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    cases = {"--help": ["--help"], "--version": ["--version"]}
    cases |= {" ".join(path) + " --help": [*path, "--help"] for path in commands}
    rounds = interleaved_rounds({label: (lambda a=argv: child_seconds(a)) for label, argv in cases.items()}, repeats,
                                desc="cli rounds", progress=progress)
    cpu, wall = medians(split_rates(rounds, "cpu")), medians(split_rates(rounds, "wall"))
    goal = {label: GOALS["version_cpu_s_max"] if label == "--version" else GOALS["help_cpu_s_max"] for label in cases}
    heavy = {label: heavy_imports(argv) for label, argv in cases.items()}
    return {
        "method": (f"each case a fresh `python -m dr_bench ARGV` (this interpreter), {repeats} interleaved rounds; CPU: the "
                   "child's user + system seconds (getrusage of the children), medians; heavy imports: one more run "
                   "under -X importtime"),
        "machine": machine(),
        "goals": GOALS,
        "cpu_seconds": cpu,
        "wall_seconds": wall,
        "cpu_seconds_rounds": split_rates(rounds, "cpu"),
        "heavy_imports": heavy,
        "met": {label: cpu[label] <= goal[label] for label in cases},
        "all_met": all(cpu[label] <= goal[label] for label in cases),
        "slowest": max(cpu, key=cpu.__getitem__),
    }


__all__ = ["GOALS", "HEAVY", "child_seconds", "heavy_imports", "run_cli_benchmark"]
