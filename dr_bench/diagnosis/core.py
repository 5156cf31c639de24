"""The diagnosis: where the simulator departs from the data, which effect causes it, how far it shrinks.

Method (the report's ``method`` key says the same):

1. Split the episodes into a fitting part (70 %) and a held-out part (30 %).
2. Replay every row once in the simulator from its recorded state (batched), with the recorded action
   (for ``action_delay`` the action ``steps`` rows earlier, zeros before); the residual of each next
   observation is divided by that signal's spread in the data.
3. Fit every candidate effect on a subsample of the fitting rows (grid, then Gauss-Newton steps).
4. Score everything on the held-out rows against the data's noise floor (:mod:`.noise`): the gap is
   the mean squared standardized residual above the floor; a candidate's ``explained`` is the share of
   the nominal gap it removes.
5. If no single effect accounts for the gap, fit pairs of the best few.
6. Verdict: ``no_gap`` when the nominal gap is within the floor's uncertainty; ``explained`` when a
   candidate removes the gap overall and on every signal that carries it, down to the floor, with no
   fitted value at a search bound; ``unexplained`` otherwise (the best candidate is named as a
   stand-in, with what it leaves).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from backends.base import PhysicsBackend, make_backend
from dr_bench.diagnosis.data import FRAME_SKIP, N_SIGNALS, Dataset, prepare, split_episodes
from dr_bench.diagnosis.fit import Fit, Fitter, moved, with_values
from dr_bench.diagnosis.noise import lag_noise, propagated_noise, replay_floor
from dr_bench.diagnosis.replay import PhaseDetector, Replayer
from dr_bench.domain.parameters import DomainParameters, resolve_domain
from dr_bench.domain.effects import EFFECTS, get_effect
from dr_bench.envs.hopper import OBSERVATION_NAMES, VELOCITY_CLIP, state_to_observation
from dr_bench.rollout.transitions import Transitions, read_transitions

PHASES = ("stance", "flight")
JDIAG_RANGE = (0.2, 1.5)  # plausible mean one-step Jacobian diagonal (a noisy estimate is clipped to it)
GAP_METRIC = (
    "held-out one-step prediction error: mean over transitions and the 11 observation signals of the "
    "squared difference between the simulator's next observation (replayed from the recorded state "
    "with the recorded action) and the recorded one, each signal divided by its spread (std) in the "
    "data, minus the data's noise floor"
)


@dataclass
class DiagnosisConfig:
    """Settings of a diagnosis (the defaults are what the published results use)."""

    heldout_fraction: float = 0.3
    fit_rows: int = 1200  # fitting subsample, engines that batch rollouts
    fit_rows_unbatched: int = 500  # engines that replay in a Python loop (PyBullet)
    pair_rows_fraction: float = 0.6  # pairs are fitted on this share of the fitting subsample
    pair_top: int = 3  # when the best effect alone fails, pairs are formed from the best this many
    partners: int = 2  # pairs of the best effect with the partners a linearized step screens best
    pair_reduction: float = 0.3  # a pair is kept when it removes this share of what its better effect leaves
    detect_min: float = 0.01  # a fitted effect that improves held-out predictions by this share of the floor
    #                            (and significantly) shows a gap even when the floor's uncertainty hides it
    horizon_steps: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
    horizon_starts: int = 150
    z: float = 3.0  # standard errors for "within the floor"
    floor_tolerance: float = 0.15  # relative uncertainty of the estimated noise floor
    signal_tolerance: float = 0.02  # share of a signal's gap a cause may leave (beyond the floor's uncertainty)
    explained_min: float = 0.995  # share of the total gap a cause must remove (beyond the floor's uncertainty)
    share_min: float = 0.05  # a signal carries the gap when it holds this share of it
    return_episodes: int = 10
    threads: int | None = None


@dataclass
class _Scored:
    """A model scored on the held-out rows."""

    fit: Fit | None  # None for the nominal simulator
    resid: np.ndarray  # [n_held, 11] standardized
    pred: np.ndarray  # [n_held, 11] predicted next observations
    obs_noise: float = 0.0  # modelled observation noise std (absolute), when the candidate has it
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def effects(self) -> tuple[str, ...]:
        return () if self.fit is None else self.fit.effects


def _cluster_se(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Standard error of the mean of ``values`` [n, k] with rows clustered by ``groups``."""
    n = len(values)
    mean = values.mean(axis=0)
    _, inverse = np.unique(groups, return_inverse=True)
    sums = np.zeros((inverse.max() + 1, values.shape[1]))
    np.add.at(sums, inverse, values - mean)
    return np.sqrt((sums**2).sum(axis=0)) / n


def _names(arg: str | Iterable[str] | None) -> list[str] | None:
    if arg is None:
        return None
    if isinstance(arg, str):
        arg = [a for a in arg.split(",")]
    names = [a.strip() for a in arg if a and a.strip()]
    for name in names:
        get_effect(name)
    return names


def candidate_names(effects: str | Iterable[str] | None = None, exclude: str | Iterable[str] | None = None) -> list[str]:
    """The candidate library after ``effects`` (a subset) and ``exclude``; ValueError if none is left."""
    chosen = _names(effects)
    excluded = set(_names(exclude) or [])
    names = [n for n in (chosen if chosen else EFFECTS) if n not in excluded]
    names = list(dict.fromkeys(names))
    if not names:
        raise ValueError("no candidate effect left after --effects/--exclude; library: " + ", ".join(EFFECTS))
    return names


def check_backend(backend: PhysicsBackend, real: Transitions) -> None:
    n_obs = 2 * len(backend.joint_names) - 1
    if n_obs != real.observations.shape[1] or len(backend.actuated_joints) != real.actions.shape[1]:
        raise ValueError(
            f"backend {backend.name} gives observations of size {n_obs} and {len(backend.actuated_joints)} "
            f"controls; the data has {real.observations.shape[1]} and {real.actions.shape[1]}"
        )


class _Diagnosis:
    def __init__(self, real: Transitions, backend: PhysicsBackend, domain: DomainParameters,
                 names: list[str], cfg: DiagnosisConfig, seed: int) -> None:
        self.cfg, self.seed, self.domain, self.names = cfg, seed, domain, names
        self.real = real
        self.data: Dataset = prepare(real)
        self.fit_rows, self.held = split_episodes(self.data, seed, cfg.heldout_fraction)
        self.backend = backend
        self.replayer = Replayer(backend, self.data)
        self.rng = np.random.default_rng(seed)
        self.obs_noise = 0.0
        self.jdiag = np.ones(N_SIGNALS)
        self.detected, self.detected_by = False, None
        self.regime = "floor"

    # ----------------------------------------------------------------------------- floor, gap
    def _phase(self) -> None:
        detector = PhaseDetector(self.backend)
        start = time.perf_counter()
        try:
            self.stance = detector.stance(self.data.qpos, self.data.qvel)
        finally:
            detector.close()
        self.phase_seconds = time.perf_counter() - start
        self.held_stance = self.stance[self.held]

    def _score_model(self, fit: Fit | None) -> _Scored:
        domain = self.domain if fit is None else with_values(self.domain, fit.values)
        pred = self.replayer.predict(domain, self.held)
        resid = (pred - self.data.target[self.held]) / self.data.scale
        noise = self._modelled_noise() if (fit is not None and "observation_noise" in fit.values) else 0.0
        return _Scored(fit, resid, pred, noise)

    def _observation_noise(self) -> tuple[float, str]:
        """The observation_noise effect's std (absolute units) and how it was estimated."""
        data = self.data
        if data.has_state:
            diff = data.observations - data.state_observations
            usable = np.abs(data.state_observations) < VELOCITY_CLIP - 1e-9
            usable[:, :5] = True
            return float(np.sqrt(np.mean(diff[usable] ** 2))), "observations against the recorded states"
        return float(np.sqrt(np.mean(self.sigma2 * data.scale**2))), (
            "the noise floor (an observation-only file cannot tell observation noise from sensor noise)")

    def _modelled_noise(self) -> float:
        """The observation noise a candidate adds to the predicted residual: none in an
        observation-only file, where the estimate comes from the noise floor (it is in the floor)."""
        return self.obs_noise if self.data.has_state else 0.0

    def _floor(self, model: _Scored) -> None:
        """Estimate the noise floor from ``model``'s held-out residual (the best model so far)."""
        self.floor_model = model.effects
        domain = self.domain if model.fit is None else with_values(self.domain, model.fit.values)
        lag = lag_noise(model.resid, self.held, self.data, self.held_stance)
        _, jdiag = propagated_noise(self.replayer, domain, self.held, lag, model.pred, self.seed)
        self.jdiag = np.clip(jdiag, JDIAG_RANGE[0], JDIAG_RANGE[1])
        self.sigma2 = lag / self.jdiag
        v, _ = propagated_noise(self.replayer, domain, self.held, self.sigma2, model.pred, self.seed + 1)
        rows, rf = replay_floor(self.replayer, domain, self.held, self.seed)
        rf_stance = np.array([self.stance[r] for r in rows], dtype=bool) if len(rows) else np.zeros(0, bool)
        floor = np.tile(self.sigma2, (len(self.held), 1))
        self.floor_parts = {"sensor": self.sigma2.copy(), "propagated": {}, "replay": {}}
        for name, mask in (("stance", self.held_stance), ("flight", ~self.held_stance)):
            v_phase = v[mask].mean(axis=0) if mask.any() else np.zeros(N_SIGNALS)
            sel = rf_stance if name == "stance" else ~rf_stance
            r_phase = rf[sel].mean(axis=0) if sel.any() else (rf.mean(axis=0) if len(rf) else np.zeros(N_SIGNALS))
            floor[mask] += v_phase + r_phase
            self.floor_parts["propagated"][name] = v_phase
            self.floor_parts["replay"][name] = r_phase
        self.floor = floor  # [n_held, 11]

    def _stats(self, model: _Scored) -> dict[str, Any]:
        """Excess over the floor per signal (and per signal and phase), with standard errors."""
        sq = model.resid**2
        extra = (model.obs_noise / self.data.scale) ** 2 if model.obs_noise else 0.0
        excess_rows = sq - self.floor - extra
        groups = self.data.episode[self.held]
        per_signal = excess_rows.mean(axis=0)
        se_signal = _cluster_se(sq, groups)
        total = float(per_signal.sum())
        se_total = float(_cluster_se(sq.sum(axis=1, keepdims=True), groups)[0])
        n = len(self.held)
        by_phase = {}
        for name, mask in (("stance", self.held_stance), ("flight", ~self.held_stance)):
            by_phase[name] = (excess_rows[mask].sum(axis=0) / n) if mask.any() else np.zeros(N_SIGNALS)
        return {"excess": per_signal, "se": se_signal, "total": total, "se_total": se_total,
                "raw": sq.mean(axis=0), "raw_total": float(sq.mean(axis=0).sum()), "by_phase": by_phase,
                "raw_by_phase": {k: (sq[m].sum(axis=0) / n if m.any() else np.zeros(N_SIGNALS))
                                 for k, m in (("stance", self.held_stance), ("flight", ~self.held_stance))}}

    # ------------------------------------------------------------------------------------ run
    def run(self) -> dict[str, Any]:
        cfg, data = self.cfg, self.data
        t0 = time.perf_counter()
        self._phase()
        n_fit = cfg.fit_rows if self.replayer.batched else cfg.fit_rows_unbatched
        fit_sub = np.sort(self.rng.choice(self.fit_rows, min(n_fit, len(self.fit_rows)), replace=False))
        fitter = Fitter(self.replayer, self.domain, fit_sub)
        pair_sub = np.sort(self.rng.choice(fit_sub, max(1, int(cfg.pair_rows_fraction * len(fit_sub))), replace=False))
        pair_fitter = Fitter(self.replayer, self.domain, pair_sub)
        physical = [n for n in self.names if n != "observation_noise"]
        singles: dict[str, Fit] = {}
        for name in physical:
            singles[name] = fitter.fit_single(name)
        nominal = self._score_model(None)
        scored: dict[tuple[str, ...], _Scored] = {(): nominal}
        for name, fit in singles.items():
            scored[(name,)] = self._score_model(fit)
        best = min(scored.values(), key=lambda m: float(np.sum(m.resid**2)))
        self._floor(best)
        self.obs_noise, obs_noise_how = self._observation_noise()
        if "observation_noise" in self.names:
            fit = Fit(("observation_noise",), {"observation_noise": self.obs_noise}, float("nan"))
            scored[("observation_noise",)] = _Scored(fit, nominal.resid, nominal.pred, self._modelled_noise())
        self._score_all(scored)

        # Pairs, when no single effect accounts for the gap.
        gap_present = self.detected
        singles_ranked = sorted((m for k, m in scored.items() if len(k) == 1),
                                key=lambda m: (-round(m.stats["explained"], 12), m.stats["raw_total"]))
        pairs_tried = 0
        if gap_present and singles_ranked:
            first = singles_ranked[0]
            pairs: list[tuple[_Scored, _Scored]] = []
            if not self._passes(first, scored[()])[0]:
                top = [m for m in singles_ranked[: cfg.pair_top] if m.stats["explained"] > 0]
                pairs += [(top[i], top[j]) for i in range(len(top)) for j in range(i + 1, len(top))]
            # Partners of the best effect, screened by the improvement one linearized step would give on
            # top of it (a second effect can hide behind a large first one and rank low on its own).
            others = [scored[(n,)] for n in physical if (n,) != first.effects and (n,) in scored]
            if first.effects != ("observation_noise",) and others:
                gains = pair_fitter.screen_partners(first.fit, [m.fit for m in others])
                ranked = sorted(zip(gains, others), key=lambda g: -g[0])
                pairs += [(first, m) for g, m in ranked[: cfg.partners] if g > 0]
            if ("observation_noise",) in scored and self.obs_noise > 0 and self.data.has_state:
                noise = scored[("observation_noise",)]
                if first is noise:  # the noise hides the physics: pair it with the effects that improve most
                    physical_ranked = sorted(others, key=lambda m: -self._paired(scored[()], m)[0])
                    pairs += [(noise, m) for m in physical_ranked[: cfg.partners]]
                else:
                    pairs += [(first, noise)]
            seen = set()
            for a, b in pairs:
                key = tuple(sorted(a.effects + b.effects, key=list(EFFECTS).index))
                if key in seen or len(set(key)) < 2:
                    continue
                seen.add(key)
                if "observation_noise" in key:
                    other = a if b.effects == ("observation_noise",) else b
                    values = {**other.fit.values, "observation_noise": self.obs_noise}
                    fit = Fit(key, {k: values[k] for k in key}, other.fit.fit_loss, 0, list(other.fit.at_bound))
                    scored[key] = _Scored(fit, other.resid, other.pred, self._modelled_noise())
                else:
                    fit = pair_fitter.fit_pair(a.fit, b.fit)
                    scored[fit.effects] = self._score_model(fit)
                pairs_tried += 1
            new_best = min(scored.values(), key=lambda m: float(np.sum(m.resid**2)))
            if new_best.effects != self.floor_model and len(new_best.effects) == 2 and \
                    "observation_noise" not in new_best.effects:
                self._floor(new_best)
                self.obs_noise, obs_noise_how = self._observation_noise()
            self._score_all(scored)
            floor_total = float(self.floor.mean(axis=0).sum())
            for key in [k for k in scored if len(k) == 2]:
                members = [scored[(n,)] for n in key if (n,) in scored]
                better = min(members, key=lambda m: m.stats["total"])
                left = max(better.stats["total"], 0.0)
                gain, se = self._paired(better, scored[key])
                if scored[key].obs_noise and not better.obs_noise:  # modelled noise: no paired evidence
                    gain, se = better.stats["total"] - scored[key].stats["total"], scored[key].stats["se_total"]
                enough = max(cfg.z * se, cfg.detect_min * floor_total, 1e-4 * max(scored[()].stats["total"], 0.0))
                both_moved = all(moved(n, scored[key].fit.values[n], self.domain) for n in key)
                if not (gain >= cfg.pair_reduction * left and gain > enough and both_moved):
                    del scored[key]

        candidates = sorted((m for k, m in scored.items() if k),
                            key=lambda m: (-round(m.stats["explained"], 12), m.stats["raw_total"]))
        gap_present = self.detected
        status, chosen = "unexplained", None
        if not gap_present:
            status = "no_gap"
        elif self.regime == "paired":
            # A gap smaller than the floor's uncertainty: an effect demonstrably improves the held-out
            # predictions, but what it leaves cannot be compared with the floor, so a cause cannot be
            # told from a stand-in: the best candidate is reported as the best stand-in.
            pass
        else:
            for m in candidates:
                if self._passes(m, scored[()])[0]:
                    status, chosen = "explained", m
                    break
        stand_in = None if (status != "unexplained" or not candidates) else candidates[0]
        after_model = chosen or stand_in
        t_fit_done = time.perf_counter()

        horizon = self._horizon(after_model)
        report = self._report(scored, candidates, status, chosen, stand_in, after_model, horizon,
                              fitter, pairs_tried, obs_noise_how)
        report["timing"] = {
            "total_s": time.perf_counter() - t0,
            "simulation_s": self.replayer.sim_seconds + self.phase_seconds,
            "fitting_s": (time.perf_counter() - t0) - self.replayer.sim_seconds - self.phase_seconds,
            "diagnosis_before_horizon_s": t_fit_done - t0,
            "replayed_transitions": int(self.replayer.replayed),
            "batched_engine": bool(self.replayer.batched),
        }
        return report

    def _paired(self, a: _Scored, b: _Scored) -> tuple[float, float]:
        """How much lower b's held-out squared residual is than a's (same rows, so sensor noise
        cancels), with its episode-clustered standard error; modelled observation noise included."""
        def per_row(m: _Scored) -> np.ndarray:
            extra = ((m.obs_noise / self.data.scale) ** 2).sum() if m.obs_noise else 0.0
            return (m.resid**2).sum(axis=1) + extra

        diff = (per_row(a) - per_row(b))[:, None]
        return float(diff.mean()), float(_cluster_se(diff, self.data.episode[self.held])[0])

    def _paired_signal(self, a: _Scored, b: _Scored) -> tuple[np.ndarray, np.ndarray]:
        """Per signal: how much lower b's held-out squared residual is than a's, and its SE."""
        diff = a.resid**2 - b.resid**2
        return diff.mean(axis=0), _cluster_se(diff, self.data.episode[self.held])

    def _score_all(self, scored: dict[tuple[str, ...], _Scored]) -> None:
        for m in scored.values():
            m.stats = self._stats(m)
        base = scored[()].stats
        # Detection: the nominal gap above the floor's uncertainty, or (more sensitive, as sensor
        # noise cancels in a paired comparison) a fitted effect that predicts the held-out data
        # significantly better. In the second case the gap is at least that improvement.
        nominal = scored[()]
        self.detected = not self._no_gap(nominal)
        self.detected_by = "gap above the noise floor" if self.detected else None
        floor_total = float(self.floor.mean(axis=0).sum())
        best_gain, best = 0.0, None
        self.detection = {"gain": 0.0, "se": 0.0, "effects": []}
        for key, m in scored.items():
            if key and m.obs_noise == 0.0 and not (m.fit and m.fit.at_bound):
                gain, se = self._paired(nominal, m)
                if gain > self.detection["gain"]:
                    self.detection = {"gain": gain, "se": se, "effects": list(key)}
                if gain > max(self.cfg.z * se, self.cfg.detect_min * floor_total) and gain > best_gain:
                    best_gain, best = gain, m
        self.regime = "floor"
        if best is not None and not self.detected:
            # The gap is within the floor's uncertainty but an effect demonstrably improves the
            # held-out predictions: measure everything against that improvement (paired, noise
            # cancels), not against the uncertain floor.
            self.detected, self.detected_by = True, f"held-out improvement by {'+'.join(best.effects)}"
            self.regime = "paired"
            gain_signal, se_signal = self._paired_signal(nominal, best)
            base.update(total=best_gain, excess=gain_signal, se=se_signal,
                        se_total=self._paired(nominal, best)[1])
            for key, m in scored.items():
                if not key:
                    continue
                g_signal, _ = self._paired_signal(nominal, m)
                if m.obs_noise:
                    g_signal = g_signal - (m.obs_noise / self.data.scale) ** 2
                m.stats["excess"] = gain_signal - g_signal
                m.stats["total"] = float(m.stats["excess"].sum())
                m.stats["se"] = self._paired_signal(best, m)[1]
                m.stats["se_total"] = self._paired(best, m)[1] if m is not best else 0.0
        for m in scored.values():
            m.stats["explained"] = self._explained(m.stats, base)
            with np.errstate(divide="ignore", invalid="ignore"):
                per = 1.0 - np.maximum(m.stats["excess"], 0.0) / base["excess"]
            m.stats["explained_by_signal"] = np.where(base["excess"] > 0, per, 0.0)

    @staticmethod
    def _explained(stats: dict[str, Any], base: dict[str, Any]) -> float:
        if base["total"] <= 0:
            return 0.0
        return float(1.0 - max(stats["total"], 0.0) / base["total"])

    def _no_gap(self, nominal: _Scored) -> bool:
        s, cfg = nominal.stats, self.cfg
        floor_total = float(self.floor.mean(axis=0).sum())
        return s["total"] <= cfg.floor_tolerance * floor_total + cfg.z * s["se_total"] + 1e-10

    def carrying(self, base: dict[str, Any]) -> np.ndarray:
        cfg = self.cfg
        excess = base["excess"]
        return (excess >= cfg.share_min * max(base["total"], 1e-300)) & (excess > cfg.z * base["se"])

    def _passes(self, m: _Scored, nominal: _Scored) -> tuple[bool, list[str]]:
        """Whether a candidate accounts for the gap down to the floor, and if not, why."""
        cfg, s, base = self.cfg, m.stats, nominal.stats
        floor_signal = self.floor.mean(axis=0) if self.regime == "floor" else np.zeros(N_SIGNALS)
        reasons = []
        limit = (1 - cfg.explained_min) * base["total"] + cfg.z * s["se_total"] + cfg.floor_tolerance * floor_signal.sum()
        if s["total"] > limit:
            reasons.append(f"leaves {100 * (1 - s['explained']):.0f}% of the held-out gap")
        carrying = self.carrying(base)
        left = [
            OBSERVATION_NAMES[k] for k in np.flatnonzero(carrying)
            if s["excess"][k] > cfg.signal_tolerance * base["excess"][k] + cfg.z * s["se"][k]
            + cfg.floor_tolerance * floor_signal[k]
        ]
        if left:
            shares = ", ".join(f"{name} {100 * (1 - s['explained_by_signal'][OBSERVATION_NAMES.index(name)]):.0f}%"
                               for name in left)
            reasons.append(f"leaves structure above the noise floor in signals that carry the gap ({shares} left)")
        if m.fit is not None and m.fit.at_bound:
            reasons.append(f"fitted value at a search bound ({', '.join(m.fit.at_bound)})")
        if m.stats["explained"] <= 0:
            reasons.append("removes none of the gap")
        return not reasons, reasons

    # -------------------------------------------------------------------------------- horizon
    def _horizon(self, after: _Scored | None) -> list[dict[str, Any]]:
        cfg, data = self.cfg, self.data
        held = self.held
        stops = np.array([data.bounds[e][1] for e in data.episode[held]])
        remaining = stops - held
        k_max = int(min(max(cfg.horizon_steps), remaining.max()))
        steps = [k for k in cfg.horizon_steps if k <= k_max]
        rng = np.random.default_rng(self.seed + 1)
        pick = np.sort(rng.choice(len(held), min(cfg.horizon_starts, len(held)), replace=False))
        starts, rem = held[pick], np.minimum(remaining[pick], k_max)
        # Starts grouped by how many steps their episode has left, so short tails are not simulated
        # to the full horizon: bucket b holds remaining lengths in [2^b, 2^(b+1)).
        buckets = [np.flatnonzero((rem >= 2**b) & (rem < 2 ** (b + 1))) for b in range(int(np.log2(k_max)) + 1)]
        buckets = [b for b in buckets if len(b)]

        def errors(domain: DomainParameters) -> np.ndarray:
            applied = self.replayer.applied_actions(domain.action_delay)
            sums, counts = np.zeros(len(steps)), np.zeros(len(steps))
            for bucket in buckets:
                horizon = int(rem[bucket].max())
                offsets = np.arange(horizon)
                index = np.minimum(starts[bucket, None] + offsets, len(data) - 1)
                inside = offsets[None, :] < rem[bucket, None]
                ctrl = np.where(inside[..., None], applied[index], 0.0)
                qpos, qvel = self.replayer.rollout(domain, data.qpos[starts[bucket]], data.qvel[starts[bucket]], ctrl)
                z2 = (((state_to_observation(qpos, qvel) - data.target[index]) / data.scale) ** 2).mean(axis=2)
                for i, k in enumerate(steps):
                    if k <= horizon:
                        mask = inside[:, k - 1]
                        sums[i] += z2[mask, k - 1].sum()
                        counts[i] += mask.sum()
            return np.sqrt(sums / np.maximum(counts, 1))

        before = errors(self.domain)
        physical_after = None
        if after is not None and after.fit is not None:
            values = {k: v for k, v in after.fit.values.items() if k != "observation_noise"}
            physical_after = with_values(self.domain, values) if values else None
        after_err = errors(physical_after) if physical_after is not None else before
        counts = [int((rem >= k).sum()) for k in steps]
        return [{"steps": k, "before": float(b), "after": float(a), "starts": c}
                for k, b, a, c in zip(steps, before, after_err, counts) if c > 0]

    # --------------------------------------------------------------------------------- report
    def _params(self, fit: Fit | None) -> dict[str, dict[str, float]]:
        if fit is None:
            return {}
        out = {}
        for name in fit.effects:
            effect = EFFECTS[name]
            value = fit.values[name]
            out[name] = {effect.key: int(round(value)) if effect.integer else float(value)}
        return out

    def _candidate(self, m: _Scored, nominal: _Scored) -> dict[str, Any]:
        ok, reasons = self._passes(m, nominal)
        s = m.stats
        return {
            "effects": list(m.effects),
            "params": self._params(m.fit),
            "explained": float(s["explained"]),
            "explained_by_signal": {OBSERVATION_NAMES[k]: float(s["explained_by_signal"][k])
                                    for k in np.flatnonzero(self.carrying(nominal.stats))},
            "gap_after": float(max(s["total"], 0.0)),
            "fit_loss": None if m.fit is None or not math.isfinite(m.fit.fit_loss) else float(m.fit.fit_loss),
            "at_bound": list(m.fit.at_bound) if m.fit else [],
            "accounts_for_gap": bool(ok),
            "reasons": reasons,
            "replays": int(m.fit.evals) if m.fit else 0,
        }

    def _report(self, scored, candidates, status, chosen, stand_in, after_model, horizon, fitter,
                pairs_tried, obs_noise_how) -> dict[str, Any]:
        nominal = scored[()]
        base = nominal.stats
        # where: the nominal simulator's held-out excess per signal and phase (raw when no gap)
        basis = "above_noise_floor"
        cells = {ph: np.maximum(base["by_phase"][ph], 0.0) for ph in PHASES}
        total = sum(float(c.sum()) for c in cells.values())
        if status == "no_gap" or total <= 0:
            basis = "raw_residual"
            cells = base["raw_by_phase"]
            total = sum(float(c.sum()) for c in cells.values())
        where = [{"signal": OBSERVATION_NAMES[k], "phase": ph, "share": float(cells[ph][k] / total) if total > 0 else
                  1.0 / (2 * N_SIGNALS)} for ph in PHASES for k in range(N_SIGNALS)]
        where.sort(key=lambda w: -w["share"])
        verdict_model = chosen
        verdict = {
            "status": status,
            "effects": list(verdict_model.effects) if verdict_model else [],
            "params": self._params(verdict_model.fit) if verdict_model else {},
            "explained": float(verdict_model.stats["explained"]) if verdict_model else 0.0,
        }
        if status == "no_gap":
            verdict["reason"] = "the simulator matches the data within the data's noise floor"
        elif status == "unexplained" and self.regime == "paired":
            verdict["reason"] = (
                "the gap is smaller than the noise floor's uncertainty: "
                f"{' + '.join(stand_in.effects) if stand_in else 'a candidate'} improves the held-out predictions "
                "significantly, but the data cannot tell a cause from a stand-in (more data or less noise would)")
        elif status == "unexplained":
            verdict["reason"] = ("no candidate accounts for the gap down to the noise floor"
                                 + (f"; best stand-in: {' + '.join(stand_in.effects)}" if stand_in else ""))
        after_total = float(max(after_model.stats["total"], 0.0)) if after_model else float(max(base["total"], 0.0))
        floor_signal = self.floor.mean(axis=0)
        report = {
            "where": where,
            "horizon": horizon,
            "candidates": [self._candidate(m, nominal) for m in candidates],
            "verdict": verdict,
            "gap": {
                "metric": GAP_METRIC,
                "before": float(max(base["total"], 0.0)),
                "after": after_total if status != "no_gap" else float(max(base["total"], 0.0)),
                "split": "held-out",
                "after_effects": list(after_model.effects) if (after_model and status != "no_gap") else [],
                "raw_before": float(base["raw_total"]),
                "raw_after": float(after_model.stats["raw_total"]) if after_model else float(base["raw_total"]),
                "noise_floor": float(floor_signal.sum()),
                "se_before": float(base["se_total"]),
                "by_signal_before": {n: float(base["excess"][k]) for k, n in enumerate(OBSERVATION_NAMES)},
            },
            "return_gap": None,
            "stand_in": None if stand_in is None else {
                "effects": list(stand_in.effects), "params": self._params(stand_in.fit),
                "explained": float(stand_in.stats["explained"]),
                "reasons": (self._passes(stand_in, nominal)[1] if self.regime == "floor" else
                            ["the gap is within the noise floor's uncertainty: cause and stand-in look alike"]),
            },
            "noise_floor": {
                "method": "sensor noise from the lag-1 covariance of the best model's held-out residual after "
                          "a local linear model; plus that noise propagated through the start state (a "
                          "perturbed replay); plus the simulator's own replay discrepancy",
                "estimated_from": list(self.floor_model),
                "total": float(floor_signal.sum()),
                "signals": {
                    n: {"sensor_std": float(math.sqrt(self.sigma2[k]) * self.data.scale[k]),
                        "floor": float(floor_signal[k]),
                        "jacobian_diagonal": float(self.jdiag[k]),
                        "replay_floor": float(np.mean([self.floor_parts["replay"][p][k] for p in PHASES]))}
                    for k, n in enumerate(OBSERVATION_NAMES)
                },
                "observation_noise_std": float(self.obs_noise),
                "observation_noise_from": obs_noise_how,
            },
            "where_basis": basis,
            "detected_by": self.detected_by,
            "gap_reference": "nominal gap above the noise floor" if self.regime == "floor" else
            "held-out improvement of the best candidate (the gap is within the floor's uncertainty)",
            "best_paired_improvement": self.detection,
            "carrying_signals": [OBSERVATION_NAMES[k] for k in np.flatnonzero(self.carrying(base))],
            "data": {
                "transitions": int(len(self.data)), "episodes": int(len(self.data.bounds)),
                "fit_transitions": int(len(self.fit_rows)), "heldout_transitions": int(len(self.held)),
                "fit_subsample": int(len(fitter.rows)), "has_state": bool(self.data.has_state),
                "unusable_transitions": int((~self.data.valid).sum()),
                "stance_fraction": float(self.stance.mean()),
                "signal_spread": {n: float(self.data.scale[k]) for k, n in enumerate(OBSERVATION_NAMES)},
            },
            "simulator": {"backend": self.backend.name, "domain": self.domain.as_dict(),
                          "frame_skip": FRAME_SKIP},
            "library": list(self.names),
            "pairs_fitted": int(pairs_tried),
            "method": __doc__.split("Method (the report's ``method`` key says the same):")[1].strip()
            if __doc__ else "",
            "seed": int(self.seed),
        }
        return report


def diagnose(
    real: Transitions | str | os.PathLike[str],
    backend: str | PhysicsBackend = "mujoco",
    domain: str | Mapping[str, float] | DomainParameters = "target",
    effects: str | Iterable[str] | None = None,
    exclude: str | Iterable[str] | None = None,
    policy: str | os.PathLike[str] | None = None,
    backend_options: Mapping[str, Any] | None = None,
    seed: int = 0,
    config: DiagnosisConfig | None = None,
    keep: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Diagnose the gap between ``real`` transitions and a simulator (a backend and a domain).

    Returns the report (a JSON-able dict; see :data:`dr_bench.diagnosis.REPORT_SCHEMA`). ``effects``
    restricts the candidate library, ``exclude`` removes effects from it; ``policy`` (a saved model)
    adds the return gap. ``keep``, when given a dict, receives internals (the data, split, and the
    verdict's domain) for plots and recordings.
    """
    cfg = config or DiagnosisConfig()
    if not isinstance(real, Transitions):
        real = read_transitions(real)
    names = candidate_names(effects, exclude)
    sim_domain = resolve_domain(domain)
    if policy is not None and not Path(policy).is_file():
        raise ValueError(f"policy model {policy} does not exist")
    own_backend = isinstance(backend, str)
    options = dict(backend_options or {})
    if own_backend:
        if backend == "mujoco" and cfg.threads is not None:
            options.setdefault("threads", cfg.threads)
        try:
            sim = make_backend(backend, **options)
        except TypeError as exc:
            raise ValueError(f"backend {backend} does not take the options {options}: {exc}") from None
    else:
        sim = backend
    try:
        check_backend(sim, real)
        run = _Diagnosis(real, sim, sim_domain, names, cfg, seed)
        report = run.run()
        report["simulator"]["backend_options"] = {k: v for k, v in options.items() if k != "threads"}
        verdict_values: dict[str, float] = {}
        after_effects = report["gap"]["after_effects"]
        for cand in report["candidates"]:
            if cand["effects"] == after_effects:
                verdict_values = {n: next(iter(p.values())) for n, p in cand["params"].items()}
        if keep is not None:
            keep.update(real=real, data=run.data, held=run.held, fit_rows=run.fit_rows, domain=sim_domain,
                        after_values=verdict_values, backend=sim, replayer=run.replayer)
        if policy is not None:
            t = time.perf_counter()
            report["return_gap"] = return_gap(real, policy, sim.name, sim_domain, verdict_values, options, cfg, seed)
            report["timing"]["return_gap_s"] = time.perf_counter() - t
    finally:
        if own_backend and keep is None:
            sim.close()
    return report


def return_gap(real: Transitions, policy: str | os.PathLike[str], backend: str, domain: DomainParameters,
               values: Mapping[str, float], backend_options: Mapping[str, Any], cfg: DiagnosisConfig,
               seed: int = 0) -> dict[str, Any]:
    """The policy's mean return in the simulator, before and after the effects, against the data's."""
    import gymnasium as gym

    from dr_bench import HOPPER_ENV_ID
    from dr_bench.agents import load_agent
    from dr_bench.rollout.evaluation import Evaluator

    episodes_returns = [float(real.rewards[a:b].sum()) for a, b in real.episode_bounds()]
    real_mean = float(np.mean(episodes_returns))
    options = {k: v for k, v in backend_options.items() if k != "threads"}
    env = gym.make(HOPPER_ENV_ID, backend=backend, domain=domain, backend_options=options)
    try:
        agent = load_agent(policy, env)
    finally:
        env.close()
    act = lambda obs: agent.act(obs, deterministic=True)  # noqa: E731
    after_domain = with_values(domain, dict(values))
    if "observation_noise" in values:
        after_domain = after_domain.replace(observation_noise=float(values["observation_noise"]))
    out = {"real": real_mean, "episodes": cfg.return_episodes}
    for label, dom in (("before", domain), ("after", after_domain)):
        evaluator = Evaluator(backend, dom, options, pool_size=min(cfg.return_episodes, 10))
        try:
            result = evaluator.evaluate(act, cfg.return_episodes, seed=seed)
        finally:
            evaluator.close()
        out[f"sim_{label}"] = float(result.returns.mean())
        out[label] = float(abs(result.returns.mean() - real_mean))
    return out
