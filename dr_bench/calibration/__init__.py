"""Calibration: identify domain parameters (by default the four masses) from real transitions.

The distance (as the seed report's DROID): the 1-D Wasserstein distance of each dimension of the data,
standardized by the *real* data's mean and std, summed over the dimensions. The exact multivariate
distance is dominated by sampling noise at these sample sizes (see ../shared/hopper-facts.md).

Two ways to get the simulated data for a candidate parameter set (``mode``):

``rollout``
    run the policy in the simulator with the candidate parameters, as the seed report's DROID does, and
    compare the (observation, action) distributions: 11 + 3 dimensions. Common random numbers: every
    candidate gets the same reset seeds and the same policy noise, so the finite-difference gradient
    measures the parameters, not the noise. The simulated episodes use their own seeds
    (``ROLLOUT_SEED_BASE + 1000 * seed + k``), not the real file's, because a real robot shares none.
    On an engine with batched rollouts (MuJoCo) all episodes of all candidates step in lockstep: one
    :meth:`backends.base.PhysicsBackend.rollout_variants` call and one batched policy call per control step.
``replay``
    reset the simulator to each real state, apply the real action for one control step (``frame_skip``
    physics steps) and compare the predicted next observations with the real ones. Observations and
    actions are then the real ones by construction (their distance is zero), so the dimensions compared
    are the 11 of the one-step change ``next_observation - observation``, standardized by the real
    change's spread: that spread is 10-100 times smaller than the spread of the observation itself, so
    a mass error moves every dimension by many of its own standard deviations, where standardizing the
    next observation itself would drown it in the state distribution. All candidates of one iteration
    (or one CMA-ES generation) go to one :meth:`backends.base.PhysicsBackend.rollout_variants` call
    (on MuJoCo a single ``mujoco.rollout`` call over a list of models). A file without the
    full state is replayed from :func:`dr_bench.envs.hopper.observation_to_state`. MuJoCo replays its
    own data bit-exactly; PyBullet does not (a reset drops Bullet's warm-started contact and gear
    impulses), which leaves a floor under the distance at the true parameters.

Two optimisers behind :func:`calibrate` (``method``):

``droid``
    the seed report's Algorithm 3: start at the source parameters; each of ``iterations`` iterations,
    for every parameter, perturb it by the probe step, collect simulated data, compute the distance,
    take the finite-difference gradient, update ``theta -= lr * grad`` and clip to [0.01, 10]. The
    gradient of all parameters is taken at the same iterate (then all are updated). Central
    differences by default (two probes per parameter): the summed 1-D Wasserstein distance is
    V-shaped around its minimum (|shift| for a pure shift), so a forward difference keeps a gradient
    of full size at the optimum and fixed-step descent rattles around it, while a central difference
    within one probe step of the optimum is proportional to the error and the iterate settles.
    ``difference="forward"`` (one probe per parameter plus the nominal) is offered too.
``cmaes``
    CMA-ES (package ``cma``) over the same distance, in coordinates relative to the start values,
    one generation evaluated as one batch; the result is the final mean of the search distribution.

Cost is counted in physics steps (``sim_steps``; one control step is ``frame_skip`` = 4 of them).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from backends.base import PhysicsBackend, backend_class, backend_settings, make_backend
from dr_bench.domain.parameters import MASS_PARAMETERS, DomainParameters, resolve_domain
from dr_bench.envs.hopper import FRAME_SKIP, observation_to_state, state_to_observation
from dr_bench.rollout.transitions import Transitions

METHODS = ("droid", "cmaes")
MODES = ("replay", "rollout")
DEFAULT_PARAMETERS = tuple(MASS_PARAMETERS)  # torso, thigh, leg, foot mass
ROLLOUT_SEED_BASE = 1_000_000  # simulated episodes' reset seeds start here (collect uses seed + episode)
CLIP = (0.01, 10.0)  # DROID's clip on every parameter


# ------------------------------------------------------------------------------------ distance
def wasserstein_1d(u: np.ndarray, v: np.ndarray, presorted: bool = False) -> float:
    """The 1-D Wasserstein-1 distance between two samples (equal weights).

    Equal sizes: the mean absolute difference of the sorted samples. Otherwise the exact integral of
    |F_u - F_v| over the merged sample points (scipy's formula, vectorized).
    """
    u = np.asarray(u, dtype=np.float64).ravel()
    v = np.asarray(v, dtype=np.float64).ravel()
    if len(u) == 0 or len(v) == 0:
        raise ValueError("wasserstein_1d needs two non-empty samples")
    if not presorted:
        u, v = np.sort(u), np.sort(v)
    if len(u) == len(v):
        return float(np.mean(np.abs(u - v)))
    values = np.sort(np.concatenate((u, v)))
    deltas = np.diff(values)
    u_cdf = np.searchsorted(u, values[:-1], side="right") / len(u)
    v_cdf = np.searchsorted(v, values[:-1], side="right") / len(v)
    return float(np.sum(np.abs(u_cdf - v_cdf) * deltas))


class WassersteinDistance:
    """Sum over dimensions of the 1-D Wasserstein distance, each dimension standardized by the real data.

    Built once from the real sample [N, D] (its mean and std, and its sorted standardized columns);
    calling it on a simulated sample [M, D] gives the distance. A dimension with (near) zero spread in
    the real data is standardized by 1 instead.
    """

    def __init__(self, real: np.ndarray) -> None:
        real = np.asarray(real, dtype=np.float64)
        if real.ndim != 2 or len(real) < 2:
            raise ValueError(f"the real sample must be [N >= 2, D], got shape {real.shape}")
        self.mean = real.mean(axis=0)
        std = real.std(axis=0)
        self.std = np.where(std > 1e-12, std, 1.0)
        self.sorted_real = np.sort((real - self.mean) / self.std, axis=0)

    @property
    def dims(self) -> int:
        return self.sorted_real.shape[1]

    def per_dimension(self, sim: np.ndarray) -> np.ndarray:
        sim = np.asarray(sim, dtype=np.float64)
        if sim.ndim != 2 or sim.shape[1] != self.dims or len(sim) == 0:
            raise ValueError(f"the simulated sample must be [M, {self.dims}], got shape {sim.shape}")
        z = np.sort((sim - self.mean) / self.std, axis=0)
        if len(z) == len(self.sorted_real):
            return np.mean(np.abs(z - self.sorted_real), axis=0)
        return np.array([wasserstein_1d(self.sorted_real[:, d], z[:, d], presorted=True) for d in range(self.dims)])

    def __call__(self, sim: np.ndarray) -> float:
        return float(np.sum(self.per_dimension(sim)))


# ------------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class CalibrationSettings:
    """How a calibration runs; fields a method does not use are ignored by it."""

    iterations: int = 15  # DROID: gradient iterations M; CMA-ES: at most this many generations
    step: float = 0.05  # DROID: finite-difference probe step, in the parameters' units (kg for masses)
    lr: float = 0.5  # DROID: learning rate, parameter units per unit of distance gradient
    difference: str = "central"  # DROID: "central" (2 probes per parameter) or "forward" (1 probe + nominal)
    sigma: float = 0.2  # CMA-ES: initial step size, relative to the start values
    popsize: int | None = None  # CMA-ES: candidates per generation (None: cma's default, 8 for 4 parameters)
    transitions: int | None = None  # replay: real transitions replayed, a fixed random subset (None: all)
    rollout_episodes: int | None = None  # rollout: simulated episodes per candidate (None: the real file's count)
    max_episode_steps: int = 1000  # rollout: episode cut, as the env's time limit
    stochastic: bool | None = None  # rollout: sample a model policy's actions (None: as the real file's meta says)
    threads: int | None = None  # MuJoCo: mujoco.rollout threads (None: one per CPU, at most 8)
    batched: bool = True  # batch the simulations (False: replay by a plain Python loop, rollout through the env)

    def __post_init__(self) -> None:
        def positive_int(name: str, value: Any, allow_none: bool = False) -> None:
            if value is None and allow_none:
                return
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"calibration setting {name} must be a positive integer, got {value!r}")

        def positive_float(name: str, value: Any) -> None:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"calibration setting {name} must be a positive number, got {value!r}")

        positive_int("iterations", self.iterations)
        positive_float("step", self.step)
        positive_float("lr", self.lr)
        positive_float("sigma", self.sigma)
        if self.difference not in ("central", "forward"):
            raise ValueError(f"calibration setting difference must be 'central' or 'forward', got {self.difference!r}")
        positive_int("popsize", self.popsize, allow_none=True)
        if self.popsize is not None and self.popsize < 2:
            raise ValueError(f"calibration setting popsize must be >= 2, got {self.popsize}")
        positive_int("transitions", self.transitions, allow_none=True)
        if self.transitions is not None and self.transitions < 2:
            raise ValueError(f"calibration setting transitions must be >= 2, got {self.transitions}")
        positive_int("rollout_episodes", self.rollout_episodes, allow_none=True)
        positive_int("max_episode_steps", self.max_episode_steps)
        positive_int("threads", self.threads, allow_none=True)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# ------------------------------------------------------------------------------------ result
@dataclass
class CalibrationResult:
    """What a calibration found and what it cost."""

    parameters: dict[str, float]  # identified values of the calibrated parameters
    history: list[float]  # distance: at the start, after each update (DROID) or each generation's best (CMA-ES), at the result
    sim_steps: int  # physics steps simulated (one control step = 4)
    seconds: float  # wall time
    method: str = "droid"
    mode: str = "replay"
    backend: str = "mujoco"
    start: dict[str, float] = field(default_factory=dict)  # the calibrated parameters' start values
    start_domain: str | dict[str, float] = "source"  # the domain the other parameters come from
    evaluations: int = 0  # candidate parameter sets evaluated
    distance: float = float("nan")  # distance at the identified parameters
    settings: dict[str, Any] = field(default_factory=dict)
    trace: list[dict[str, float]] = field(default_factory=list)  # parameters per iteration
    real: dict[str, Any] = field(default_factory=dict)  # what the real data was

    def domain(self) -> dict[str, Any]:
        """The identified domain as ``dr-bench train --train-domain`` reads it (a preset plus overrides)."""
        if isinstance(self.start_domain, str):
            return {"preset": self.start_domain, **self.parameters}
        return {**dict(self.start_domain), **self.parameters}

    def as_dict(self) -> dict[str, Any]:
        return {
            "parameters": self.domain(),
            "identified": dict(self.parameters),
            "start": dict(self.start),
            "method": self.method,
            "mode": self.mode,
            "backend": self.backend,
            "distance": self.distance,
            "history": list(self.history),
            "trace": list(self.trace),
            "cost": {"sim_steps": int(self.sim_steps), "control_steps": int(self.sim_steps // FRAME_SKIP),
                     "evaluations": int(self.evaluations), "seconds": float(self.seconds)},
            "settings": dict(self.settings),
            "real": dict(self.real),
        }


# ------------------------------------------------------------------------------------ simulators
class _Objective:
    """Distance of candidate parameter sets to the real data; counts the simulated steps."""

    sim_steps: int = 0
    evaluations: int = 0

    def __call__(self, candidates: Sequence[DomainParameters]) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        pass


def _make_sim(backend: str, settings: CalibrationSettings, options: Mapping[str, Any]) -> PhysicsBackend:
    """The engine, with ``settings.threads`` for an engine that takes a thread count."""
    options = dict(options)
    if settings.threads is not None and "threads" in backend_settings(backend):
        options.setdefault("threads", settings.threads)
    return make_backend(backend, **options)


class ReplayObjective(_Objective):
    """Replay mode: one control step from every real state with the real action, per candidate."""

    def __init__(
        self, real: Transitions, backend: str, settings: CalibrationSettings, seed: int = 0,
        backend_options: Mapping[str, Any] | None = None,
    ) -> None:
        rows = np.arange(len(real))
        if settings.transitions is not None and settings.transitions < len(real):
            rows = np.sort(np.random.default_rng(seed).choice(len(real), settings.transitions, replace=False))
        obs = real.observations[rows]
        if real.has_state:
            self.qpos, self.qvel = real.qpos[rows], real.qvel[rows]
        else:
            self.qpos, self.qvel = observation_to_state(obs)
        self.obs, self.actions = obs, real.actions[rows]
        self.distance = WassersteinDistance(real.next_observations[rows] - obs)
        self.backend_name = backend
        self.backend_options = dict(backend_options or {})
        self.settings = settings
        self.sim = _make_sim(backend, settings, self.backend_options)

    def __len__(self) -> int:
        return len(self.actions)

    def predict(self, candidates: Sequence[DomainParameters]) -> list[np.ndarray]:
        """Predicted next observations [N, 11] for each candidate."""
        n = len(self.actions)
        self.sim_steps += len(candidates) * n * FRAME_SKIP
        self.evaluations += len(candidates)
        if self.settings.batched:  # every candidate in one call (one mujoco.rollout on MuJoCo)
            k = len(candidates)
            qpos, qvel = self.sim.rollout_variants(
                [c.to_physical() for c in candidates], np.repeat(np.arange(k), n), np.tile(self.qpos, (k, 1)),
                np.tile(self.qvel, (k, 1)), np.tile(self.actions, (k, 1))[:, None, :], FRAME_SKIP)
            return [state_to_observation(qpos[j * n : (j + 1) * n, -1], qvel[j * n : (j + 1) * n, -1])
                    for j in range(k)]
        out = []
        for candidate in candidates:  # the engine seam's reference loop (set_state, step, get_state)
            self.sim.set_parameters(candidate.to_physical())
            qpos, qvel = PhysicsBackend.rollout(self.sim, self.qpos, self.qvel, self.actions[:, None, :], FRAME_SKIP)
            out.append(state_to_observation(qpos[:, -1], qvel[:, -1]))
        return out

    def __call__(self, candidates: Sequence[DomainParameters]) -> np.ndarray:
        return np.array([self.distance(pred - self.obs) for pred in self.predict(candidates)])

    def close(self) -> None:
        self.sim.close()


class RolloutObjective(_Objective):
    """Rollout mode: run the policy in the simulator with each candidate (common random numbers).

    Episode k of every candidate resets with the same seed and, for the built-in random policies, draws
    its actions from its own generator seeded ``(seed, k)``; a stochastic model policy is reseeded to
    ``seed`` before each candidate. On an engine with batched rollouts (MuJoCo), for built-in or
    deterministic policies, all episodes of all candidates run in lockstep: one ``rollout_variants``
    call over every live episode and one batched policy call per control step; elsewhere each episode
    runs through the env. Both give the same data
    (MuJoCo's one-step result does not depend on the solver's warm start here, see the replay test).
    """

    def __init__(
        self, real: Transitions, backend: str, settings: CalibrationSettings, policy: str | Path | None = None,
        seed: int = 0, backend_options: Mapping[str, Any] | None = None,
    ) -> None:
        from dr_bench.envs.hopper import HopperEnv

        meta = real.meta or {}
        if policy is None:
            policy = meta.get("policy")
            if policy is None:
                raise ValueError("rollout mode needs a policy: give one (the real file's meta names none)")
        self.policy = str(policy)
        self.stochastic = (not bool(meta.get("deterministic", True))) if settings.stochastic is None else settings.stochastic
        self.distance = WassersteinDistance(np.concatenate((real.observations, real.actions), axis=1))
        self.episodes = settings.rollout_episodes or len(real.episode_bounds())
        self.max_steps = settings.max_episode_steps
        self.seed = int(seed)
        self.reset_seeds = [ROLLOUT_SEED_BASE + 1000 * self.seed + k for k in range(self.episodes)]
        self.env = HopperEnv(backend=backend, domain="source", backend_options=dict(backend_options or {}))
        self.agent = None
        if self.policy not in ("random", "smooth"):
            if not Path(self.policy).is_file():
                raise ValueError(f"rollout policy {self.policy!r} is neither a model file nor random or smooth")
            from dr_bench.agents import load_agent

            self.agent = load_agent(self.policy, env=self.env)
        self.builtin = self.agent is None
        lockstep = settings.batched and backend_class(backend).batched_rollout and (self.builtin or not self.stochastic)
        self.sim = _make_sim(backend, settings, backend_options or {}) if lockstep else None

    def _actors(self) -> list[Any]:
        from dr_bench.rollout.collection import _RandomPolicy

        return [_RandomPolicy(self.policy, np.random.default_rng([self.seed, k])) for k in range(self.episodes)]

    def _initial_states(self) -> tuple[np.ndarray, np.ndarray]:
        """The states the env's reset draws for the episodes' seeds (Hopper-v5's reset noise)."""
        from gymnasium.utils import seeding

        from dr_bench.envs.hopper import INIT_QPOS

        noise = self.env.task.reset_noise_scale
        qpos, qvel = [], []
        for reset_seed in self.reset_seeds:
            rng, _ = seeding.np_random(reset_seed)
            qpos.append(INIT_QPOS + rng.uniform(-noise, noise, size=INIT_QPOS.size))
            qvel.append(rng.uniform(-noise, noise, size=INIT_QPOS.size))
        return np.array(qpos), np.array(qvel)

    def simulate(self, candidate: DomainParameters) -> np.ndarray:
        """(observation, action) rows [M, 14] of the policy's episodes in the candidate domain, via the env."""
        env = self.env
        env.set_domain(candidate)
        actors = self._actors() if self.builtin else None
        if not self.builtin and self.stochastic:
            self.agent.reseed(self.seed)  # the same policy noise for every candidate
        rows = []
        for k, reset_seed in enumerate(self.reset_seeds):
            obs, _ = env.reset(seed=reset_seed)
            for _ in range(self.max_steps):
                if actors is not None:
                    action = actors[k](obs)
                else:
                    action = self.agent.act(obs, deterministic=not self.stochastic)
                action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
                rows.append(np.concatenate((obs, action)))
                obs, _, terminated, _, _ = env.step(action)
                self.sim_steps += FRAME_SKIP
                if terminated:
                    break
        self.evaluations += 1
        return np.array(rows)

    def simulate_many(self, candidates: Sequence[DomainParameters]) -> list[np.ndarray]:
        """:meth:`simulate` for every candidate; in lockstep on MuJoCo."""
        if self.sim is None:
            return [self.simulate(c) for c in candidates]
        from dr_bench.envs.hopper import state_to_observation as observe

        k, e = len(candidates), self.episodes
        variants = [c.to_physical() for c in candidates]
        q0, v0 = self._initial_states()
        qpos, qvel = np.tile(q0, (k, 1)), np.tile(v0, (k, 1))
        owner = np.repeat(np.arange(k), e)  # candidate of each simulated episode
        actors = [a for _ in range(k) for a in self._actors()] if self.builtin else None
        task = self.env.task
        alive = np.ones(k * e, dtype=bool)
        chunks: list[tuple[np.ndarray, np.ndarray]] = []  # (episode ids, rows [n, 14]) per control step
        for _ in range(self.max_steps):
            idx = np.flatnonzero(alive)
            if len(idx) == 0:
                break
            obs = observe(qpos[idx], qvel[idx])
            if actors is not None:
                actions = np.array([actors[i](o) for i, o in zip(idx, obs)])
            else:
                actions = np.asarray(self.agent.act(obs, deterministic=True), dtype=np.float64)
            actions = np.clip(actions, -1.0, 1.0)
            chunks.append((idx, np.concatenate((obs, actions), axis=1)))
            q, v = self.sim.rollout_variants(variants, owner[idx], qpos[idx], qvel[idx], actions[:, None, :],
                                             FRAME_SKIP)
            qpos[idx], qvel[idx] = q[:, -1], v[:, -1]
            self.sim_steps += len(idx) * FRAME_SKIP
            alive[idx] = task.healthy(qpos[idx], qvel[idx])
        self.evaluations += k
        ids = np.concatenate([c[0] for c in chunks])
        rows = np.concatenate([c[1] for c in chunks])
        order = np.argsort(ids, kind="stable")  # episode by episode, each in time order
        ids, rows = ids[order], rows[order]
        return [rows[owner[ids] == j] for j in range(k)]

    def __call__(self, candidates: Sequence[DomainParameters]) -> np.ndarray:
        return np.array([self.distance(rows) for rows in self.simulate_many(candidates)])

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
        self.env.close()


# ------------------------------------------------------------------------------------ optimisers
def _droid(objective: _Objective, names: Sequence[str], start: DomainParameters, settings: CalibrationSettings,
           progress: bool) -> tuple[np.ndarray, list[float], list[np.ndarray], float]:
    from tqdm import tqdm

    theta = np.array([getattr(start, n) for n in names], dtype=np.float64)
    h, p = settings.step, len(names)
    history: list[float] = []
    trace: list[np.ndarray] = []
    bar = tqdm(range(settings.iterations), disable=not progress, desc="droid", unit="it")
    for _ in bar:
        probes = [theta]
        for i in range(p):
            up = theta.copy()
            up[i] += h
            probes.append(up)
            if settings.difference == "central":
                down = theta.copy()
                down[i] -= h
                probes.append(down)
        d = objective([_candidate(start, names, x) for x in probes])
        history.append(float(d[0]))
        trace.append(theta.copy())
        if settings.difference == "central":
            grad = (d[1::2] - d[2::2]) / (2 * h)
        else:
            grad = (d[1:] - d[0]) / h
        theta = np.clip(theta - settings.lr * grad, *CLIP)
        bar.set_postfix(distance=f"{d[0]:.4f}")
    final = float(objective([_candidate(start, names, theta)])[0])
    history.append(final)
    trace.append(theta.copy())
    return theta, history, trace, final


def _cmaes(objective: _Objective, names: Sequence[str], start: DomainParameters, settings: CalibrationSettings,
           seed: int, progress: bool) -> tuple[np.ndarray, list[float], list[np.ndarray], float]:
    import cma
    from tqdm import tqdm

    scale = np.array([getattr(start, n) for n in names], dtype=np.float64)
    options: dict[str, Any] = {
        "bounds": [list(CLIP[0] / scale), list(CLIP[1] / scale)],
        "seed": 1_000 + int(seed),  # cma treats 0 as "seed from the clock"
        "verbose": -9,
        "maxiter": settings.iterations,
        "tolfun": 1e-9,
        "tolx": 1e-6,
    }
    if settings.popsize is not None:
        options["popsize"] = settings.popsize
    global_state = np.random.get_state()  # cma seeds numpy's global generator; leave it as it was
    try:
        es = cma.CMAEvolutionStrategy(np.ones(len(names)), settings.sigma, options)
        history: list[float] = []
        trace: list[np.ndarray] = []
        best_d = float(objective([start])[0])
        history.append(best_d)
        trace.append(scale.copy())
        bar = tqdm(range(settings.iterations), disable=not progress, desc="cmaes", unit="gen")
        for _ in bar:
            if es.stop():
                break
            xs = es.ask()
            d = objective([_candidate(start, names, scale * np.asarray(x)) for x in xs])
            es.tell(xs, d.tolist())
            i = int(np.argmin(d))
            best_d = min(best_d, float(d[i]))
            history.append(float(d[i]))
            trace.append(scale * np.asarray(xs[i]))
            bar.set_postfix(distance=f"{best_d:.4f}")
        # The result is the final mean of the search distribution (evaluated once more), not the best
        # candidate seen: with a noisy distance (rollout mode) the best sample is mostly the luckiest.
        theta = np.clip(scale * np.asarray(es.result.xfavorite, dtype=np.float64), *CLIP)
    finally:
        np.random.set_state(global_state)
    final = float(objective([_candidate(start, names, theta)])[0])
    history.append(final)
    trace.append(theta.copy())
    return theta, history, trace, final


def _candidate(start: DomainParameters, names: Sequence[str], values: np.ndarray) -> DomainParameters:
    return start.replace(**{n: float(v) for n, v in zip(names, values)})


# ------------------------------------------------------------------------------------ entry point
def calibrate(
    real: Transitions,
    backend: str = "mujoco",
    method: str = "droid",
    mode: str = "replay",
    parameters: Sequence[str] = DEFAULT_PARAMETERS,
    start: str | Mapping[str, float] | DomainParameters = "source",
    policy: str | Path | None = None,
    settings: CalibrationSettings | Mapping[str, Any] | None = None,
    seed: int = 0,
    progress: bool = False,
    backend_options: Mapping[str, Any] | None = None,
) -> CalibrationResult:
    """Identify ``parameters`` from the real transitions, starting at ``start``.

    ``policy`` (rollout mode): a model file, ``"random"`` or ``"smooth"``; None takes the one the real
    file's meta names. ``settings``: :class:`CalibrationSettings` or a mapping of its fields.
    """
    from backends.base import backend_class

    if not isinstance(real, Transitions):
        raise ValueError(f"real must be Transitions (see dr_bench.rollout.transitions.read_transitions), got {type(real).__name__}")
    backend_class(backend)  # unknown engine: a ValueError listing the valid ones
    if method not in METHODS:
        raise ValueError(f"unknown calibration method {method!r}; methods: {', '.join(METHODS)}")
    if mode not in MODES:
        raise ValueError(f"unknown calibration mode {mode!r}; modes: {', '.join(MODES)}")
    if settings is None:
        settings = CalibrationSettings()
    elif isinstance(settings, Mapping):
        valid = {f.name for f in dataclasses.fields(CalibrationSettings)}
        unknown = sorted(set(settings) - valid)
        if unknown:
            raise ValueError(f"unknown calibration setting {unknown[0]!r}; settings: {', '.join(sorted(valid))}")
        settings = CalibrationSettings(**settings)
    elif not isinstance(settings, CalibrationSettings):
        raise ValueError(f"settings must be CalibrationSettings or a mapping, got {type(settings).__name__}")
    names = tuple(parameters)
    if isinstance(parameters, str) or not names:
        raise ValueError("parameters must be a non-empty sequence of domain parameter names")
    valid_names = DomainParameters.physical_names()
    for n in names:
        if n not in valid_names:
            raise ValueError(f"cannot calibrate {n!r}; calibratable parameters: {', '.join(valid_names)}")
    if len(set(names)) != len(names):
        raise ValueError(f"parameters named twice: {', '.join(names)}")
    start_domain = resolve_domain(start)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    t0 = time.perf_counter()
    if mode == "replay":
        objective: _Objective = ReplayObjective(real, backend, settings, seed, backend_options)
    else:
        objective = RolloutObjective(real, backend, settings, policy, seed, backend_options)
    try:
        if method == "droid":
            theta, history, trace, final = _droid(objective, names, start_domain, settings, progress)
        else:
            theta, history, trace, final = _cmaes(objective, names, start_domain, settings, seed, progress)
    finally:
        objective.close()
    seconds = time.perf_counter() - t0
    start_record: str | dict[str, float] = start if isinstance(start, str) else start_domain.as_dict()
    meta = real.meta or {}
    return CalibrationResult(
        parameters={n: float(v) for n, v in zip(names, theta)},
        history=history, sim_steps=int(objective.sim_steps), seconds=seconds, method=method, mode=mode,
        backend=backend, start={n: float(getattr(start_domain, n)) for n in names}, start_domain=start_record,
        evaluations=int(objective.evaluations), distance=final,
        settings={**settings.as_dict(), "seed": int(seed),
                  **({"policy": getattr(objective, "policy", None), "stochastic": getattr(objective, "stochastic", None)}
                     if mode == "rollout" else {})},
        trace=[{n: float(v) for n, v in zip(names, x)} for x in trace],
        real={"transitions": len(real), "episodes": len(real.episode_bounds()), "has_state": real.has_state,
              **{k: meta[k] for k in ("backend", "policy", "episodes", "seed", "effects", "domain") if k in meta}},
    )


def replay_speed(real: Transitions, backend: str = "mujoco", candidates: int = 9, repeats: int = 3,
                 threads: int | None = None) -> dict[str, Any]:
    """Replay mode's physics steps per second, batched against a plain Python loop over the engine.

    Each round evaluates ``candidates`` parameter sets (one DROID iteration with central differences on
    four parameters has 9) on every real transition, batched and looped, interleaved; medians.
    """
    from dr_bench.domain.parameters import SOURCE

    probes = [SOURCE.replace(torso_mass=SOURCE.torso_mass + 0.01 * i) for i in range(candidates)]
    rates: dict[str, list[float]] = {"batched": [], "loop": []}
    cpu_rates: dict[str, list[float]] = {"batched": [], "loop": []}  # per CPU-second of this process
    load_before = os.getloadavg()
    objectives = {
        label: ReplayObjective(real, backend, CalibrationSettings(batched=(label == "batched"), threads=threads))
        for label in rates
    }
    try:
        objectives["batched"].predict(probes[:1])  # build the models and the thread pool once
        predictions: dict[str, list[np.ndarray]] = {}
        for _ in range(repeats):
            for label, objective in objectives.items():
                before = objective.sim_steps
                t0, c0 = time.perf_counter(), time.process_time()
                predictions[label] = objective.predict(probes)
                steps = objective.sim_steps - before
                rates[label].append(steps / (time.perf_counter() - t0))
                cpu_rates[label].append(steps / max(time.process_time() - c0, 1e-9))
        max_diff = max(float(np.max(np.abs(a - b))) for a, b in zip(predictions["batched"], predictions["loop"]))
    finally:
        for objective in objectives.values():
            objective.close()
    batched, loop = float(np.median(rates["batched"])), float(np.median(rates["loop"]))
    return {
        "backend": backend, "transitions": len(real), "candidates": candidates, "repeats": repeats,
        "physics_steps_per_round": candidates * len(real) * FRAME_SKIP,
        "threads": threads or min(os.cpu_count() or 1, 8), "cpu_count": os.cpu_count(),
        "steps_per_s": {"batched": batched, "loop": loop},
        "rounds": rates, "ratio": batched / loop, "target": 1.5,
        "steps_per_cpu_s": {k: float(np.median(v)) for k, v in cpu_rates.items()},
        "load_average_1min": {"before": load_before[0], "after": os.getloadavg()[0]},
        "max_abs_difference": max_diff,
    }
