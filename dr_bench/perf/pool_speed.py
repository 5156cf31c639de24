"""The local pool's speed-up (``dr-bench benchmark --bench-pool``): equal short runs on the pool against
the same runs one after another.

Both sides use the same executor (a fresh process per run), so the ratio measures the parallelism and
nothing else; the runs are identical (same seed) so every run does the same work. The two sides are
the candidates of :func:`dr_bench.perf.timer.interleaved_rounds` and the median of the per-round
ratios is reported: this machine's neighbours change its speed by tens of percent from minute to
minute, and a ratio taken from two phases minutes apart measures that as much as the pool.
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from dr_bench.experiments.executors import LocalExecutor
from dr_bench.experiments.grid import algorithms, check_names, check_positive_int
from dr_bench.experiments.tasks import execute_run
from dr_bench.io import atomic_write_json
from dr_bench.perf.timer import interleaved_rounds, machine
from dr_bench.training import RunSpec

POOL_TASK = "dr_bench.perf.pool_speed:timed_execute_run"
GOAL = 0.6  # pool wall / sequential wall on two cores


def timed_execute_run(payload: Mapping[str, Any]) -> dict[str, float]:
    """:func:`dr_bench.experiments.tasks.execute_run` with its process's wall and CPU seconds."""
    started = time.perf_counter()
    execute_run(payload)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return {"wall": time.perf_counter() - started, "cpu": usage.ru_utime + usage.ru_stime}


def _side(workers: int, runs: int, spec: RunSpec, scratch: Path, name: str,
          measured: list[dict[str, Any]]) -> Callable[[], float]:
    """A candidate: ``runs`` runs on a pool of ``workers``; appends its figures to ``measured``, returns runs/s."""

    def measure() -> float:
        load = [round(x, 2) for x in os.getloadavg()]
        started = time.perf_counter()
        with LocalExecutor(workers) as ex:
            for i in range(runs):
                ex.submit(i, POOL_TASK, {"spec": spec.as_dict(), "folder": str(scratch / f"{len(measured)}_{name}_{i}"),
                                         "cross_backends": [], "cross_episodes": 1})
            outcomes = [o for _, o in ex.results()]
        elapsed = time.perf_counter() - started
        errors = [o.error for o in outcomes if not o.ok]
        if errors:
            raise RuntimeError(f"a pool-speed run failed: {errors[0]}")
        measured.append({"seconds": round(elapsed, 2), "load_average_before": load,
                         "wall_per_run": [round(o.value["wall"], 2) for o in outcomes],
                         "cpu_per_run": [round(o.value["cpu"], 2) for o in outcomes]})
        return runs / elapsed

    return measure


def bench_pool(runs: int = 4, timesteps: int = 4000, algo: str = "ppo", workers: int = 2, rounds: int = 3,
               out: str | Path | None = "results/pool_speed.json", echo: Callable[[str], None] = print,
               progress: bool = True) -> dict[str, Any]:
    """Wall time of ``runs`` equal short runs on the local pool against the same runs one after another.

    ``cpu_inflation`` (a run's CPU seconds in the pool over those alone) says how much slower each core
    got while both were busy; ``inflation / workers`` is the best ratio the pool could reach.
    """
    check_positive_int("runs", runs)
    check_positive_int("timesteps", timesteps)
    check_positive_int("workers", workers)
    check_positive_int("rounds", rounds)
    check_names("algorithm", [algo], algorithms())
    spec = RunSpec(algo=algo, backend="mujoco", train_domain="source", eval_domain="target", timesteps=timesteps,
                   eval_every=10**9, eval_episodes=5, seed=0)
    sides: dict[str, list[dict[str, Any]]] = {"pool": [], "sequential": []}
    scratch = Path(tempfile.mkdtemp(prefix="dr-bench-pool-"))
    try:
        with LocalExecutor(1) as ex:  # start the fork server (it imports the kit once) outside the timings
            ex.submit("warm-up", "os:getpid")
            list(ex.results())
        rates = interleaved_rounds({"pool": _side(workers, runs, spec, scratch, "pool", sides["pool"]),
                                    "sequential": _side(1, runs, spec, scratch, "sequential", sides["sequential"])},
                                   rounds, desc="pool rounds", progress=progress)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    measured = []
    for index, (pool, sequential) in enumerate(zip(sides["pool"], sides["sequential"])):
        row = {"pool": pool, "sequential": sequential, "ratio": round(pool["seconds"] / sequential["seconds"], 3),
               "cpu_inflation": round(sum(pool["cpu_per_run"]) / sum(sequential["cpu_per_run"]), 3)}
        measured.append(row)
        echo(f"round {index + 1}/{rounds}: {runs} runs of {algo} ({timesteps:,} timesteps each): "
             f"pool ({workers} at a time) {pool['seconds']:.1f} s, sequential {sequential['seconds']:.1f} s, "
             f"ratio {row['ratio']:.2f}; CPU per run {row['cpu_inflation']:.2f}x in the pool")
    result = _result(measured, runs, algo, timesteps, workers, rounds)
    result["runs_per_s_rounds"], result["machine"] = rates, machine()
    echo(f"pool / sequential wall time = {result['ratio']:.2f} (median of {rounds} rounds: "
         f"{', '.join(f'{r:.2f}' for r in result['ratios'])}; goal <= {GOAL}); CPU per run "
         f"{result['cpu_inflation']:.2f}x in the pool, so {result['cpu_inflation'] / workers:.2f} is the best a pool "
         "could reach")
    if out is not None:
        atomic_write_json(out, result)
    return result


def _result(measured: list[dict[str, Any]], runs: int, algo: str, timesteps: int, workers: int,
            rounds: int) -> dict[str, Any]:
    """results/pool_speed.json's figures: the medians over rounds and every round's."""
    ratio = round(statistics.median(r["ratio"] for r in measured), 3)
    inflation = round(statistics.median(r["cpu_inflation"] for r in measured), 3)
    return {"runs": runs, "algo": algo, "timesteps_per_run": timesteps, "workers": workers, "rounds": rounds,
            "cpu_count": os.cpu_count(), "ratio": ratio, "ratios": [r["ratio"] for r in measured],
            "goal": GOAL, "cpu_inflation": inflation, "best_possible_ratio": round(inflation / workers, 3),
            "per_round": measured, "date": time.strftime("%Y-%m-%d"),
            "note": "ratio: median over rounds of pool wall / sequential wall. cpu_inflation: a run's CPU seconds "
                    "in the pool over alone (cores slowed by sharing); best_possible_ratio = inflation / workers"}


__all__ = ["bench_pool", "timed_execute_run"]
