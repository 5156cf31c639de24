"""Reading ``.rrd`` files back (:func:`read_recording`, with Rerun's own reader), and what works on the
episodes read: :func:`summarize_recording`, :func:`compare_recordings` (their export as transitions is
:mod:`dr_bench.transitions.recordings`)."""

from __future__ import annotations

import json
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.extras import needs_extra
from dr_bench.recording.episode import ACTION_NAMES, OBSERVATION_NAMES, QPOS_NAMES, RecordedEpisode
from dr_bench.recording.writer import FORMAT

try:  # the rerun extra (rerun-sdk, which brings pyarrow)
    import pyarrow as pa
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader
except ImportError:  # not installed: reading a recording says so
    pa = pc = RrdReader = None

_INFO_ENTITY = re.compile(r"^/?(?P<root>.+)/episode_info$")
_FORMAT_FAMILY = FORMAT.rsplit("/", 1)[0] + "/"  # any version of the format is read


# --------------------------------------------------------------------------------------- reading
def _open_reader(path: Path):
    """Rerun's reader for ``path``, or a one-line ValueError naming the file and the problem."""
    if RrdReader is None:
        raise ValueError(needs_extra("reading a Rerun recording (.rrd)", "rerun"))
    if not path.exists():
        raise ValueError(f"recording {path} does not exist")
    if not path.is_file():
        raise ValueError(f"recording {path} is not a file")
    with open(path, "rb") as handle:
        head = handle.read(4)
    if len(head) < 4:
        raise ValueError(f"recording {path} is empty or truncated ({path.stat().st_size} bytes)")
    if not head.startswith(b"RR"):
        raise ValueError(f"{path} is not a Rerun .rrd file (it starts with {head!r}, not Rerun's 'RRF2' header)")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reader = RrdReader(path)
    except (RuntimeError, ValueError, OSError) as exc:
        raise ValueError(f"recording {path} is truncated or damaged: {_one_line(exc)}") from None
    if any("no footer" in str(w.message) for w in caught):
        raise ValueError(f"recording {path} is truncated: it has no footer (the writing command was killed "
                         "or the file was cut); record it again")
    return reader


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _entity(path: str) -> str:
    return path.lstrip("/")


def _scalar_rows(batch) -> tuple[np.ndarray, np.ndarray]:
    steps = batch.column(batch.schema.get_field_index("step")).to_numpy()
    column = batch.column(batch.schema.get_field_index("Scalars:scalars"))
    if isinstance(column, pa.ChunkedArray):
        column = column.combine_chunks()
    width = pc.list_value_length(column).to_numpy(zero_copy_only=False)
    values = column.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
    if len(width) and not (width == width[0]).all():
        raise ValueError("scalar rows of varying width")
    return steps, values.reshape(len(steps), int(width[0]) if len(width) else 0)


def read_recording(path: str | Path) -> list[RecordedEpisode]:
    """Every episode in the ``.rrd`` file (all recordings, roots and episodes, in that order).

    A missing, truncated (no footer) or foreign file, or one not written by :class:`RerunRecorder`,
    raises a ValueError whose one line names the file and the problem.
    """
    path = Path(path)
    reader = _open_reader(path)
    episodes: list[RecordedEpisode] = []
    try:
        entries = reader.recordings()
        for entry in entries:
            episodes.extend(_read_store(reader, entry))
    except (RuntimeError, OSError) as exc:
        raise ValueError(f"{path} could not be read: {_one_line(exc)}") from None
    except (KeyError, IndexError) as exc:
        raise ValueError(f"{path} is not a dr-bench recording (malformed entity {exc})") from None
    except _Damaged as exc:
        raise ValueError(f"recording {path}: {exc}") from None
    if not episodes:
        raise ValueError(f"{path} holds no dr-bench episodes (not written by dr-bench's RerunRecorder)")
    return episodes


def _read_store(reader: RrdReader, entry) -> list[RecordedEpisode]:
    """The episodes of one recording in the file: its info rows say where each lies on the step timeline."""
    infos, series = _scan_store(reader, entry)
    windows = _SeriesWindows(series)
    return [_episode_at(windows, root, k, info, entry) for (root, k), info in sorted(infos.items())]


def _scan_store(reader: RrdReader, entry):
    """(root, episode) -> its info row, and entity -> its scalar chunks as (steps, values) pairs."""
    infos: dict[tuple[str, int], dict[str, Any]] = {}
    series: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in reader.store(store=entry).stream():
        if chunk.is_static:
            continue
        entity = _entity(chunk.entity_path)
        batch = chunk.to_record_batch()
        names = batch.schema.names
        match = _INFO_ENTITY.match(entity)
        if match and "format" in names:
            columns = {field.name: batch.column(i).to_pylist() for i, field in enumerate(batch.schema)
                       if (field.metadata or {}).get(b"rerun:kind") == b"data"}
            for r in range(batch.num_rows):
                row = {k: (v[r][0] if isinstance(v[r], list) and len(v[r]) == 1 else v[r]) for k, v in columns.items()}
                if str(row.get("format", "")).startswith(_FORMAT_FAMILY):
                    infos[(match["root"], int(row["episode_index"]))] = row
        elif "Scalars:scalars" in names and "step" in names:
            series.setdefault(entity, []).append(_scalar_rows(batch))
    return infos, series


class _SeriesWindows:
    """Each entity's scalar rows merged in step order, cut into an episode's window of steps."""

    def __init__(self, series: dict[str, list[tuple[np.ndarray, np.ndarray]]]) -> None:
        self.merged: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for entity, parts in series.items():
            steps = np.concatenate([s for s, _ in parts])
            values = np.concatenate([v for _, v in parts])
            order = np.argsort(steps, kind="stable")
            self.merged[entity] = (steps[order], values[order])

    def __contains__(self, entity: str) -> bool:
        return entity in self.merged

    def __call__(self, entity: str, start: int, count: int) -> np.ndarray:
        steps, values = self.merged[entity]
        lo = np.searchsorted(steps, start)
        got = values[lo:lo + count]
        if len(got) != count or (count and (steps[lo] != start or steps[lo + count - 1] != start + count - 1)):
            raise ValueError(f"recording entity {entity} is missing steps {start}..{start + count - 1}")
        return got


def _episode_at(window: _SeriesWindows, root: str, k: int, info: dict[str, Any], entry) -> RecordedEpisode:
    t, offset = int(info["steps"]), int(info["step_offset"])
    terms = [name for name in str(info.get("reward_terms", "")).split(",") if name]
    has_obs = bool(info.get("has_observations")) and f"{root}/observation" in window
    episode = RecordedEpisode(
        qpos=window(f"{root}/qpos", offset, t + 1), qvel=window(f"{root}/qvel", offset, t + 1),
        actions=window(f"{root}/action", offset, t) if t else np.zeros((0, 3)),
        rewards=window(f"{root}/reward", offset + 1, t)[:, 0] if t else np.zeros(0),
        reward_terms={name: window(f"{root}/reward_terms/{name}", offset + 1, t)[:, 0] for name in terms} if t else {},
        observations=window(f"{root}/observation", offset, t + 1) if has_obs else None,
        domain=json.loads(info["domain_json"]), effects=json.loads(info["effects_json"]),
        episode=k, dt=float(info["dt"]), terminated=bool(info["terminated"]), truncated=bool(info["truncated"]),
        meta=json.loads(info.get("meta_json") or "{}"),
        root=root, recording_id=entry.recording_id, application_id=entry.application_id, step_offset=offset,
    )
    stored = info.get("sha256")  # recordings made before checksums have none
    texts = [info["domain_json"], info["effects_json"], info.get("meta_json") or "{}"]
    if stored is not None and episode.sha256(texts, has_obs) != stored:
        raise _Damaged(f"episode {k} of root {root!r} does not match the checksum recorded with it: the file was "
                       "changed or damaged after it was written; record it again")
    return episode


class _Damaged(ValueError):
    """An episode whose data decode but do not match their checksum (read_recording names the file)."""


def summarize_recording(path: str | Path) -> dict[str, Any]:
    """What ``dr-bench inspect`` prints: per recording and root, episodes, steps, returns, parameters."""
    episodes = read_recording(path)
    recordings: dict[str, dict[str, Any]] = {}
    for ep in episodes:
        rec = recordings.setdefault(ep.recording_id, {"recording_id": ep.recording_id,
                                                      "application_id": ep.application_id, "roots": {}})
        rec["roots"].setdefault(ep.root, []).append(ep)
    out = {"file": str(path), "bytes": Path(path).stat().st_size, "recordings": []}
    for rec in recordings.values():
        roots = []
        for root, eps in rec["roots"].items():
            returns = np.array([e.episode_return for e in eps])
            lengths = np.array([e.length for e in eps])
            domains = {json.dumps(e.domain, sort_keys=True) for e in eps}
            effects = {json.dumps(e.effects, sort_keys=True) for e in eps}
            roots.append({
                "root": root, "episodes": len(eps), "steps": int(lengths.sum()),
                "length_mean": float(lengths.mean()), "length_min": int(lengths.min()), "length_max": int(lengths.max()),
                "return_mean": float(returns.mean()), "return_std": float(returns.std()),
                "return_min": float(returns.min()), "return_max": float(returns.max()),
                "terminated": int(sum(e.terminated for e in eps)), "truncated": int(sum(e.truncated for e in eps)),
                "domain": eps[0].domain if len(domains) == 1 else f"{len(domains)} different domains",
                "effects": eps[0].effects if len(effects) == 1 else f"{len(effects)} different effect sets",
                "meta": eps[0].meta,
            })
        out["recordings"].append({"recording_id": rec["recording_id"], "application_id": rec["application_id"],
                                  "roots": roots})
    return out


# ---------------------------------------------------------------------------- comparing, exporting
def _episodes(source: str | Path | Sequence[RecordedEpisode]) -> list[RecordedEpisode]:
    return read_recording(source) if isinstance(source, (str, Path)) else list(source)


def _of_root(episodes: list[RecordedEpisode], root: str | None, which: str) -> list[RecordedEpisode]:
    if root is None:
        return episodes
    chosen = [e for e in episodes if e.root == root]
    if not chosen:
        roots = ", ".join(sorted({e.root for e in episodes})) or "none"
        raise ValueError(f"the {which} recording has no root {root!r}; its roots: {roots}")
    return chosen


def _pair_episodes(a: list[RecordedEpisode], b: list[RecordedEpisode], root_a: str | None, root_b: str | None):
    a, b = _of_root(a, root_a, "first"), _of_root(b, root_b, "second")
    roots_a, roots_b = {e.root for e in a}, {e.root for e in b}
    if roots_a == roots_b:
        by_b = {e.key: e for e in b}
        pairs = [(e, by_b[e.key]) for e in a if e.key in by_b]
        keys_a = {e.key for e in a}
        unmatched = [e.key for e in a if e.key not in by_b] + [e.key for e in b if e.key not in keys_a]
    elif len(roots_a) == 1 and len(roots_b) == 1:  # one root each, named differently: match episode numbers
        by_b = {e.episode: e for e in b}
        pairs = [(e, by_b[e.episode]) for e in a if e.episode in by_b]
        eps_a = {e.episode for e in a}
        unmatched = [e.key for e in a if e.episode not in by_b] + [e.key for e in b if e.episode not in eps_a]
    else:
        raise ValueError(f"the recordings hold different roots ({', '.join(sorted(roots_a))} against "
                         f"{', '.join(sorted(roots_b))}); pick one of each to compare")
    return pairs, unmatched


def compare_recordings(a: str | Path | Sequence[RecordedEpisode], b: str | Path | Sequence[RecordedEpisode],
                       root_a: str | None = None, root_b: str | None = None) -> dict[str, Any]:
    """How two recordings' trajectories differ: episodes paired by (root, episode) (by episode number
    when each has one root), each pair cut to its shorter length; per signal (``qpos.thigh``,
    ``action.foot``, ``reward``, ...) the max and mean absolute difference over the aligned steps."""
    pairs, unmatched = _pair_episodes(_episodes(a), _episodes(b), root_a, root_b)
    if not pairs:
        raise ValueError("the two recordings have no episode in common to compare")
    diffs: dict[str, list[np.ndarray]] = {}

    def add(name: str, x: np.ndarray, y: np.ndarray) -> None:
        diffs.setdefault(name, []).append(np.abs(x - y))

    per_episode = []
    for ea, eb in pairs:
        t = min(ea.length, eb.length)
        for i, name in enumerate(QPOS_NAMES):
            add(f"qpos.{name}", ea.qpos[: t + 1, i], eb.qpos[: t + 1, i])
            add(f"qvel.{name}", ea.qvel[: t + 1, i], eb.qvel[: t + 1, i])
        for i, name in enumerate(ACTION_NAMES):
            add(f"action.{name}", ea.actions[:t, i], eb.actions[:t, i])
        add("reward", ea.rewards[:t], eb.rewards[:t])
        for term in sorted(set(ea.reward_terms) & set(eb.reward_terms)):
            add(term, ea.reward_terms[term][:t], eb.reward_terms[term][:t])
        if ea.observations is not None and eb.observations is not None:
            for i, name in enumerate(OBSERVATION_NAMES):
                add(f"observation.{name}", ea.observations[: t + 1, i], eb.observations[: t + 1, i])
        per_episode.append({"root_a": ea.root, "root_b": eb.root, "episode": ea.episode, "steps_compared": t,
                            "length_a": ea.length, "length_b": eb.length, "return_a": ea.episode_return,
                            "return_b": eb.episode_return,
                            "qpos_max_abs": float(np.abs(ea.qpos[: t + 1] - eb.qpos[: t + 1]).max())})
    signals = {}
    for name, parts in diffs.items():
        values = np.concatenate(parts)
        values = values[np.isfinite(values)]
        signals[name] = {"max_abs": float(values.max()) if values.size else 0.0,
                         "mean_abs": float(values.mean()) if values.size else 0.0, "samples": int(values.size)}
    return {"pairs": len(pairs), "unmatched": [list(k) for k in unmatched], "signals": signals,
            "episodes": per_episode,
            "identical": all(s["max_abs"] == 0.0 for s in signals.values())
            and all(e["length_a"] == e["length_b"] for e in per_episode)}
