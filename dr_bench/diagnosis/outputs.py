"""What a diagnosis writes besides its report: plots (matplotlib, Agg) and a Rerun recording."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from dr_bench.diagnosis.core import Diagnosis
from dr_bench.diagnosis.fit import with_values
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import CONTROL_DT, OBSERVATION_NAMES, observation_to_state, state_to_observation
from dr_bench.recording import EpisodeLog, RerunRecorder



def plot_where(report: dict[str, Any], path: str | Path) -> None:
    """Share of the held-out one-step gap by signal, stance and flight stacked."""
    shares = {(w["signal"], w["phase"]): w["share"] for w in report["where"]}
    names = list(OBSERVATION_NAMES)
    stance = np.array([shares.get((n, "stance"), 0.0) for n in names])
    flight = np.array([shares.get((n, "flight"), 0.0) for n in names])
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    y = np.arange(len(names))
    ax.barh(y, stance, color="#b5542c", label="stance (foot on the ground)")
    ax.barh(y, flight, left=stance, color="#4f7fb0", label="flight")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xlabel("share of the held-out one-step gap" + (" (raw residual: no gap above the noise floor)"
                                                         if report.get("where_basis") == "raw_residual" else ""))
    verdict = report["verdict"]
    title = f"where the gap lies — verdict: {verdict['status']}"
    if verdict["effects"]:
        title += f" ({' + '.join(verdict['effects'])})"
    ax.set_title(title, fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)


def plot_horizon(report: dict[str, Any], path: str | Path) -> None:
    """Open-loop rollout error over the horizon, before and after the effects."""
    rows = report["horizon"]
    steps = [r["steps"] for r in rows]
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    ax.plot(steps, [r["before"] for r in rows], "o-", color="#b5542c", label="simulator as given")
    after = report["gap"].get("after_effects") or []
    if not after:
        label = "after (no effect chosen)"
    elif report["verdict"]["status"] == "explained":
        label = "with " + " + ".join(after)
    else:
        label = "with the best stand-in, " + " + ".join(after)
    ax.plot(steps, [r["after"] for r in rows], "s--", color="#3d8a4f", label=label)
    ax.set_xscale("log", base=2)
    ax.set_xticks(steps, [str(s) for s in steps])
    ax.set_xlabel("control steps of open-loop rollout from held-out states (8 ms each)")
    ax.set_ylabel("RMS standardized observation error")
    ax.set_title("error growth over the horizon (held-out)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=110)


def record_rerun(path: str | Path, diagnosis: Diagnosis, episodes: int = 5) -> int:
    """Log held-out episodes to a Rerun file: the recorded trajectory (root ``real``) and the
    simulator's open-loop replay of its actions from the episode's first state, before and after the
    chosen effect (``sim_before``, ``sim_after``). Returns the number of episodes logged. The
    diagnosis must still hold its simulator (``run_diagnosis(..., keep_simulator=True)``)."""
    ctx, report = diagnosis.context, diagnosis.report
    data, domain = ctx.data, ctx.domain
    after_values = {k: v for k, v in diagnosis.after_values.items() if k != "observation_noise"}
    after = with_values(domain, after_values)
    held_episodes = sorted(set(int(e) for e in data.episode[ctx.held]))[:episodes]
    meta = {"source": "dr-bench diagnose", "verdict": report.verdict.status}
    with RerunRecorder(path) as recorder:
        for k in held_episodes:
            a, b = data.bounds[k]
            qpos, qvel = _recorded_states(diagnosis, a, b)
            obs = np.vstack([data.observations[a:b], data.target[b - 1:b]])
            recorder.log_episode(EpisodeLog(qpos, qvel, data.actions[a:b], data.rewards[a:b], observations=obs,
                                            domain={}, episode=k, dt=CONTROL_DT, meta=meta), root="real")
            for root, dom in (("sim_before", domain), ("sim_after", after)):
                effects = {} if root == "sim_before" else dict(after_values)
                recorder.log_episode(_replayed_episode(diagnosis, dom, a, b, qpos[:1], qvel[:1], k, effects, meta),
                                     root=root)
    return len(held_episodes)


def _recorded_states(diagnosis: Diagnosis, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) of the recorded rows ``a..b-1`` and the state after the last one (rootx integrated from
    vx for display where the data hold observations only)."""
    ctx = diagnosis.context
    data = ctx.data
    qpos = np.vstack([data.qpos[a:b], data.qpos[b - 1:b]])
    qvel = np.vstack([data.qvel[a:b], data.qvel[b - 1:b]])
    if data.has_state:
        real = ctx.real
        qpos[-1], qvel[-1] = real.next_qpos[b - 1], real.next_qvel[b - 1]
    else:  # rootx is not observed: integrate vx for display
        qpos[-1], qvel[-1] = observation_to_state(data.target[b - 1])
        qpos[:, 0] = np.concatenate([[0.0], np.cumsum(qvel[:-1, 0] * CONTROL_DT)])
    return qpos, qvel


def _replayed_episode(diagnosis: Diagnosis, dom: DomainParameters, a: int, b: int, qpos0: np.ndarray,
                      qvel0: np.ndarray, episode: int, effects: dict[str, Any], meta: dict[str, Any]) -> EpisodeLog:
    """The simulator in ``dom`` replaying the recorded actions of rows ``a..b-1`` open loop from (``qpos0``,
    ``qvel0``), as an episode log (rewards: healthy + forward - ctrl, healthy assumed)."""
    data, replayer = diagnosis.context.data, diagnosis.context.replayer
    actions = data.actions[a:b]
    ctrl = replayer.applied_actions(dom.action_delay)[a:b][None]
    sq, sv = replayer.rollout(dom, qpos0, qvel0, ctrl)
    sim_q = np.vstack([qpos0, sq[0]])
    sim_v = np.vstack([qvel0, sv[0]])
    forward = np.diff(sim_q[:, 0]) / CONTROL_DT
    rewards = 1.0 + forward - 1e-3 * (actions**2).sum(axis=1)
    return EpisodeLog(sim_q, sim_v, actions, rewards, observations=state_to_observation(sim_q, sim_v),
                      domain=dom.as_dict(), episode=episode, dt=CONTROL_DT, effects=effects,
                      meta={**meta, "rewards": "healthy + forward - ctrl, healthy assumed"})
