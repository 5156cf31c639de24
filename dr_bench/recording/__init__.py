"""Rerun recordings of Hopper rollouts (``.rrd`` files), written and read back without a viewer.

Commands record with ``--rerun FILE.rrd``; any code can do the same without knowing Rerun::

    from dr_bench.recording import EpisodeBuffer, RerunRecorder

    with RerunRecorder("run.rrd") as recorder:          # nothing exists under run.rrd until the end
        for k in range(episodes):
            obs, _ = env.reset(seed=k)
            buffer = EpisodeBuffer.for_env(env, episode=k)   # domain and dt read from the env
            buffer.start(*env.unwrapped.state(), observation=obs)
            done = False
            while not done:
                action = policy(obs)
                obs, reward, terminated, truncated, info = env.step(action)
                buffer.add(action, reward, *env.unwrapped.state(), observation=obs, info=info)
                done = terminated or truncated
            recorder.log_episode(buffer.finish(terminated, truncated), root="episodes")

``EpisodeBuffer.add`` appends references to Python lists (a few microseconds a step; the arrays are
not copied, so pass ones that are not changed afterwards, as ``env.step`` and ``env.unwrapped.state()``
return); build buffers only when recording is on, e.g. ``recorder = RerunRecorder.open_or_none(path)``
(None without a path) and ``if recorder is not None:`` around the buffer calls, then
``recorder.close()`` in a ``finally`` (or ``close(discard=True)`` on an error). ``log_episode`` only
keeps the :class:`EpisodeLog`; everything is sent when the recorder closes, as columns
(``send_columns``: about a dozen calls per root for the whole run, not one per value), into a
temporary file beside the target that is renamed once Rerun has closed it, so a killed command leaves
no half-written ``.rrd`` under the final name. An exception inside the ``with`` block discards the
recording. A diagnosis logs the same episode numbers under the roots ``real``, ``sim_before`` and
``sim_after`` of one recorder (each root gets its own colour); an ``EpisodeLog`` can also be built
directly from arrays (``EpisodeLog(qpos=..., qvel=..., actions=..., rewards=..., ...)``).

Layout of a recording (``root`` is ``log_episode``'s argument; one recording may hold several roots,
e.g. a diagnosis's ``real``, ``sim_before`` and ``sim_after``):

- timelines ``step`` (sequence), ``sim_time`` (duration, ``step * dt``) and ``episode`` (sequence). The
  episodes of a root follow each other on ``step``: episode k occupies steps ``offset_k .. offset_k +
  T_k``, and the offsets are shared by all roots (each episode gets the room of its longest root), so
  episode k of ``real`` and of ``sim_after`` play at the same time, side by side in the 3D view;
- ``{root}/robot/{torso,thigh,leg,foot}``: one capsule per link (static ``Capsules3D``, sizes from the
  asset), posed every step by a ``Transform3D`` (world frame, z up; planar forward kinematics of qpos);
- ``{root}/qpos`` and ``{root}/qvel`` (6 series each, MuJoCo's order rootx, rootz, rooty, thigh, leg,
  foot), ``{root}/observation`` (11, when recorded), ``{root}/action`` (3, at the step it is applied),
  ``{root}/reward`` and ``{root}/reward_terms/{name}`` (at the step they are received),
  ``{root}/return`` (the running return, 0 at each episode's start): ``Scalars`` in float64, so a
  recording reads back exactly;
- ``{root}/episode_info``: ``AnyValues``, one row per episode at its first step: its domain parameters
  (``domain.NAME``), effects (``effect.NAME.KEY``), return, length, termination, dt and offset, and the
  same as JSON for reading back; ``{root}/domain`` and ``{root}/effects``: static ``AnyValues`` of the
  domain parameters and effects when all the root's episodes share them (the usual case).

:func:`read_recording` reads a file back into :class:`RecordedEpisode` objects (per recording, root
and episode) with Rerun's own reader (``rerun.chunk.RrdReader``, which needs only pyarrow);
:func:`compare_recordings` and :func:`export_transitions` work on them. Only rerun-sdk 0.41.0 is
supported: ``.rrd`` files are only readable by neighbouring SDK versions, so the version is pinned.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import time
import uuid
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.envs.hopper import CONTROL_DT, OBSERVATION_NAMES

APP_ID = "dr-bench"
FORMAT = "dr-bench-recording/1"
QPOS_NAMES = ("rootx", "rootz", "rooty", "thigh", "leg", "foot")
QVEL_NAMES = tuple(f"v{name}" for name in QPOS_NAMES)
ACTION_NAMES = ("thigh", "leg", "foot")
REWARD_TERMS = ("reward_forward", "reward_ctrl", "reward_survive")  # the env's info keys
LINKS = ("torso", "thigh", "leg", "foot")
#: link colours per well-known root (others get the first)
ROOT_COLORS = {"real": (230, 140, 40), "sim_before": (70, 120, 220), "sim_after": (60, 180, 90)}
DEFAULT_COLOR = (204, 153, 102)

_INFO_ENTITY = re.compile(r"^/?(?P<root>.+)/episode_info$")


# ------------------------------------------------------------------------------------------ episodes
@dataclass
class EpisodeLog:
    """One episode's arrays. T steps: states ``[T+1, 6]``, actions ``[T, 3]``, rewards ``[T]``."""

    qpos: np.ndarray  # [T+1, 6] MuJoCo's order: rootx, rootz, rooty, thigh, leg, foot
    qvel: np.ndarray  # [T+1, 6]
    actions: np.ndarray  # [T, 3]
    rewards: np.ndarray  # [T]
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)  # name -> [T]
    observations: np.ndarray | None = None  # [T+1, 11]
    domain: dict[str, Any] = field(default_factory=dict)  # domain parameters (static over the episode)
    effects: dict[str, Any] = field(default_factory=dict)  # unmodelled effects, {name: {key: value}}
    episode: int = 0
    dt: float = CONTROL_DT  # control step, s
    terminated: bool = False
    truncated: bool = False
    meta: dict[str, Any] = field(default_factory=dict)  # provenance (backend, policy, ...), JSON-able

    def __post_init__(self) -> None:
        self.qpos = np.asarray(self.qpos, dtype=np.float64)
        self.qvel = np.asarray(self.qvel, dtype=np.float64)
        self.actions = np.asarray(self.actions, dtype=np.float64).reshape(-1, len(ACTION_NAMES))
        self.rewards = np.asarray(self.rewards, dtype=np.float64).reshape(-1)
        self.reward_terms = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in self.reward_terms.items()}
        if self.observations is not None:
            self.observations = np.asarray(self.observations, dtype=np.float64)
        t = len(self.actions)
        expected = {"qpos": (self.qpos, (t + 1, 6)), "qvel": (self.qvel, (t + 1, 6)), "rewards": (self.rewards, (t,))}
        if self.observations is not None:
            expected["observations"] = (self.observations, (t + 1, len(OBSERVATION_NAMES)))
        expected.update({f"reward_terms[{k!r}]": (v, (t,)) for k, v in self.reward_terms.items()})
        for name, (value, shape) in expected.items():
            if value.shape != shape:
                raise ValueError(f"episode {self.episode}: {name} has shape {value.shape}, expected {shape} "
                                 f"for {t} steps")
        self.episode, self.dt = int(self.episode), float(self.dt)
        self.terminated, self.truncated = bool(self.terminated), bool(self.truncated)

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())


@dataclass(kw_only=True)
class RecordedEpisode(EpisodeLog):
    """An episode read back from a recording, with where it was found."""

    root: str
    recording_id: str = ""
    application_id: str = ""
    step_offset: int = 0

    @property
    def key(self) -> tuple[str, int]:
        return self.root, self.episode


class EpisodeBuffer:
    """Collects one episode step by step (cheap list appends); :meth:`finish` gives the EpisodeLog."""

    def __init__(self, episode: int = 0, domain: Mapping[str, Any] | None = None,
                 effects: Mapping[str, Any] | None = None, dt: float = CONTROL_DT,
                 meta: Mapping[str, Any] | None = None) -> None:
        self.episode, self.dt = int(episode), float(dt)
        self.domain, self.effects, self.meta = dict(domain or {}), dict(effects or {}), dict(meta or {})
        self._qpos: list[np.ndarray] = []
        self._qvel: list[np.ndarray] = []
        self._obs: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._infos: list[Mapping[str, Any]] = []

    @classmethod
    def for_env(cls, env: Any, episode: int = 0, effects: Mapping[str, Any] | None = None,
                meta: Mapping[str, Any] | None = None) -> EpisodeBuffer:
        """A buffer for the episode now starting in ``env`` (domain and control step read from it)."""
        base = env.unwrapped
        info = {"backend": getattr(base, "backend_name", None), **dict(meta or {})}
        return cls(episode, base.domain.as_dict(), effects, base.dt, info)

    def start(self, qpos: np.ndarray, qvel: np.ndarray, observation: np.ndarray | None = None) -> None:
        """The state after the reset."""
        if self._qpos:
            raise ValueError("EpisodeBuffer.start called twice; make one buffer per episode")
        self._qpos.append(np.array(qpos, dtype=np.float64))
        self._qvel.append(np.array(qvel, dtype=np.float64))
        if observation is not None:
            self._obs.append(np.array(observation, dtype=np.float64))

    def add(self, action: np.ndarray, reward: float, qpos: np.ndarray, qvel: np.ndarray,
            observation: np.ndarray | None = None, info: Mapping[str, Any] | None = None) -> None:
        """One step: the action applied, the reward received and the state (observation) after it.

        The arrays are kept as given, not copied (``finish`` stacks them): pass arrays that are not
        changed afterwards (``env.unwrapped.state()`` and ``env.step`` return fresh ones)."""
        self._actions.append(action)
        self._rewards.append(reward)
        self._qpos.append(qpos)
        self._qvel.append(qvel)
        if observation is not None:
            self._obs.append(observation)
        if info is not None:
            self._infos.append(info)  # reward terms are picked out at finish

    def __len__(self) -> int:
        return len(self._actions)

    def finish(self, terminated: bool = False, truncated: bool = False) -> EpisodeLog:
        if not self._qpos:
            raise ValueError("EpisodeBuffer.finish before start: no initial state")
        n = len(self._actions)
        infos = self._infos if len(self._infos) == n else []
        terms = {k: np.array([info[k] for info in infos], dtype=np.float64)
                 for k in REWARD_TERMS if infos and all(k in info for info in infos)}
        obs = np.array(self._obs, dtype=np.float64) if self._obs and len(self._obs) == n + 1 else None
        return EpisodeLog(
            qpos=np.array(self._qpos, dtype=np.float64), qvel=np.array(self._qvel, dtype=np.float64),
            actions=np.array(self._actions, dtype=np.float64) if n else np.zeros((0, len(ACTION_NAMES))),
            rewards=np.array(self._rewards, dtype=np.float64), reward_terms=terms, observations=obs,
            domain=self.domain, effects=self.effects, episode=self.episode, dt=self.dt,
            terminated=terminated, truncated=truncated, meta=self.meta,
        )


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
    from backends import mjcf
    from backends.base import HOPPER_ASSET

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
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        tmp_path = Path(tmp)
        try:
            self._write(tmp_path)
            os.chmod(tmp_path, 0o644)
            self.bytes_written = tmp_path.stat().st_size
            os.replace(tmp_path, self.path)
        finally:
            tmp_path.unlink(missing_ok=True)
        return self.path

    # -- the actual Rerun calls
    def _write(self, tmp_path: Path) -> None:
        import rerun as rr

        offsets: dict[int, int] = {}
        next_offset = 0
        for k in sorted({episode for _, episode in self._episodes}):
            offsets[k] = next_offset
            next_offset += 1 + max(log.length for (_, e), log in self._episodes.items() if e == k)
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
                self._write_root(rec, rr, root, logs, offsets)

    def _write_root(self, rec, rr, root: str, logs: list[EpisodeLog], offsets: dict[int, int]) -> None:
        def timed(rows: list[tuple[EpisodeLog, np.ndarray]]) -> list:
            steps = np.concatenate([offsets[log.episode] + t for log, t in rows])
            sim_time = np.concatenate([(offsets[log.episode] + t) * log.dt for log, t in rows])
            episode = np.concatenate([np.full(len(t), log.episode, dtype=np.int64) for log, t in rows])
            return [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=sim_time),
                    rr.TimeColumn("episode", sequence=episode)]

        states = timed([(log, np.arange(log.length + 1)) for log in logs])
        actions = timed([(log, np.arange(log.length)) for log in logs])
        rewards = timed([(log, np.arange(1, log.length + 1)) for log in logs])
        color = ROOT_COLORS.get(root.rsplit("/", 1)[-1], DEFAULT_COLOR)

        qpos = np.concatenate([log.qpos for log in logs])
        poses = link_poses(qpos)
        for name, capsule in link_capsules().items():
            entity = f"{root}/robot/{name}"
            q = capsule["quat"]
            rec.log(entity, rr.Capsules3D(lengths=[capsule["length"]], radii=[capsule["radius"]],
                                          translations=[capsule["start"]], quaternions=[[q[1], q[2], q[3], q[0]]],
                                          colors=[color]), static=True)
            pos, quat = poses[name]
            rec.send_columns(entity, indexes=states, columns=rr.Transform3D.columns(
                translation=pos, quaternion=quat[:, [1, 2, 3, 0]]))

        def scalars(entity: str, index: list, values: np.ndarray, names: Sequence[str] | None = None) -> None:
            if names is not None:
                rec.log(entity, rr.SeriesLines(names=list(names)), static=True)
            rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))

        scalars(f"{root}/qpos", states, qpos, QPOS_NAMES)
        scalars(f"{root}/qvel", states, np.concatenate([log.qvel for log in logs]), QVEL_NAMES)
        if all(log.observations is not None for log in logs):
            scalars(f"{root}/observation", states, np.concatenate([log.observations for log in logs]),
                    OBSERVATION_NAMES)
        if sum(log.length for log in logs):
            scalars(f"{root}/action", actions, np.concatenate([log.actions for log in logs]), ACTION_NAMES)
            scalars(f"{root}/reward", rewards, np.concatenate([log.rewards for log in logs]))
            terms = sorted(set().union(*(log.reward_terms for log in logs)))
            for term in terms:
                values = np.concatenate([log.reward_terms.get(term, np.full(log.length, np.nan)) for log in logs])
                scalars(f"{root}/reward_terms/{term}", rewards, values)
        running = np.concatenate([np.concatenate(([0.0], np.cumsum(log.rewards))) for log in logs])
        scalars(f"{root}/return", states, running)

        # One row per episode, at its first step: read back by read_recording, shown by the viewer as
        # the current episode's values. Shared domain and effects are also static values of the root.
        infos = []
        cache: dict[int, tuple[Any, str]] = {}
        for log in logs:
            info = {
                "format": FORMAT, "episode_index": log.episode, "steps": log.length, "return": log.episode_return,
                "terminated": log.terminated, "truncated": log.truncated, "dt": log.dt,
                "step_offset": offsets[log.episode],
                "domain_json": _dumps(log.domain, cache), "effects_json": _dumps(log.effects, cache),
                "meta_json": _dumps(log.meta, cache),
                "reward_terms": ",".join(sorted(log.reward_terms)),
                "has_observations": log.observations is not None,
            }
            _flat_numbers("domain", log.domain, info)
            _flat_numbers("effect", log.effects, info)
            infos.append(info)
        common = [k for k in infos[0] if all(k in i and type(i[k]) is type(infos[0][k]) for i in infos)]
        rec.send_columns(f"{root}/episode_info", indexes=timed([(log, np.array([0])) for log in logs]),
                         columns=rr.AnyValues.columns(**{k: [i[k] for i in infos] for k in common}))
        for name, values in (("domain", [log.domain for log in logs]), ("effects", [log.effects for log in logs])):
            flat: dict[str, Any] = {}
            _flat_numbers(name, values[0], flat)
            if flat and all(v == values[0] for v in values):
                rec.log(f"{root}/{name}", rr.AnyValues(**{k.split(".", 1)[1]: v for k, v in flat.items()}),
                        static=True)


# --------------------------------------------------------------------------------------- reading
def _open_reader(path: Path):
    """Rerun's reader for ``path``, or a one-line ValueError naming the file and the problem."""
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
    from rerun.chunk import RrdReader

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
    import pyarrow as pa
    import pyarrow.compute as pc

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
    if not episodes:
        raise ValueError(f"{path} holds no dr-bench episodes (not written by dr-bench's RerunRecorder)")
    return episodes


def _read_store(reader, entry) -> list[RecordedEpisode]:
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
                if str(row.get("format", "")).startswith("dr-bench-recording/"):
                    infos[(match["root"], int(row["episode_index"]))] = row
        elif "Scalars:scalars" in names and "step" in names:
            series.setdefault(entity, []).append(_scalar_rows(batch))

    merged: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for entity, parts in series.items():
        steps = np.concatenate([s for s, _ in parts])
        values = np.concatenate([v for _, v in parts])
        order = np.argsort(steps, kind="stable")
        merged[entity] = (steps[order], values[order])

    def window(entity: str, start: int, count: int) -> np.ndarray:
        steps, values = merged[entity]
        lo = np.searchsorted(steps, start)
        got = values[lo:lo + count]
        if len(got) != count or (count and (steps[lo] != start or steps[lo + count - 1] != start + count - 1)):
            raise ValueError(f"recording entity {entity} is missing steps {start}..{start + count - 1}")
        return got

    out = []
    for (root, k), info in sorted(infos.items()):
        t, offset = int(info["steps"]), int(info["step_offset"])
        terms = [name for name in str(info.get("reward_terms", "")).split(",") if name]
        has_obs = bool(info.get("has_observations")) and f"{root}/observation" in merged
        out.append(RecordedEpisode(
            qpos=window(f"{root}/qpos", offset, t + 1), qvel=window(f"{root}/qvel", offset, t + 1),
            actions=window(f"{root}/action", offset, t) if t else np.zeros((0, 3)),
            rewards=window(f"{root}/reward", offset + 1, t)[:, 0] if t else np.zeros(0),
            reward_terms={name: window(f"{root}/reward_terms/{name}", offset + 1, t)[:, 0] for name in terms} if t else {},
            observations=window(f"{root}/observation", offset, t + 1) if has_obs else None,
            domain=json.loads(info["domain_json"]), effects=json.loads(info["effects_json"]),
            episode=k, dt=float(info["dt"]), terminated=bool(info["terminated"]), truncated=bool(info["truncated"]),
            meta=json.loads(info.get("meta_json") or "{}"),
            root=root, recording_id=entry.recording_id, application_id=entry.application_id, step_offset=offset,
        ))
    return out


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


def _pair_episodes(a: list[RecordedEpisode], b: list[RecordedEpisode], root_a: str | None, root_b: str | None):
    if root_a is not None:
        a = [e for e in a if e.root == root_a]
    if root_b is not None:
        b = [e for e in b if e.root == root_b]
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


def _observations(ep: RecordedEpisode) -> np.ndarray:
    if ep.observations is not None:
        return ep.observations
    from dr_bench.envs.hopper import VELOCITY_CLIP

    return np.concatenate((ep.qpos[:, 1:], np.clip(ep.qvel, -VELOCITY_CLIP, VELOCITY_CLIP)), axis=1)


def export_transitions(path: str | Path, out_npz: str | Path, root: str | None = None) -> dict[str, Any]:
    """Write the recording's episodes (of one root) as a transitions file (see :mod:`dr_bench.rollout.transitions`).

    An episode that neither terminated nor was truncated is closed with ``timeouts`` (the data end
    there). Empty episodes are skipped. Returns the file's meta."""
    from dr_bench.rollout.transitions import write_transitions

    episodes = read_recording(path)
    roots = sorted({e.root for e in episodes})
    if root is None:
        if len(roots) > 1:
            raise ValueError(f"{path} holds several roots ({', '.join(roots)}); choose one with --root")
        root = roots[0]
    elif root not in roots:
        raise ValueError(f"{path} has no root {root!r}; its roots: {', '.join(roots)}")
    chosen = [e for e in episodes if e.root == root and e.length > 0]
    if not chosen:
        raise ValueError(f"{path}: root {root!r} has no steps to export")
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
    data = {k: np.concatenate(v) for k, v in parts.items()}
    domains = [e.domain for e in chosen]
    effects = [e.effects for e in chosen]
    meta = {
        "source": "dr-bench inspect --export", "recording": str(path), "root": root,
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
    write_transitions(out_npz, data, meta)
    return meta


# -------------------------------------------------------------------------------------- speed
def benchmark_overhead(model: str | Path, backend: str = "mujoco", domain: Any = "target", episodes: int = 50,
                       repeats: int = 5, seed: int = 0, workdir: str | Path | None = None) -> dict[str, Any]:
    """Time ``evaluate_model`` with and without a recording, interleaved, ``repeats`` times each.

    Both include env creation, model loading and the evaluation; the recorded one also buffers every
    step and writes and closes the ``.rrd``. Rerun is imported once before timing (the import itself
    is reported apart). Wall-clock and process CPU time (all threads, so Rerun's writer threads count)
    are both measured: on a shared machine the CPU ratio is the steadier one. Returns medians, ratios
    and the recording's size."""
    start = time.perf_counter()
    import rerun  # noqa: F401

    import_seconds = time.perf_counter() - start
    from dr_bench.training import evaluate_model

    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="dr-bench-bench-"))
    wall: dict[bool, list[float]] = {False: [], True: []}
    cpu: dict[bool, list[float]] = {False: [], True: []}
    sizes, steps = [], []
    evaluate_model(model, backend, domain, episodes, seed, rerun=work / "warmup.rrd")  # imports, caches
    for i in range(repeats):
        for record in ((False, True) if i % 2 == 0 else (True, False)):
            target = work / f"bench_{i}.rrd"
            t0, c0 = time.perf_counter(), time.process_time()
            result = evaluate_model(model, backend, domain, episodes, seed, rerun=target if record else None)
            wall[record].append(time.perf_counter() - t0)
            cpu[record].append(time.process_time() - c0)
            if record:
                sizes.append(target.stat().st_size)
                steps.append(int(round(result["length_mean"] * result["episodes"])))
                target.unlink()
    med = {k: float(np.median(v)) for k, v in (("wall_off", wall[False]), ("wall_on", wall[True]),
                                               ("cpu_off", cpu[False]), ("cpu_on", cpu[True]))}
    size, total_steps = float(np.median(sizes)), int(np.median(steps))
    return {
        "model": str(model), "backend": backend, "episodes": episodes, "repeats": repeats,
        "steps_per_evaluation": total_steps, "mean_episode_length": total_steps / episodes,
        "seconds_without_rerun": med["wall_off"], "seconds_with_rerun": med["wall_on"],
        "ratio": med["wall_on"] / med["wall_off"],
        "cpu_seconds_without_rerun": med["cpu_off"], "cpu_seconds_with_rerun": med["cpu_on"],
        "cpu_ratio": med["cpu_on"] / med["cpu_off"],
        "overhead_cpu_seconds": med["cpu_on"] - med["cpu_off"],
        "all_seconds_without": wall[False], "all_seconds_with": wall[True],
        "all_cpu_seconds_without": cpu[False], "all_cpu_seconds_with": cpu[True],
        "rerun_import_seconds": import_seconds,
        "recording_bytes": int(size), "bytes_per_1000_steps": size / max(total_steps, 1) * 1000.0,
        "rerun_sdk": _rerun_version(),
    }


def _rerun_version() -> str:
    import rerun

    return str(rerun.__version__)


__all__ = [
    "EpisodeBuffer", "EpisodeLog", "RecordedEpisode", "RerunRecorder", "benchmark_overhead",
    "compare_recordings", "export_transitions", "link_capsules", "link_poses", "read_recording",
    "summarize_recording",
]
