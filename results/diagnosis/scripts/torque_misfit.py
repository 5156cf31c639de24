"""An experiment on a suite's case files: a misfit test against an unmodelled generalized torque. Most effects a
Hopper's model can miss act on the hinges as a torque (a weaker motor: in proportion to the command; damping: to
the joint velocity; armature: to the joint acceleration; joint friction: to the velocity's sign). Such a torque
moves the next state through the simulator's response to the motor commands, B_t = d x_{t+1} / d u_t (3
columns, by finite differences), so the test models a cause's standardized one-step residual as

    r_t ~ B_t W phi_{t-2}

with phi the joint velocities, their change over one step and the commands, two rows earlier (instruments that
white sensor noise leaves uncorrelated with the true model's residual), and 1: 3 x 10 coefficients W, fitted by
least squares on the diagnosis' fitting rows. Its statistic is the paired drop in held-out squared error over
its episode- and block-clustered SE (z, one-sided). For each case: z under the truth, the report's named set
(its best candidate where nothing is named) and the simulator as given.

    python results/diagnosis/scripts/torque_misfit.py results/diagnosis/suite_dev_seed1 [--cases 0-40]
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
from dr_bench.envs.hopper import state_to_observation
from dr_bench.rollout.replay import make_simulator

LAG = 3  # the instruments' rows: t-2, and t-3 for the change of the velocities
FIT_ROWS = 6000  # fitting rows the regression is fitted on (a seeded sample)
FD_STEP = 0.05  # the command step of B's finite differences
JOINT_VELOCITIES = slice(8, 11)  # vthigh, vleg, vfoot in the observation
RIDGE = 1e-2  # ridge penalty on the standardized design
CUT = 20.0  # rows whose response |B| exceeds this many times its median (contacts) are left out


def response(ctx: Context, domain, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(prediction [n, 11], B [n, 11, 3]): the next observation and its change per unit of each command."""
    rep = ctx.replayer
    rep.set_domain(domain)
    ctrl = rep.applied_actions(domain.action_delay)[rows]
    qpos, qvel = rep.qpos[rows], rep.qvel[rows]

    def step(c: np.ndarray) -> np.ndarray:
        out_qpos, out_qvel = rep._rollout(qpos, qvel, c[:, None, :])
        return state_to_observation(out_qpos[:, -1], out_qvel[:, -1])

    base = step(ctrl)
    columns = []
    for j in range(3):
        sign = np.where(ctrl[:, j] > 0, -1.0, 1.0)  # away from the command's bound
        moved = ctrl.copy()
        moved[:, j] += sign * FD_STEP
        columns.append((step(moved) - base) / (sign * FD_STEP)[:, None])
    return base, np.stack(columns, axis=2) / ctx.data.scale[None, :, None]


def instruments(ctx: Context, rows: np.ndarray) -> np.ndarray:
    data = ctx.data
    obs = data.observations / data.scale
    vel, vel_before = obs[rows - 2, JOINT_VELOCITIES], obs[rows - 3, JOINT_VELOCITIES]
    return np.hstack([vel, vel - vel_before, data.actions[rows - 2], np.ones((len(rows), 1))])


def design(b: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """[n * 11, 3 k]: the residual's model B_t W phi_t, linear in W's 3 k entries."""
    n, signals, joints = b.shape
    return (b[:, :, :, None] * phi[:, None, None, :]).reshape(n * signals, joints * phi.shape[1])


def misfit_z(ctx: Context, domain, fit_rows: np.ndarray, held: np.ndarray) -> float:
    data = ctx.data
    pred_fit, b_fit = response(ctx, domain, fit_rows)
    pred_held, b_held = response(ctx, domain, held)
    size_fit, size_held = (np.abs(b).sum(axis=(1, 2)) for b in (b_fit, b_held))
    keep_fit, keep_held = size_fit <= CUT * np.median(size_fit), size_held <= CUT * np.median(size_fit)
    fit_rows, pred_fit, b_fit = fit_rows[keep_fit], pred_fit[keep_fit], b_fit[keep_fit]
    held, pred_held, b_held = held[keep_held], pred_held[keep_held], b_held[keep_held]
    r_fit = ((data.target[fit_rows] - pred_fit) / data.scale).reshape(-1)
    r_held = (data.target[held] - pred_held) / data.scale
    x_fit = design(b_fit, instruments(ctx, fit_rows))
    scale = np.sqrt((x_fit ** 2).mean(axis=0)) + 1e-12
    gram = (x_fit / scale).T @ (x_fit / scale) / len(x_fit)
    weights = np.linalg.solve(gram + RIDGE * np.eye(len(gram)), (x_fit / scale).T @ r_fit / len(x_fit)) / scale
    fitted = (design(b_held, instruments(ctx, held)) @ weights).reshape(r_held.shape)
    drop = (r_held ** 2).sum(axis=1) - ((r_held - fitted) ** 2).sum(axis=1)
    se = detection_se(drop[:, None], data.unit[held], data.block[held])
    return float(drop.mean() / se) if se > 0 else 0.0


def _domain(values: dict):
    return with_values(TARGET, {n: float(v) for n, v in values.items() if n != "observation_noise"})


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folder")
    parser.add_argument("--cases", default="", help="FIRST-LAST (default: every case file)")
    args = parser.parse_args()
    print("case,kind,backend,noise,obs_only,status,correct,weakest_lambda,z_truth,z_named,z_simulator,named")
    for case in diagnosed_cases(args.folder, args.cases):
        spec, sized = case["spec"], sized_case(case)
        real = case_data(sized)
        sim = make_simulator(sized.backend, sized.backend_options)
        try:
            ctx = Context.build(real, sim, TARGET, list(EFFECTS), DiagnosisConfig(), sized.seed)
            rng = np.random.default_rng(0)
            fit_rows = ctx.fit_rows[ctx.data.t[ctx.fit_rows] >= LAG]
            fit_rows = np.sort(rng.choice(fit_rows, min(FIT_ROWS, len(fit_rows)), replace=False))
            held = ctx.held[ctx.data.t[ctx.held] >= LAG]
            verdict, named = case["report"]["verdict"], named_values(case)
            z = [misfit_z(ctx, _domain(values), fit_rows, held) for values in (sized.effects, named, {})]
        finally:
            sim.close()
        lam = (case.get("strength") or {}).get("weakest_lambda")
        print(f"{spec['index']},{spec['kind']},{spec['backend']},{spec['noise']},{spec['obs_only']},{verdict['status']},"
              f"{case['score']['correct']},{'' if lam is None else round(lam, 1)},{z[0]:.2f},{z[1]:.2f},{z[2]:.2f},"
              f"{'+'.join(named)}", flush=True)


if __name__ == "__main__":
    main()
