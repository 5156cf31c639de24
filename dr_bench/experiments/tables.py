"""Summaries of finished training runs: tables over seeds and learning-curve plots.

A run folder (see :mod:`dr_bench.training`) holds ``spec.json``, ``curve.csv`` and ``metrics.json``.
Runs are grouped by spec fields (dotted names reach into ``config``: ``config.baseline``); each group
is reported as mean, standard deviation and a 95 % Student-t interval over its seeds.

A run's score is :mod:`dr_bench.experiments.scores` (the primary ``late`` score by default). A benchmark
folder's tables are :mod:`dr_bench.experiments.benchmark_report`; a tuning folder gets its tune.csv and tune.md
here (:func:`write_tune_tables`).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from dr_bench.experiments.scores import PRIMARY_SCORE, SCORE_DESCRIPTIONS, run_score
from dr_bench.experiments.statistics import improvement_probability, iqm, suptitle
from dr_bench.io import atomic_write, atomic_write_text
from dr_bench.learning_curve import non_finite_score, read_curve

# ------------------------------------------------------------------------------------ cells and tables
def csv_cell(value: Any) -> Any:
    """A table value as a CSV cell: lists space-separated, floats to 3 decimals, NaN empty."""
    if isinstance(value, list):
        return " ".join(f"{v:.1f}" if isinstance(v, float) else str(v) for v in value)
    if isinstance(value, float):
        return "" if math.isnan(value) else round(value, 3)
    return value


def fmt(value: float | None, digits: int = 0) -> str:
    """A number for a Markdown table ("n/a" for a missing or NaN one)."""
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:,.{digits}f}"


def csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]], extrasaction: str = "ignore") -> str:
    """CSV text with a header; keys beyond ``columns`` are left out (``extrasaction="raise"``: refused)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n", extrasaction=extrasaction)
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    return buffer.getvalue()


# ------------------------------------------------------------------------------------ run folders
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

    def has(self, name: str) -> bool:
        """Whether the spec holds the (dotted) field ``name``, whatever its value."""
        value: Any = self.spec
        for part in name.split("."):
            if not isinstance(value, dict) or part not in value:
                return False
            value = value[part]
        return True


def check_fields(records: Sequence[RunRecord], names: Sequence[str]) -> None:
    """ValueError naming the first of ``names`` that none of the runs' specs holds (a typo groups nothing)."""
    for name in names:
        if not any(record.has(name) for record in records):
            fields = sorted({key for record in records for key in record.spec})
            raise ValueError(f"no run has the field {name!r}; fields: {', '.join(fields)} (dotted names reach "
                             "into config, e.g. config.baseline)")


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
        bad = non_finite_score(records[-1].metrics)
        if bad is not None:  # a diverged run: no score to average, and one NaN would void every table
            raise ValueError(f"{path}: {bad}, not a finite score (the run diverged); leave the folder out")
    return records


def interval(values: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """Mean, std (ddof 1) and the Student-t interval of the mean; n = 1 gives a NaN half-width."""
    x = np.asarray(values, dtype=float)
    n = len(x)
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else float("nan")
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * std / math.sqrt(n)) if n > 1 else float("nan")
    return {"n": n, "mean": mean, "std": std, "ci_low": mean - half, "ci_high": mean + half}


def summarize(records: Sequence[RunRecord], by: Sequence[str], score: str = PRIMARY_SCORE) -> list[dict[str, Any]]:
    """One row per group of runs sharing the ``by`` fields: statistics of each run's ``score`` over seeds."""
    groups: dict[tuple, list[RunRecord]] = {}
    for record in records:
        groups.setdefault(tuple(record.field(k) for k in by), []).append(record)
    rows = []
    for key, members in groups.items():
        values = [run_score(m.spec, m.metrics, m.curve, score) for m in members]
        rows.append({**dict(zip(by, key)), **interval(values), **iqm(values),
                     "seeds": sorted(m.spec["seed"] for m in members),
                     "values": values, "timesteps_mean": float(np.mean([m.metrics["timesteps"] for m in members])),
                     "episodes_mean": float(np.mean([m.metrics["episodes"] for m in members]))})
    return rows


def add_improvements(rows: Sequence[dict[str, Any]], by: Sequence[str], field: str, value: Any) -> None:
    """Give each row ``improvement``: P(a run of it beats a run of the row equal in every other ``by`` field
    whose ``field`` is ``value``), with its bootstrap interval (None where there is no such row)."""
    if field not in by:
        raise ValueError(f"against names {field!r}, which is not one of the grouping fields {', '.join(by)}")
    rest = [k for k in by if k != field]
    for row in rows:
        base = [r for r in rows if str(r[field]) == str(value) and all(r[k] == row[k] for k in rest)]
        row["improvement"] = (improvement_probability(row["values"], base[0]["values"])
                              if base and base[0] is not row else None)


def table_markdown(rows: Sequence[dict[str, Any]], by: Sequence[str], label: str = "final return",
                   against: str | None = None) -> str:
    """A table of ``summarize``'s rows (and of their ``improvement`` over ``against``, where computed)."""
    head = [*by, "seeds", f"{label} mean ± std", "95 % t-interval", "IQM", "IQM 95 % CI", "per seed", "steps (mean)"]
    if against:
        head.append(f"P(> {against}) [95 % CI]")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [str(row[k]) for k in by] + [
            str(row["n"]), f"{row['mean']:.1f} ± {row['std']:.1f}", f"[{row['ci_low']:.1f}, {row['ci_high']:.1f}]",
            f"{row['iqm']:.1f}", f"[{row['iqm_ci_low']:.1f}, {row['iqm_ci_high']:.1f}]",
            ", ".join(f"{v:.1f}" for v in row["values"]), f"{row['timesteps_mean']:,.0f}",
        ]
        if against:
            p = row.get("improvement")
            cells.append("" if p is None else f"{p['p']:.2f} [{p['p_ci_low']:.2f}, {p['p_ci_high']:.2f}]")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tidy_curves_csv(records: Sequence[RunRecord], by: Sequence[str]) -> str:
    fields = [*by, "seed", "episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std"]
    points = ({**{k: record.field(k) for k in by}, "seed": record.spec["seed"], **point}
              for record in records for point in record.curve)
    return csv_text(fields, points, extrasaction="raise")


def plot_curves(
    records: Sequence[RunRecord], panel_by: str, line_by: Sequence[str], out: str | Path,
    x: str = "timesteps", title: str = "", ylabel: str = "evaluation return",
    colors: Mapping[str, str] | None = None, order: Sequence[str] = (),
) -> Path:
    """One panel per value of ``panel_by``, one line per ``line_by`` group: the mean over seeds with the band of
    its 95 % Student-t interval (none for one seed).

    Seeds' curves are put on a common x grid by linear interpolation over the range all seeds reached.
    ``colors``: a line label's colour, the same in every panel (default: matplotlib's cycle in label order, also
    the same in every panel); ``order``: labels drawn first, in this order.
    """
    panels = sorted({str(r.field(panel_by)) for r in records})
    labels = sorted({" ".join(str(r.field(k)) for k in line_by) for r in records},
                    key=lambda label: (list(order).index(label) if label in order else len(order), label))
    cycle = [f"C{i % 10}" for i in range(len(labels))]
    color_of = {label: (colors or {}).get(label, cycle[i]) for i, label in enumerate(labels)}
    # a Figure of its own, not pyplot's: no global backend or figure state (the same PNG bytes)
    fig = Figure(figsize=(5.5 * len(panels), 4))
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)
    for ax, panel in zip(axes[0], panels):
        lines: dict[str, list[RunRecord]] = {}
        for r in records:
            if str(r.field(panel_by)) == panel:
                lines.setdefault(" ".join(str(r.field(k)) for k in line_by), []).append(r)
        for label in [lb for lb in labels if lb in lines]:
            members = lines[label]
            end = min(m.curve[-1][x] for m in members)
            grid = np.linspace(0, end, 60)
            ys = np.array([np.interp(grid, [p[x] for p in m.curve], [p["eval_mean"] for p in m.curve]) for m in members])
            mean = ys.mean(axis=0)
            ax.plot(grid, mean, label=f"{label} (n={len(members)})", color=color_of[label])
            if len(members) > 1:
                half = stats.t.ppf(0.975, len(members) - 1) * ys.std(axis=0, ddof=1) / math.sqrt(len(members))
                ax.fill_between(grid, mean - half, mean + half, color=color_of[label], alpha=0.2)
        ax.set_title(f"{panel_by} = {panel}")
        ax.set_xlabel(x)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel(ylabel + " (mean, 95 % CI over seeds)")
    if title:
        suptitle(fig, title)
    fig.tight_layout()
    out = Path(out)
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    return out


# ------------------------------------------------------------------------------------ a tuning folder
TUNE_COLUMNS = ("algo", "stage", "setting", "n", "mean", "std", "ci_low", "ci_high", "per_seed", "complete", "error")


def write_tune_tables(out: Path, trials: Sequence[Mapping[str, Any]], best: Mapping[str, Mapping[str, Any]],
                      tune: Any) -> dict[str, Path]:
    """tune.csv (every trial row) and tune.md (the best row per algorithm, then every complete one) of a
    tuning (``tune``: its :class:`dr_bench.experiments.tune_spec.TuneSpec`, which scores the rows)."""
    cells = ({**{k: csv_cell(row.get(k, "")) for k in TUNE_COLUMNS}, "setting": json.dumps(row["setting"], sort_keys=True)}
             for row in trials)
    files = {"csv": atomic_write_text(out / "tune.csv", csv_text(TUNE_COLUMNS, cells))}
    budget = f"{tune.timesteps:,} timesteps" if tune.timesteps else f"{tune.episodes:,} episodes"
    rule = {"lcb": "lower end of the 95 % t-interval of the mean over seeds", "iqm": "interquartile mean over seeds",
            "mean": "mean over seeds"}[tune.select]
    lines = [f"Best setting per algorithm ({tune.search} search on {tune.backend}, {budget} per run, seeds "
             f"{list(tune.seeds)}; a run's score: {SCORE_DESCRIPTIONS[tune.run_score]} on the eval domain; the best "
             f"setting has the highest {rule}).", "",
             "| algo | eval domain | setting | selection score | mean ± std | 95 % interval | per seed |",
             "|---|---|---|---|---|---|---|"]
    for algo, row in best.items():
        lines.append(f"| {algo} | {tune.eval_domain_for(algo)} | {json.dumps(row['setting'], sort_keys=True)} | "
                     f"{fmt(tune.score(row), 1)} | {fmt(row['mean'], 1)} ± {fmt(row['std'], 1)} | "
                     f"[{fmt(row['ci_low'], 1)}, {fmt(row['ci_high'], 1)}] | "
                     f"{', '.join(fmt(v, 1) for v in row['per_seed'])} |")
    lines += ["", "Every setting:", "", "| algo | stage | setting | selection score | mean ± std | per seed |",
              "|---|---|---|---|---|---|"]
    for row in trials:
        if row["complete"]:
            lines.append(f"| {row['algo']} | {row['stage'] + 1} | {json.dumps(row['setting'], sort_keys=True)} | "
                         f"{fmt(tune.score(row), 1)} | {fmt(row['mean'], 1)} ± {fmt(row['std'], 1)} | "
                         f"{', '.join(fmt(v, 1) for v in row['per_seed'])} |")
    files["md"] = atomic_write_text(out / "tune.md", "\n".join(lines) + "\n")
    return files


__all__ = ["RunRecord", "check_fields", "csv_cell", "csv_text", "fmt", "interval", "load_runs", "plot_curves", "summarize",
           "table_markdown", "tidy_curves_csv", "write_tune_tables"]
