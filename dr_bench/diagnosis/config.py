"""The settings of a diagnosis, and the names its report uses for the gap and the phases."""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from dr_bench.errors import SettingError

PHASES = ("stance", "flight")
GAP_METRIC = (
    "held-out one-step prediction error: mean over transitions and the 11 observation signals of the "
    "squared difference between the simulator's next observation (replayed from the recorded state "
    "with the recorded action) and the recorded one, each signal divided by its spread (std) in the "
    "data, minus the data's noise floor"
)


@dataclass(frozen=True)
class DataSettings:
    """How the data are cut into units and split (:mod:`.data`)."""

    min_episodes: int = 2  # split units (episodes, or blocks) each part of the split needs
    min_rows: int = 100  # usable transitions each part needs
    #: rows per block of a long episode, the second clustering of the gap's detection (``data.blocks``). Under
    #: the simulator as given, when it is right, a row's residual is sensor noise on its own start and on the
    #: next rows of its horizon (at most 16 in the multi-step test), so blocks this long are nearly
    #: independent, and a file of a few long episodes still gives enough clusters for its SE. Candidates keep
    #: whole episodes: where a policy repeats one trajectory, a stand-in's error is alike in every episode but
    #: not along it, and blocks would let such stand-ins pass. A file of too few episodes to split by episode
    #: is split, and clustered, by blocks (``data.split_units``).
    block_rows: int = 64
    #: a file whose positions move as if its control step differed from the simulator's by more than this
    #: share gets a caution (well above the estimate's own error on data recorded at the simulator's step)
    step_tolerance: float = 0.1


@dataclass(frozen=True)
class FitSettings:
    """The fits' search (:mod:`.fit`): a coarse grid, then Gauss-Newton steps in each effect's coordinate."""

    grid_factors: tuple[float, ...] = (0.6, 1.0, 1.6)  # log effects: nominal times these
    linear_grid: tuple[float, ...] = (0.3, 1.0, 2.5)  # damping, armature: nominal times these
    gn_steps: int = 6  # Gauss-Newton steps of one effect's fit
    set_gn_steps: int = 4  # joint steps on a set of effects
    fd_step: float = 0.02  # finite-difference step of a Jacobian column, in the search coordinate
    interval_z: float = 1.959964  # two-sided 95 % normal quantile of the reported intervals
    step_tol: float = 5e-4  # stop when a step changes the (log) parameter by less than this
    memo_size: int = 64  # residuals a fitter keeps (64 x 720 rows x 11 signals: 4 MB)
    bound_margin: float = 0.01  # a fitted value within this share of the bounds' span of a bound is "at" it


@dataclass(frozen=True)
class NoiseSettings:
    """The noise floor's estimate (:mod:`.noise`)."""

    rows_per_feature: int = 20  # the local model uses its full feature set once it has this many rows each
    replay_floor_rows: int = 600  # held-out rows the simulator's own replay floor is measured on
    jdiag_range: tuple[float, float] = (0.2, 1.5)  # plausible mean one-step Jacobian diagonal (clipped to it)
    shift_rounds: int = 2  # re-estimates of the mean shift's lag covariance ...
    shift_draws: int = 2  # ... with this many perturbed replays each


@dataclass(frozen=True)
class ScalingSettings:
    """When a set of fitted values reads as a common scaling of others (:mod:`.scaling`)."""

    #: spread of the log factors that counts as one (weakly seen ones scatter under noise)
    tolerance: float = 0.15
    #: a common factor at least this far from 1 makes a set's shared scaling a possible stand-in (smaller ones,
    #: such as every link a few per cent heavier in Gymnasium's Hopper-v5, are read as what they are). The
    #: reading only acts when it needs an effect the library excludes; a larger threshold lets a moderately
    #: changed withheld effect (the motors' gain) pass as the others' common scaling.
    stand_in: float = 1.15


@dataclass(frozen=True)
class LimitsSettings:
    """The search for the smallest change the data would show (:mod:`.limits`)."""

    grid_per_decade: int = 24  # the line search tries this many points per decade of |xi| ...
    xi_min: float = 1e-9  # ... from this change up
    bisections: int = 40
    #: a replayed change whose lambda is off the target by more than this factor is solved again from the
    #: secant through it, at most ``refine_rounds`` times
    lambda_tolerance: float = 1.5
    refine_rounds: int = 2
    #: the search's single fits serve as probes where they moved the value by this much in u (less: the change
    #: is rounding; more: far from linear)
    free_probe: tuple[float, float] = (1e-3, 0.7)
    #: delays tried each way: a one-step delay moves every row's command, so more is rarely needed
    delay_steps_max: int = 3


@dataclass
class DiagnosisConfig:
    """Settings of a diagnosis (the defaults are what the published results use). Why each threshold has
    its value, and the evidence for it: results/diagnosis/thresholds.md."""

    heldout_fraction: float = 0.3  # the share of the episodes (or blocks) held out from the fits
    heldout_rows_max: int = 20_000  # held-out transitions scored: a larger file's held-out episodes are sampled
    #                                 (seeded, whole ones) to about this many (every candidate replays them all)
    fit_rows: int = 1200  # fitting subsample, engines that batch rollouts
    fit_rows_unbatched: int = 500  # engines that replay in a Python loop (PyBullet)
    set_rows_fraction: float = 0.6  # sets of effects are fitted on this share of the fitting subsample
    set_top: int = 3  # while the set fails, forward selection also tries the best this many single effects
    partners: int = 2  # ... and the additions a linearized step screens best
    set_reduction: float = 0.1  # an addition is kept when it removes this share of what the set leaves (a
    #                               larger share refuses true additions that are significant, paired)
    detect_min: float = 0.01  # a fitted effect that improves held-out predictions by this share of the floor
    #                            (and significantly) shows a gap even when the floor's uncertainty hides it
    tail_cut: float = 20.0  # paired comparisons leave out rows where the baseline errs beyond this many
    #                         times its median (PyBullet's inexact contact replay; inf keeps every row)
    horizon_steps: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
    horizon_starts: int = 150
    z: float = 3.0  # standard errors for "within the floor"
    multistep_steps: tuple[int, ...] = (4, 8, 16)  # horizons of the multi-step test (:mod:`.multistep`)
    multistep_starts: int = 400  # held-out starts it replays from
    multistep_candidates: int = 3  # best candidates it tries before the verdict gives up
    multistep_fit_steps: int = 4  # a tried candidate is refitted on the error after 2 to this many steps
    multistep_floor_tolerance: float = 0.35  # a cause's multi-step error may exceed its floor by this share
    #                                          (the floor is simulated from the estimated noise, itself uncertain)
    multistep_fit_share: float = 1e-4  # ... and leave this share of the simulator's excess at each horizon (a
    #                                    fitted value is never exact; where the floor is nil, at zero noise,
    #                                    this is all a cause may leave, and a stand-in leaves more)
    multistep_detect_tolerance: float = 0.5  # ... the simulator's must exceed it by more to show a gap
    multistep_leave: float = 0.25  # share of the simulator's multi-step excess a cause may leave
    multistep_name_z: float = 6.0  # a cause only the multi-step test sees is named when it gains there by this
    #                                 many SE, paired: stricter than z, as with the one-step test blind a
    #                                 withheld effect's stand-in gains there almost as much as a cause
    multistep_extend_share: float = 3e-4  # an addition to a set that passes must remove this share of the
    #                                     simulator's multi-step excess (at zero noise a spurious addition's
    #                                     tiny gain is still many SE)
    multistep_grow: int = 2  # effects a candidate that fails it may gain by selection on the multi-step error
    floor_tolerance: float = 0.15  # relative uncertainty of the estimated noise floor
    signal_tolerance: float = 0.02  # share of a signal's gap a cause may leave (beyond the floor's uncertainty)
    explained_min: float = 0.9999  # share of the total gap a cause must remove (beyond the floor's uncertainty)
    misfit_floors: float = 10.0  # ... and the sampling error it may claim for what it leaves is at most this many
    #                              noise floors (a stand-in's own wide SE must not excuse a large misfit)
    share_min: float = 0.05  # a signal carries the gap when it holds this share of it
    gap_share_named: float = 1e-4  # an effect is named (added to a set, or kept in it) only when it removes
    #                                this share of the simulator's gap: on noise-free data, where any change is
    #                                significant, this is the resolution
    noise_free: float = 1e-12  # data whose noise floor is below this share of the simulator's error are noise-free
    few_heldout_episodes: int = 10  # fewer held-out episodes (the clusters of every SE) make the report caution
    multistep_min_starts: int = 30  # starts a horizon of the multi-step test (or the refit on it) needs
    return_episodes: int = 10
    detection_lambda: float = 10.0  # a report's detection limits are the changes at which an oracle's paired
    #                                 test has this lambda (:mod:`.power`). Why 10: at the config's z = 3 that
    #                                 test's power is Phi(sqrt(10) - 3) = 0.56, about even odds, where what the
    #                                 data show ends (below lambda 9 it misses more often than not); a change
    #                                 3 times as large (lambda 90) it sees with power 1 - 4e-11
    threads: int | None = None  # an engine that takes a thread count (MuJoCo's mujoco.rollout)
    data: DataSettings = field(default_factory=DataSettings)
    fit: FitSettings = field(default_factory=FitSettings)
    noise: NoiseSettings = field(default_factory=NoiseSettings)
    scaling: ScalingSettings = field(default_factory=ScalingSettings)
    limits: LimitsSettings = field(default_factory=LimitsSettings)


#: the groups of :class:`DiagnosisConfig`, whose settings are named ``group.setting`` (``fit.interval_z``)
GROUPS = ("data", "fit", "noise", "scaling", "limits")


def with_settings(settings: Mapping[str, Any], config: DiagnosisConfig | None = None) -> DiagnosisConfig:
    """``config`` (the defaults) with ``settings`` changed: ``{"z": 2.5, "fit.interval_z": 2.576}``, a value as
    its type or as text (``"2.5"``, ``"4,8,16"`` for a tuple, ``"none"``). SettingError (field ``settings``)
    naming an unknown setting or a value of the wrong type or sign."""
    config = config or DiagnosisConfig()
    top: dict[str, Any] = {}
    grouped: dict[str, dict[str, Any]] = {}
    for key, value in settings.items():
        group, _, name = key.rpartition(".")
        owner = getattr(config, group) if group in GROUPS else config if not group else None
        fields = {} if owner is None else {f.name: f for f in dataclasses.fields(owner)}
        if name not in fields or (owner is config and name in GROUPS):
            raise SettingError("settings", f"unknown diagnosis setting {key!r}; settings: {', '.join(setting_names())}")
        kind = typing.get_type_hints(type(owner))[name]
        parsed = _parsed(key, value, kind, getattr(owner, name))
        (grouped.setdefault(group, {}) if group else top)[name] = parsed
    return dataclasses.replace(config, **top, **{g: dataclasses.replace(getattr(config, g), **v)
                                                 for g, v in grouped.items()})


def setting_names() -> list[str]:
    """Every setting :func:`with_settings` takes."""
    config = DiagnosisConfig()
    names = [f.name for f in dataclasses.fields(config) if f.name not in GROUPS]
    return names + [f"{g}.{f.name}" for g in GROUPS for f in dataclasses.fields(getattr(config, g))]


def changed_settings(config: DiagnosisConfig) -> dict[str, Any]:
    """The settings of ``config`` that differ from the defaults, named as :func:`with_settings` takes them
    (``threads`` aside: it changes no result)."""
    default = DiagnosisConfig()
    out: dict[str, Any] = {}
    for name in setting_names():
        if name == "threads":
            continue
        ours = _setting(config, name)
        if ours != _setting(default, name):
            out[name] = list(ours) if isinstance(ours, tuple) else ours
    return out


def _setting(config: DiagnosisConfig, name: str) -> Any:
    """The value of setting ``name`` (``z``, ``fit.interval_z``) in ``config``."""
    group, _, leaf = name.rpartition(".")
    return getattr(getattr(config, group) if group else config, leaf)


def _parsed(key: str, value: Any, kind: Any, default: Any) -> Any:
    """``value`` as the setting's type, checked against the sign of its default; SettingError naming ``key``."""
    args = typing.get_args(kind)
    if type(None) in args:  # int | None: "none" or the number
        if value is None or (isinstance(value, str) and value.strip().lower() == "none"):
            return None
        kind = next(a for a in args if a is not type(None))
    if typing.get_origin(kind) is tuple:
        elements = typing.get_args(kind)
        items = value.split(",") if isinstance(value, str) else list(value) if isinstance(value, (list, tuple)) else []
        parsed = tuple(_number(key, item, elements[0]) for item in items)
        size = None if Ellipsis in elements else len(elements)
        if not parsed or any(not v > 0 for v in parsed) or (size is not None and len(parsed) != size):
            raise SettingError("settings", f"{key} must be a comma-separated list of {size or 'some'} positive "
                                           f"numbers, got {value!r}")
        return parsed
    number = _number(key, value, kind)
    if default is not None and default > 0 and not number > 0:
        raise SettingError("settings", f"{key} must be positive, got {value!r}")
    if key.endswith("_fraction") and not number < 1:
        raise SettingError("settings", f"{key} must be below 1, got {value!r}")
    return number


def _number(key: str, value: Any, kind: type) -> Any:
    try:
        if isinstance(value, str):
            number = kind(value.strip()) if kind is int else float(value)
        elif isinstance(value, bool) or not isinstance(value, (int, float)) or (kind is int and value != int(value)):
            raise ValueError
        else:
            number = kind(value)
    except (ValueError, OverflowError):
        raise SettingError("settings", f"{key} must be {'an integer' if kind is int else 'a number'}, "
                                       f"got {value!r}") from None
    if isinstance(number, float) and math.isnan(number):
        raise SettingError("settings", f"{key} must be a number, got {value!r}")
    return number

