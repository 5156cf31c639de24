"""What a worker runs: one training run of a grid, one DROID calibration of an engine, or one gap diagnosis
of an engine (the simulator fix the ``diagnosed`` configurations train on).

Each task takes one picklable payload and is named for the executors by its target string
(:data:`RUN_TASK`, :data:`CALIBRATION_TASK`, :data:`DIAGNOSIS_TASK`; see :mod:`dr_bench.experiments.executors`).
A calibration and a diagnosis collect the same data budget (:class:`dr_bench.experiments.grid.DroidSetup`) in
the payload's ``target`` domain and start from its ``start`` (the simulator); payloads without them are the
seed report's (target, source).
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dr_bench.calibration import calibrate
from dr_bench.diagnosis import diagnose
from dr_bench.diagnosis.fix import simulator_fix
from dr_bench.io import atomic_write_json
from dr_bench.provenance import PROVENANCE_KEY, provenance
from dr_bench.rollout.collection import collect
from dr_bench.rollout.model_evaluation import evaluate_model
from dr_bench.training import EVAL_SEED_OFFSET, RunSpec, train
from dr_bench.transitions.npz import write_transitions

RUN_TASK = "dr_bench.experiments.tasks:execute_run"
CALIBRATION_TASK = "dr_bench.experiments.tasks:execute_calibration"
DIAGNOSIS_TASK = "dr_bench.experiments.tasks:execute_diagnosis"
#: what a run sends back besides its metrics (for a cluster whose nodes share no disk with the driver)
SMALL_FILES = ("spec.json", "curve.csv", "metrics.json", "cross.json")
RUN_RECORDING = "eval.rrd"
CROSS_KEYS = ("return_mean", "return_std", "return_min", "return_max", "length_mean", "episodes")


def execute_run(payload: Mapping[str, Any]) -> dict[str, Any]:
    """One run: train (or resume, or skip if complete), then evaluate on the other engines' target domain."""
    spec = RunSpec(**payload["spec"])
    folder = Path(payload["folder"])
    # rerun: each run records its final evaluation episodes beside its model (one recording per run).
    metrics = train(spec, folder, progress=False, rerun=folder / RUN_RECORDING if payload.get("rerun") else None,
                    threads=payload.get("threads"))
    cross_path = folder / "cross.json"
    if cross_path.is_file():
        cross = json.loads(cross_path.read_text())
    else:
        cross = {}
        for other in payload["cross_backends"]:
            result = evaluate_model(folder / "model.zip", other, payload.get("cross_domain", "target"),
                                    int(payload["cross_episodes"]), EVAL_SEED_OFFSET + spec.seed)
            cross[other] = {k: result[k] for k in CROSS_KEYS}
        atomic_write_json(cross_path, cross)
    files = {name: (folder / name).read_text() for name in SMALL_FILES if (folder / name).is_file()}
    return {"metrics": metrics, "cross": cross, "files": files}


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def _target_data(payload: Mapping[str, Any], path: Path) -> Any:
    """The target-domain data a calibration or diagnosis learns from (collected once, kept beside its result)."""
    backend, c = payload["backend"], payload["calibration"]
    real = collect(backend, payload.get("target", "target"), policy=c["policy"], episodes=int(c["episodes"]),
                   seed=int(c["seed"]))
    write_transitions(path, real)
    return real


def execute_calibration(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Collect "real" data in the target domain of one engine, calibrate the masses, write the cache file."""
    backend, path = payload["backend"], Path(payload["path"])
    c = payload["calibration"]
    started = time.perf_counter()
    real = _target_data(payload, path.with_name(f"{backend}_real.npz"))
    settings = {"threads": 1, **c["settings"]}  # one thread per worker, as the training runs
    result = calibrate(real, backend=backend, method=c["method"], mode=c["mode"], settings=settings,
                       seed=int(c["seed"]), start=payload.get("start", "source"))
    record = {"backend": backend, "source": "calibrate", "calibration": dict(c), "domain": result.domain(),
              "result": _jsonable(result.as_dict()), "wall_seconds": time.perf_counter() - started,
              PROVENANCE_KEY: provenance()}
    atomic_write_json(path, record)
    return record


def execute_diagnosis(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Collect "real" data in the target domain of one engine, diagnose it against the simulator (the whole
    effect library), and write the report and the simulator fix (the fix file last: it is the cache)."""
    backend, path = payload["backend"], Path(payload["path"])
    started = time.perf_counter()
    real = _target_data(payload, path.with_name(f"{backend}_real.npz"))
    report = diagnose(real, backend, payload.get("start", "source"), seed=int(payload["calibration"]["seed"]))
    atomic_write_json(path.with_name(f"{backend}_report.json"), report)
    fix = {**simulator_fix(report), "wall_seconds": time.perf_counter() - started}
    atomic_write_json(path, {**fix, PROVENANCE_KEY: provenance()})
    return fix


__all__ = ["CALIBRATION_TASK", "DIAGNOSIS_TASK", "RUN_TASK", "execute_calibration", "execute_diagnosis", "execute_run"]
