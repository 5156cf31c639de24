"""Summaries of finished training runs: tables over seeds and learning-curve plots.

A run folder (see :mod:`dr_bench.training`) holds ``spec.json``, ``curve.csv`` and ``metrics.json``.
Runs are grouped by spec fields (dotted names reach into ``config``: ``config.baseline``); each group
is reported as mean, standard deviation and a 95 % Student-t interval over its seeds.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from dr_bench.training import read_curve


@dataclass
class RunRecord:
    """One finished run: what it was, its final figures and its curve."""

    path: Path
    spec: dict[str, Any]
    metrics: dict[str, Any]
    curve: list[dict[str, float]]

    def field(self, name: str) -> Any:
        value: Any = self.spec
        for part in name.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        if isinstance(value, dict):
            return json.dumps(value, sort_keys=True)
        return value


def load_runs(paths: Iterable[str | Path]) -> list[RunRecord]:
    """The finished runs among ``paths`` (run folders); unfinished ones are skipped, bad ones refused."""
    records = []
    for path in map(Path, paths):
        if not (path / "metrics.json").is_file():
            continue
        try:
            records.append(RunRecord(path, json.loads((path / "spec.json").read_text()),
                                     json.loads((path / "metrics.json").read_text()), read_curve(path / "curve.csv")))
        except (OSError, json.JSONDecodeError, KeyError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable run folder ({exc})") from None
    return records


def interval(values: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """Mean, std (ddof 1) and the Student-t interval of the mean; n = 1 gives a NaN half-width."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else float("nan")
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * std / math.sqrt(n)) if n > 1 else float("nan")
    return {"n": n, "mean": mean, "std": std, "ci_low": mean - half, "ci_high": mean + half}


def summarize(records: Sequence[RunRecord], by: Sequence[str], value: str = "final_eval_mean") -> list[dict[str, Any]]:
    """One row per group of runs sharing the ``by`` fields: statistics of ``metrics[value]`` over seeds."""
    groups: dict[tuple, list[RunRecord]] = {}
    for record in records:
        groups.setdefault(tuple(record.field(k) for k in by), []).append(record)
    rows = []
    for key, members in groups.items():
        values = [float(m.metrics[value]) for m in members]
        rows.append({**dict(zip(by, key)), **interval(values), "seeds": sorted(m.spec["seed"] for m in members),
                     "values": values, "timesteps_mean": float(np.mean([m.metrics["timesteps"] for m in members])),
                     "episodes_mean": float(np.mean([m.metrics["episodes"] for m in members]))})
    return rows


def table_markdown(rows: Sequence[dict[str, Any]], by: Sequence[str], label: str = "final return") -> str:
    head = [*by, "seeds", f"{label} mean ± std", "95 % interval", "per seed", "steps (mean)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [str(row[k]) for k in by] + [
            str(row["n"]), f"{row['mean']:.1f} ± {row['std']:.1f}", f"[{row['ci_low']:.1f}, {row['ci_high']:.1f}]",
            ", ".join(f"{v:.1f}" for v in row["values"]), f"{row['timesteps_mean']:,.0f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tidy_curves_csv(records: Sequence[RunRecord], by: Sequence[str]) -> str:
    buffer = io.StringIO()
    fields = [*by, "seed", "episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std"]
    writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for record in records:
        for point in record.curve:
            writer.writerow({**{k: record.field(k) for k in by}, "seed": record.spec["seed"], **point})
    return buffer.getvalue()


def plot_curves(
    records: Sequence[RunRecord], panel_by: str, line_by: Sequence[str], out: str | Path,
    x: str = "timesteps", title: str = "", ylabel: str = "evaluation return",
) -> Path:
    """One panel per value of ``panel_by``, one line per ``line_by`` group: mean over seeds with a min-max band.

    Seeds' curves are put on a common x grid by linear interpolation over the range all seeds reached.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dr_bench.io import atomic_write

    panels = sorted({str(r.field(panel_by)) for r in records})
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False, sharey=True)
    for ax, panel in zip(axes[0], panels):
        lines: dict[str, list[RunRecord]] = {}
        for r in records:
            if str(r.field(panel_by)) == panel:
                lines.setdefault(" ".join(str(r.field(k)) for k in line_by), []).append(r)
        for label, members in sorted(lines.items()):
            end = min(m.curve[-1][x] for m in members)
            grid = np.linspace(0, end, 60)
            ys = np.array([np.interp(grid, [p[x] for p in m.curve], [p["eval_mean"] for p in m.curve]) for m in members])
            mean = ys.mean(axis=0)
            (line,) = ax.plot(grid, mean, label=f"{label} (n={len(members)})")
            ax.fill_between(grid, ys.min(axis=0), ys.max(axis=0), color=line.get_color(), alpha=0.2)
        ax.set_title(f"{panel_by} = {panel}")
        ax.set_xlabel(x)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel(ylabel)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    return out
