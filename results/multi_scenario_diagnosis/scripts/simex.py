"""An experiment on the multi scenario's noisy data: does simulation-extrapolation (SIMEX; Cook & Stefanski
1994, "Simulation-extrapolation estimation in parametric measurement error models", JASA 89:1314) remove
the bias that sensor noise on the start states gives the one-step fits of the named effects?

For each noisy case of ``run.sh`` (its data made again, seeded as ``run.sh`` makes them) the named set of the
committed report is fitted again on every usable row (not the diagnosis' 500-row fitting sample), from the
report's values: that is the naive estimate. The same fit on the same episodes without their sensor noise
(``noise_free``) separates the noise's bias from the variance of short files. Then the data get extra sensor noise of ``zeta`` times the
noise's variance (``add_sensor_noise`` at level ``sqrt(zeta) x`` the case's level, the level known, not
estimated), ``REPLICATES`` draws per ``zeta``, each fitted again; a quadratic in ``zeta`` through the mean
fits, extrapolated to ``zeta = -1`` (no noise), is the SIMEX estimate. Prints one CSV row per case and
effect: truth, report, naive, SIMEX and each one's error in per cent.

Usage, from the repository root: python results/multi_scenario_diagnosis/scripts/simex.py [--engines E,...]
[--seeds 0,1,...] > results/multi_scenario_diagnosis/simex.csv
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
from dr_bench.diagnosis.fit import Fitter
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.scenarios import SCENARIOS
from dr_bench.rollout.collection import collect
from dr_bench.rollout.replay import Replayer, make_simulator
from dr_bench.rollout.sensor_noise import add_sensor_noise
from dr_bench.transitions.npz import Transitions

HERE = Path(__file__).resolve().parents[1]
NOISE = 0.02
ZETAS = (0.5, 1.0, 1.5, 2.0)
REPLICATES = 3


def case_data(engine: str, seed: int, level: float) -> tuple[Transitions, Transitions]:
    """The case's transitions as run.sh makes them: collect, then sensor noise drawn from seed + 1."""
    clean = collect(backend=engine, domain=dict(SCENARIOS["multi"].target), policy="smooth", episodes=100,
                    seed=seed)
    return clean, add_sensor_noise(clean, level, np.random.default_rng(seed + 1))


def refit(engine: str, real: Transitions, names: tuple[str, ...], start: dict[str, float]) -> dict[str, float]:
    data = prepare(real)
    sim = make_simulator(engine)
    replayer = Replayer(sim, data.qpos, data.qvel, data.actions, data.t)
    fitter = Fitter(replayer, data, resolve_domain("source"), np.flatnonzero(data.valid), FitSettings())
    return dict(fitter.refit(names, start).values)


def with_more_noise(clean: Transitions, noisy: Transitions, level: float, rng: np.random.Generator) -> Transitions:
    """``noisy`` with more sensor noise of ``level``, drawn as the original was (one draw per recorded state,
    shared by a row's next state and the next row's start; the spreads of the clean data)."""
    more = add_sensor_noise(clean, level, rng)

    def plus(key: str) -> np.ndarray:
        return getattr(noisy, key) + getattr(more, key) - getattr(clean, key)

    return Transitions(plus("observations"), noisy.actions, plus("next_observations"), noisy.rewards,
                       noisy.terminals, noisy.timeouts, plus("qpos"), plus("qvel"), plus("next_qpos"),
                       plus("next_qvel"), dict(noisy.meta))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--engines", default="mujoco,pybullet")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    args = parser.parse_args()
    truth = resolve_domain(SCENARIOS["multi"].target).as_dict()
    writer = csv.writer(sys.stdout)
    writer.writerow(["engine", "seed", "effect", "truth", "report", "noise_free", "naive", "simex",
                     "report_err_pct", "noise_free_err_pct", "naive_err_pct", "simex_err_pct"])
    for engine in args.engines.split(","):
        for seed in map(int, args.seeds.split(",")):
            report = json.loads((HERE / f"{engine}_noise{NOISE}_seed{seed}_report.json").read_text())
            params = report["verdict"]["params"]
            names = tuple(report["verdict"]["effects"])
            clean, noisy = case_data(engine, seed, NOISE)
            naive = refit(engine, noisy, names, params)
            noise_free = refit(engine, clean, names, params)
            rng = np.random.default_rng(1000 + seed)
            means = []
            for zeta in ZETAS:
                fits = [refit(engine, with_more_noise(clean, noisy, np.sqrt(zeta) * NOISE, rng), names, naive)
                        for _ in range(REPLICATES)]
                means.append({n: float(np.mean([f[n] for f in fits])) for n in naive})
            for name in names:
                if name == "action_delay":
                    continue
                z = np.array((0.0, *ZETAS))
                y = np.array([naive[name], *[m[name] for m in means]])
                simex = float(np.polyval(np.polyfit(z, y, 2), -1.0))
                true = float(truth[name])
                row = [params[name], noise_free[name], naive[name], simex]
                writer.writerow([engine, seed, name, true, *(f"{v:.4f}" for v in row),
                                 *(f"{100 * (v - true) / true:+.1f}" for v in row)])
                sys.stdout.flush()


if __name__ == "__main__":
    main()
