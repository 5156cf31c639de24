"""A run's learning curve: its CSV file (``curve.csv``) and the primary score read from it.

One row per evaluation: ``episodes`` and ``timesteps`` trained so far, ``wall_seconds``, and the mean and std
of the deterministic evaluation episodes' returns.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from dr_bench.agents import Budget
from dr_bench.names import LATE_SHARE

CURVE_FIELDS = ("episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std")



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
