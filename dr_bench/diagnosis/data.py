"""The data side of a diagnosis: start states, targets, episodes, the fit / held-out split.

A row's start state is the recorded full state when the file has one (``infos/qpos``, ``infos/qvel``),
otherwise the state its observation shows (rootx = 0, which does not matter on flat ground). Rows whose
observed velocities sit at the observation's clip (±10) cannot be reconstructed and are left out of
every score (``valid``). The target of a row is the file's ``next_observations``: what the real sensors
showed after the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_bench.diagnosis.config import DataSettings, DiagnosisConfig
from dr_bench.envs.hopper import CONTROL_DT, FRAME_SKIP, OBSERVATION_NAMES, VELOCITY_CLIP, state_to_observation
from dr_bench.errors import DataError
from dr_bench.rollout.replay import delayed_actions, recorded_states
from dr_bench.transitions.npz import Transitions

N_SIGNALS = len(OBSERVATION_NAMES)


@dataclass
class Dataset:
    """The arrays a diagnosis works on (N rows)."""

    qpos: np.ndarray  # [N, 6] start states
    qvel: np.ndarray  # [N, 6]
    actions: np.ndarray  # [N, 3] commands sent
    target: np.ndarray  # [N, 11] next observations
    observations: np.ndarray  # [N, 11]
    rewards: np.ndarray  # [N]
    episode: np.ndarray  # [N] episode number
    t: np.ndarray  # [N] step within the episode
    block: np.ndarray  # [N] the episode cut into blocks of ``settings.block_rows`` rows (:func:`blocks`)
    unit: np.ndarray  # [N] the unit of the fit / held-out split and of the SE clusters (:func:`split_units`)
    valid: np.ndarray  # [N] bool, usable in scores
    has_state: bool
    scale: np.ndarray  # [11] each signal's spread (std of the targets over valid rows)
    bounds: list[tuple[int, int]]  # episodes' [start, stop) rows
    state_observations: np.ndarray | None = None  # [N, 11] observations of the recorded states
    settings: DataSettings = DataSettings()  # how the rows are cut into units and split

    def __len__(self) -> int:
        return len(self.actions)

    def delayed_actions(self, steps: int) -> np.ndarray:
        """The action the motors apply at each row under a delay of ``steps``: the command ``steps``
        rows earlier in the same episode, zeros before the episode's first ``steps`` rows."""
        return delayed_actions(self.actions, self.t, steps)

    def perturbed_states(self, rows: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The recorded (qpos, qvel) of ``rows`` moved by ``delta`` [len(rows), 11], standardized and in
        observation order (qpos without x, then qvel): a start state under sensor noise."""
        qpos, qvel = self.qpos[rows].copy(), self.qvel[rows].copy()
        qpos[:, 1:] += delta[:, :5] * self.scale[:5]
        qvel += delta[:, 5:] * self.scale[5:]
        return qpos, qvel

    def next_rows(self) -> np.ndarray:
        """For each row, the following row of its episode, or -1 at an episode's last row."""
        nxt = np.arange(1, len(self) + 1)
        nxt[np.array([b - 1 for _, b in self.bounds])] = -1
        return nxt


def prepare(real: Transitions, settings: DataSettings = DataSettings()) -> Dataset:
    """Start states, targets and bookkeeping from a checked transitions file."""
    qpos, qvel = recorded_states(real)
    if real.has_state:
        valid = np.ones(len(real), dtype=bool)
        state_obs = state_to_observation(real.qpos, real.qvel)
    else:
        valid = (np.abs(real.observations[:, 5:]) < VELOCITY_CLIP - 1e-9).all(axis=1)
        state_obs = None
    bounds = real.episode_bounds()
    episode = real.episode_index()
    starts = np.array([a for a, _ in bounds])
    t = np.arange(len(real)) - starts[episode]
    target = real.next_observations
    scale = target[valid].std(axis=0) if valid.sum() > 1 else np.ones(N_SIGNALS)
    scale = np.where(scale > 1e-12, scale, 1.0)
    block = blocks(episode, t, bounds, settings.block_rows)
    return Dataset(qpos, qvel, real.actions, target, real.observations, real.rewards, episode, t, block,
                   split_units(episode, block, len(bounds), settings.min_episodes), valid, real.has_state, scale,
                   bounds, state_obs, settings)


def split_units(episode: np.ndarray, block: np.ndarray, episodes: int, min_episodes: int) -> np.ndarray:
    """[N] the unit of each row for the fit / held-out split and the SEs: its episode, or, in a file of fewer
    than ``2 * min_episodes`` episodes (one or a few long recordings, which could not be split by episode),
    its block."""
    return block if episodes < 2 * min_episodes else episode


def split_by_blocks(data: Dataset) -> bool:
    """Whether the split and the SEs use blocks of long episodes, not whole episodes (:func:`split_units`)."""
    return len(data.bounds) < 2 * data.settings.min_episodes


def blocks(episode: np.ndarray, t: np.ndarray, bounds: list[tuple[int, int]], rows: int) -> np.ndarray:
    """[N] the block of each row: its episode cut into consecutive blocks of ``rows`` rows, the last block
    taking the remainder (so every block has at least ``rows`` rows, or the whole episode, and an episode
    shorter than ``2 * rows`` is one block). Numbered from 0 in row order."""
    lengths = np.array([b - a for a, b in bounds], dtype=int)
    per_episode = np.maximum(lengths // rows, 1)
    block = np.minimum(t // rows, per_episode[episode] - 1)
    first = np.concatenate([[0], np.cumsum(per_episode)[:-1]])  # each episode's first block number
    return first[episode] + block


def sample_units(data: Dataset, rows: np.ndarray, limit: int, seed: int = 0) -> np.ndarray:
    """``rows`` (whole split units) cut to about ``limit`` rows: whole units in a seeded order until the
    limit is reached; ``rows`` themselves when they are no more."""
    if len(rows) <= limit:
        return rows
    units, counts = np.unique(data.unit[rows], return_counts=True)
    order = np.random.default_rng([seed, 5]).permutation(len(units))
    enough = int(np.searchsorted(np.cumsum(counts[order]), limit)) + 1
    return rows[np.isin(data.unit[rows], units[order[:enough]])]


def recorded_step(data: Dataset) -> float | None:
    """The control step (s) the recorded observations move by: the least-squares time that turns each row's mean
    velocity (this and the next observation's, trapezoidal) into its change of position, over the observed
    positions (height, torso and joint angles) and their velocities; rows with a clipped velocity left out.
    None without such rows. The kit's and Gymnasium's Hopper give 0.008 s (4 physics steps of 0.002 s);
    data recorded at another rate are replayed with the wrong step and show a gap no effect explains."""
    obs, nxt = data.observations, data.target
    clipped = VELOCITY_CLIP - 1e-9
    rows = (np.abs(obs[:, 5:]) < clipped).all(axis=1) & (np.abs(nxt[:, 5:]) < clipped).all(axis=1)
    moved = nxt[rows, :5] - obs[rows, :5]
    velocity = 0.5 * (obs[rows, 6:] + nxt[rows, 6:])  # observation 5 is vx: its position, x, is not observed
    power = float((velocity * velocity).sum())
    return float((moved * velocity).sum() / power) if power > 0 else None


def step_caution(step: float | None, tolerance: float = DataSettings.step_tolerance) -> str | None:
    """A caution when :func:`recorded_step` differs from the simulator's control step by more than the share
    ``tolerance``."""
    if step is None or abs(step / CONTROL_DT - 1) <= tolerance:
        return None
    return (f"the recorded positions move as if each step lasted {step:.4f} s, not the simulator's {CONTROL_DT} s "
            f"({FRAME_SKIP} physics steps): resample the data to that rate, or the replay is not of the same motion")


def split_episodes(data: Dataset, seed: int = 0,
                   heldout_fraction: float = DiagnosisConfig.heldout_fraction) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of the fitting and held-out parts: whole split units (episodes, or blocks of a few long
    ones: :func:`split_units`), in a seeded random order, until the held-out part has ``heldout_fraction``
    of the valid rows. DataError when the file is too short."""
    starts = np.flatnonzero(np.diff(data.unit, prepend=-1))  # units are runs of consecutive rows
    bounds = list(zip(starts, np.append(starts[1:], len(data))))
    n_units = len(bounds)
    n_valid = int(data.valid.sum())
    min_units, min_rows = data.settings.min_episodes, data.settings.min_rows
    what = "blocks" if split_by_blocks(data) else "episodes"
    need = (f"at least {2 * min_units} episodes (or, from fewer and longer ones, "
            f"{2 * min_units} blocks of {data.settings.block_rows} rows) and {min_rows} usable transitions "
            "in each part")
    if n_units < 2 * min_units or n_valid < 2 * min_rows:
        raise DataError(
            f"too short to split into fitting and held-out parts: {len(data)} transitions "
            f"({n_valid} usable) in {len(data.bounds)} episodes; need {need}"
        )
    order = np.random.default_rng(seed).permutation(n_units)
    valid_per_unit = np.array([data.valid[a:b].sum() for a, b in bounds])
    held, count = [], 0
    for k in order:
        if count >= heldout_fraction * n_valid and len(held) >= min_units:
            break
        held.append(k)
        count += valid_per_unit[k]
    held_set = set(int(k) for k in held)
    fit_units = [k for k in range(n_units) if k not in held_set]
    rows = lambda units: np.concatenate([np.arange(*bounds[k]) for k in sorted(units)])  # noqa: E731
    fit_rows, held_rows = rows(fit_units), rows(held_set)
    fit_rows, held_rows = fit_rows[data.valid[fit_rows]], held_rows[data.valid[held_rows]]
    if len(fit_units) < min_units or len(fit_rows) < min_rows or len(held_rows) < min_rows:
        raise DataError(
            f"too short to split into fitting and held-out parts: {len(data)} transitions in {n_units} "
            f"{what} give {len(fit_rows)} fitting and {len(held_rows)} held-out usable transitions; need {need}"
        )
    return fit_rows, held_rows
