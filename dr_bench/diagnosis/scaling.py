"""Common scalings of the effects that leave the dynamics unchanged, and what a fitted set amounts to
under one: a set of effects the data cannot tell from another set, which may need an effect the library
excludes (then the set is a stand-in, not a cause)."""

from __future__ import annotations

import numpy as np

from dr_bench.diagnosis.config import ScalingSettings
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import DomainParameters

#: Effects whose common scaling leaves the dynamics unchanged: every link mass, the joint damping, the
#: armature and the motors' gain, all times one factor k, give the same accelerations (gravity's does not
#: depend on mass, Coulomb friction scales with the normal force and MuJoCo's contacts are mass-normalized,
#: solref). So a set that scales all of them but one, X, by k is X scaled by 1/k, and no data tell the two
#: apart.
SCALE_INVARIANT = ("torso_mass", "thigh_mass", "leg_mass", "foot_mass", "joint_damping", "joint_armature",
                   "actuator_gain")
DEFAULT = ScalingSettings()


def _log_factors(values: dict[str, float], base: DomainParameters) -> tuple[list[str], dict[str, float]]:
    """The members of :data:`SCALE_INVARIANT` not zero in ``base``, and the log factor of each in ``values``
    (minus infinity for one fitted at zero: it shares no factor, and any scaling leaves it at zero)."""
    names = [n for n in SCALE_INVARIANT if EFFECTS[n].value_in(base) > 0]
    return names, {n: float(np.log(values[n] / EFFECTS[n].value_in(base))) if values[n] > 0 else -np.inf
                   for n in names if n in values}


def scale_equivalent(values: dict[str, float], base: DomainParameters, centre: str = "mean",
                     tolerance: float = DEFAULT.tolerance) -> tuple[str, float] | None:
    """The one effect X a set of fitted ``values`` amounts to, and X's value, when the set scales every other
    effect of :data:`SCALE_INVARIANT` (those not zero in ``base``) by one factor k (the ``centre``, "mean"
    or "median", of the log factors, each within ``tolerance`` of it): X at its value in ``base`` over k.
    None when it does not."""
    names, factors = _log_factors(values, base)
    missing = [n for n in names if n not in values]
    logs = np.array(list(factors.values()))
    if len(missing) != 1 or not np.isfinite(logs).all():
        return None  # an effect fitted at zero is no scaling of its value
    k = float(np.mean(logs) if centre == "mean" else np.median(logs))
    if abs(k) < 0.01 or np.max(np.abs(logs - k)) > tolerance:
        return None
    (other,) = missing
    return other, float(EFFECTS[other].value_in(base) * np.exp(-k))


def _shared_factors(logs: dict[str, float], settings: ScalingSettings) -> list[tuple[float, list[str]]]:
    """(k, members) for each member's cluster: the members within ``settings.tolerance`` of its log factor,
    at least two, whose mean log factor k is at least ``settings.stand_in`` from 1 (in log)."""
    clusters = []
    for centre in filter(np.isfinite, logs.values()):
        shared = [n for n, f in logs.items() if abs(f - centre) <= settings.tolerance]
        k = float(np.mean([logs[n] for n in shared]))
        if len(shared) >= 2 and abs(k) >= np.log(settings.stand_in):
            clusters.append((k, shared))
    return clusters


def scaled_stand_in(values: dict[str, float], base: DomainParameters,
                    settings: ScalingSettings = DEFAULT) -> dict[str, float] | None:
    """The simplest other reading of ``values`` up to a common scaling, when it needs effects ``values``
    do not have: members of :data:`SCALE_INVARIANT` that share one factor k (at least two, within
    ``settings.tolerance``, k at least ``settings.stand_in`` from 1) divided by k leave the others
    at their factor over k and every effect outside the set at its value in ``base`` over k; that reading
    is returned (the effects it moves and their values) when it moves no more effects than ``values`` do
    (a withheld armature fitted as torso, thigh and foot masses and the gain, all about x2)."""
    names, logs = _log_factors(values, base)
    best = max(_shared_factors(logs, settings), key=lambda c: len(c[1]), default=None)  # the first of the largest
    if best is None:
        return None
    k, shared = best
    reading = {n: EFFECTS[n].value_in(base) * np.exp(logs.get(n, 0.0) - k) for n in names if n not in shared}
    moved_now = sum(abs(f) > 0.01 for f in logs.values())
    if len(reading) > moved_now or all(n in values for n in reading):
        return None
    return {n: float(v) for n, v in reading.items()}


def partial_readings(values: dict[str, float], base: DomainParameters, library: tuple[str, ...] | list[str],
                     settings: ScalingSettings = DEFAULT) -> list[dict[str, float]]:
    """Smaller readings of ``values`` that hold when the members of :data:`SCALE_INVARIANT` the set leaves
    at ``base`` moved with a cluster of its members (at least two sharing one factor k within
    ``settings.tolerance``, k at least ``settings.stand_in`` from 1) and the data could not see it:
    the cluster and those members drop out, the set's other members keep their factor over k, and at most
    one left member of the library, the carrier, stays where it was (so moves by 1/k). Not the same
    dynamics as ``values``: each is a hypothesis for the data to test (for example, under sensor noise, a
    torso mass, the armature and the gain fitted as three masses and the armature, the leg and the damping
    unseen)."""
    names, logs = _log_factors(values, base)
    carriers = [None, *(n for n in names if n not in values and n in library)]
    readings: list[dict[str, float]] = []
    for k, cluster in _shared_factors(logs, settings):
        rest = {n: EFFECTS[n].value_in(base) * np.exp(f - k) for n, f in logs.items() if n not in cluster}
        for carrier in carriers:
            reading = {**rest, **({carrier: EFFECTS[carrier].value_in(base) * np.exp(-k)} if carrier else {})}
            if reading and len(reading) < len(logs) and reading not in readings:
                readings.append({n: float(v) for n, v in reading.items()})
    return readings


def smaller_readings(values: dict[str, float], exact: dict[str, float] | None, base: DomainParameters,
                     library: tuple[str, ...] | list[str], settings: ScalingSettings = DEFAULT
                     ) -> list[dict[str, float]]:
    """The readings of ``values`` in fewer effects: ``exact`` (the same dynamics, from :func:`scale_equivalent`
    or :func:`scaled_stand_in`) and :func:`partial_readings`, each with the effects outside
    :data:`SCALE_INVARIANT` kept; one per set of effects (``exact`` where it gives one); ``exact`` first, then the
    partial ones smallest first. A reading that puts an effect outside its bounds is none the library can
    make (no fit reaches it), so it is left out."""
    kept = {n: v for n, v in values.items() if n not in SCALE_INVARIANT}
    readings: dict[frozenset[str], dict[str, float]] = {}
    for reading in [exact] * bool(exact) + sorted(partial_readings(values, base, library, settings), key=len):
        readings.setdefault(frozenset([*kept, *reading]), {**kept, **reading})
    return [r for r in readings.values() if len(r) < len(values) and within_bounds(r)]


def within_bounds(values: dict[str, float]) -> bool:
    """Whether every effect of ``values`` lies within its bounds."""
    return all(EFFECTS[n].bounds[0] <= v <= EFFECTS[n].bounds[1] for n, v in values.items())
