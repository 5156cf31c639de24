"""Transitions from Rerun recordings: the episodes of one root of an ``.rrd`` file as the kit's transitions
(``dr-bench inspect --export``), with the full state before and after every step and the recording's domain,
effects and provenance in the meta."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.envs.hopper import state_to_observation
from dr_bench.recording.episode import RecordedEpisode
from dr_bench.recording.reader import read_recording
from dr_bench.transitions.npz import Transitions, validate, write_transitions


def _observations(ep: RecordedEpisode) -> np.ndarray:
    if ep.observations is not None:
        return ep.observations
    return state_to_observation(ep.qpos, ep.qvel)


def export_transitions(path: str | Path, out_npz: str | Path, root: str | None = None) -> dict[str, Any]:
    """Write the recording's episodes (of one root) as a transitions file (see :mod:`dr_bench.transitions.npz`).

    An episode that neither terminated nor was truncated is closed with ``timeouts`` (the data end
    there). Empty episodes are skipped. Returns the file's meta."""
    data = recorded_transitions(path, root)
    write_transitions(out_npz, data)
    return data.meta


def recorded_transitions(path: str | Path, root: str | None = None) -> Transitions:
    """The recording's episodes (of one root) as checked transitions, as :func:`export_transitions` writes them."""
    chosen = _episodes_of_root(path, read_recording(path), root)
    arrays = _transition_arrays(chosen)
    return validate({**arrays, "meta": np.array(json.dumps(_export_meta(path, chosen)))}, source=str(path))


def _episodes_of_root(path: str | Path, episodes: list[RecordedEpisode], root: str | None) -> list[RecordedEpisode]:
    """The non-empty episodes of ``root`` (None: the file's only root)."""
    roots = sorted({e.root for e in episodes})
    if root is None:
        if len(roots) > 1:
            raise ValueError(f"{path} holds several roots ({', '.join(roots)}); choose one with root")
        root = roots[0]
    elif root not in roots:
        raise ValueError(f"{path} has no root {root!r}; its roots: {', '.join(roots)}")
    chosen = [e for e in episodes if e.root == root and e.length > 0]
    if not chosen:
        raise ValueError(f"{path}: root {root!r} has no steps to export")
    return chosen


def _transition_arrays(chosen: list[RecordedEpisode]) -> dict[str, np.ndarray]:
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (
        "observations", "actions", "next_observations", "rewards", "terminals", "timeouts",
        "infos/qpos", "infos/qvel", "infos/next_qpos", "infos/next_qvel")}
    for ep in chosen:
        t, obs = ep.length, _observations(ep)
        terminals = np.zeros(t, dtype=bool)
        timeouts = np.zeros(t, dtype=bool)
        terminals[-1] = ep.terminated
        timeouts[-1] = not ep.terminated
        for key, value in (("observations", obs[:-1]), ("actions", ep.actions), ("next_observations", obs[1:]),
                           ("rewards", ep.rewards), ("terminals", terminals), ("timeouts", timeouts),
                           ("infos/qpos", ep.qpos[:-1]), ("infos/qvel", ep.qvel[:-1]),
                           ("infos/next_qpos", ep.qpos[1:]), ("infos/next_qvel", ep.qvel[1:])):
            parts[key].append(value)
    return {k: np.concatenate(v) for k, v in parts.items()}


def _export_meta(path: str | Path, chosen: list[RecordedEpisode]) -> dict[str, Any]:
    domains = [e.domain for e in chosen]
    effects = [e.effects for e in chosen]
    meta = {
        "source": "dr-bench inspect --export", "recording": str(path), "root": chosen[0].root,
        "recording_ids": sorted({e.recording_id for e in chosen}), "episodes": len(chosen),
        "episode_numbers": [e.episode for e in chosen],
        "domain": domains[0] if all(d == domains[0] for d in domains) else None,
        "effects": effects[0] if all(x == effects[0] for x in effects) else None,
        "dt": chosen[0].dt, "return_mean": float(np.mean([e.episode_return for e in chosen])),
        **{k: v for k, v in chosen[0].meta.items() if k not in ("source", "domain", "effects", "reset_seed")},
    }
    if any("reset_seed" in e.meta for e in chosen):
        meta["reset_seeds"] = [e.meta.get("reset_seed") for e in chosen]
    if meta["domain"] is None:
        meta["domains"] = domains
    return meta
