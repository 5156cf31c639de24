"""A run's learning curve: its CSV file (``curve.csv``) and the primary score read from it.

One row per evaluation: ``episodes`` and ``timesteps`` trained so far, ``wall_seconds``, and the mean and std
of the deterministic evaluation episodes' returns.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dr_bench.agents import Budget
from dr_bench.names import LATE_SHARE

CURVE_FIELDS = ("episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std")
#: the scores of a finished run's metrics.json, each a finite number in a run that did not diverge
SCORE_KEYS = ("final_eval_mean", "late_eval_mean")


def non_finite_score(metrics: Any) -> str | None:
    """What makes a run's metrics no result (``"final_eval_mean is nan"``), None when its scores are finite.
    A late score of a curve with no point in its window is NaN by design (``late_eval_points`` 0) and counts
    as no score, not a bad one; metrics that are not a mapping of numbers are no result either."""
    if not isinstance(metrics, Mapping):
        return "metrics.json holds no mapping"
    for key in SCORE_KEYS:
        value = metrics.get(key)
        if key == "late_eval_mean" and (value is None or metrics.get("late_eval_points") == 0):
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{key} is {value!r}, not a number"
        if not math.isfinite(value):
            return f"{key} is {value}"
    return None


def late_window(rows: list[dict[str, float]], budget: Budget, share: float = LATE_SHARE) -> list[dict[str, float]]:
    """The curve points in the last ``share`` of the budget (by its unit: timesteps or episodes)."""
    unit, total = ("timesteps", budget.timesteps) if budget.timesteps is not None else ("episodes", budget.episodes)
    return [row for row in rows if row[unit] >= (1.0 - share) * total]


def late_eval_mean(rows: list[dict[str, float]], budget: Budget, share: float = LATE_SHARE) -> tuple[float, int]:
    """A run's primary score: the mean of its evaluations in the last ``share`` of training, each evaluation
    weighing the same (one lucky or unlucky evaluation cannot swing it as it swings the final one), and how
    many evaluations that is. NaN and 0 for a curve with none there."""
    window = late_window(rows, budget, share)
    if not window:
        return float("nan"), 0
    return float(sum(row["eval_mean"] for row in window) / len(window)), len(window)


def curve_csv(rows: list[dict[str, float]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CURVE_FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def read_curve(path: str | Path) -> list[dict[str, float]]:
    with open(path, newline="") as handle:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]
