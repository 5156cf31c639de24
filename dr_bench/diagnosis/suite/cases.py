"""The suite's cases: what each case is (:class:`CaseSpec`, drawn by :func:`make_case`), its "real" data
(:func:`case_data`) and what a report got right about it (:func:`score_case`).

Two drawings. :func:`make_case` (the suite's): each effect's size is chosen by its signal strength, a
target lambda (:mod:`.strength`), and both engines get half the cases. :func:`make_case_by_size`: the
sizes themselves drawn (factors of 1.2 to 1.6, a fifth of single cases near the limit), 70 % MuJoCo; the
drawing of the suites before, kept so that their cases (and the tests built on them) stay the same.

Suite seeds: :data:`DEV_SEED` is the one thresholds and settings are chosen on; :data:`TEST_SEED` is run
once per release of the diagnosis (or of the suite's drawing), after they are frozen, and is a new seed for
each release (results/diagnosis names the release of each). Seed 0 was the size-drawn suite the thresholds
were first tuned on."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dr_bench.diagnosis.data import prepare, split_episodes
from dr_bench.diagnosis.suite.strength import draw_targets, effect_params
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET
from dr_bench.rollout.collection import collect
from dr_bench.rollout.sensor_noise import add_sensor_noise
from dr_bench.transitions.npz import Transitions

#: sensor noise levels: std of the noise on every recorded state signal, as a fraction of its spread
NOISE_LEVELS = (0.0, 0.005, 0.01, 0.02, 0.05)
#: case kinds in a repeating schedule (35 % single, 10 % pair, 15 % multi, 15 % withheld, 10 %
#: multi_withheld, 15 % clean); its first ten are the schedule suites had before the multi kinds
SCHEDULE = ("single", "withheld", "single", "clean", "single", "pair", "single", "withheld", "single", "clean",
            "multi", "single", "multi_withheld", "pair", "clean", "multi", "single", "withheld", "multi",
            "multi_withheld")
IN_LIBRARY = ("single", "pair", "multi")
WITHHELD = ("withheld", "multi_withheld")
EPISODES, SHORT_EPISODES = 120, 30
DEV_SEED, TEST_SEED = 1, 3
DRAWINGS = ("strength", "size")
#: a true effect that moves the one-step predictions by less than this share of the noise floor is weak
#: (:mod:`dr_bench.diagnosis.visibility`); the tables count such cases apart
WEAK = 0.1
#: the engines cases are made in: engine -> (share of the cases, its settings). Both at their defaults:
#: PyBullet replays exactly from (qpos, qvel), as its armature rotors are synced at each control step.
CASE_ENGINES: dict[str, tuple[float, dict[str, Any]]] = {
    "mujoco": (0.5, {}),
    "pybullet": (0.5, {}),
}
SIZE_DRAWN_ENGINE_SHARES = (0.7, 0.3)  # make_case_by_size's


@dataclass
class CaseSpec:
    index: int
    seed: int
    kind: str
    backend: str
    effects: dict[str, float]
    exclude: list[str]
    noise: float
    obs_only: bool
    short: bool
    near_limit: bool
    backend_options: dict[str, Any] = field(default_factory=dict)
    #: effect -> the lambda its size is chosen for (:mod:`.strength`); empty in a size-drawn case
    target_lambdas: dict[str, float] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"case_{self.index:04d}"


def effect_value(name: str, rng: np.random.Generator, near_limit: bool = False) -> float:
    """A random size for an effect, relative to the target domain (near_limit: a small change)."""
    effect = EFFECTS[name]
    if name == "action_delay":
        return 1.0 if near_limit else float(rng.integers(1, 4))
    if name == "observation_noise":
        return float(rng.uniform(0.002, 0.005) if near_limit else rng.uniform(0.01, 0.05))
    nominal = effect.value_in(TARGET)
    up = bool(rng.integers(0, 2))
    if near_limit:
        factor = {"ground_friction": rng.uniform(1.25, 1.5), "joint_damping": rng.uniform(1.15, 1.3)}.get(
            name, rng.uniform(1.03, 1.08))
    else:
        factor = {"ground_friction": rng.uniform(2.0, 4.0), "joint_damping": rng.uniform(2.0, 4.0),
                  "actuator_gain": rng.uniform(1.15, 1.4), "joint_armature": rng.uniform(1.4, 2.5)}.get(
            name, rng.uniform(1.2, 1.6))
    value = nominal * factor if up else nominal / factor
    low, high = effect.bounds
    return float(min(max(value, low), high))


def make_case(index: int, seed: int, drawing: str = "strength") -> CaseSpec:
    """The ``index``-th case of suite ``seed`` (independent of how many cases the suite has), its effects
    sized by signal strength (``drawing="strength"``: their targets here, their sizes by
    :func:`.strength.size_case` on the case's data) or by size (:func:`make_case_by_size`)."""
    if drawing not in DRAWINGS:
        raise ValueError(f"unknown drawing {drawing!r}; valid: {', '.join(DRAWINGS)}")
    if drawing == "size":
        return make_case_by_size(index, seed)
    spec = _draw(index, seed, [share for share, _ in CASE_ENGINES.values()], near_limits=False)
    targets = draw_targets(list(spec.effects), np.random.default_rng([seed, index, 1]))
    return replace(spec, target_lambdas=targets)


def make_case_by_size(index: int, seed: int) -> CaseSpec:
    """The ``index``-th case of size-drawn suite ``seed``: the drawing of the suites before (module docstring)."""
    return _draw(index, seed, list(SIZE_DRAWN_ENGINE_SHARES), near_limits=True)


def _draw(index: int, seed: int, engine_shares: list[float], near_limits: bool) -> CaseSpec:
    rng = np.random.default_rng([seed, index])
    kind = SCHEDULE[index % len(SCHEDULE)]
    names = list(EFFECTS)
    # effects go round-robin through a seeded order of the library, by kind
    order = [str(n) for n in np.random.default_rng([seed, 7919]).permutation(names)]
    rank = sum(1 for i in range(index) if SCHEDULE[i % len(SCHEDULE)] == kind)
    backend = str(rng.choice(list(CASE_ENGINES), p=engine_shares))
    noise = float(rng.choice(NOISE_LEVELS))
    obs_only = bool(rng.random() < 0.25)
    short = bool(rng.random() < 0.15)
    near = kind == "single" and bool(rng.random() < 0.2) and near_limits
    exclude: list[str] = []
    if kind in ("single", "withheld"):
        chosen = [order[rank % len(order)]]
    elif kind == "pair":
        first = order[rank % len(order)]
        chosen = [first, str(rng.choice([n for n in names if n != first]))]
    elif kind in ("multi", "multi_withheld"):
        first = order[rank % len(order)]
        others = [n for n in names if n != first]
        chosen = [first] + [str(n) for n in rng.choice(others, int(rng.integers(1, 4)), replace=False)]
    else:
        chosen = []
    effects = effect_params({name: effect_value(name, rng, near) for name in chosen})
    if "observation_noise" in effects:
        obs_only = False  # observation noise in an observation-only file is indistinguishable from sensor noise
    if kind == "withheld":
        exclude = list(chosen)
    elif kind == "multi_withheld":
        exclude = [chosen[int(rng.integers(0, len(chosen)))]]
    options = dict(CASE_ENGINES[backend][1])
    return CaseSpec(index, int(rng.integers(0, 2**31 - 1)), kind, backend, effects, exclude, noise, obs_only,
                    short, near, options)


def observation_only(real: Transitions) -> Transitions:
    return Transitions(real.observations, real.actions, real.next_observations, real.rewards, real.terminals,
                       real.timeouts, meta=dict(real.meta))


def case_data(spec: CaseSpec) -> Transitions:
    """The case's "real" data: collected in the target domain with its effects, noise and cuts. A short case
    whose episodes end so early (a heavy torso on light hinges falls within steps) that the diagnosis could not
    split them is collected again with twice the episodes, up to a full case's (the first episodes keep their
    seeds, and data that split are never made again)."""
    episodes = SHORT_EPISODES if spec.short else EPISODES
    while True:
        real = collect(spec.backend, "target", "smooth", episodes=episodes, seed=spec.seed % 100_000,
                       effects=spec.effects or None, backend_options=spec.backend_options)
        real = add_sensor_noise(real, spec.noise, np.random.default_rng(spec.seed + 1))
        real = observation_only(real) if spec.obs_only else real
        if episodes >= EPISODES or _splits(real, spec.seed):
            return real
        episodes = min(2 * episodes, EPISODES)


def _splits(real: Transitions, seed: int) -> bool:
    """Whether the diagnosis (and the case's lambda measurement) can split ``real`` with the case's seed."""
    try:
        split_episodes(prepare(real), seed)
    except ValueError:
        return False
    return True


def true_value(spec: CaseSpec, name: str) -> float:
    """The size the case gave effect ``name``."""
    return float(spec.effects[name])


#: a withheld effect whose own lambda is below this, or a named set whose lambda against the truth is, cannot be
#: told apart from the named set by any test at the report's level (an oracle's power there is about 0.5 at
#: z = 3): such cases are scored apart
DETECTABLE_LAMBDA = 10.0


def score_case(spec: CaseSpec, report: dict[str, Any], lambdas: dict[str, float] | None = None,
               stand_in_lambda: float | None = None) -> dict[str, Any]:
    """What a case's report got right; ``lambdas``: the case's measured lambda of each effect
    (:func:`.strength.measure`), which marks a withheld effect too weak to show as ``below_limit``;
    ``stand_in_lambda``: on a withheld case explained, the named set's lambda against the truth
    (:func:`dr_bench.diagnosis.power.reading_lambda`), which marks a stand-in the data cannot refuse so too."""
    verdict = report["verdict"]
    cands = report["candidates"]
    truth = set(spec.effects)
    out: dict[str, Any] = {"status": verdict["status"], "verdict_effects": "+".join(verdict["effects"]),
                           "top": "+".join(cands[0]["effects"]) if cands else "",
                           "top_explained": cands[0]["explained"] if cands else float("nan")}
    if spec.kind in IN_LIBRARY:
        out["top1"] = bool(cands) and set(cands[0]["effects"]) == truth
        out["correct"] = verdict["status"] == "explained" and set(verdict["effects"]) == truth
        match = next((c for c in cands if set(c["effects"]) == truth), None)
        if match is not None:
            errors = []
            for name in truth:
                true = true_value(spec, name)
                fitted = float(match["params"][name])
                errors.append(abs(fitted - true) / abs(true) if true else abs(fitted))
            out["param_error"] = float(max(errors))
            out["shrinkage"] = float(match["explained"])
        else:
            out["param_error"], out["shrinkage"] = float("nan"), float("nan")
    elif spec.kind in WITHHELD:
        out["correct"] = verdict["status"] == "unexplained"
        out["false_verdict"] = verdict["status"] == "explained"  # named a wrong effect
        weak = bool(lambdas) and any(lambdas.get(n, math.inf) < DETECTABLE_LAMBDA for n in spec.exclude)
        if stand_in_lambda is not None:
            out["stand_in_lambda"] = float(stand_in_lambda)
        if lambdas or stand_in_lambda is not None:
            out["below_limit"] = weak or (stand_in_lambda is not None and stand_in_lambda < DETECTABLE_LAMBDA)
    else:
        out["correct"] = verdict["status"] == "no_gap"
        out["false_verdict"] = not out["correct"]
    out["missed"] = spec.kind != "clean" and verdict["status"] == "no_gap"
    return out


