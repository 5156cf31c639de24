"""The diagnosis report as types: dataclasses whose :meth:`Report.to_dict` is the report's JSON, and
the JSON Schema (draft 2020-12) generated from them, :data:`REPORT_SCHEMA`.

A field's Python type gives its schema (``float``: number, ``int``: integer, ``list[X]``: array of X,
``dict[str, X]``: object of X, ``X | None``: X or null, a dataclass: an object with its fields
required); a field's metadata adds constraints (``schema``: enum, bounds, ...) or leaves the key out
of the report when it is None (``omit_none``: keys only some reports have, e.g. ``verdict.reason``).
:func:`dr_bench.diagnosis.schema.validate_report` checks a report read back from a file.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from dr_bench.diagnosis.config import PHASES
from dr_bench.domain.effects import EFFECTS
from dr_bench.envs.hopper import OBSERVATION_NAMES

STATUSES = ("explained", "unexplained", "no_gap")
#: effect name -> its fitted value, e.g. {"torso_mass": 3.53}
Params = dict[str, float]
PARAMS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "propertyNames": {"enum": list(EFFECTS)},
    "additionalProperties": {"type": "number"},
}
EFFECT_LIST = {"items": {"enum": list(EFFECTS)}, "uniqueItems": True}
#: effect name -> [low, high], the 95 % confidence interval of its parameter (continuous effects)
Intervals = dict[str, list[float]]
INTERVALS_SCHEMA: dict[str, Any] = {
    "type": "object",
    "propertyNames": {"enum": list(EFFECTS)},
    "additionalProperties": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
}


def _field(schema: dict[str, Any] | None = None, omit_none: bool = False, **options: Any) -> Any:
    """A dataclass field with schema metadata: ``schema`` merged into the generated one (a ``type`` in
    it replaces the generated schema), ``omit_none`` leaves the key out when the value is None."""
    if omit_none:
        options.setdefault("default", None)
    return field(metadata={"schema": schema or {}, "omit_none": omit_none}, **options)


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return value.to_dict()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


class _ReportPart:
    """A dataclass of the report: ``to_dict`` gives its JSON object, fields in declaration order."""

    def to_dict(self) -> dict[str, Any]:
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None and f.metadata.get("omit_none"):
                continue
            out[f.name] = _plain(value)
        return out


@dataclass
class WhereCell(_ReportPart):
    signal: str = _field({"enum": list(OBSERVATION_NAMES)})
    phase: str = _field({"enum": list(PHASES)})
    share: float = _field({"minimum": 0, "maximum": 1})  # of the held-out gap (or raw residual)


@dataclass
class HorizonPoint(_ReportPart):
    steps: int = _field({"minimum": 1})  # control steps of open-loop rollout
    before: float = _field()  # RMS standardized observation error, the simulator as given
    after: float = _field()  # with the effects of the verdict (or the best stand-in)
    starts: int = _field()  # held-out starts whose episode lasts this long


@dataclass
class Candidate(_ReportPart):
    effects: list[str] = _field({**EFFECT_LIST, "minItems": 1})
    params: Params = _field(PARAMS_SCHEMA)
    explained: float = _field()  # share of the held-out gap removed
    explained_by_signal: dict[str, float] = _field()  # of each signal that carries the gap
    gap_after: float = _field()
    fit_loss: float | None = _field()
    at_bound: list[str] = _field()
    accounts_for_gap: bool = _field()
    reasons: list[str] = _field()  # why not, when it does not
    replays: int = _field()  # replays its fit took


@dataclass
class Verdict(_ReportPart):
    status: str = _field({"enum": list(STATUSES)})
    effects: list[str] = _field(EFFECT_LIST)
    params: Params = _field(PARAMS_SCHEMA)
    explained: float = _field()
    reason: str | None = _field(omit_none=True)  # why unexplained or no gap; when explained, a note on the set
    intervals: Intervals | None = _field(INTERVALS_SCHEMA, omit_none=True)  # of params, when explained
    # where only the multi-step test shows the gap (``explained`` is then a share of noise): the share of the
    # simulator's multi-step excess the cause removes, at the horizon (steps) where that excess is most significant
    horizon_explained: float | None = _field(omit_none=True)
    horizon_steps: int | None = _field({"minimum": 1}, omit_none=True)


@dataclass
class Gap(_ReportPart):
    metric: str = _field()
    before: float = _field()
    after: float = _field()
    split: str = _field({"const": "held-out"})
    after_effects: list[str] = _field()
    raw_before: float = _field()
    raw_after: float = _field()
    noise_floor: float = _field()
    se_before: float = _field()
    by_signal_before: dict[str, float] = _field()


@dataclass
class ReturnGap(_ReportPart):
    real: float = _field()  # the data's mean episode return
    episodes: int = _field()
    sim_before: float = _field()
    before: float = _field()  # |simulated - real| mean return, the simulator as given
    sim_after: float = _field()
    after: float = _field()  # with the effects of the verdict


@dataclass
class MultiStepPoint(_ReportPart):
    steps: int = _field({"minimum": 1})  # control steps of open-loop replay from a held-out state
    error: float = _field()  # mean squared standardized error after that many steps
    floor: float = _field()  # the same, simulated from the model with the estimated sensor noise
    excess: float = _field()  # error - floor
    se: float = _field()  # its episode-clustered standard error
    starts: int = _field()
    se_blocks: float | None = _field(omit_none=True)  # clustered by blocks of long episodes (absent before it)


@dataclass
class MultiStepModel(_ReportPart):
    effects: list[str] = _field(EFFECT_LIST)  # [] for the simulator as given
    passes: bool = _field()  # no horizon shows an error significantly above the floor
    points: list[MultiStepPoint] = _field()


@dataclass
class StandIn(_ReportPart):
    effects: list[str] = _field(EFFECT_LIST)
    params: Params = _field(PARAMS_SCHEMA)
    explained: float = _field()
    reasons: list[str] = _field()
    intervals: Intervals | None = _field(INTERVALS_SCHEMA, omit_none=True)  # of params


@dataclass
class SignalFloor(_ReportPart):
    sensor_std: float = _field()
    floor: float = _field()
    jacobian_diagonal: float = _field()
    replay_floor: float = _field()


@dataclass
class NoiseFloorReport(_ReportPart):
    method: str = _field()
    estimated_from: list[str] = _field()
    total: float = _field()
    signals: dict[str, SignalFloor] = _field()
    observation_noise_std: float = _field()
    observation_noise_from: str = _field()


@dataclass
class SelectionStep(_ReportPart):
    """A step of the selection: forward, the best addition to the set and whether it was kept; backward,
    an effect removed because keeping it was not significant."""

    effects: list[str] = _field({**EFFECT_LIST, "minItems": 1})  # the set after the step
    added: list[str] = _field(EFFECT_LIST)  # forward selection's addition ...
    removed: list[str] = _field(EFFECT_LIST)  # ... or backward elimination's removal
    params: Params = _field(PARAMS_SCHEMA)
    explained: float = _field()  # held-out share of the gap the set removes
    gain: float = _field()  # paired held-out improvement over the set before
    se: float = _field()
    z: float | None = _field()  # gain / se (None when se is 0)
    needed: float = _field()  # the improvement a kept step must exceed
    accepted: bool = _field()
    reason: str = _field()
    tried: list[list[str]] = _field()  # every addition fitted at this step (sets after it)


@dataclass
class PairedImprovement(_ReportPart):
    gain: float = _field()
    se: float = _field()
    effects: list[str] = _field()


@dataclass
class DataSummary(_ReportPart):
    transitions: int = _field()
    episodes: int = _field()
    fit_transitions: int = _field()
    heldout_transitions: int = _field()
    fit_subsample: int = _field()
    has_state: bool = _field()
    unusable_transitions: int = _field()
    stance_fraction: float = _field()
    signal_spread: dict[str, float] = _field()
    heldout_episodes: int | None = _field(omit_none=True)  # the clusters of every SE (absent in reports before it)
    heldout_sampled_from: int | None = _field(omit_none=True)  # the held-out transitions before sampling, when sampled
    heldout_blocks: int | None = _field(omit_none=True)  # the gap detection's second clustering (absent before it)
    split_by: str | None = _field({"enum": ["episodes", "blocks"]}, omit_none=True)  # the split's and SEs' unit
    step_seconds: float | None = _field(omit_none=True)  # the control step the recorded positions move by
    caution: str | None = _field(omit_none=True)  # why the verdict may be less reliable than its tests say


@dataclass
class Simulator(_ReportPart):
    backend: str = _field()
    domain: dict[str, float] = _field()
    frame_skip: int = _field()
    backend_options: dict[str, Any] = _field(default_factory=dict)


@dataclass
class Timing(_ReportPart):
    total_s: float = _field()
    simulation_s: float = _field()
    fitting_s: float = _field()
    diagnosis_before_horizon_s: float = _field()
    replayed_transitions: int = _field()
    batched_engine: bool = _field()
    return_gap_s: float | None = _field(omit_none=True)
    detection_limits_s: float | None = _field(omit_none=True)  # besides total_s, as return_gap_s
    detection_limits_transitions: int | None = _field(omit_none=True)  # besides replayed_transitions


@dataclass
class DetectionLimit(_ReportPart):
    """The smallest change of an effect's parameter these data would have shown: the change at which the
    oracle's paired test has lambda = ``DiagnosisConfig.detection_lambda`` (:mod:`.limits`)."""

    parameter: str = _field()  # the effect's parameter, e.g. "torso_mass"
    unit: str = _field()
    reference: float = _field()  # its value in the model the change is from (the verdict's, or the simulator's)
    # [down, up] in the parameter's unit (down negative); None: no change within the effect's bounds shows
    change: list[float | None] = _field({"minItems": 2, "maxItems": 2})
    lambda_at_change: list[float | None] = _field({"minItems": 2, "maxItems": 2})
    # each way's lambda: replayed at its change, or on the secant through the other way's replay
    replayed: list[bool] = _field({"minItems": 2, "maxItems": 2})


@dataclass
class Plots(_ReportPart):
    where: str = _field()  # file names, beside the report
    horizon: str = _field()


@dataclass
class Report(_ReportPart):
    """A diagnosis report; the keys after ``timing`` are the files a pipeline wrote beside it."""

    where: list[WhereCell] = _field({"minItems": 1})  # largest share first
    horizon: list[HorizonPoint] = _field()
    candidates: list[Candidate] = _field()  # best first
    verdict: Verdict = _field()
    gap: Gap = _field()
    return_gap: ReturnGap | None = _field()
    stand_in: StandIn | None = _field()
    noise_floor: NoiseFloorReport = _field()
    where_basis: str = _field({"enum": ["above_noise_floor", "raw_residual"]})
    detected_by: str | None = _field()
    gap_reference: str = _field()
    best_paired_improvement: PairedImprovement = _field()
    carrying_signals: list[str] = _field()
    data: DataSummary = _field()
    simulator: Simulator = _field()
    library: list[str] = _field()
    selection: list[SelectionStep] = _field()  # forward selection from the best single candidate
    sets_fitted: int = _field()  # sets of two or more effects fitted
    method: str = _field()
    seed: int = _field()
    timing: Timing = _field()
    multistep: list[MultiStepModel] | None = _field(omit_none=True)  # the multi-step test, nominal first
    # for each effect of the library the verdict does not name (but observation noise, which moves no
    # prediction): the smallest change these data would have shown (absent in reports before it)
    detection_limits: dict[str, DetectionLimit] | None = _field({"propertyNames": {"enum": list(EFFECTS)}},
                                                                omit_none=True)
    command: str | None = _field(omit_none=True)
    # the settings that differ from DiagnosisConfig's defaults, named as with_settings takes them (absent: none)
    settings: dict[str, Any] | None = _field(omit_none=True)
    plots: Plots | None = _field(omit_none=True)
    rerun: str | None = _field(omit_none=True)


# ---------------------------------------------------------------------------------------- schema
_SCALARS = {float: "number", int: "integer", str: "string", bool: "boolean"}


def type_schema(hint: Any) -> dict[str, Any]:
    """The JSON Schema of a field's type (see the module's docstring)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return {}
    if hint in _SCALARS:
        return {"type": _SCALARS[hint]}
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        schema = type_schema(inner[0]) if len(inner) == 1 else {"anyOf": [type_schema(a) for a in inner]}
        return {"oneOf": [{"type": "null"}, schema]} if len(inner) < len(args) else schema
    if origin is list:
        return {"type": "array", "items": type_schema(args[0])}
    if origin is dict:
        return {"type": "object", "additionalProperties": type_schema(args[1])}
    if dataclasses.is_dataclass(hint):
        return dataclass_schema(hint)
    raise TypeError(f"no JSON Schema for {hint!r}")


def dataclass_schema(cls: type) -> dict[str, Any]:
    """An object with the dataclass' fields; every field is required except ``omit_none`` ones."""
    hints = typing.get_type_hints(cls)
    properties, required = {}, []
    for f in dataclasses.fields(cls):
        extra = f.metadata.get("schema", {})
        hint = hints[f.name]
        if f.metadata.get("omit_none"):
            hint = next(a for a in typing.get_args(hint) if a is not type(None))
        else:
            required.append(f.name)
        properties[f.name] = dict(extra) if "type" in extra else {**type_schema(hint), **extra}
    return {"type": "object", "required": required, "properties": properties}


REPORT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "dr-bench gap diagnosis report",
    **dataclass_schema(Report),
}
