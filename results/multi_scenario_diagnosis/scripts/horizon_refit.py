"""An experiment on the multi scenario's noisy data: is the damping that the diagnosis reports on PyBullet at 2 %
sensor noise off by 15-19 % because its fit sees too few rows, and would a refit on the multi-step error over
every usable start bring each value within 5 %?

The diagnosis fits on a subsample (``fit_rows_unbatched``: 500 rows on PyBullet, ``fit_rows``: 1200 on MuJoCo)
and polishes a candidate on the error after 2 to ``multistep_fit_steps`` steps from at most ``multistep_starts``
starts. Here the committed report's named set is refitted, from the report's values, on the K-step error
(:class:`HorizonFitter`, K in ``--steps``) from every row of the case whose episode lasts K more rows. The case's
data are made again as ``run.sh`` makes them (``simex.py``'s ``case_data``). Prints one CSV row per case, K and
effect: truth, the report's value, the refit, and each one's error in per cent.

Usage, from the repository root: python results/multi_scenario_diagnosis/scripts/horizon_refit.py [--engines
E,...] [--seeds 0,1,...] [--steps 4,8,12] > results/multi_scenario_diagnosis/horizon_refit.csv
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from dr_bench.diagnosis.config import FitSettings
from dr_bench.diagnosis.data import prepare
from dr_bench.diagnosis.fit import Fit
from dr_bench.diagnosis.multistep_fit import HorizonFitter
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.scenarios import SCENARIOS
from dr_bench.rollout.replay import Replayer, make_simulator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from simex import HERE, NOISE, case_data  # noqa: E402 - the sibling script's data, made the same way


def horizon_refit(engine: str, real, names: tuple[str, ...], start: dict[str, float], steps: int
                  ) -> tuple[dict[str, float], int]:
    """``names`` refitted from ``start`` on the ``steps``-step error from every usable start; the values and
    the number of starts."""
    data = prepare(real)
    replayer = Replayer(make_simulator(engine), data.qpos, data.qvel, data.actions, data.t)
    rows = np.flatnonzero(data.valid)
    stops = np.array([data.bounds[e][1] for e in data.episode[rows]], dtype=int).reshape(-1)
    rows = rows[stops - rows >= steps]
    fitter = HorizonFitter(replayer, data, resolve_domain("source"), rows, steps, FitSettings())
    fit = fitter.polish(Fit(names, {n: start[n] for n in names}, float("nan")))
    return dict(fit.values), len(rows)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--engines", default="mujoco,pybullet")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--steps", default="4,8,12")
    args = parser.parse_args()
    truth = resolve_domain(SCENARIOS["multi"].target).as_dict()
    writer = csv.writer(sys.stdout)
    writer.writerow(["engine", "seed", "steps", "starts", "effect", "truth", "report", "refit", "report_err_pct",
                     "refit_err_pct"])
    for engine in args.engines.split(","):
        for seed in map(int, args.seeds.split(",")):
            report = json.loads((HERE / f"{engine}_noise{NOISE}_seed{seed}_report.json").read_text())
            params, names = report["verdict"]["params"], tuple(report["verdict"]["effects"])
            _, noisy = case_data(engine, seed, NOISE)
            for steps in map(int, args.steps.split(",")):
                values, starts = horizon_refit(engine, noisy, names, params, steps)
                for name in names:
                    if name in ("action_delay", "observation_noise"):
                        continue
                    true = float(truth[name])
                    writer.writerow([engine, seed, steps, starts, name, true, f"{params[name]:.4f}",
                                     f"{values[name]:.4f}", f"{100 * (params[name] - true) / true:+.1f}",
                                     f"{100 * (values[name] - true) / true:+.1f}"])
                    sys.stdout.flush()


if __name__ == "__main__":
    main()
