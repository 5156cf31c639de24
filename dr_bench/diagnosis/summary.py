"""The report of a finished search: where the gap lies, the verdict, the candidates, the noise floor."""

from __future__ import annotations

import math

import numpy as np

from dr_bench.diagnosis.config import GAP_METRIC, PHASES, changed_settings
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.data import N_SIGNALS, recorded_step, split_by_blocks, step_caution
from dr_bench.diagnosis.fit import Fit
from dr_bench.diagnosis.multistep import MULTISTEP_DETECTION
from dr_bench.diagnosis.report import (
    Candidate,
    DataSummary,
    Gap,
    HorizonPoint,
    MultiStepModel,
    MultiStepPoint,
    NoiseFloorReport,
    PairedImprovement,
    Params,
    Report,
    SignalFloor,
    SelectionStep,
    Simulator,
    StandIn,
    Timing,
    Verdict,
    WhereCell,
)
from dr_bench.diagnosis.scoring import Scored
from dr_bench.diagnosis.outcome import Outcome
from dr_bench.domain.effects import EFFECTS
from dr_bench.envs.hopper import OBSERVATION_NAMES
from dr_bench.envs.hopper import FRAME_SKIP

FLOOR_METHOD = ("sensor noise from the lag-1 covariance of the best model's held-out residual after "
                "a local linear model; plus that noise propagated through the start state (a "
                "perturbed replay); plus the simulator's own replay discrepancy")


def params(fit: Fit | None) -> Params:
    """The report's form of fitted values: effect -> value (an integer effect as an int)."""
    if fit is None:
        return {}
    out = {}
    for name in fit.effects:
        effect = EFFECTS[name]
        value = fit.values[name]
        out[name] = int(round(value)) if effect.integer else float(value)
    return out


def _where(outcome: Outcome) -> tuple[list[WhereCell], str]:
    """The nominal simulator's held-out excess per signal and phase (the raw residual when there is
    no gap), largest share first; and which of the two it is."""
    base = outcome.nominal.stats
    basis = "above_noise_floor"
    cells = {ph: np.maximum(base.by_phase[ph], 0.0) for ph in PHASES}
    total = sum(float(c.sum()) for c in cells.values())
    if outcome.status == "no_gap" or total <= 0:
        basis = "raw_residual"
        cells = base.raw_by_phase
        total = sum(float(c.sum()) for c in cells.values())
    where = [WhereCell(OBSERVATION_NAMES[k], ph, float(cells[ph][k] / total) if total > 0 else 1.0 / (2 * N_SIGNALS))
             for ph in PHASES for k in range(N_SIGNALS)]
    where.sort(key=lambda w: -w.share)
    return where, basis


def _candidate(outcome: Outcome, m: Scored) -> Candidate:
    judge, nominal = outcome.judge, outcome.nominal
    ok, reasons = judge.passes(m, nominal)
    s = m.stats
    return Candidate(
        effects=list(m.effects), params=params(m.fit), explained=float(s.explained),
        explained_by_signal={OBSERVATION_NAMES[k]: float(s.explained_by_signal[k])
                             for k in np.flatnonzero(judge.carrying(nominal.stats))},
        gap_after=float(max(s.total, 0.0)),
        fit_loss=None if m.fit is None or not math.isfinite(m.fit.fit_loss) else float(m.fit.fit_loss),
        at_bound=list(m.fit.at_bound) if m.fit else [], accounts_for_gap=bool(ok), reasons=reasons,
        replays=int(m.fit.evals) if m.fit else 0,
    )


def _equivalence(reading: dict[str, float]) -> str:
    values = ", ".join(f"{name} at {value:.4g}" for name, value in reading.items())
    if len(reading) == 1:
        (name,) = reading
        return (f"it scales the link masses, joint damping, armature and motor gain, all but {name}, by one "
                f"factor, which is the same dynamics as {values.replace(' at ', ' alone at ', 1)} (excluded from "
                "the library): the data cannot tell the two apart")
    return ("it scales several of the link masses, joint damping, armature and motor gain by one factor, which "
            f"is the same dynamics as {values} (some excluded from the library): the data cannot tell them apart")


def _horizon_share(outcome: Outcome, effects: tuple[str, ...]) -> tuple[float | None, int | None]:
    """The share of the simulator's multi-step excess over its floor that the model ``effects`` removes, at the
    horizon where that excess is most significant (its larger SE), and that horizon's steps."""
    simulator, model = outcome.multistep.get(()), outcome.multistep.get(effects)
    if not simulator or not model:
        return None, None
    best = max(range(len(simulator)), key=lambda i: simulator[i].excess / max(simulator[i].se_detect, 1e-300))
    if simulator[best].excess <= 0:
        return None, None
    return float(1.0 - max(model[best].excess, 0.0) / simulator[best].excess), int(simulator[best].steps)


def _intervals(outcome: Outcome) -> dict[str, list[float]]:
    return {name: [float(low), float(high)] for name, (low, high) in outcome.intervals.items()}


def _verdict(outcome: Outcome) -> Verdict:
    chosen, stand_in, status = outcome.chosen, outcome.stand_in, outcome.status
    verdict = Verdict(status, list(chosen.effects) if chosen else [], params(chosen.fit) if chosen else {},
                      float(chosen.stats.explained) if chosen else 0.0)
    if chosen is not None:
        verdict.intervals = _intervals(outcome) or None
    if chosen is not None and outcome.judge.detected_by == MULTISTEP_DETECTION:
        verdict.horizon_explained, verdict.horizon_steps = _horizon_share(outcome, chosen.effects)
    if chosen is not None and outcome.larger_reading:
        verdict.reason = (f"the smaller of two readings the data cannot tell apart: {' + '.join(outcome.larger_reading)}, "
                          "fitted, predicts the data no better, and a common scaling of the masses, damping, armature "
                          "and gain relates the two")
    if status == "no_gap":
        verdict.reason = "the simulator matches the data within the data's noise floor"
    elif status == "unexplained" and outcome.judge.regime == "paired":
        name = " + ".join(stand_in.effects) if stand_in else "a candidate"
        verdict.reason = (
            "the one-step gap is smaller than the noise floor's uncertainty and " + (
                f"{name} improves the held-out predictions significantly, but the multi-step test does not "
                "show the gap growing over the horizon either, so a cause cannot be told from a stand-in "
                "(more data or less noise would)" if outcome.multistep_passes() is not False else
                f"the multi-step test shows the gap, but no candidate removes it over the horizon "
                f"(best stand-in: {name})"))
    elif status == "unexplained" and outcome.equivalent is not None:
        verdict.reason = f"{' + '.join(stand_in.effects)} accounts for the gap, but " + _equivalence(outcome.equivalent)
    elif status == "unexplained":
        verdict.reason = ("no candidate accounts for the gap down to the noise floor"
                          + (f"; best stand-in: {' + '.join(stand_in.effects)}" if stand_in else ""))
    return verdict


def _gap(outcome: Outcome) -> Gap:
    base, after_model, status = outcome.nominal.stats, outcome.after_model, outcome.status
    before = float(max(base.total, 0.0))
    after_total = float(max(after_model.stats.total, 0.0)) if after_model else before
    return Gap(
        metric=GAP_METRIC, before=before, after=after_total if status != "no_gap" else before, split="held-out",
        after_effects=list(after_model.effects) if (after_model and status != "no_gap") else [],
        raw_before=float(base.raw_total),
        raw_after=float(after_model.stats.raw_total) if after_model else float(base.raw_total),
        noise_floor=float(outcome.judge.floor.signal.sum()), se_before=float(base.se_total),
        by_signal_before={n: float(base.excess[k]) for k, n in enumerate(OBSERVATION_NAMES)},
    )


def _stand_in(outcome: Outcome) -> StandIn | None:
    m = outcome.stand_in
    if m is None:
        return None
    reasons = (outcome.judge.passes(m, outcome.nominal)[1] if outcome.judge.regime == "floor" else
               ["the one-step gap is within the noise floor's uncertainty"])
    if outcome.multistep_passes(m.effects) is False:
        worst = max(outcome.multistep[m.effects], key=lambda p: p.excess / max(p.se, 1e-300))
        reasons.append(f"leaves an error that grows over the horizon ({worst.steps} steps: "
                       f"{worst.excess:.3g} above the simulated noise floor, {worst.excess / max(worst.se, 1e-300):.1f} SE)")
    if outcome.equivalent is not None:
        reasons.append(_equivalence(outcome.equivalent))
    return StandIn(list(m.effects), params(m.fit), float(m.stats.explained), reasons, _intervals(outcome) or None)


def _noise_floor(ctx: Context, outcome: Outcome) -> NoiseFloorReport:
    floor = outcome.judge.floor
    floor_signal = floor.signal
    signals = {
        n: SignalFloor(sensor_std=float(math.sqrt(floor.sensor[k]) * ctx.data.scale[k]),
                       floor=float(floor_signal[k]), jacobian_diagonal=float(floor.jacobian_diagonal[k]),
                       replay_floor=float(np.mean([floor.replay[p][k] for p in PHASES])))
        for k, n in enumerate(OBSERVATION_NAMES)
    }
    return NoiseFloorReport(FLOOR_METHOD, list(floor.model), float(floor_signal.sum()), signals,
                            float(outcome.obs_noise), outcome.obs_noise_how)


def _data(ctx: Context, outcome: Outcome) -> DataSummary:
    data = ctx.data
    heldout_episodes = int(len(np.unique(data.episode[ctx.held])))
    heldout_blocks = int(len(np.unique(data.block[ctx.held])))
    step = recorded_step(data)
    by_blocks = split_by_blocks(data)
    return DataSummary(
        transitions=int(len(data)), episodes=int(len(data.bounds)), fit_transitions=int(len(ctx.fit_rows)),
        heldout_transitions=int(len(ctx.held)), heldout_episodes=heldout_episodes,
        heldout_blocks=heldout_blocks,
        heldout_sampled_from=ctx.heldout_total if ctx.heldout_total > len(ctx.held) else None,
        fit_subsample=int(outcome.fit_subsample),
        has_state=bool(data.has_state), unusable_transitions=int((~data.valid).sum()),
        stance_fraction=float(ctx.stance.mean()),
        signal_spread={n: float(data.scale[k]) for k, n in enumerate(OBSERVATION_NAMES)},
        caution=_cautions(_blocks_caution(heldout_blocks, len(data.bounds), data.settings.block_rows) if by_blocks
                          else _few_episodes_caution(heldout_episodes, len(data.bounds), ctx.cfg.few_heldout_episodes),
                          step_caution(step, data.settings.step_tolerance)),
        split_by="blocks" if by_blocks else "episodes",
        step_seconds=step,
    )


def _cautions(*texts: str | None) -> str | None:
    """The cautions that apply, in one line."""
    return "; and ".join(t for t in texts if t) or None


def _few_episodes_caution(heldout_episodes: int, episodes: int, few: int) -> str | None:
    """A caution where the held-out episodes are too few for the episode-clustered standard errors: with
    G clusters such an SE has about G - 1 degrees of freedom, so "z standard errors" overstates the
    evidence when G is small (results/diagnosis/thresholds.md, "few_heldout_episodes"); ``few``: the least
    count without the caution."""
    if heldout_episodes >= few:
        return None
    return (f"only {heldout_episodes} held-out episodes (of {episodes}): the standard errors are clustered by episode "
            f"and understate the uncertainty with fewer than {few}; collect more episodes "
            "(short, varied ones, e.g. --policy smooth) before trusting the verdict")


def _blocks_caution(heldout_blocks: int, episodes: int, block_rows: int) -> str:
    """The caution of a file of too few episodes to split by episode: its split and SEs use blocks."""
    return (f"{episodes} episode{'s' if episodes > 1 else ''}: too few to split by episode, so the fit / held-out "
            f"split and the standard errors use blocks of {block_rows} rows ({heldout_blocks} held out), which "
            "count an error that differs along the trajectory as noise and may let a stand-in pass; collect "
            "more episodes (short, varied ones, e.g. --policy smooth) before trusting the verdict")


def _selection(outcome: Outcome) -> list[SelectionStep]:
    out = []
    for step in outcome.selection:
        fit = Fit(step.effects, step.values, float("nan"))
        out.append(SelectionStep(list(step.effects), list(step.added), list(step.removed), params(fit),
                                 step.explained, step.gain,
                                 step.se, step.gain / step.se if step.se > 0 else None, step.needed,
                                 step.accepted, step.reason, [list(t) for t in step.tried]))
    return out


def _multistep(outcome: Outcome) -> list[MultiStepModel] | None:
    if not outcome.multistep:
        return None
    keys = sorted((k for k in outcome.multistep if k in outcome.scored), key=len)  # the nominal simulator () first
    return [MultiStepModel(list(k), bool(outcome.multistep_passes(k)),
                           [MultiStepPoint(**p.as_dict()) for p in outcome.multistep[k]]) for k in keys]


def build_report(ctx: Context, outcome: Outcome, horizon: list[HorizonPoint], timing: Timing, method: str,
                 backend_options: dict[str, object]) -> Report:
    """The report of a diagnosis (``method``: the text of its method; ``return_gap`` is left None)."""
    judge = outcome.judge
    where, basis = _where(outcome)
    return Report(
        where=where, horizon=horizon, candidates=[_candidate(outcome, m) for m in outcome.candidates],
        verdict=_verdict(outcome), gap=_gap(outcome), return_gap=None, stand_in=_stand_in(outcome),
        noise_floor=_noise_floor(ctx, outcome), where_basis=basis, detected_by=judge.detected_by,
        gap_reference="nominal gap above the noise floor" if judge.regime == "floor" else
        "held-out improvement of the best candidate (the gap is within the floor's uncertainty)",
        best_paired_improvement=PairedImprovement(**judge.detection),
        carrying_signals=[OBSERVATION_NAMES[k] for k in np.flatnonzero(judge.carrying(outcome.nominal.stats))],
        data=_data(ctx, outcome),
        simulator=Simulator(ctx.sim.name, ctx.domain.as_dict(), FRAME_SKIP, dict(backend_options)),
        library=list(ctx.names), selection=_selection(outcome), sets_fitted=int(outcome.sets_fitted),
        multistep=_multistep(outcome), method=method, seed=int(ctx.seed),
        timing=timing, settings=changed_settings(ctx.cfg) or None,
    )
