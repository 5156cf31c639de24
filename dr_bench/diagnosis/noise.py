"""The data's noise floor: the one-step gap a perfect simulator would still show on this data.

Why it is not zero: the recorded states carry sensor noise e. Row t starts from x_t + e_t and is
compared with x_{t+1} + e_{t+1}, so even the true dynamics f leaves the residual

    r_t = e_{t+1} - J_t e_t + m_t        (J_t: the one-step map's Jacobian, m_t: the model error)

and E r_t^2 = s^2 + E (J e)^2 + E m^2 for each signal. Three pieces are estimated from the data:

1. **Sensor noise s (per signal), from the residual's lag structure.** In a transitions file row t's
   next observation is row t+1's observation, so the same e_{t+1} enters r_t with sign + and r_{t+1}
   with sign -J_ss (J_ss = 1 - O(dt): a state changes little in one 8 ms step). Noise therefore gives
   consecutive residuals the covariance -s^2, while a model error is a function of (state, action) that
   changes slowly along an episode and gives a positive one. To keep the model error from masking the
   noise, its predictable part is removed first with a flexible local model (least squares on the
   state, the action, the previous action, the contact phase and their products with it), which can
   not predict e_{t+1} (it is independent of row t's inputs). Then s^2 = max(0, -cov(r'_t, r'_{t+1})) / J_ss,
   with J_ss, the mean diagonal of the one-step Jacobian, measured by the perturbed replay of step 2
   (it is well below 1 for velocities in stance, where the contact damps them within a step).
   A remaining smooth model error biases s low (a stricter floor), never high. So does the noise itself
   where the dynamics are nonlinear in the start state (contacts): it shifts the mean prediction by
   b(x) = E f(x + e) - f(x), which on joint velocities at 5 % noise is as large as the noise and alike
   from row to row, so E b_t b_{t+1} enters the lag covariance and biases s^2 low. A replay from starts
   perturbed by the estimated noise has the same mean shift, at the noisy state, and no noise shared
   between rows: the lag covariance of its change estimates that term, which is removed (two rounds, each
   re-estimating s; what remains is b's smoothing at noisy states).
2. **Noise carried through the start state, E (J e)^2,** by simulation: replaying the rows once more
   from starts perturbed by N(0, s^2) gives it per signal and phase, contact nonlinearity included.
3. **The simulator's own replay floor:** an engine whose state is more than (qpos, qvel) (hidden solver
   or constraint state) does not reproduce a continuous run when replayed from a recorded state. Stepping the simulator twice without reset and comparing the
   second step with a replay from the first step's result measures it.

The floor of a signal and phase is the sum of the three, in the gap's units (standardized MS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_bench.diagnosis.config import PHASES
from dr_bench.diagnosis.context import Context
from dr_bench.diagnosis.data import N_SIGNALS, Dataset
from dr_bench.domain.parameters import DomainParameters
from dr_bench.envs.hopper import VELOCITY_CLIP, state_to_observation
from dr_bench.rollout.replay import Replayer


def local_features(data: Dataset, rows: np.ndarray, stance: np.ndarray, rows_per_feature: int) -> np.ndarray:
    """Features of the flexible local model of the model error: row inputs and their phase products (fewer
    where the rows are fewer than ``rows_per_feature`` per feature)."""
    obs = data.observations[rows] / data.scale
    act = data.actions[rows]
    prev = data.delayed_actions(1)[rows]
    s = stance.astype(float)[:, None]
    full = np.hstack([np.ones((len(rows), 1)), obs, act, prev, s, s * obs, s * act, s * prev])
    if len(rows) >= rows_per_feature * full.shape[1]:
        return full
    small = np.hstack([np.ones((len(rows), 1)), act, prev, s, s * act])
    if len(rows) >= rows_per_feature * small.shape[1]:
        return small
    return np.ones((len(rows), 1))


def lag_noise(resid: np.ndarray, rows: np.ndarray, data: Dataset, stance: np.ndarray, rows_per_feature: int,
              shifts: list[np.ndarray] | None = None) -> np.ndarray:
    """Per-signal sensor-noise variance times J_ss (standardized units) from the residuals ``resid`` of
    ``rows`` (whole split units: episodes, or blocks of a few long ones), by the lag-1 covariance of the
    residual left after the local model; ``shifts``: prediction changes under perturbed starts (step 1 of
    the module's docstring)."""
    features = local_features(data, rows, stance, rows_per_feature)
    coef, *_ = np.linalg.lstsq(features, resid, rcond=None)
    left = resid - features @ coef
    position = {int(r): i for i, r in enumerate(rows)}
    nxt = data.next_rows()[rows]
    pairs = np.array([(i, position[int(j)]) for i, j in enumerate(nxt) if j >= 0 and int(j) in position])
    if len(pairs) < 10:
        return np.zeros(resid.shape[1])
    lag1 = (left[pairs[:, 0]] * left[pairs[:, 1]]).mean(axis=0)
    for shift in shifts or []:
        lag1 = lag1 - (shift[pairs[:, 0]] * shift[pairs[:, 1]]).mean(axis=0) / len(shifts)
    return np.maximum(0.0, -lag1)


def propagated_noise(replayer: Replayer, data: Dataset, domain: DomainParameters, rows: np.ndarray,
                     sigma2: np.ndarray, base_prediction: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The prediction's change per row and signal [len(rows), 11], standardized, when the start state
    moves by noise of the estimated size (one draw per row; its square is E (J e)^2); and the mean
    diagonal of the one-step Jacobian J_ss [11] (from the same draws; 1 where a signal has no noise)."""
    n_signals = len(sigma2)
    if not np.any(sigma2 > 0):
        return np.zeros((len(rows), n_signals)), np.ones(n_signals)
    rng = np.random.default_rng(seed)
    xi = rng.normal(size=(len(rows), n_signals))
    delta = xi * np.sqrt(sigma2)  # standardized, observation order: qpos[1:], qvel
    perturbed = replayer.predict(domain, rows, *data.perturbed_states(rows, delta))
    change = (perturbed - base_prediction) / data.scale
    jdiag = np.ones(n_signals)
    noisy = sigma2 > 0
    jdiag[noisy] = (change[:, noisy] * delta[:, noisy]).mean(axis=0) / (delta[:, noisy] ** 2).mean(axis=0)
    return change, jdiag


def replay_floor(replayer: Replayer, data: Dataset, domain: DomainParameters, rows: np.ndarray, seed: int,
                 max_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """The simulator's warm-versus-replayed discrepancy: (rows used [M], at most ``max_rows`` of ``rows``,
    squared standardized difference [M, 11]). Row i is stepped with its action and the next row's without a
    reset; the second step is compared with a replay from the first step's result."""
    nxt = data.next_rows()
    usable = rows[nxt[rows] >= 0]
    if len(usable) == 0:
        return usable, np.zeros((0, len(data.scale)))
    rng = np.random.default_rng(seed)
    if len(usable) > max_rows:
        usable = np.sort(rng.choice(usable, max_rows, replace=False))
    applied = replayer.applied_actions(domain.action_delay)
    ctrl = np.stack([applied[usable], applied[nxt[usable]]], axis=1)
    qpos, qvel = replayer.rollout(domain, data.qpos[usable], data.qvel[usable], ctrl)
    warm = state_to_observation(qpos[:, 1], qvel[:, 1])
    cold_q, cold_v = replayer.rollout(domain, qpos[:, 0], qvel[:, 0], ctrl[:, 1:])
    cold = state_to_observation(cold_q[:, 0], cold_v[:, 0])
    return nxt[usable], ((warm - cold) / data.scale) ** 2


@dataclass
class NoiseFloor:
    """The noise floor estimated from one model's held-out residual (standardized MS units)."""

    model: tuple[str, ...]  # effects of the model it was estimated from (() for the nominal simulator)
    rows: np.ndarray  # [n_held, 11] floor of each held-out row and signal: the three pieces summed
    sensor: np.ndarray  # [11] sensor-noise variance s^2
    jacobian_diagonal: np.ndarray  # [11] mean one-step Jacobian diagonal J_ss (clipped to settings' jdiag_range)
    propagated: dict[str, np.ndarray]  # phase -> [11] noise carried through the start state
    replay: dict[str, np.ndarray]  # phase -> [11] the simulator's own replay floor

    @property
    def signal(self) -> np.ndarray:
        """[11] the floor of each signal, averaged over the held-out rows."""
        return self.rows.mean(axis=0)

    @property
    def total(self) -> float:
        return float(self.signal.sum())


def estimate_floor(ctx: Context, effects: tuple[str, ...], domain: DomainParameters, resid: np.ndarray,
                   pred: np.ndarray) -> NoiseFloor:
    """The floor from a model's held-out residual ``resid`` and predictions ``pred`` (the model: the
    simulator in ``domain``, with ``effects``): the three pieces of the module's docstring."""
    data, held, seed, replayer, settings = ctx.data, ctx.held, ctx.seed, ctx.replayer, ctx.cfg.noise
    low, high = settings.jdiag_range
    lag = lag_noise(resid, held, data, ctx.held_stance, settings.rows_per_feature)
    _, jdiag = propagated_noise(replayer, data, domain, held, lag, pred, seed)
    jdiag = np.clip(jdiag, low, high)
    sigma2 = lag / jdiag
    for round_ in range(settings.shift_rounds):  # the mean shift's share of the lag covariance (module docstring)
        draws = [propagated_noise(replayer, data, domain, held, sigma2, pred, seed + 10 * (round_ + 1) + k)
                 for k in range(settings.shift_draws)]
        jdiag = np.clip(np.mean([j for _, j in draws], axis=0), low, high)
        shifts = [c for c, _ in draws]
        sigma2 = lag_noise(resid, held, data, ctx.held_stance, settings.rows_per_feature, shifts) / jdiag
    change, _ = propagated_noise(replayer, data, domain, held, sigma2, pred, seed + 1)
    v = change**2
    rows, rf = replay_floor(replayer, data, domain, held, seed, settings.replay_floor_rows)
    rf_stance = np.array([ctx.stance[r] for r in rows], dtype=bool) if len(rows) else np.zeros(0, bool)
    floor = np.tile(sigma2, (len(held), 1))
    propagated, replay = {}, {}
    for name, mask in zip(PHASES, (ctx.held_stance, ~ctx.held_stance)):
        v_phase = v[mask].mean(axis=0) if mask.any() else np.zeros(N_SIGNALS)
        sel = rf_stance if name == "stance" else ~rf_stance
        r_phase = rf[sel].mean(axis=0) if sel.any() else (rf.mean(axis=0) if len(rf) else np.zeros(N_SIGNALS))
        floor[mask] += v_phase + r_phase
        propagated[name], replay[name] = v_phase, r_phase
    return NoiseFloor(effects, floor, sigma2, jdiag, propagated, replay)


def observation_noise(data: Dataset, sensor: np.ndarray) -> tuple[float, str]:
    """The observation_noise effect's std (absolute units) and how it was estimated: from the
    observations against the recorded states, or (observation-only file) from the sensor noise ``sensor``."""
    if data.has_state:
        diff = data.observations - data.state_observations
        usable = np.abs(data.state_observations) < VELOCITY_CLIP - 1e-9
        usable[:, :5] = True
        return float(np.sqrt(np.mean(diff[usable] ** 2))), "observations against the recorded states"
    return float(np.sqrt(np.mean(sensor * data.scale**2))), (
        "the noise floor (an observation-only file cannot tell observation noise from sensor noise)")
