"""Writing ``.rrd`` files: :class:`RerunRecorder`, and the link geometry it logs (capsules posed by the
planar forward kinematics of qpos). The layout of a recording is in :mod:`dr_bench.recording`."""

from __future__ import annotations

import errno
import json
import os
import re
import uuid
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from backends import mjcf
from backends.base import HOPPER_ASSET
from dr_bench.extras import needs_extra
from dr_bench.io import temp_file_beside
from dr_bench.recording.episode import ACTION_NAMES, OBSERVATION_NAMES, QPOS_NAMES, QVEL_NAMES, EpisodeLog

try:
    import rerun as rr
except ImportError:  # the rerun extra is not installed: a recorder says so when it is made
    rr = None

APP_ID = "dr-bench"
FORMAT = "dr-bench-recording/1"
LINKS = ("torso", "thigh", "leg", "foot")
#: link colours per well-known root (others get the first)
ROOT_COLORS = {"real": (230, 140, 40), "sim_before": (70, 120, 220), "sim_after": (60, 180, 90)}
DEFAULT_COLOR = (204, 153, 102)


# ------------------------------------------------------------------------ geometry and kinematics
def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions, broadcast over leading axes."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack((aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw), axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx), axis=-1)


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v by (w, x, y, z) quaternions q (broadcast)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


@lru_cache(maxsize=1)
def _hopper_model():  # the asset, read once
    return mjcf.load(HOPPER_ASSET)


def link_capsules() -> dict[str, dict[str, Any]]:
    """Each link's capsule in its body frame, from the asset: radius, length (between the cap centres),
    start (centre of one cap) and quat (w, x, y, z; the capsule runs along its local +z from start)."""
    out = {}
    for name in LINKS:
        body = _hopper_model().body(name)
        geom = next(g for g in body.geoms if g.type == "capsule")
        radius, half = geom.size[:2]
        start = geom.pos + _qrot(geom.quat, np.array([0.0, 0.0, -half]))
        out[name] = {"radius": float(radius), "length": 2.0 * float(half), "start": start, "quat": geom.quat.copy()}
    return out


def link_poses(qpos: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World pose of each link's body frame for states qpos [..., 6]: (position [..., 3], quaternion
    [..., 4] as (w, x, y, z)), as MuJoCo's ``xpos`` / ``xquat``. The hopper moves in the x-z plane:
    slides along x and z, hinges about y, each joint applied about its anchor from the asset."""
    model = _hopper_model()
    qpos = np.asarray(qpos, dtype=np.float64)
    lead = qpos.shape[:-1]
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    index = 0
    for body in model.bodies:
        if body.parent is None:
            pos, quat = np.zeros(lead + (3,)), np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), lead + (4,))
        else:
            pos, quat = poses[body.parent]
        pos = pos + _qrot(quat, np.broadcast_to(body.pos, lead + (3,)))
        for joint in body.joints:
            q = qpos[..., index] - joint.ref
            index += 1
            if joint.type == "slide":
                pos = pos + _qrot(quat, q[..., None] * joint.axis)
            else:
                anchor = np.broadcast_to(joint.pos, lead + (3,))
                world_anchor = pos + _qrot(quat, anchor)
                half = q[..., None] / 2.0
                turn = np.concatenate((np.cos(half), np.sin(half) * joint.axis), axis=-1)
                quat = _qmul(quat, turn)
                pos = world_anchor - _qrot(quat, anchor)
        poses[body.name] = (pos, quat)
    return {name: poses[name] for name in LINKS}


# --------------------------------------------------------------------------------------- writing
def _json_default(value: Any) -> Any:
    return value.item() if hasattr(value, "item") else str(value)


def _dumps(value: Any, cache: dict[int, tuple[Any, str]]) -> str:
    """JSON text of a value (numpy scalars as numbers); ``cache`` skips dicts shared by many episodes."""
    hit = cache.get(id(value))
    if hit is not None and hit[0] is value:
        return hit[1]
    text = json.dumps(value, default=_json_default)
    cache[id(value)] = (value, text)
    return text


def _flat_numbers(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flat_numbers(f"{prefix}.{k}", v, out)
    elif isinstance(value, (bool, int, float, str)):
        out[prefix] = value


class RerunRecorder:
    """Writes episodes to one ``.rrd`` file; use as a context manager (or call :meth:`close`).

    ``log_episode`` keeps the episode; the data are sent, as columns, and the file renamed into place
    when the recorder closes. ``root`` selects the entity root; each (root, episode) may be logged once.
    """

    def __init__(self, path: str | Path, app_id: str = APP_ID, recording_id: str | None = None) -> None:
        if rr is None:
            raise ValueError(needs_extra("writing a Rerun recording (.rrd)", "rerun"))
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise ValueError(f"recording file {self.path} must end in .rrd")
        if self.path.is_dir():
            raise ValueError(f"recording file {self.path} is a folder")
        self.app_id = app_id
        self.recording_id = recording_id or str(uuid.uuid4())
        self._episodes: dict[tuple[str, int], EpisodeLog] = {}
        self._closed = False
        self.bytes_written: int | None = None

    @staticmethod
    def open_or_none(path: str | Path | None, **kwargs: Any) -> RerunRecorder | None:
        """A recorder for ``path``, or None when no path is given (so callers can skip all buffering)."""
        return None if path is None else RerunRecorder(path, **kwargs)

    def __enter__(self) -> RerunRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(discard=exc_type is not None)

    @property
    def steps(self) -> int:
        return sum(log.length for log in self._episodes.values())

    def log_episode(self, log: EpisodeLog, root: str = "episodes") -> None:
        if self._closed:
            raise ValueError(f"recorder for {self.path} is closed")
        root = root.strip("/")
        if (not root or "episode_info" in root.split("/") or "//" in root
                or not re.fullmatch(r"[A-Za-z0-9_\-/]+", root)):
            raise ValueError(f"bad recording root {root!r}: use letters, digits, _ - and / (no 'episode_info' part)")
        key = (root, int(log.episode))
        if key in self._episodes:
            raise ValueError(f"episode {log.episode} under root {root!r} is already in {self.path}")
        self._episodes[key] = log

    def close(self, discard: bool = False) -> Path | None:
        """Send everything, close the stream and rename the file into place (or drop it: ``discard``)."""
        if self._closed:
            return None
        self._closed = True
        if discard:
            return None
        tmp_path = temp_file_beside(self.path)
        try:
            self._write(tmp_path)
            self.bytes_written = tmp_path.stat().st_size
            os.replace(tmp_path, self.path)
        except RuntimeError as exc:  # Rerun's sink reports a failed write so, naming neither file nor cause
            text = " ".join(str(exc).split())
            if "os error 28" in text or "No space left" in text:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path)) from None
            raise ValueError(f"recording {self.path} could not be written ({text})") from None
        finally:
            tmp_path.unlink(missing_ok=True)
        return self.path

    # -- the actual Rerun calls
    def _write(self, tmp_path: Path) -> None:
        offsets = self._step_offsets()
        with rr.RecordingStream(self.app_id, recording_id=self.recording_id, send_properties=True) as rec:
            rec.save(tmp_path)
            rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            if self._episodes:
                xs = np.concatenate([log.qpos[:, 0] for log in self._episodes.values()])
                lo, hi = float(xs.min()) - 1.0, float(xs.max()) + 1.0
                rec.log("floor", rr.Boxes3D(centers=[[(lo + hi) / 2, 0.0, -0.005]],
                                            half_sizes=[[(hi - lo) / 2, 0.5, 0.005]], colors=[(200, 220, 200)]),
                        static=True)
            for root in sorted({r for r, _ in self._episodes}):
                logs = [self._episodes[key] for key in sorted(self._episodes) if key[0] == root]
                _RootWriter(rec, root, logs, offsets).write()

    def _step_offsets(self) -> dict[int, int]:
        """Where each episode number starts on the step timeline: episode k gets the room of its
        longest root, so episode k of every root plays at the same time."""
        offsets: dict[int, int] = {}
        next_offset = 0
        for k in sorted({episode for _, episode in self._episodes}):
            offsets[k] = next_offset
            next_offset += 1 + max(log.length for (_, e), log in self._episodes.items() if e == k)
        return offsets


class _RootWriter:
    """The Rerun calls for one root's episodes: link poses, scalar series, one info row per episode."""

    def __init__(self, rec: rr.RecordingStream, root: str, logs: list[EpisodeLog], offsets: dict[int, int]) -> None:
        self.rec, self.root, self.logs, self.offsets = rec, root, logs, offsets
        self.states = self._timed([(log, np.arange(log.length + 1)) for log in logs])
        self.actions = self._timed([(log, np.arange(log.length)) for log in logs])
        self.rewards = self._timed([(log, np.arange(1, log.length + 1)) for log in logs])

    def write(self) -> None:
        qpos = np.concatenate([log.qpos for log in self.logs])
        self._links(qpos)
        self._series(qpos)
        self._episode_info()

    def _timed(self, rows: list[tuple[EpisodeLog, np.ndarray]]) -> list:
        steps = np.concatenate([self.offsets[log.episode] + t for log, t in rows])
        sim_time = np.concatenate([(self.offsets[log.episode] + t) * log.dt for log, t in rows])
        episode = np.concatenate([np.full(len(t), log.episode, dtype=np.int64) for log, t in rows])
        return [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=sim_time),
                rr.TimeColumn("episode", sequence=episode)]

    def _links(self, qpos: np.ndarray) -> None:
        color = ROOT_COLORS.get(self.root.rsplit("/", 1)[-1], DEFAULT_COLOR)
        poses = link_poses(qpos)
        for name, capsule in link_capsules().items():
            entity = f"{self.root}/robot/{name}"
            q = capsule["quat"]
            self.rec.log(entity, rr.Capsules3D(lengths=[capsule["length"]], radii=[capsule["radius"]],
                                               translations=[capsule["start"]],
                                               quaternions=[[q[1], q[2], q[3], q[0]]], colors=[color]), static=True)
            pos, quat = poses[name]
            self.rec.send_columns(entity, indexes=self.states, columns=rr.Transform3D.columns(
                translation=pos, quaternion=quat[:, [1, 2, 3, 0]]))

    def _scalars(self, entity: str, index: list, values: np.ndarray, names: Sequence[str] | None = None) -> None:
        if names is not None:
            self.rec.log(entity, rr.SeriesLines(names=list(names)), static=True)
        self.rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))

    def _series(self, qpos: np.ndarray) -> None:
        root, logs = self.root, self.logs
        self._scalars(f"{root}/qpos", self.states, qpos, QPOS_NAMES)
        self._scalars(f"{root}/qvel", self.states, np.concatenate([log.qvel for log in logs]), QVEL_NAMES)
        if all(log.observations is not None for log in logs):
            self._scalars(f"{root}/observation", self.states, np.concatenate([log.observations for log in logs]),
                          OBSERVATION_NAMES)
        if sum(log.length for log in logs):
            self._scalars(f"{root}/action", self.actions, np.concatenate([log.actions for log in logs]), ACTION_NAMES)
            self._scalars(f"{root}/reward", self.rewards, np.concatenate([log.rewards for log in logs]))
            for term in sorted(set().union(*(log.reward_terms for log in logs))):
                values = np.concatenate([log.reward_terms.get(term, np.full(log.length, np.nan)) for log in logs])
                self._scalars(f"{root}/reward_terms/{term}", self.rewards, values)
        running = np.concatenate([np.concatenate(([0.0], np.cumsum(log.rewards))) for log in logs])
        self._scalars(f"{root}/return", self.states, running)

    def _episode_info(self) -> None:
        """One row per episode, at its first step: read back by read_recording, shown by the viewer as
        the current episode's values. Shared domain and effects are also static values of the root."""
        infos = []
        cache: dict[int, tuple[Any, str]] = {}
        with_observations = all(log.observations is not None for log in self.logs)  # as _series logs them
        for log in self.logs:
            texts = [_dumps(value, cache) for value in (log.domain, log.effects, log.meta)]
            info = {
                "format": FORMAT, "episode_index": log.episode, "steps": log.length, "return": log.episode_return,
                "terminated": log.terminated, "truncated": log.truncated, "dt": log.dt,
                "step_offset": self.offsets[log.episode],
                "domain_json": texts[0], "effects_json": texts[1], "meta_json": texts[2],
                "sha256": log.sha256(texts, with_observations),
                "reward_terms": ",".join(sorted(log.reward_terms)),
                "has_observations": log.observations is not None,
            }
            _flat_numbers("domain", log.domain, info)
            _flat_numbers("effect", log.effects, info)
            infos.append(info)
        common = [k for k in infos[0] if all(k in i and type(i[k]) is type(infos[0][k]) for i in infos)]
        self.rec.send_columns(f"{self.root}/episode_info",
                              indexes=self._timed([(log, np.array([0])) for log in self.logs]),
                              columns=rr.AnyValues.columns(**{k: [i[k] for i in infos] for k in common}))
        for name, values in (("domain", [log.domain for log in self.logs]),
                             ("effects", [log.effects for log in self.logs])):
            flat: dict[str, Any] = {}
            _flat_numbers(name, values[0], flat)
            if flat and all(v == values[0] for v in values):
                self.rec.log(f"{self.root}/{name}", rr.AnyValues(**{k.split(".", 1)[1]: v for k, v in flat.items()}),
                             static=True)
