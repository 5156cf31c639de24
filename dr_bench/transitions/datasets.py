"""Transitions in two forms: the kit's ``.npz`` files (:mod:`dr_bench.transitions.npz`) and Minari
datasets (Farama's standard for offline RL data, https://minari.farama.org; the optional extra
``minari``). :func:`load_transitions` reads either; :func:`write_minari` writes the second.

A Minari dataset is a folder ``<dataset>/data`` holding ``metadata.json`` and the episodes (HDF5,
Minari's default format). It is named by a folder path or by its id ``namespace/name-vN`` (the
namespace is optional), which lives under ``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``).
Each episode stores its T + 1 observations and T actions, rewards, terminations and truncations, as
Minari does. What the kit adds goes where Minari keeps extras: the full state before each observation
in the episode's ``infos`` (``qpos``, ``qvel``, T + 1 rows each), each episode's reset seed in its
``seed``, and the Transitions' ``meta`` (domain parameters, effects, policy, command, ...) under the
dataset metadata key ``dr_bench``; the env that made the data (the kit's Hopper with the collection's
backend and domain, or the Gymnasium env collected) is the dataset's env spec, so that Minari's
``recover_environment`` makes it again. Reading such a dataset back gives the same arrays and meta; a
dataset made elsewhere (say ``minari.DataCollector`` around Gymnasium's ``Hopper-v5``) loads as
observations only, with its episodes' seeds in ``meta["reset_seeds"]``.

Within an episode the stored observations are shared by consecutive rows, so a row's
``next_observations`` comes back as the next row's ``observations`` (the readers accept rows that
differ by up to :data:`~dr_bench.transitions.npz.CONTINUITY_TOL`; the kit's collectors write them
equal).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import re
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from dr_bench import HOPPER_ENV_ID
from dr_bench.io import check_output_folder, folder_built_beside
from dr_bench.transitions.npz import (
    ACT_DIM, OBS_DIM, STATE_DIM, Transitions, read_transitions, validate, write_transitions,
)

#: the dataset metadata key that holds the Transitions' meta
META_KEY = "dr_bench"
#: Minari's default storage (minari/dataset/minari_storage.py, MinariStorage.new)
DATA_FORMAT = "hdf5"
#: the meta sources of the kit's own Hopper data (collection.collect, transitions.recordings.recorded_transitions)
_KIT_SOURCES = ("dr-bench collect", "dr-bench inspect --export")
INSTALL_HINT = "reading or writing Minari datasets needs the minari extra: pip install 'dr-bench[minari]'"
#: a dataset id with its version, as minari/dataset/minari_dataset.py's DATASET_ID_RE reads it (kept here
#: so that telling an id from a path needs no Minari)
DATASET_ID = re.compile(r"^(?:[-_\w][-_\w/]*[-_\w]+/)?[-_\w]+?-v\d+$")
_ID_NAME = re.compile(r"^[-_\w]+?-v\d+$")


def require_minari() -> Any:
    """The minari module; ValueError saying how to install it when it is missing."""
    try:
        import minari
    except ImportError:
        raise ValueError(INSTALL_HINT) from None
    return minari


def datasets_root() -> Path:
    """Where Minari keeps datasets by id: ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets`` (the rule of
    minari/storage/datasets_root_dir.py, read here without its side effect of making the folder)."""
    root = os.environ.get("MINARI_DATASETS_PATH")
    return Path(root) if root is not None else Path.home() / ".minari" / "datasets"


def is_dataset_id(text: str) -> bool:
    """``text`` reads as a Minari dataset id rather than a path: ``(namespace/)name-vN``, not starting
    like a path (``/``, ``.``, ``~``) and naming nothing that exists here."""
    return bool(DATASET_ID.match(text)) and not text.startswith(("/", ".", "~")) and not Path(text).exists()


# ----------------------------------------------------------------------------- reading
def load_transitions(source: str | Path) -> Transitions:
    """Transitions from an ``.npz`` file, a Minari dataset folder or a Minari dataset id; ValueError (one
    line) naming the source and the problem."""
    text = str(source)
    path = Path(text).expanduser()
    if path.is_dir():
        return read_minari(_data_folder(path))
    if not path.exists() and is_dataset_id(text):
        folder = datasets_root() / text / "data"
        if not folder.is_dir():
            raise ValueError(f"no Minari dataset {text!r} in {datasets_root()} (set MINARI_DATASETS_PATH to "
                             "look elsewhere, or give the dataset's folder)")
        return read_minari(folder, name=text)
    if not path.exists() and path.suffix != ".npz":
        raise ValueError(f"{text} does not exist (give a transitions file .npz, a Minari dataset folder or a Minari "
                         "dataset id namespace/name-vN)")
    return read_transitions(path)


def _data_folder(path: Path) -> Path:
    """The folder with a dataset's ``metadata.json``: ``path/data`` (Minari's layout) or ``path`` itself."""
    for folder in (path / "data", path):
        if (folder / "metadata.json").is_file():
            return folder
    raise ValueError(f"{path} is a folder but not a Minari dataset (no data/metadata.json in it)")


def read_minari(folder: str | Path, name: str | None = None) -> Transitions:
    """The transitions of the Minari dataset whose ``metadata.json`` is in ``folder``, checked like a
    transitions file. Its spaces must be Hopper's: observations (11,), actions (3,)."""
    minari = require_minari()
    source = name or str(folder)
    with _readable(source):
        dataset = minari.MinariDataset(str(folder))
    _check_spaces(dataset.observation_space, dataset.action_space, source)
    with _readable(source):
        episodes = list(dataset.iterate_episodes())
        seeds = [m.get("seed") for m in dataset.storage.get_episode_metadata(dataset.episode_indices)]
        metadata = dataset.storage.metadata
    arrays = _rows(episodes, source)
    kit_meta = metadata.get(META_KEY)
    if isinstance(kit_meta, dict):
        meta = kit_meta
    else:
        returns = [float(np.sum(e.rewards)) for e in episodes if len(e.rewards)]
        meta = {"source": "minari", "dataset_id": dataset.id, "episodes": len(returns),
                "return_mean": float(np.mean(returns)) if returns else 0.0,
                "return_std": float(np.std(returns)) if returns else 0.0}
        meta.update({k: metadata[k] for k in ("algorithm_name", "description") if k in metadata})
        if dataset.env_spec is not None:
            meta["env_id"] = dataset.env_spec.id
        if any(s is not None for s in seeds):
            meta["reset_seeds"] = [None if s is None else int(s) for e, s in zip(episodes, seeds) if len(e.rewards)]
    return validate({**arrays, "meta": np.array(json.dumps(meta))}, source=source)


@contextlib.contextmanager
def _readable(source: str) -> Iterator[None]:
    """Minari's errors on a broken dataset (its asserts, missing keys, unreadable files) as one ValueError line."""
    try:
        yield
    except ImportError as exc:  # h5py or pyarrow, which Minari imports for the dataset's format
        raise ValueError(f"{source}: {exc}") from None
    except (KeyError, AssertionError, OSError, TypeError, json.JSONDecodeError) as exc:
        why = f"{type(exc).__name__}: {exc}" if str(exc) else "its metadata or episodes fail Minari's own checks"
        raise ValueError(f"{source}: not a readable Minari dataset ({why})") from None
    except ValueError as exc:
        raise ValueError(f"{source}: not a readable Minari dataset ({exc})") from None


def _check_spaces(observation_space: spaces.Space, action_space: spaces.Space, source: str) -> None:
    shapes = [getattr(s, "shape", None) if isinstance(s, spaces.Box) else type(s).__name__
              for s in (observation_space, action_space)]
    if shapes != [(OBS_DIM,), (ACT_DIM,)]:
        raise ValueError(f"{source}: a Minari dataset with observations {shapes[0]} and actions {shapes[1]}; "
                         f"Hopper's are Box spaces of shape ({OBS_DIM},) and ({ACT_DIM},)")


def _rows(episodes: list[Any], source: str) -> dict[str, np.ndarray]:
    """The episodes as transition rows; the full state when every episode's ``infos`` has ``qpos`` and
    ``qvel`` of shape (T + 1, 6). An episode that ends with neither a termination nor a truncation is
    closed with ``timeouts`` (the data end there); empty episodes are skipped."""
    parts: dict[str, list[np.ndarray]] = {}
    with_state = [_state(e) is not None for e in episodes if len(e.rewards)]
    for episode in episodes:
        t = len(episode.rewards)
        if t == 0:
            continue
        obs = np.asarray(episode.observations)
        if obs.shape[:1] != (t + 1,):
            raise ValueError(f"{source}: episode {episode.id} has {obs.shape[:1]} observations for {t} steps "
                             f"(a Minari episode has one more observation than steps)")
        timeouts = np.asarray(episode.truncations, dtype=bool).copy()
        terminals = np.asarray(episode.terminations, dtype=bool)
        timeouts[-1] |= not terminals[-1]
        rows = {"observations": obs[:-1], "actions": episode.actions, "next_observations": obs[1:],
                "rewards": episode.rewards, "terminals": terminals, "timeouts": timeouts}
        if all(with_state):
            qpos, qvel = _state(episode)
            rows.update({"infos/qpos": qpos[:-1], "infos/qvel": qvel[:-1],
                         "infos/next_qpos": qpos[1:], "infos/next_qvel": qvel[1:]})
        for key, value in rows.items():
            parts.setdefault(key, []).append(np.asarray(value))
    if not parts:
        raise ValueError(f"{source}: no transitions (the Minari dataset has no steps)")
    return {k: np.concatenate(v) for k, v in parts.items()}


def _state(episode: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """The episode's (qpos, qvel) from its ``infos``, None when they are not there in Hopper's shape."""
    infos = episode.infos if isinstance(episode.infos, Mapping) else {}
    shape = (len(episode.rewards) + 1, STATE_DIM)
    qpos, qvel = infos.get("qpos"), infos.get("qvel")
    if qpos is None or qvel is None or np.shape(qpos) != shape or np.shape(qvel) != shape:
        return None
    return np.asarray(qpos), np.asarray(qvel)


# ----------------------------------------------------------------------------- writing
def minari_target(text: str | Path) -> tuple[Path, str]:
    """Where a dataset named ``text`` goes and its id, checked before any work (writes nothing): a
    dataset id goes under :func:`datasets_root`; a folder path keeps its name as id (``name-v0`` unless
    the name ends with ``-vN``). Refused: a folder that exists and is not empty, a file, a read-only place."""
    require_minari()
    text = str(text)
    if is_dataset_id(text):
        final, dataset_id = (datasets_root() / text).resolve(), text
    else:  # absolute: Minari's storage joins relative paths twice (MinariStorage.get_size)
        final = Path(text).expanduser().resolve()
        name = re.sub(r"[^-\w]", "_", final.name) or "dataset"
        dataset_id = name if _ID_NAME.match(name) else f"{name}-v0"
    if final.is_dir() and any(final.iterdir()):
        raise ValueError(f"Minari dataset {final} already exists (Minari datasets are not overwritten: choose "
                         "another name or version)")
    check_output_folder(final, "Minari dataset")
    return final, dataset_id


def write_minari(target: str | Path, data: Transitions) -> tuple[Path, str]:
    """Write ``data`` as a Minari dataset at ``target`` (a folder path or a dataset id, see
    :func:`minari_target`); returns its folder and id. The dataset is made in a hidden folder beside
    its place and renamed there when complete, so a failure leaves nothing."""
    minari = require_minari()
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_storage import MinariStorage

    final, dataset_id = minari_target(target)
    _check_room(final, data)
    namespace = dataset_id.rpartition("/")[0] if is_dataset_id(str(target)) else ""
    try:
        with folder_built_beside(final) as tmp:  # an empty folder there (checked) is replaced
            storage = MinariStorage.new(tmp / "data", observation_space=_box(OBS_DIM, np.inf),
                                        action_space=_box(ACT_DIM, 1.0), env_spec=_env_spec(data.meta),
                                        data_format=DATA_FORMAT)
            storage.update_metadata(_dataset_metadata(dataset_id, data, minari.__version__))
            storage.update_episodes(_episode_buffers(data, EpisodeBuffer))
            storage.update_episode_metadata(storage.apply(minari.EpisodeMetadataCallback()))
            if namespace:
                _make_namespace(namespace)
    except ImportError as exc:  # h5py, which Minari's HDF5 storage needs
        raise ValueError(f"{INSTALL_HINT} ({exc})") from None
    return final, dataset_id



def dataset_size(data: Transitions) -> int:
    """About how many bytes the Minari dataset of ``data`` takes on disk, on the generous side: its arrays (in
    float64) 1.5 times over, and 32 KiB per episode for HDF5's groups and headers (Minari's files of 1 to 200
    Hopper episodes measure 21-25 KiB per episode over their arrays) and 16 KiB for the metadata."""
    rows, episodes = len(data.rewards), len(data.episode_bounds())
    state = 2 * STATE_DIM if data.has_state else 0
    arrays = 8 * (rows * (OBS_DIM + ACT_DIM + 1 + state) + episodes * (OBS_DIM + state)) + 2 * rows
    return int(1.5 * arrays) + (32 << 10) * episodes + (16 << 10)


def _check_room(final: Path, data: Transitions) -> None:
    """Refuse a dataset its file system has no room for: h5py meets a full disk with errors and then a
    segmentation fault, which leaves its hidden folder behind."""
    need = dataset_size(data)
    existing = next(p for p in (final, *final.parents) if p.exists())
    free = shutil.disk_usage(existing).free
    if need > free:
        raise OSError(errno.ENOSPC, f"no space left for the Minari dataset (about {need >> 10} KiB needed, "
                                    f"{free >> 10} KiB free)", str(final))


def _box(dim: int, bound: float) -> spaces.Box:
    """Hopper's space as the data are stored: float64 (the kit's actions are float64 after clipping)."""
    return spaces.Box(-bound, bound, shape=(dim,), dtype=np.float64)


def _env_spec(meta: Mapping[str, Any]) -> EnvSpec | None:
    """The env that made the data, so that Minari's ``recover_environment`` makes it again: the kit's Hopper
    with the backend, backend options, domain (effects included: the kit's domains hold them) and
    termination of a collection or of an exported recording, or the Gymnasium env collected; None for other
    sources, and for a recording whose engine is not recorded or whose episodes ran in different domains."""
    source = str(meta.get("source", ""))
    if source in _KIT_SOURCES and meta.get("backend") and isinstance(meta.get("domain"), Mapping) and meta["domain"]:
        env_id = HOPPER_ENV_ID
        kwargs = {"backend": meta["backend"], "domain": dict(meta["domain"]),
                  "backend_options": dict(meta.get("backend_options") or {})}
        if "terminate_when_unhealthy" in meta:
            kwargs["terminate_when_unhealthy"] = bool(meta["terminate_when_unhealthy"])
    elif source.startswith("gymnasium:"):
        env_id, kwargs = source.partition(":")[2], dict(meta.get("env_kwargs") or {})
    else:
        return None
    try:
        spec = gym.spec(env_id)
    except gym.error.Error:  # an env not registered in this process: the data still go, without it
        return None
    steps = meta.get("max_episode_steps", spec.max_episode_steps)
    return dataclasses.replace(spec, kwargs={**spec.kwargs, **kwargs}, max_episode_steps=steps)


def _dataset_metadata(dataset_id: str, data: Transitions, version: str) -> dict[str, Any]:
    meta = data.meta
    source = ", ".join(f"{k} {meta[k]}" for k in ("backend", "env_id", "policy") if k in meta)
    return {
        "dataset_id": dataset_id, "minari_version": version, META_KEY: meta,
        "algorithm_name": str(meta.get("policy", "unknown")),
        "description": f"Hopper transitions from {meta.get('source', 'dr-bench')}" + (f" ({source})" if source else ""),
    }


def _episode_seeds(meta: Mapping[str, Any], episodes: int) -> list[int | None]:
    """Each episode's reset seed: the meta's ``reset_seeds``, else ``seed + k`` (the kit's collectors
    reset episode k with it), else unknown."""
    seeds = meta.get("reset_seeds")
    if isinstance(seeds, list) and len(seeds) == episodes:
        return [None if s is None else int(s) for s in seeds]
    if isinstance(meta.get("seed"), int):
        return [meta["seed"] + k for k in range(episodes)]
    return [None] * episodes


def _episode_buffers(data: Transitions, buffer_class: type) -> list[Any]:
    bounds = data.episode_bounds()
    buffers = []
    for k, ((a, b), seed) in enumerate(zip(bounds, _episode_seeds(data.meta, len(bounds)))):
        infos = None
        if data.has_state:
            infos = {"qpos": np.vstack([data.qpos[a:b], data.next_qpos[b - 1]]),
                     "qvel": np.vstack([data.qvel[a:b], data.next_qvel[b - 1]])}
        buffers.append(buffer_class(
            id=k, seed=seed, observations=np.vstack([data.observations[a:b], data.next_observations[b - 1]]),
            actions=data.actions[a:b], rewards=data.rewards[a:b], terminations=data.terminals[a:b],
            truncations=data.timeouts[a:b], infos=infos))
    return buffers


def _make_namespace(namespace: str) -> None:
    """Register the id's namespace with Minari (its ``namespace_metadata.json``) unless it is there."""
    from minari.namespace import create_namespace, list_local_namespaces

    if namespace not in list_local_namespaces():
        create_namespace(namespace)


def write_transitions_as(target: str | Path, data: Transitions, data_format: str) -> tuple[Transitions, str]:
    """Write ``data`` as a transitions file (``data_format`` "npz") or a Minari dataset ("minari", ``target`` a
    folder or an id: :func:`minari_target`); what was written and a name for it."""
    if data_format == "npz":
        return write_transitions(target, data), str(target)
    folder, dataset_id = write_minari(target, data)
    return data, f"Minari dataset {dataset_id} ({folder})"
