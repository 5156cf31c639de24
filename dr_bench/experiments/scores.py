"""How a finished run is scored: one number per run, from its learning curve.

``late`` (the primary score) is the mean return over the run's evaluations in the last 20 % of its budget
(:func:`dr_bench.learning_curve.late_eval_mean`): with evaluations evenly spread in steps that is several
evaluations of 10 or more episodes each, so one lucky or unlucky evaluation cannot swing it.
``final`` is the last evaluation alone, after training (the seed report's score; the benchmark gives it more
episodes).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from dr_bench.agents import Budget
from dr_bench.learning_curve import late_eval_mean
from dr_bench.names import PRIMARY_SCORE, SCORE_DESCRIPTIONS, SCORES


def check_score(score: str) -> str:
    if score not in SCORES:
        raise ValueError(f"unknown score {score!r}; valid: {', '.join(SCORES)}")
    return score


def run_score(spec: Mapping[str, Any], metrics: Mapping[str, Any], curve: Sequence[Mapping[str, float]] | None,
              score: str = PRIMARY_SCORE) -> float:
    """The ``score`` of one finished run from its metrics (runs made before metrics.json recorded the primary
    score are scored from their spec and curve alike)."""
    check_score(score)
    if score == "final":
        return float(metrics["final_eval_mean"])
    if "late_eval_mean" in metrics:
        return float(metrics["late_eval_mean"])
    if curve is None:
        raise ValueError("a run whose metrics.json predates the late score needs its curve to be scored")
    budget = Budget(timesteps=spec.get("timesteps"), episodes=spec.get("episodes"))
    return late_eval_mean(list(curve), budget)[0]


__all__ = ["PRIMARY_SCORE", "SCORES", "SCORE_DESCRIPTIONS", "check_score", "run_score"]
