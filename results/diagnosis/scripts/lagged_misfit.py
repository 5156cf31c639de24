"""An experiment on a suite's case files: does a model's one-step residual carry structure that the states
and commands two steps earlier predict? Under the true model and white sensor noise, the residual of row t
(the noise of x_{t+1} and of x_t carried through the step) is independent of x_{t-2} and u_{t-2} (their noise
is another draw; a policy's command at t-2 saw only x_{t-2}), so those are instruments: they predict none of
it. A model missing an effect leaves a residual that depends on the state, which two steps earlier still
shows. The test: a ridge regression of the standardized residual on the instruments, fitted on the
diagnosis' fitting rows, and the paired drop in squared error it gives on the held-out rows, over its
episode- and block-clustered SE (z; one-sided). For each case: z under the truth and under the report's
named set (its best candidate where nothing is named).

    python results/diagnosis/scripts/lagged_misfit.py results/diagnosis/suite_dev_seed1 [--cases 0-40] [--squares]
"""

from __future__ import annotations

import argparse

import numpy as np
from case_files import case_data, diagnosed_cases, named_values, sized_case

from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.fit import with_values
from dr_bench.diagnosis.scoring import detection_se
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.replay import make_simulator

FIT_ROWS = 6000  # fitting rows the residual regression is fitted on (a seeded sample)


def instruments(ctx: Context, rows: np.ndarray, lag: int, squares: bool) -> np.ndarray:
    """[len(rows), k]: the observations (standardized, centred) and commands ``lag`` rows earlier, the
    observations' squares where ``squares``, and 1."""
    data = ctx.data
    earlier = rows - lag
    obs = data.observations[earlier] / data.scale
    obs = obs - obs.mean(axis=0)
    acts = data.actions[earlier]
    parts = [obs, acts, obs ** 2] if squares else [obs, acts]
    return np.hstack([*parts, np.ones((len(rows), 1))])


def lagged(ctx: Context, rows: np.ndarray, lag: int) -> np.ndarray:
    """The rows with ``lag`` earlier rows in their episode."""
    return rows[ctx.data.t[rows] >= lag]


def misfit_z(ctx: Context, domain, fit_rows: np.ndarray, held: np.ndarray, args: argparse.Namespace) -> float:
    data = ctx.data
    pred_fit, = ctx.replayer.predict_many([domain], fit_rows)
    pred_held, = ctx.replayer.predict_many([domain], held)
    r_fit = (data.target[fit_rows] - pred_fit) / data.scale
    r_held = (data.target[held] - pred_held) / data.scale
    phi_fit, phi_held = (instruments(ctx, rows, args.lag, args.squares) for rows in (fit_rows, held))
    gram = phi_fit.T @ phi_fit / len(fit_rows)
    weights = np.linalg.solve(gram + args.ridge * np.eye(len(gram)), phi_fit.T @ r_fit / len(fit_rows))
    drop = (r_held ** 2).sum(axis=1) - ((r_held - phi_held @ weights) ** 2).sum(axis=1)
    se = detection_se(drop[:, None], data.unit[held], data.block[held])
    return float(drop.mean() / se) if se > 0 else 0.0


def _domain(values: dict) -> object:
    return with_values(TARGET, {n: float(v) for n, v in values.items() if n != "observation_noise"})


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folder")
    parser.add_argument("--cases", default="", help="FIRST-LAST (default: every case file)")
    parser.add_argument("--lag", type=int, default=2, help="how many rows earlier the instruments are")
    parser.add_argument("--ridge", type=float, default=1e-2, help="ridge penalty of the residual regression")
    parser.add_argument("--squares", action="store_true", help="the observations' squares as instruments too")
    args = parser.parse_args()
    print("case,kind,backend,noise,obs_only,status,correct,weakest_lambda,z_truth,z_named,named")
    for case in diagnosed_cases(args.folder, args.cases):
        spec, sized = case["spec"], sized_case(case)
        real = case_data(sized)
        sim = make_simulator(sized.backend, sized.backend_options)
        try:
            ctx = Context.build(real, sim, TARGET, list(EFFECTS), DiagnosisConfig(), sized.seed)
            rng = np.random.default_rng(0)
            fit_rows = lagged(ctx, ctx.fit_rows, args.lag)
            fit_rows = np.sort(rng.choice(fit_rows, min(FIT_ROWS, len(fit_rows)), replace=False))
            held = lagged(ctx, ctx.held, args.lag)
            verdict, named = case["report"]["verdict"], named_values(case)
            z_truth = misfit_z(ctx, _domain(sized.effects), fit_rows, held, args)
            z_named = misfit_z(ctx, _domain(named), fit_rows, held, args)
        finally:
            sim.close()
        lam = (case.get("strength") or {}).get("weakest_lambda")
        print(f"{spec['index']},{spec['kind']},{spec['backend']},{spec['noise']},{spec['obs_only']},{verdict['status']},"
              f"{case['score']['correct']},{'' if lam is None else round(lam, 1)},{z_truth:.2f},{z_named:.2f},"
              f"{'+'.join(named)}", flush=True)


if __name__ == "__main__":
    main()
