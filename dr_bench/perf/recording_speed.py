"""Overhead of recording an evaluation: ``dr-bench perf recording`` (``results/recording.json``).

The same evaluation of a saved model, with and without ``--rerun``, in interleaved rounds
(:func:`dr_bench.perf.timer.interleaved_rounds`); the figures that count are ratios of medians.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.extras import has_extra, needs_extra
from dr_bench.names import EVAL_EPISODES
from dr_bench.perf.timer import interleaved_rounds, machine
from dr_bench.rollout.model_evaluation import evaluate_model

#: candidate name -> whether it records
CANDIDATES = {"without_rerun": False, "with_rerun": True}


@dataclass
class _EvaluationTimer:
    """Times whole evaluations (env creation, model loading, the episodes; with ``record`` also the
    buffering and the writing and closing of the ``.rrd``), keeping wall and process CPU seconds."""

    model: str | Path
    backend: str
    domain: Any
    episodes: int
    seed: int
    work: Path
    wall: dict[bool, list[float]] = field(default_factory=lambda: {False: [], True: []})
    cpu: dict[bool, list[float]] = field(default_factory=lambda: {False: [], True: []})
    sizes: list[int] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)

    def measure(self, record: bool) -> float:
        """One evaluation; returns its env steps per wall second."""
        target = self.work / f"bench_{len(self.wall[record])}.rrd"
        t0, c0 = time.perf_counter(), time.process_time()
        result = evaluate_model(self.model, self.backend, self.domain, self.episodes, self.seed,
                                rerun=target if record else None)
        wall = time.perf_counter() - t0
        self.wall[record].append(wall)
        self.cpu[record].append(time.process_time() - c0)
        steps = int(round(result["length_mean"] * result["episodes"]))
        if record:
            self.sizes.append(target.stat().st_size)
            self.steps.append(steps)
            target.unlink()
        return steps / wall


def _rerun_import_seconds() -> float:
    """Seconds a fresh interpreter takes to import rerun (this one has it already: the recorder
    imports it when it is itself imported), i.e. what recording adds to a command's start."""
    code = "import time; t = time.perf_counter(); import rerun; print(time.perf_counter() - t)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(done.stdout.strip().splitlines()[-1])


def benchmark_overhead(model: str | Path, backend: str = "mujoco", domain: Any = "target", episodes: int = EVAL_EPISODES,
                       repeats: int = 5, seed: int = 0, workdir: str | Path | None = None,
                       progress: bool = False) -> dict[str, Any]:
    """Time ``evaluate_model`` with and without a recording, ``repeats`` interleaved rounds of both.

    Both include env creation, model loading and the evaluation; the recorded one also buffers every
    step and writes and closes the ``.rrd``. One recorded evaluation runs first, untimed (caches).
    Wall-clock and process CPU time (all threads, so Rerun's writer threads count) are both
    measured: on a shared machine the CPU ratio is the steadier one. Returns medians, ratios and the
    recording's size."""
    if not has_extra("rerun"):
        raise ValueError(needs_extra("timing a Rerun recording", "rerun"))
    import_seconds = _rerun_import_seconds()
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="dr-bench-bench-"))
    timer = _EvaluationTimer(model, backend, domain, episodes, seed, work)
    evaluate_model(model, backend, domain, episodes, seed, rerun=work / "warmup.rrd")  # imports, caches
    rates = interleaved_rounds({name: (lambda record=record: timer.measure(record))
                                for name, record in CANDIDATES.items()}, repeats, desc="perf recording rounds",
                               progress=progress)
    return {"model": str(model), "backend": backend, "episodes": episodes, "repeats": repeats,
            **_figures(timer, episodes, import_seconds), "rerun_sdk": metadata.version("rerun-sdk"),
            "steps_per_wall_second": {name: float(np.median(r)) for name, r in rates.items()},
            "method": (f"{repeats} interleaved rounds of one evaluation without and one with --rerun "
                       f"({episodes} episodes each, after one untimed recorded evaluation); medians"),
            "machine": machine()}


def _figures(timer: _EvaluationTimer, episodes: int, import_seconds: float) -> dict[str, Any]:
    wall, cpu = timer.wall, timer.cpu
    med = {k: float(np.median(v)) for k, v in (("wall_off", wall[False]), ("wall_on", wall[True]),
                                               ("cpu_off", cpu[False]), ("cpu_on", cpu[True]))}
    size, total_steps = float(np.median(timer.sizes)), int(np.median(timer.steps))
    return {
        "steps_per_evaluation": total_steps, "mean_episode_length": total_steps / episodes,
        "seconds_without_rerun": med["wall_off"], "seconds_with_rerun": med["wall_on"],
        "ratio": med["wall_on"] / med["wall_off"],
        "cpu_seconds_without_rerun": med["cpu_off"], "cpu_seconds_with_rerun": med["cpu_on"],
        "cpu_ratio": med["cpu_on"] / med["cpu_off"],
        "overhead_cpu_seconds": med["cpu_on"] - med["cpu_off"],
        "all_seconds_without": wall[False], "all_seconds_with": wall[True],
        "all_cpu_seconds_without": cpu[False], "all_cpu_seconds_with": cpu[True],
        "rerun_import_seconds": import_seconds,
        "recording_bytes": int(size), "bytes_per_1000_steps": size / max(total_steps, 1) * 1000.0,
    }


__all__ = ["benchmark_overhead"]
