"""The benchmark's grid: configurations × backends × algorithms × seeds, and how DROID's masses are obtained.

Configurations (every run is evaluated on the *target* domain of its engine):

``lower``  train in the source domain (the simulator as it is)
``upper``  train in the target domain (as if training on the real robot)
``udr``    train in the source domain with uniform domain randomization (:func:`dr_bench.domain.randomization.udr`)
``udr-torso`` the same with the torso mass randomized too
``droid``  train in the source domain with the masses that DROID identified from data collected in that
           engine's target domain (:func:`dr_bench.calibration.calibrate`), optionally with UDR around them
``diagnosed``    train on the simulator fix that the gap diagnosis names from the same data budget
                 (:mod:`dr_bench.diagnosis.fix`: every effect of the library, not only masses)
``diagnosed-dr`` the same, each fitted value drawn uniformly in its 95 % interval widened by ``dr_widen``

The domains come from the grid's scenario (:mod:`dr_bench.domain.scenarios`): ``seed`` (the seed report's
source and target, the default) or ``multi`` (a target that differs by effects masses cannot stand in for).

Every field of :class:`Grid`, :class:`DroidSetup` (and :class:`dr_bench.experiments.tune_spec.TuneSpec`)
carries its help in its metadata (:func:`~dr_bench.experiment_fields.param`); the fields are declared in
:mod:`dr_bench.experiment_fields`, which the command line reads without loading the experiments.
A results folder keeps one set of settings (:meth:`Grid.settings`); its run folders are named by
:attr:`RunKey.name`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from dataclasses import replace as dataclasses_replace
from pathlib import Path
from typing import Any

from backends.registry import BACKENDS
from dr_bench.agents import AGENTS, agent_class
from dr_bench.calibration import METHODS, MODES, CalibrationSettings
from dr_bench.domain.parameters import PARAMETERS, load_domain_file
from dr_bench.domain.randomization import UDR_TORSO_PARAMETERS, IntervalRandomizer, udr
from dr_bench.domain.scenarios import get_scenario
from dr_bench.errors import SettingError
from dr_bench.experiment_fields import ALL_CONFIGS, CONFIGS, DEFAULT_CALIBRATION_SETTINGS, DroidSetupFields, GridFields
from dr_bench.io import check_output_folder
from dr_bench.learning_curve import non_finite_score
from dr_bench.names import BUILTIN_POLICIES
from dr_bench.seeds import MAX_SEED, check_seed, seed_error
from dr_bench.training import CHECKPOINT, PROGRESS, RunSpec

#: the configurations that randomize with UDR's spread phi
UDR_CONFIGS = {"udr": None, "udr-torso": UDR_TORSO_PARAMETERS}  # None: the seed report's masses
CONFIG_DESCRIPTIONS = {
    "lower": "train source",
    "upper": "train target",
    "udr": "train source + UDR",
    "udr-torso": "train source + UDR of all four masses (the torso too)",
    "droid": "train source with DROID's masses (replay identification)",
    "droid-rollout": "train source with DROID's masses (rollout identification, the seed report's)",
    "diagnosed": "train on the simulator fix the gap diagnosis names",
    "diagnosed-dr": "train on the diagnosis' fix, each fitted value randomized over its widened interval",
}
#: the configurations trained on the diagnosis' fix: False plain, True randomized over its intervals
DIAGNOSED_CONFIGS = {"diagnosed": False, "diagnosed-dr": True}
#: the calibration mode each DROID configuration identifies its masses with
DROID_MODES = {"droid": None, "droid-rollout": "rollout"}  # None: the grid's DroidSetup.mode (replay)
BENCHMARK_FILE = "benchmark.json"


# ------------------------------------------------------------------------------------ checks
def engines() -> tuple[str, ...]:
    return tuple(sorted(BACKENDS))


def algorithms() -> tuple[str, ...]:
    return tuple(AGENTS)


def check_positive_int(name: str, value: Any, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SettingError(name, f"{name} must be a positive integer, got {value!r}")


def check_names(kind: str, values: Sequence[str], valid: Sequence[str]) -> tuple[str, ...]:
    values = tuple(values)
    if not values:
        raise ValueError(f"give at least one {kind}")
    for value in values:
        if value not in valid:
            raise ValueError(f"unknown {kind} {value!r}; valid: {', '.join(valid)}")
    if len(set(values)) != len(values):
        raise ValueError(f"a {kind} is named twice: {', '.join(values)}")
    return values


def check_seeds(seeds: Sequence[int], unique: bool = True) -> tuple[int, ...]:
    seeds = tuple(seeds)
    if not seeds or any(seed_error(s) for s in seeds):
        raise SettingError("seeds", f"seeds must be integers from 0 to {MAX_SEED}, got {list(seeds)}")
    if unique and len(set(seeds)) != len(seeds):
        raise SettingError("seeds", f"a seed is named twice: {list(seeds)}")
    return seeds


def check_budget(timesteps: int | None, episodes: int | None) -> None:
    if (timesteps is None) == (episodes is None):
        raise SettingError("budget", "give exactly one budget: timesteps or episodes")
    check_positive_int("timesteps", timesteps, allow_none=True)
    check_positive_int("episodes", episodes, allow_none=True)


def check_algo_config(algo_config: Mapping[str, Any]) -> None:
    unknown = sorted(set(algo_config) - set(algorithms()))
    if unknown:
        raise ValueError(f"algo_config names unknown algorithm(s) {', '.join(unknown)}")


# ------------------------------------------------------------------------------------ DROID's setup
@dataclass(frozen=True)
class DroidSetup(DroidSetupFields):
    """How DROID's parameters are obtained for the ``droid`` configurations (per engine; the fields:
    :class:`~dr_bench.experiment_fields.DroidSetupFields`)."""

    def __post_init__(self) -> None:
        check_positive_int("calibration episodes", self.episodes)
        check_seed(self.seed, "calibration seed")
        if str(self.policy) not in BUILTIN_POLICIES and not Path(self.policy).exists():  # a file or rl-zoo3 folder
            raise ValueError(f"calibration policy {self.policy!r} is neither {' nor '.join(BUILTIN_POLICIES)} nor a "
                             "model file or folder")
        if self.method not in METHODS:
            raise ValueError(f"unknown calibration method {self.method!r}; methods: {', '.join(METHODS)}")
        if self.mode not in MODES:
            raise ValueError(f"unknown calibration mode {self.mode!r}; modes: {', '.join(MODES)}")
        valid = set(CalibrationSettings.__dataclass_fields__)
        unknown = sorted(set(self.settings) - valid)
        if unknown:
            raise ValueError(f"unknown calibration setting {unknown[0]!r}; settings: {', '.join(sorted(valid))}")
        CalibrationSettings(**self.settings)  # validates the values


# ------------------------------------------------------------------------------------ the grid
@dataclass(frozen=True)
class RunKey:
    config: str
    backend: str
    algo: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.config}_{self.backend}_{self.algo}_s{self.seed}"


@dataclass(frozen=True)
class Grid(GridFields):
    """A benchmark grid. Lists name what to run; the other fields (:class:`~dr_bench.experiment_fields.GridFields`)
    define every run (see :meth:`settings`)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "configs", check_names("configuration", self.configs, ALL_CONFIGS))
        object.__setattr__(self, "backends", check_names("backend", self.backends, engines()))
        object.__setattr__(self, "algos", check_names("algorithm", self.algos, algorithms()))
        object.__setattr__(self, "seeds", check_seeds(self.seeds))
        check_budget(self.timesteps, self.episodes)
        check_positive_int("eval_every", self.eval_every)
        check_positive_int("eval_episodes", self.eval_episodes)
        check_positive_int("eval_every_timesteps", self.eval_every_timesteps, allow_none=True)
        check_positive_int("cross_episodes", self.cross_episodes, allow_none=True)
        check_positive_int("final_episodes", self.final_episodes, allow_none=True)
        udr(self.phi)  # validates phi in (0, 1)
        get_scenario(self.scenario)
        if isinstance(self.dr_widen, bool) or not isinstance(self.dr_widen, (int, float)) or not self.dr_widen > 0:
            raise SettingError("dr_widen", f"dr_widen must be a positive number, got {self.dr_widen!r}")
        check_algo_config(self.algo_config)
        if isinstance(self.calibration, Mapping):
            object.__setattr__(self, "calibration", DroidSetup(**self.calibration))

    def runs(self) -> list[RunKey]:
        return [RunKey(c, b, a, s) for a in self.algos for b in self.backends for c in self.configs for s in self.seeds]

    def settings(self) -> dict[str, Any]:
        """What makes two grids' runs the same runs (a results folder keeps one set of settings). φ belongs to
        the settings only when a configuration uses it (udr, or droid with droid_udr), DROID's setup only
        when a DROID configuration runs: a folder can first hold lower and upper runs, and later gain udr and
        droid runs whose φ and η were chosen meanwhile (:func:`check_folder` merges the settings)."""
        droid = any(c in DROID_MODES for c in self.configs)
        data = {"timesteps": self.timesteps, "episodes": self.episodes, "eval_every": self.eval_every,
                "eval_episodes": self.eval_episodes, "algo_config": self.algo_config,
                "cross_episodes": self.cross_episodes or self.eval_episodes,
                # what each algorithm trains with, resolved: a preset whose entry changed is another grid
                "hyperparameters": self.hyperparameters()}
        if any(c in UDR_CONFIGS for c in self.configs) or (droid and self.droid_udr):
            data["phi"] = self.phi
        diagnosed = any(c in DIAGNOSED_CONFIGS for c in self.configs)
        if droid or diagnosed:  # the data budget both identify from
            data.update(calibration=asdict(self.calibration))
        if droid:
            data.update(droid_udr=self.droid_udr,
                        calibration_settings=CalibrationSettings.of(self.calibration.settings).as_dict())
        if "diagnosed-dr" in self.configs:
            data["dr_widen"] = self.dr_widen
        # settings added after folders were made: in the settings only when given, so those folders keep theirs
        if self.final_episodes is not None:
            data["final_episodes"] = self.final_episodes
        if self.eval_every_timesteps is not None:
            data["eval_every_timesteps"] = self.eval_every_timesteps
        if self.scenario != "seed":
            data["scenario"] = self.scenario
        return json.loads(json.dumps(data))

    def hyperparameters(self) -> dict[str, dict[str, Any]]:
        """Per algorithm of the grid, every hyperparameter its runs train with (as their metrics.json records)."""
        return {algo: agent_class(algo).hyperparameters(self.algo_config.get(algo, {})) for algo in self.algos}

    def describe(self) -> dict[str, Any]:
        return {"configs": list(self.configs), "backends": list(self.backends), "algos": list(self.algos),
                "seeds": list(self.seeds), **self.settings()}

    def run_spec(self, key: RunKey, learned: Mapping[str, Any] | None = None) -> RunSpec:
        """The run of ``key``; ``learned``: what its configuration learned from target data first (DROID's
        domain, or the diagnosis' fix with its ``domain`` and ``intervals``)."""
        scenario = get_scenario(self.scenario)
        source = scenario.source if isinstance(scenario.source, str) else dict(scenario.source)
        randomizer = None
        if key.config == "lower":
            train_domain: str | dict[str, Any] = source
        elif key.config == "upper":
            train_domain = scenario.target if isinstance(scenario.target, str) else dict(scenario.target)
        elif key.config in UDR_CONFIGS:
            train_domain = source
            masses = UDR_CONFIGS[key.config]
            randomizer = (udr(self.phi, base=source) if masses is None
                          else udr(self.phi, base=source, parameters=masses)).describe()
        elif learned is None:
            raise ValueError(f"{key.name}: what {key.config} learns from {key.backend}'s target data is not known yet")
        elif key.config in DIAGNOSED_CONFIGS:
            train_domain = dict(learned["domain"])
            if DIAGNOSED_CONFIGS[key.config] and learned.get("intervals"):
                randomizer = IntervalRandomizer(widened(learned["domain"], learned["intervals"], self.dr_widen),
                                                base=train_domain).describe()
        else:  # droid, droid-rollout
            train_domain = dict(learned)
            if self.droid_udr:
                randomizer = udr(self.phi, base=train_domain).describe()
        target = scenario.target if isinstance(scenario.target, str) else dict(scenario.target)
        return RunSpec(algo=key.algo, backend=key.backend, train_domain=train_domain, eval_domain=target,
                       timesteps=self.timesteps, episodes=self.episodes, seed=key.seed, eval_every=self.eval_every,
                       eval_every_timesteps=self.eval_every_timesteps, eval_episodes=self.eval_episodes,
                       config=dict(self.algo_config.get(key.algo, {})), randomizer=randomizer,
                       final_episodes=self.final_episodes)


def widened(domain: Mapping[str, Any], intervals: Mapping[str, Sequence[float]], factor: float) -> dict[str, list[float]]:
    """Each fitted value's interval with both sides widened ``factor`` times around the value, kept inside the
    parameter's bounds."""
    bounds = {}
    for name, (low, high) in intervals.items():
        value = float(domain[name])
        parameter = PARAMETERS[name]
        floor, ceiling = parameter.bounds
        wide = [value - factor * (value - low), value + factor * (high - value)]
        if parameter.low_excluded:
            floor = max(floor, 1e-3 * value)  # a mass stays positive
        bounds[name] = [max(floor, wide[0]), min(ceiling, wide[1])]
    return bounds


def calibration_of(grid: Grid, config: str) -> DroidSetup:
    """How a DROID configuration identifies its masses: the grid's setup, in that config's mode."""
    mode = DROID_MODES[config]
    return grid.calibration if mode is None else dataclasses_replace(grid.calibration, mode=mode)


# ------------------------------------------------------------------------------------ results folders
def run_folder(out: Path, key: RunKey) -> Path:
    return out / "runs" / key.name


def is_complete(folder: Path) -> bool:
    """A run is complete when training wrote ``metrics.json`` (last) with finite scores and the cross evaluation
    wrote ``cross.json``. Its record alone counts (a clean clone of results/, or a cluster node without shared
    disk, has no model); but a folder that holds the run's checkpoint and no ``model.zip`` lost its final
    agent, and a run that diverged has no score: both are run again (training rebuilds or refuses them)."""
    if not ((folder / "cross.json").is_file() and (folder / "metrics.json").is_file()):
        return False
    if not (folder / "model.zip").is_file() and any((folder / name).exists() for name in (CHECKPOINT, PROGRESS)):
        return False
    try:
        metrics = json.loads((folder / "metrics.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return non_finite_score(metrics) is None


def diagnosis_path(out: Path, backend: str) -> Path:
    """The simulator fix the diagnosed configurations train on (its report, data beside it)."""
    return out / "diagnosis" / f"{backend}_fix.json"


def calibration_path(out: Path, backend: str, config: str = "droid") -> Path:
    """The cache of a DROID configuration's identified parameters (``droid``: ``<engine>.json``)."""
    suffix = "" if config == "droid" else "_" + config.removeprefix("droid-")
    return out / "calibration" / f"{backend}{suffix}.json"


def read_domain_file(path: str | Path) -> dict[str, Any]:
    """DROID's domain from a JSON file (``dr-bench calibrate``'s output or a mapping of parameters);
    a mapping without a preset is taken on top of the source domain."""
    domain = load_domain_file(path)
    return domain if "preset" in domain else {"preset": "source", **domain}


def folder_grid(out: Path) -> Grid:
    """The grid a benchmark folder holds, from its benchmark.json (what it ran, all commands together)."""
    path = Path(out) / BENCHMARK_FILE
    try:
        described = json.loads(path.read_text())["grid"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{out} is not a benchmark folder ({path}: {exc})") from None
    fields = {f for f in Grid.__dataclass_fields__}
    return Grid(**{k: tuple(v) if isinstance(v, list) else v for k, v in described.items() if k in fields})


def check_folder(out: Path, kind: str, settings: Mapping[str, Any], file: str, merge: bool = False) -> dict[str, Any]:
    """Refuse a results folder that holds another ``kind`` of experiment: its settings must be these, or with
    ``merge``, every setting both fix must agree. Returns the folder's settings merged with these."""
    check_output_folder(out, f"{kind} folder")
    path = out / file
    if path.is_file():
        try:
            existing = json.loads(path.read_text()).get("settings")
        except (json.JSONDecodeError, AttributeError):
            raise ValueError(f"{path} is not readable; choose another output folder") from None
        there = existing if isinstance(existing, dict) else {}
        keys = [k for k in settings if k in there] if merge else sorted(set(settings) | set(there))
        diffs = [f"{k} {there.get(k)!r} there, {settings.get(k)!r} here" for k in keys if there.get(k) != settings.get(k)]
        if diffs or not isinstance(existing, dict):
            raise ValueError(f"{out} holds a {kind} with other settings ({'; '.join(diffs) or 'none readable'}); "
                             "choose another output folder")
        return {**there, **settings}
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} exists and is not a folder")
    return dict(settings)


__all__ = ["ALL_CONFIGS", "BENCHMARK_FILE", "CONFIGS", "CONFIG_DESCRIPTIONS", "DEFAULT_CALIBRATION_SETTINGS",
           "DIAGNOSED_CONFIGS", "DROID_MODES", "UDR_CONFIGS", "DroidSetup", "Grid", "RunKey",
           "calibration_of", "calibration_path", "check_folder", "diagnosis_path", "folder_grid", "is_complete",
           "read_domain_file", "run_folder", "widened"]
