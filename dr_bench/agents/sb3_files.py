"""Stable-Baselines3 model files read without running code from them.

An SB3 zip stores its class parameters as the JSON file ``data``; values JSON cannot hold (the
policy class, spaces, schedules, policy_kwargs with classes in them, numpy buffers) are cloudpickled
under ``":serialized:"`` keys, beside their first-level attributes in plain JSON
(``stable_baselines3/common/save_util.py``: ``data_to_json``). :func:`safe_custom_objects` rebuilds
every such entry from those plain attributes, so that ``PPO.load(..., custom_objects=...)`` unpickles
nothing (``json_to_data`` uses a ``custom_objects`` entry in place of the pickle). SB3 2.9.2 reads the
``.pth`` files with ``torch.load(..., weights_only=True)`` (``save_util.load_from_zip_file``): tensors
and plain containers only. An entry that cannot be rebuilt raises :class:`UntrustedModelError`. What a zip
declares (its members' sizes, the .pth zips' inside it, its spaces' shapes) is checked before anything is
inflated or built (:mod:`dr_bench.archives`).

VecNormalize statistics are kept as arrays (:mod:`dr_bench.agents.vecnormalize_files`). rl-zoo3's folders
(``rl_zoo3/exp_manager.py``: ``<env>.zip``, ``best_model.zip``, ``<env>/vecnormalize.pkl``) are found by
:func:`locate_sb3_model`; their pickle is read only when the caller trusts the file.
"""

from __future__ import annotations

import collections
import contextlib
import importlib
import io
import os
import re
import warnings
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import yaml
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.policies import ActorCriticCnnPolicy, ActorCriticPolicy, MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv

from dr_bench.agents.vecnormalize_files import VECNORMALIZE_NPZ, VECNORMALIZE_PKL
from dr_bench.archives import bounded_shape, checked_zip, one_line, read_json_member, read_member
from dr_bench.io import UntrustedModelError

SERIALIZED = ":serialized:"
SB3_DATA = "data"  #: the JSON file of an SB3 zip's class parameters
BEST_MODEL = "best_model.zip"  #: rl-zoo3's EvalCallback model


def untrusted(path: str, what: str) -> UntrustedModelError:
    """The one-line refusal of a file (``what``: the part of it that is pickled)."""
    return UntrustedModelError(f"cannot load model: '{path}' {what}, which can be read only by unpickling "
                               "(that runs code from the file)")


# ----------------------------------------------------------------------------- SB3 zips


@contextlib.contextmanager
def weights_loaded_quietly() -> Iterator[None]:
    """Around ``torch.load(..., weights_only=True)``: without torch's warning that a file's pickle protocol is not
    2 (its own default), nothing a user can act on: the weights load, or the load fails with its error."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
        yield


class _Unreadable(Exception):
    """An entry of ``data`` that its plain attributes do not describe."""


class ScheduleNotRestored:
    """A training schedule a model file holds only pickled: the model acts, it cannot be trained further."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __call__(self, progress_remaining: float) -> float:
        raise ValueError(f"this model's {self.name} was not restored (its file holds it pickled); it can act, "
                         "not train")


#: (module, class name) -> class, for the classes a PPO zip names
_CLASSES = {(klass.__module__, klass.__name__): klass for klass in (
    ActorCriticPolicy, ActorCriticCnnPolicy, MultiInputActorCriticPolicy, RolloutBuffer, DictRolloutBuffer)}
#: modules whose classes policy_kwargs may name, and the base class they must derive from
_KWARG_CLASS_MODULES = (("torch.nn.modules.", torch.nn.Module), ("torch.optim.", torch.optim.Optimizer),
                        ("stable_baselines3.common.torch_layers", BaseFeaturesExtractor))
_CLASS_REPR = re.compile(r"^<class '([A-Za-z_][\w.]*)\.([A-Za-z_]\w*)'>$")
_SCHEDULE_REPR = re.compile(r"^(?:FloatSchedule\()?(\w+)\(([^()]*)\)\)?$")
_NUMBER = re.compile(r"[-+]?(?:inf|nan|(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?)", re.IGNORECASE)


def _class_of(item: Mapping[str, Any]) -> type:
    match = re.match(r"<function (\w+)\.__init__ ", str(item.get("__init__", "")))
    key = (item.get("__module__"), match.group(1) if match else None)
    if key not in _CLASSES and str(key[0]).startswith("stable_baselines3.") and key[1]:
        raise ValueError(f"is not a PPO model (its policy is {key[1]} from {key[0]})")  # SAC, DQN, ...
    if key not in _CLASSES:
        raise _Unreadable
    return _CLASSES[key]


def _kwarg_class(text: str) -> type:
    match = _CLASS_REPR.match(text)
    if match is None:
        raise _Unreadable
    module, name = match.groups()
    for prefix, base in _KWARG_CLASS_MODULES:
        if module.startswith(prefix):
            klass = getattr(importlib.import_module(module), name, None)
            if isinstance(klass, type) and issubclass(klass, base):
                return klass
    raise _Unreadable


def _policy_kwargs(item: Mapping[str, Any]) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    for key, value in item.items():
        if key.startswith(":"):
            continue
        if isinstance(value, str) and value.startswith("<class "):
            value = _kwarg_class(value)
        elif isinstance(value, str) and ("<" in value or value.startswith(("{", "["))):
            raise _Unreadable  # the repr of something JSON could not hold (a nested class, an object)
        kwargs[key] = value
    return kwargs


def _schedule_from_repr(text: str) -> Any:
    """A schedule from its repr: SB3's Constant/LinearSchedule, rl-zoo3's SimpleLinearSchedule (the kit's
    ZooLinearSchedule is the same function)."""
    match = _SCHEDULE_REPR.match(text.strip())
    if match is None:
        raise _Unreadable
    name, body = match.groups()
    try:
        args = {k.strip(): float(v) for k, v in (part.split("=") for part in body.split(","))}
    except ValueError:
        raise _Unreadable from None
    if name == "ConstantSchedule" and set(args) == {"val"}:
        return args["val"]
    if name == "LinearSchedule" and set(args) == {"start", "end", "end_fraction"}:
        return LinearSchedule(args["start"], args["end"], args["end_fraction"])
    if name in ("SimpleLinearSchedule", "ZooLinearSchedule") and set(args) == {"initial_value"}:
        return ZooLinearSchedule(args["initial_value"])
    raise _Unreadable


class ZooLinearSchedule:
    """rl-zoo3's SimpleLinearSchedule: initial_value * progress_remaining (1 -> 0)."""

    def __init__(self, initial_value: float) -> None:
        self.initial_value = float(initial_value)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial_value

    def __repr__(self) -> str:
        return f"ZooLinearSchedule(initial_value={self.initial_value})"


def _schedule(item: Mapping[str, Any]) -> Any:
    if "value_schedule" in item:
        return _schedule_from_repr(str(item["value_schedule"]))
    if "initial_value" in item and re.search(r"\.(Simple|Zoo)LinearSchedule'>$", str(item.get(":type:"))):
        return ZooLinearSchedule(float(item["initial_value"]))
    raise _Unreadable


def _bounds(text: Any, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    values = [float(v) for v in _NUMBER.findall(str(text))]
    size = int(np.prod(shape))
    if len(values) not in (1, size):
        raise _Unreadable  # numpy abbreviates long arrays with '...'
    return np.broadcast_to(np.asarray(values, dtype=dtype), (size,)).reshape(shape).copy()


def _box(item: Mapping[str, Any]) -> spaces.Box:
    if not str(item.get(":type:")).endswith(".Box'>"):
        raise _Unreadable
    try:
        dtype = np.dtype(item["dtype"])
        shape = tuple(int(n) for n in item["_shape"])
    except (KeyError, TypeError, ValueError):
        raise _Unreadable from None
    shape = bounded_shape(shape)
    return spaces.Box(_bounds(item.get("low"), shape, dtype), _bounds(item.get("high"), shape, dtype), shape, dtype)


def _resolve(key: str, item: Mapping[str, Any], data: Mapping[str, Any], act_only: bool) -> Any:
    if key in ("policy_class", "rollout_buffer_class"):
        return _class_of(item)
    if key in ("_last_obs", "_last_episode_starts", "_last_original_obs"):
        return None  # the rollout in progress: learn() starts fresh episodes after a load
    if key in ("ep_info_buffer", "ep_success_buffer"):
        return collections.deque(maxlen=int(data.get("_stats_window_size", 100)))  # logging only
    if key in ("observation_space", "action_space"):
        return _box(item)
    if key == "policy_kwargs":
        return _policy_kwargs(item)
    if key in ("learning_rate", "lr_schedule", "clip_range", "clip_range_vf"):
        try:
            return _schedule(item)
        except _Unreadable:
            # learn() and the optimizer's construction call the learning rate; the others only learn()
            if act_only and key in ("clip_range", "clip_range_vf"):
                return ScheduleNotRestored(key)
            raise
    raise _Unreadable


def safe_custom_objects(data: Mapping[str, Any], given: Mapping[str, Any] | None = None,
                        act_only: bool = False) -> dict[str, Any]:
    """``custom_objects`` for ``PPO.load`` replacing every serialized entry of ``data`` (the parsed JSON):
    ``given`` first (what the caller knows exactly), else rebuilt from the entry's plain attributes.
    ``act_only``: schedules only training uses may be left unrestored. Raises UntrustedModelError
    naming an entry that cannot be rebuilt."""
    objects: dict[str, Any] = {}
    for key, item in data.items():
        if not (isinstance(item, dict) and SERIALIZED in item):
            continue
        if given is not None and key in given:
            objects[key] = given[key]
            continue
        try:
            objects[key] = _resolve(key, item, data, act_only)
        except _Unreadable:
            raise UntrustedModelError(f"holds its entry {key!r} ({item.get(':type:')}) pickled") from None
    return objects


def read_sb3_data(archive: zipfile.ZipFile) -> dict[str, Any]:
    """The parsed ``data`` JSON of an SB3 zip (plain JSON: nothing is unpickled)."""
    if SB3_DATA not in archive.namelist():
        raise ValueError(f"is neither a dr-bench nor a Stable-Baselines3 model (no {SB3_DATA} in the zip)")
    data = read_json_member(archive, SB3_DATA)
    if not isinstance(data, dict):
        raise ValueError(f"is corrupt ({SB3_DATA} is not a JSON object)")
    return data


def load_sb3_zip(klass: type[PPO], content: bytes, venv: VecEnv | None, trust_model: bool, act_only: bool,
                 spaces: Mapping[str, Any] | None = None) -> PPO:
    """``klass.load`` of an SB3 zip's bytes; without ``trust_model`` every serialized entry of its data is
    replaced (:func:`safe_custom_objects`), so nothing is unpickled (the .pth files: torch, weights only).
    Errors name what is wrong, not the file (the caller does)."""
    custom_objects = None
    try:
        archive = checked_zip(content, "model")  # its declared sizes, before SB3 inflates anything
    except zipfile.BadZipFile:
        raise ValueError("is not a readable zip archive") from None
    with archive:
        for name in archive.namelist():  # torch's .pth files are zips too, whose records torch inflates
            if name.endswith(".pth") and zipfile.is_zipfile(io.BytesIO(pth := read_member(archive, name))):
                checked_zip(pth, "model").close()
        if not trust_model:
            custom_objects = safe_custom_objects(read_sb3_data(archive), spaces, act_only)
    try:
        with weights_loaded_quietly():
            return klass.load(io.BytesIO(content), env=venv, device="cpu", custom_objects=custom_objects)
    except Exception as exc:  # a .pth that is not weights only, a missing entry, mismatched shapes, ...
        raise ValueError(f"is not a usable SB3 PPO model ({one_line(exc)})") from None


# ----------------------------------------------------------------------------- rl-zoo3 folders


@dataclass(frozen=True)
class SB3Model:
    """Where an SB3 model's files are: the zip and its VecNormalize statistics (None: none)."""

    zip_path: str
    stats_path: str | None
    normalizes: bool = False  #: its rl-zoo3 config.yml asks for normalized observations


class _ZooConfigLoader(yaml.SafeLoader):
    """yaml's safe loader that also reads the OrderedDict tag rl-zoo3 writes config.yml with (as pairs)."""


_ZooConfigLoader.add_constructor(
    "tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
    lambda loader, node: dict(loader.construct_sequence(node.value[0], deep=True)) if node.value else {})


def _zoo_normalizes(folder: str) -> bool:
    """Whether rl-zoo3's ``config.yml`` in ``folder`` normalizes observations (``normalize: true`` or a
    dict/string of VecNormalize kwargs without ``norm_obs=False``)."""
    path = os.path.join(folder, "config.yml")
    if not os.path.isfile(path):
        return False
    try:
        with open(path) as handle:
            config = yaml.load(handle, Loader=_ZooConfigLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ValueError(f"cannot load model: '{path}' is not readable YAML ({' '.join(str(exc).split())})") from None
    normalize = config.get("normalize", False) if isinstance(config, dict) else False
    if isinstance(normalize, (str, dict)):
        return re.search(r"norm_obs\W+False", str(normalize)) is None
    return bool(normalize)


def locate_sb3_model(path: str) -> SB3Model:
    """An SB3 zip, or an rl-zoo3 model folder (``<env>.zip`` with ``<env>/``, else ``best_model.zip``),
    with the statistics rl-zoo3 keeps beside it (``<env>/vecnormalize.pkl``; ``vecnormalize.npz`` too)."""
    if os.path.isdir(path):
        zips = sorted(name for name in os.listdir(path) if name.endswith(".zip"))
        named = [name for name in zips if os.path.isdir(os.path.join(path, name[:-4]))]
        chosen = named if named else [name for name in zips if name == BEST_MODEL] or zips
        if len(chosen) != 1:
            found = ", ".join(zips) if zips else "none"
            raise ValueError(f"cannot load model: folder '{path}' is not an rl-zoo3 model folder (it needs one "
                             f"<env>.zip beside an <env>/ folder, or one {BEST_MODEL}; zips found: {found})")
        zip_path = os.path.join(path, chosen[0])
    else:
        zip_path = path
    folder, stem = os.path.dirname(zip_path), os.path.basename(zip_path)[:-4]
    # rl-zoo3 keeps the statistics in <env>/ beside <env>.zip; best_model.zip shares that folder
    candidates = [os.path.join(folder, stem)] if stem != "best_model" else sorted(
        os.path.join(folder, name) for name in os.listdir(folder or ".") if os.path.isdir(os.path.join(folder, name)))
    normalizes = any(_zoo_normalizes(candidate) for candidate in candidates)
    for candidate in candidates:
        for name in (VECNORMALIZE_NPZ, VECNORMALIZE_PKL):
            if os.path.isfile(os.path.join(candidate, name)):
                return SB3Model(zip_path, os.path.join(candidate, name), normalizes)
    return SB3Model(zip_path, None, normalizes)
