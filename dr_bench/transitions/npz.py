"""Transitions files: one ``.npz`` of (state, action, next state) rows with D4RL's key names.

Keys (N rows; rows of one episode are consecutive and in time order, and an episode ends at a row
whose ``terminals`` or ``timeouts`` is true):

=========================  ===========  ====================================================
``observations``           [N, 11]      float, the env's observation before the step
``actions``                [N, 3]       float, the command sent
``next_observations``      [N, 11]      float, the observation after the step
``rewards``                [N]          float
``terminals``              [N] bool     the episode ended by the task's rules
``timeouts``               [N] bool     the episode was cut by the time limit (or the file ends)
``infos/qpos`` ...         [N, 6]       optional: full state before (``infos/qpos``, ``infos/qvel``)
``infos/next_qpos`` ...    [N, 6]       and after (``infos/next_qpos``, ``infos/next_qvel``) the step
``meta``                   0-d str      JSON: provenance (backend, domain, effects, policy, seed, ...)
=========================  ===========  ====================================================

Readers check all of it and name the first problem found; what a file declares is checked before it is
inflated (:mod:`dr_bench.archives`: at most 2 GiB, and 32 times the file's size past 32 MiB). D4RL: Fu
et al., "D4RL: Datasets for Deep Data-Driven Reinforcement Learning", 2020.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.archives import ArchiveError, read_npz
from dr_bench.io import atomic_write

OBS_DIM, ACT_DIM, STATE_DIM = 11, 3, 6
REQUIRED = ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts")
STATE_KEYS = ("infos/qpos", "infos/qvel", "infos/next_qpos", "infos/next_qvel")
#: a row's next observation and the following row's observation must agree within this (same episode)
CONTINUITY_TOL = 1e-6


@dataclass
class Transitions:
    """The arrays of a transitions file, checked. ``qpos`` etc. are None in observation-only files."""

    observations: np.ndarray
    actions: np.ndarray
    next_observations: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    qpos: np.ndarray | None = None
    qvel: np.ndarray | None = None
    next_qpos: np.ndarray | None = None
    next_qvel: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def has_state(self) -> bool:
        return self.qpos is not None

    def episode_bounds(self) -> list[tuple[int, int]]:
        """[start, stop) row ranges of the episodes, in file order."""
        ends = np.flatnonzero(self.terminals | self.timeouts) + 1
        starts = np.concatenate(([0], ends[:-1]))
        return list(zip(starts.tolist(), ends.tolist()))

    def episode_index(self) -> np.ndarray:
        """The episode number of each row."""
        index = np.empty(len(self), dtype=np.int64)
        for i, (a, b) in enumerate(self.episode_bounds()):
            index[a:b] = i
        return index

    def select(self, rows: np.ndarray) -> Transitions:
        """The given rows (e.g. some episodes) as a new Transitions; keep whole episodes to stay valid."""
        pick = (lambda a: None if a is None else a[rows])
        return Transitions(
            self.observations[rows], self.actions[rows], self.next_observations[rows], self.rewards[rows],
            self.terminals[rows], self.timeouts[rows], pick(self.qpos), pick(self.qvel), pick(self.next_qpos),
            pick(self.next_qvel), dict(self.meta),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        """The file's keys and arrays (without ``meta``)."""
        out = {
            "observations": self.observations, "actions": self.actions,
            "next_observations": self.next_observations, "rewards": self.rewards,
            "terminals": self.terminals, "timeouts": self.timeouts,
        }
        if self.has_state:
            out.update({"infos/qpos": self.qpos, "infos/qvel": self.qvel,
                        "infos/next_qpos": self.next_qpos, "infos/next_qvel": self.next_qvel})
        return out


def validate(arrays: Mapping[str, np.ndarray], source: str = "transitions") -> Transitions:
    """Check the arrays of a transitions file; a ValueError names the first problem."""
    for key in REQUIRED:
        if key not in arrays:
            raise ValueError(f"{source}: missing key {key!r} (a transitions file has {', '.join(REQUIRED)})")
    observations = np.asarray(arrays["observations"])
    if observations.ndim == 0:  # len() of a 0-d array is a TypeError
        raise ValueError(f"{source}: 'observations' is a single value (shape ()), expected (N, {OBS_DIM})")
    n = len(observations)
    if n == 0:
        raise ValueError(f"{source}: no transitions")
    shapes = {"observations": (n, OBS_DIM), "actions": (n, ACT_DIM), "next_observations": (n, OBS_DIM),
              "rewards": (n,), "terminals": (n,), "timeouts": (n,)}
    present_states = [k for k in STATE_KEYS if k in arrays]
    if present_states and len(present_states) != len(STATE_KEYS):
        missing = sorted(set(STATE_KEYS) - set(present_states))
        raise ValueError(f"{source}: has {present_states[0]!r} but not {missing[0]!r} (give all four state keys or none)")
    shapes.update({k: (n, STATE_DIM) for k in present_states})
    checked = {key: _checked_array(np.asarray(arrays[key]), key, shape, source) for key, shape in shapes.items()}
    _check_episodes(checked, source)
    return Transitions(
        checked["observations"], checked["actions"], checked["next_observations"], checked["rewards"],
        checked["terminals"], checked["timeouts"], checked.get("infos/qpos"), checked.get("infos/qvel"),
        checked.get("infos/next_qpos"), checked.get("infos/next_qvel"), _meta(arrays.get("meta"), source),
    )


def _checked_array(value: np.ndarray, key: str, shape: tuple[int, ...], source: str) -> np.ndarray:
    """One array of a transitions file at its expected shape: flags as booleans, the rest as finite floats."""
    n = shape[0]
    if value.ndim >= 1 and len(value) != n:  # the arrays disagree on the count: name the one that differs
        raise ValueError(f"{source}: {key!r} has {len(value)} rows but 'observations' has {n}")
    if value.shape != shape:
        raise ValueError(f"{source}: {key!r} has shape {value.shape}, expected {shape}")
    if key in ("terminals", "timeouts"):
        if value.dtype != bool:
            if not np.isin(value, (0, 1)).all():
                raise ValueError(f"{source}: {key!r} must be boolean")
            value = value.astype(bool)
        return value
    if not np.issubdtype(value.dtype, np.number) or np.issubdtype(value.dtype, np.complexfloating):
        raise ValueError(f"{source}: {key!r} must be real numbers, got dtype {value.dtype}")
    value = value.astype(np.float64)
    bad = ~np.isfinite(value)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{source}: {key!r} has a non-finite value (NaN or inf) at row {row}")
    return value


def _check_episodes(checked: Mapping[str, np.ndarray], source: str) -> None:
    """The last row ends an episode, and within an episode each row starts where the previous one
    ended (otherwise rows are out of order)."""
    done = checked["terminals"] | checked["timeouts"]
    if not done[-1]:
        raise ValueError(f"{source}: the last row ends no episode (its terminal or timeout must be true)")
    same_episode = ~done[:-1]
    pairs = [("observations", "next_observations")]
    if "infos/qpos" in checked:
        pairs += [("infos/qpos", "infos/next_qpos"), ("infos/qvel", "infos/next_qvel")]
    for now_key, next_key in pairs:
        now, before = checked[now_key][1:], checked[next_key][:-1]
        broken = same_episode & (np.abs(now - before) > CONTINUITY_TOL * (1 + np.abs(before))).any(axis=1)
        if broken.any():
            row = int(np.flatnonzero(broken)[0]) + 1
            raise ValueError(
                f"{source}: episode out of order at row {row}: its {now_key!r} is not row {row - 1}'s "
                f"{next_key!r}, and row {row - 1} ends no episode"
            )


def _meta(meta: np.ndarray | None, source: str) -> dict[str, Any]:
    """The file's provenance: its ``meta`` JSON string as a dict (empty when there is none)."""
    if meta is None:
        return {}
    try:
        return json.loads(str(np.asarray(meta).item()))
    except (json.JSONDecodeError, ValueError) as exc:
        raise ValueError(f"{source}: 'meta' is not a JSON string: {exc}") from None


def read_transitions(path: str | Path) -> Transitions:
    """Load and check a transitions file; ValueError (one line) naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"transitions file {path} does not exist")
    with open(path, "rb") as handle:
        magic = handle.read(6)
    if not magic.startswith(b"PK"):  # np.load takes anything else for a pickle and says so
        kind = "a single .npy array" if magic == b"\x93NUMPY" else "not a zip archive"
        raise ValueError(f"{path}: not a readable .npz transitions file ({kind}; dr-bench collect writes them)")
    try:
        arrays = read_npz(path, "transitions")  # sizes checked before anything is inflated
    except ArchiveError as exc:
        raise ValueError(f"{path}: not a readable .npz transitions file: it {exc}") from None
    return validate(arrays, source=str(path))


def write_transitions(path: str | Path, data: Transitions | Mapping[str, np.ndarray], meta: Mapping[str, Any] | None = None) -> Transitions:
    """Check and write a transitions file atomically; returns what was written."""
    if isinstance(data, Transitions):
        checked = validate({**data.arrays(), "meta": np.array(json.dumps(data.meta))})
        if meta:
            checked.meta = {**checked.meta, **meta}
    else:
        checked = validate(data)
        checked.meta = {**checked.meta, **(meta or {})}
    payload = {**checked.arrays(), "meta": np.array(json.dumps(checked.meta))}

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:  # a file object: np.savez would append ".npz" to a path
            np.savez_compressed(handle, **payload)

    atomic_write(path, write)
    return checked


#: the largest magnitude a Hopper's state reaches, generously: positions (m, rad; 1000 steps cover well under
#: 1 km) and velocities (m/s, rad/s). Beyond, the data are no motion a simulator can replay.
STATE_BOUNDS = {"qpos": 1e3, "next_qpos": 1e3, "qvel": 1e4, "next_qvel": 1e4, "observations": 1e4,
                "next_observations": 1e4}


def check_plausible(real: Transitions) -> None:
    """Refuse data no Hopper could have recorded (a non-finite value, or a state beyond
    :data:`STATE_BOUNDS`), naming the array and row (ValueError, one line): an engine fed them warns once per
    step and identifies nothing."""
    arrays = {"actions": real.actions, "rewards": real.rewards, **{k: getattr(real, k) for k in STATE_BOUNDS}}
    for key, values in arrays.items():
        if values is None:  # no state in observation-only data
            continue
        values = np.asarray(values, dtype=np.float64)
        bad = ~np.isfinite(values) | (np.abs(values) > STATE_BOUNDS.get(key, np.inf))
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            value = values.reshape(len(values), -1)[row][bad.reshape(len(values), -1)[row]][0]
            what = ("a non-finite value" if not np.isfinite(value)
                    else f"{value:.3g}, beyond the bound {STATE_BOUNDS[key]:g}")
            raise ValueError(f"the real data are too wild to identify anything: {key} holds {what} at row {row} (no "
                             "Hopper moves so); check the data")
