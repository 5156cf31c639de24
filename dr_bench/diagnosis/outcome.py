"""What the search over the candidate library keeps: its selection steps and its outcome (the ranked
candidates and the verdict), and how it keys a set of effects."""

from __future__ import annotations

from dataclasses import dataclass, field

from dr_bench.diagnosis.multistep import MultiStep, horizon_passes
from dr_bench.diagnosis.scoring import Judge, Scored
from dr_bench.domain.effects import EFFECTS


def effect_key(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """A set of effects as the search keys it: unique names in the library's order."""
    return tuple(sorted(set(names), key=list(EFFECTS).index))


@dataclass
class SearchStep:
    """One step of the search's selection (forward or backward), as the search keeps it; the report's
    :class:`~dr_bench.diagnosis.report.SelectionStep` is its published form (lists, z, params)."""

    effects: tuple[str, ...]  # the set after the step
    added: tuple[str, ...]  # what the step adds (forward) ...
    values: dict[str, float]
    explained: float  # held-out share of the nominal gap the set removes
    gain: float  # paired held-out improvement over the set before (sum over signals)
    se: float  # its episode-clustered standard error
    needed: float  # the improvement a kept step must exceed
    accepted: bool
    reason: str
    tried: list[tuple[str, ...]] = field(default_factory=list)  # every addition fitted at this step
    removed: tuple[str, ...] = ()  # ... or removes (backward elimination; gain: what keeping it gains)


@dataclass
class Outcome:
    """What the search found: every model kept, the ranked candidates and the verdict."""

    scored: dict[tuple[str, ...], Scored]  # () is the nominal simulator
    candidates: list[Scored]  # best first
    status: str  # "explained", "unexplained" or "no_gap"
    chosen: Scored | None  # the cause, when explained
    stand_in: Scored | None  # the best candidate, when unexplained
    judge: Judge
    fit_subsample: int  # fitting rows the single effects were fitted on
    sets_fitted: int  # effect sets of two or more fitted by forward selection
    selection: list[SearchStep]
    obs_noise: float  # the observation_noise effect's std (absolute)
    obs_noise_how: str  # how it was estimated
    #: the reading of the best candidate, up to a common scaling, that needs excluded effects (and their values)
    equivalent: dict[str, float] | None = None
    #: 95 % intervals of the after-model's continuous parameters (see :func:`.fit.confidence_intervals`)
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: the multi-step test of every model it was run on (() is the nominal simulator)
    multistep: dict[tuple[str, ...], list[MultiStep]] = field(default_factory=dict)
    #: the larger set the cause is a smaller reading of, up to a common scaling (:mod:`.scaling`; None: none)
    larger_reading: tuple[str, ...] | None = None

    def multistep_passes(self, key: tuple[str, ...] = ()) -> bool | None:
        """Whether model ``key`` (() the nominal simulator) passed the multi-step test; None if not run."""
        return None if key not in self.multistep else horizon_passes(self.multistep, key, self.judge.cfg)

    @property
    def nominal(self) -> Scored:
        return self.scored[()]

    @property
    def after_model(self) -> Scored | None:
        """The model the gap is shown after: the cause, else the best stand-in."""
        return self.chosen or self.stand_in
