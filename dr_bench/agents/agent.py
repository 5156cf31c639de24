"""Shared machinery of the dr-bench agents.

The abstract :class:`Agent` the three algorithms share: acting, counters, RNG, single-file
checkpoints with atomic writes and clear load errors. The training budget and progress report are
:mod:`.budget`; the networks of REINFORCE and A2C and the seeding helper :mod:`.networks`.

Checkpoint format: one zip archive holding ``meta.json`` (format tag, algorithm, config,
spaces, counters, numpy RNG state), ``rng.pt`` (the agent's torch generator state) and
the algorithm's own payload files (weights, optimizer state, unfinished batches).
"""

from __future__ import annotations

import abc
import dataclasses
import io
import json
import os
import typing
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import VectorEnv

from dr_bench.agents.budget import Budget, EpisodeCallback, TrainingProgress
from dr_bench.agents.episode_log import LogsTraining
from dr_bench.agents.sb3_files import UntrustedModelError, untrusted, weights_loaded_quietly
from dr_bench.agents.values import check_value_type
from dr_bench.archives import ArchiveError, bounded_shape, checked_zip, one_line, read_json_member
from dr_bench.io import atomic_write

FORMAT = "dr-bench-model"
FORMAT_VERSION = 1
META_FILE = "meta.json"
RNG_FILE = "rng.pt"


# ----------------------------------------------------------------------------- helpers


def _box_to_json(space: spaces.Box) -> dict[str, Any]:
    return {"shape": list(space.shape), "dtype": str(space.dtype), "low": space.low.tolist(), "high": space.high.tolist()}


def _box_from_json(d: Mapping[str, Any]) -> spaces.Box:
    dtype = np.dtype(d["dtype"])
    shape = bounded_shape(d["shape"])
    low = np.asarray(d["low"], dtype=dtype).reshape(shape)
    high = np.asarray(d["high"], dtype=dtype).reshape(shape)
    return spaces.Box(low=low, high=high, shape=shape, dtype=dtype)


def _check_spaces(env: gym.Env | VectorEnv) -> tuple[spaces.Box, spaces.Box]:
    if isinstance(env, VectorEnv):
        obs_space, act_space = env.single_observation_space, env.single_action_space
    else:
        obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"dr-bench agents need a 1-D Box observation space, got {obs_space}")
    if not isinstance(act_space, spaces.Box):
        raise ValueError(f"dr-bench agents need a Box action space, got {act_space}")
    return obs_space, act_space


def check_loss(loss: torch.Tensor, timesteps: int) -> None:
    """Refuse an update on a NaN or infinite loss: the step would make every weight NaN, and the engines
    take NaN actions without complaint. The message has "invalid values", which training reads as divergence."""
    if not bool(torch.isfinite(loss)):
        raise ValueError(f"the training loss is {loss.item()} after {timesteps} steps (invalid values)")


def tensor_to_bytes(obj: Any) -> bytes:
    """``torch.save`` into bytes (for payload files)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def tensor_from_bytes(data: bytes) -> Any:
    """``torch.load`` from bytes with ``weights_only=True`` (tensors and plain containers only)."""
    with weights_loaded_quietly():
        return torch.load(io.BytesIO(data), weights_only=True)


# ----------------------------------------------------------------------------- agent


class Agent(LogsTraining, abc.ABC):
    """Base class of all dr-bench agents.

    Subclasses set ``algo`` and ``config_class`` and implement ``_build`` (fresh networks),
    ``_learn`` (the training loop), ``_act`` (batch of float64 observations -> raw actions),
    ``_payload`` (extra checkpoint files) and ``_restore`` (rebuild from those files).
    """

    algo: ClassVar[str]
    config_class: ClassVar[type]
    #: what the model file is to other tools, said in its zip comment (``unzip -l`` prints it): SB3's
    #: ``load`` reads only SB3's own entries, which REINFORCE's and A2C's files do not have
    file_kind: ClassVar[str] = "not a Stable-Baselines3 file (SB3's load says 'No data found in the saved file')"
    #: algorithm name -> class, filled as each algorithm's module defines its class (load() finds it here)
    registry: ClassVar[dict[str, type[Agent]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "algo" in cls.__dict__:
            Agent.registry[cls.algo] = cls
    #: whether the agent trains in a Gymnasium vector env (many envs per policy call)
    vector_env: ClassVar[bool] = False

    def __init__(self, env: gym.Env | VectorEnv, config: Any = None, seed: int = 0, threads: int = 1) -> None:
        obs_space, act_space = _check_spaces(env)
        if isinstance(env, VectorEnv) and not self.vector_env:
            raise ValueError(f"{self.algo} trains in one env, not a vector env of {env.num_envs}")
        self._setup_common(env, self.config_from(config), seed, obs_space, act_space, threads)
        self._build()

    # -- construction -------------------------------------------------------------------

    def _setup_common(
        self, env: gym.Env | VectorEnv | None, config: Any, seed: int, obs_space: spaces.Box, act_space: spaces.Box,
        threads: int = 1,
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {seed!r}")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        # One thread suits small MLPs on one env (and keeps single-env results reproducible); the
        # many-env presets' large minibatches use the run's threads.
        torch.set_num_threads(int(threads))
        self.threads = int(threads)
        self.env: gym.Env | VectorEnv | None = env
        self.config = config
        self.seed = int(seed)
        self.observation_space = obs_space
        self.action_space = act_space
        self.obs_dim = int(obs_space.shape[0])
        self.act_dim = int(np.prod(act_space.shape))
        self._episodes = 0
        self._timesteps = 0
        self._rng = np.random.default_rng(self.seed)  # env reset seeds
        self._generator = torch.Generator().manual_seed(self.seed)  # action noise

    @classmethod
    def config_from(cls, config: Any) -> Any:
        """The typed config (``config_class``) of ``config``: None (the defaults), an instance, or a dict of
        overrides; ValueError naming an unknown key or a value of the wrong type."""
        if config is None:
            return cls.config_class()
        if isinstance(config, cls.config_class):
            return config
        if isinstance(config, Mapping):
            valid = [f.name for f in dataclasses.fields(cls.config_class)]
            unknown = sorted(set(config) - set(valid))
            if unknown:
                raise ValueError(f"unknown {cls.algo} config key(s) {', '.join(unknown)}; valid: {', '.join(valid)}")
            hints = typing.get_type_hints(cls.config_class)
            for key, value in config.items():
                check_value_type(f"{cls.algo} hyperparameter {key}", value, hints[key])
            try:
                return cls.config_class(**config)
            except TypeError as exc:  # e.g. a string where a number belongs: '<=' not supported ...
                raise ValueError(f"{cls.algo} config {dict(config)}: a value has the wrong type ({exc})") from None
        raise ValueError(f"{cls.algo} config must be a {cls.config_class.__name__} or a dict, got {type(config).__name__}")

    @classmethod
    def env_count(cls, config: Any = None) -> int:
        """How many envs an agent with this config trains in at once (a vector env when more than one)."""
        cls.config_from(config)
        return 1

    @classmethod
    def hyperparameters(cls, config: Any = None) -> dict[str, Any]:
        """Every hyperparameter an agent with this config trains with, resolved (as JSON values)."""
        return json.loads(json.dumps(dataclasses.asdict(cls.config_from(config))))

    @abc.abstractmethod
    def _build(self) -> None:
        """Create fresh networks and optimizer from ``self.config`` and ``self.seed``."""

    # -- counters and RNG ---------------------------------------------------------------

    @property
    def episodes(self) -> int:
        """Training episodes finished over the agent's whole life (survives save/load)."""
        return self._episodes

    @property
    def timesteps(self) -> int:
        """Training environment steps taken over the agent's whole life (survives save/load)."""
        return self._timesteps

    def reseed(self, seed: int) -> None:
        """Reset the agent's own random streams (action noise, env reset seeds) to ``seed``."""
        self._rng = np.random.default_rng(int(seed))
        self._generator.manual_seed(int(seed))

    def _reset_env(self) -> np.ndarray:
        """Start a new training episode, seeding the reset from the agent's RNG."""
        assert self.env is not None
        obs, _ = self.env.reset(seed=int(self._rng.integers(2**31 - 1)))
        return np.asarray(obs)

    def _env_action(self, raw_action: np.ndarray) -> np.ndarray:
        """A raw policy sample reshaped to the action space and clipped to its bounds."""
        action = np.asarray(raw_action, dtype=np.float32).reshape(self.action_space.shape)
        return np.clip(action, self.action_space.low, self.action_space.high).astype(np.float32)

    def _report(self, callback: EpisodeCallback | None, episode_return: float, episode_length: int) -> bool:
        """Call the episode callback; False means 'stop training'."""
        if callback is None:
            return True
        progress = TrainingProgress(self.episodes, self.timesteps, float(episode_return), int(episode_length))
        return callback(progress) is not False

    # -- public API ---------------------------------------------------------------------

    def learn(self, budget: Budget, callback: EpisodeCallback | None = None) -> None:
        """Train until the agent's counters reach ``budget`` (a total, not an increment).

        ``callback`` is called after every finished training episode with a
        :class:`TrainingProgress` and may return ``False`` to stop early. When a timesteps
        budget runs out mid-episode, that episode ends there (as a truncation) and counts.
        """
        if not isinstance(budget, Budget):
            raise ValueError(f"budget must be a Budget, got {type(budget).__name__}")
        if self.env is None:
            raise ValueError("this agent has no env to train in; pass env= to load()")
        if budget.reached(self.episodes, self.timesteps):
            return
        self._learn(budget, callback)

    @abc.abstractmethod
    def _learn(self, budget: Budget, callback: EpisodeCallback | None) -> None:
        """The training loop; called only when the budget is not yet reached."""

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action for one observation (obs_dim,) or a batch (n, obs_dim).

        Deterministic: the policy mean (mode). Stochastic: a sample drawn with the agent's
        own generator. The result is float32 and clipped to the action space.
        """
        x = np.asarray(obs, dtype=np.float64)
        single = x.ndim == 1
        if x.shape[-1:] != (self.obs_dim,) or x.ndim > 2:
            raise ValueError(f"expected an observation of shape ({self.obs_dim},) or (n, {self.obs_dim}), got {x.shape}")
        batch = x.reshape(-1, self.obs_dim)
        with torch.no_grad():
            raw = np.asarray(self._act(batch, deterministic), dtype=np.float32)
        actions = raw.reshape((batch.shape[0], *self.action_space.shape))
        actions = np.clip(actions, self.action_space.low, self.action_space.high).astype(np.float32)
        return actions[0] if single else actions

    @abc.abstractmethod
    def _act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """Raw (unclipped) actions (n, act_dim) for float64 observations (n, obs_dim)."""

    # -- checkpoints --------------------------------------------------------------------

    @abc.abstractmethod
    def _payload(self) -> dict[str, bytes]:
        """Algorithm-specific checkpoint files (name -> bytes)."""

    @abc.abstractmethod
    def _restore(self, files: Mapping[str, bytes], trust_model: bool = False) -> None:
        """Rebuild networks, optimizer and pending data from ``_payload``'s files; a part that can be read
        only by unpickling raises UntrustedModelError (naming that part) unless ``trust_model``."""

    def _meta(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "algo": self.algo,
            "config": dataclasses.asdict(self.config),
            "seed": self.seed,
            "observation_space": _box_to_json(self.observation_space),
            "action_space": _box_to_json(self.action_space),
            "episodes": self.episodes,
            "timesteps": self.timesteps,
            "numpy_rng": self._rng.bit_generator.state,
        }

    def file_comment(self) -> str:
        """The model file's zip comment: its format, algorithm, what it is to SB3 and what loads it."""
        return f"{FORMAT} v{FORMAT_VERSION}, {self.algo}: {self.file_kind}; dr_bench.agents.load_agent loads it"

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the whole agent state to one file, atomically (temp file + ``os.replace``)."""
        files = {RNG_FILE: tensor_to_bytes(self._generator.get_state()), **self._payload()}
        meta = json.dumps(self._meta())

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as handle:
                with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED) as archive:
                    archive.writestr(META_FILE, meta)
                    for name, data in files.items():
                        archive.writestr(name, data)
                    archive.comment = self.file_comment().encode()
                handle.flush()
                os.fsync(handle.fileno())

        atomic_write(os.path.abspath(os.fspath(path)), write)

    @classmethod
    def load(cls, path: str | os.PathLike[str], env: gym.Env | VectorEnv | None = None, threads: int = 1,
             trust_model: bool = False) -> Agent:
        """Load an agent saved with :meth:`save`; ``env`` (optional) is the env to keep training in.
        ``trust_model``: also read parts that only unpickling reads (UntrustedModelError without it).

        Raises ``ValueError`` (one line) when the file is missing, is not a dr-bench model,
        is corrupt, holds another algorithm than ``cls``, or when ``env``'s observation or
        action shape differs from the model's.
        """
        path = os.fspath(path)
        klass, meta, files, obs_space, act_space = _read_model(path, cls)
        if env is not None:
            _check_env_fits(path, env, obs_space, act_space)
        try:
            agent = klass.__new__(klass)
            agent._setup_common(env, klass.config_from(meta["config"]), meta["seed"], obs_space, act_space, threads)
            agent._episodes = int(meta["episodes"])
            agent._timesteps = int(meta["timesteps"])
            agent._rng.bit_generator.state = meta["numpy_rng"]
            agent._generator.set_state(tensor_from_bytes(files[RNG_FILE]))
            agent._restore(files, trust_model)
        except UntrustedModelError as exc:
            raise untrusted(path, str(exc)) from None
        except Exception as exc:
            raise ValueError(f"cannot load model: '{path}' is corrupt ({one_line(exc)})") from exc
        return agent


def _read_model(
    path: str, cls: type[Agent]
) -> tuple[type[Agent], dict[str, Any], dict[str, bytes], spaces.Box, spaces.Box]:
    """The agent class, metadata, member files and spaces of a model file; one-line ValueErrors otherwise."""
    if not os.path.isfile(path):
        raise ValueError(f"cannot load model: no such file '{path}'")
    try:
        archive = checked_zip(path, "model")  # its declared sizes, before anything is inflated
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(
            f"cannot load model: '{path}' is not a dr-bench model file or is corrupt (not a readable zip archive)"
        ) from exc
    except ArchiveError as exc:
        raise ValueError(f"cannot load model: '{path}' {exc}") from None
    with archive:
        meta = _read_meta(path, archive)
        algo = meta.get("algo")
        if algo not in Agent.registry:
            raise ValueError(f"cannot load model: '{path}' is corrupt (unknown algorithm {algo!r})")
        klass: type[Agent] = Agent.registry[algo]
        if not issubclass(klass, cls):
            raise ValueError(f"cannot load model: '{path}' holds a {algo} model, not {cls.algo}")
        try:
            files = {name: archive.read(name) for name in archive.namelist() if name != META_FILE}
            obs_space = _box_from_json(meta["observation_space"])
            act_space = _box_from_json(meta["action_space"])
        except Exception as exc:
            raise ValueError(f"cannot load model: '{path}' is corrupt ({one_line(exc)})") from exc
    return klass, meta, files, obs_space, act_space


def _read_meta(path: str, archive: zipfile.ZipFile) -> dict[str, Any]:
    """The model file's metadata, checked for the kit's format tag and version."""
    if META_FILE not in archive.namelist():
        raise ValueError(f"cannot load model: '{path}' is not a dr-bench model file (no {META_FILE})")
    try:
        meta = read_json_member(archive, META_FILE)
    except ValueError as exc:
        raise ValueError(f"cannot load model: '{path}' {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ValueError(f"cannot load model: '{path}' is not a dr-bench model file (wrong format tag)")
    if meta.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"cannot load model: '{path}' has format version {meta.get('version')!r}, expected {FORMAT_VERSION}"
        )
    return meta


def _check_env_fits(path: str, env: gym.Env | VectorEnv, obs_space: spaces.Box, act_space: spaces.Box) -> None:
    env_obs, env_act = _check_spaces(env)
    if env_obs.shape != obs_space.shape or env_act.shape != act_space.shape:
        raise ValueError(
            f"cannot load model '{path}' for this env: the model has observation shape {obs_space.shape} "
            f"and action shape {act_space.shape}, the env has observation shape {env_obs.shape} "
            f"and action shape {env_act.shape}"
        )
