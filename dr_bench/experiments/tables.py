"""Summaries of finished training runs: tables over seeds and learning-curve plots.

A run folder (see :mod:`dr_bench.training`) holds ``spec.json``, ``curve.csv`` and ``metrics.json``.
Runs are grouped by spec fields (dotted names reach into ``config``: ``config.baseline``); each group
is reported as mean, standard deviation and a 95 % Student-t interval over its seeds.

A benchmark folder (:mod:`dr_bench.experiments.benchmark`) gets its tables from its grid's complete runs
(:func:`write_reports`)::

    curves.csv                every curve point: config, backend, algo, seed, episodes, timesteps, eval_mean, ...
    summary.csv, summary.md   final target return per (algo, engine, config): mean, std, 95 % t-interval over
                              seeds, and the same policies on the other engine's target domain
    curves_<algo>.png         one panel per engine, one line per configuration, band = min-max over seeds

and a tuning folder (:mod:`dr_bench.experiments.tune`) its tune.csv and tune.md (:func:`write_tune_tables`).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from dr_bench.experiments.grid import Grid, RunKey, is_complete, run_folder
from dr_bench.io import atomic_write, atomic_write_text
from dr_bench.training import read_curve

CURVE_COLUMNS = ("config", "backend", "algo", "seed", "episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std")
SUMMARY_COLUMNS = ("algo", "backend", "config", "n", "target_mean", "target_std", "target_ci_low", "target_ci_high",
                   "cross_backend", "cross_mean", "cross_std", "cross_ci_low", "cross_ci_high", "timesteps_mean",
                   "episodes_mean", "seeds", "target_per_seed")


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
    fields = [*by, "seed", "episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std"]
    points = ({**{k: record.field(k) for k in by}, "seed": record.spec["seed"], **point}
              for record in records for point in record.curve)
    return csv_text(fields, points, extrasaction="raise")


def plot_curves(
    records: Sequence[RunRecord], panel_by: str, line_by: Sequence[str], out: str | Path,
    x: str = "timesteps", title: str = "", ylabel: str = "evaluation return",
) -> Path:
    """One panel per value of ``panel_by``, one line per ``line_by`` group: mean over seeds with a min-max band.

    Seeds' curves are put on a common x grid by linear interpolation over the range all seeds reached.
    """
    panels = sorted({str(r.field(panel_by)) for r in records})
    # a Figure of its own, not pyplot's: no global backend or figure state (the same PNG bytes)
    fig = Figure(figsize=(5.5 * len(panels), 4))
    axes = fig.subplots(1, len(panels), squeeze=False, sharey=True)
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
    return out


# ------------------------------------------------------------------------------------ a benchmark folder
def benchmark_records(out: Path, grid: Grid) -> list[tuple[RunKey, RunRecord, dict[str, Any]]]:
    """(key, record, cross evaluation) of each complete run of the grid; the record's spec gains its configuration."""
    records = []
    for key in grid.runs():
        folder = run_folder(out, key)
        if not is_complete(folder):
            continue
        spec = json.loads((folder / "spec.json").read_text())
        record = RunRecord(folder, {**spec, "configuration": key.config}, json.loads((folder / "metrics.json").read_text()),
                           read_curve(folder / "curve.csv"))
        records.append((key, record, json.loads((folder / "cross.json").read_text())))
    return records


def summary_rows(out: Path, grid: Grid) -> list[dict[str, Any]]:
    """One row per (algo, engine, config): the final target return and the other engine's, over seeds."""
    records = benchmark_records(out, grid)
    rows = []
    for algo, backend, config in itertools.product(grid.algos, grid.backends, grid.configs):
        members = [(k, r, c) for k, r, c in records if (k.algo, k.backend, k.config) == (algo, backend, config)]
        if not members:
            continue
        final = interval([r.metrics["final_eval_mean"] for _, r, _ in members])
        row = {"algo": algo, "backend": backend, "config": config, "seeds": [k.seed for k, _, _ in members],
               "n": final["n"], "target_mean": final["mean"], "target_std": final["std"],
               "target_ci_low": final["ci_low"], "target_ci_high": final["ci_high"],
               "target_per_seed": [r.metrics["final_eval_mean"] for _, r, _ in members],
               "timesteps_mean": sum(r.metrics["timesteps"] for _, r, _ in members) / len(members),
               "episodes_mean": sum(r.metrics["episodes"] for _, r, _ in members) / len(members)}
        others = sorted({o for _, _, c in members for o in c})
        for other in others:
            cross = interval([c[other]["return_mean"] for _, _, c in members if other in c])
            row.update({"cross_backend": other, "cross_mean": cross["mean"], "cross_std": cross["std"],
                        "cross_ci_low": cross["ci_low"], "cross_ci_high": cross["ci_high"]})
        rows.append(row)
    return rows


def summary_markdown(rows: Sequence[Mapping[str, Any]], grid: Grid) -> str:
    budget = f"{grid.timesteps:,} timesteps" if grid.timesteps else f"{grid.episodes:,} episodes"
    lines = [f"Final return on the target domain ({budget} per run; evaluation every {grid.eval_every} episodes, "
             f"{grid.eval_episodes} deterministic episodes; mean ± std and 95 % t-interval over seeds). "
             "The last two columns: the same policies on the other engine's target domain.", "",
             "| algo | engine | config | seeds | target return | 95 % interval | per seed | other engine | "
             "other engine's target | 95 % interval |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['algo']} | {r['backend']} | {r['config']} | {r['n']} | {fmt(r['target_mean'])} ± {fmt(r['target_std'])} "
            f"| [{fmt(r['target_ci_low'])}, {fmt(r['target_ci_high'])}] | "
            f"{', '.join(fmt(v) for v in r['target_per_seed'])} | {r.get('cross_backend', '')} | "
            f"{fmt(r.get('cross_mean'))} ± {fmt(r.get('cross_std'))} | "
            f"[{fmt(r.get('cross_ci_low'))}, {fmt(r.get('cross_ci_high'))}] |")
    return "\n".join(lines) + "\n"


def write_reports(out: Path, grid: Grid) -> dict[str, Path]:
    """curves.csv, summary.csv, summary.md and one curves_<algo>.png from the grid's complete runs."""
    records = benchmark_records(out, grid)
    points = ({"config": key.config, "backend": key.backend, "algo": key.algo, "seed": key.seed,
               **{k: int(v) if k in ("episodes", "timesteps") else v for k, v in point.items()}}
              for key, record, _ in records for point in record.curve)
    files = {"curves": atomic_write_text(out / "curves.csv", csv_text(CURVE_COLUMNS, points))}
    rows = summary_rows(out, grid)
    cells = ({k: csv_cell(row.get(k, "")) for k in SUMMARY_COLUMNS} for row in rows)
    files["summary_csv"] = atomic_write_text(out / "summary.csv", csv_text(SUMMARY_COLUMNS, cells))
    files["summary_md"] = atomic_write_text(out / "summary.md", summary_markdown(rows, grid))
    for algo in grid.algos:
        members = [r for k, r, _ in records if k.algo == algo]
        if members:
            files[f"plot_{algo}"] = plot_curves(members, panel_by="backend", line_by=["configuration"],
                                                out=out / f"curves_{algo}.png",
                                                # the budget's unit: every seed's curve reaches its end
                                                x="timesteps" if grid.timesteps else "episodes",
                                                title=f"{algo.upper()}: return on the target domain",
                                                ylabel="return on the target domain")
    return files


# ------------------------------------------------------------------------------------ a tuning folder
TUNE_COLUMNS = ("algo", "stage", "setting", "n", "mean", "std", "ci_low", "ci_high", "per_seed", "complete", "error")


def write_tune_tables(out: Path, trials: Sequence[Mapping[str, Any]], best: Mapping[str, Mapping[str, Any]],
                      tune: Any) -> dict[str, Path]:
    """tune.csv (every trial row) and tune.md (the best row per algorithm, then every complete one) of a
    tuning (``tune``: its :class:`dr_bench.experiments.tune.TuneSpec`, which scores the rows)."""
    cells = ({**{k: csv_cell(row.get(k, "")) for k in TUNE_COLUMNS}, "setting": json.dumps(row["setting"], sort_keys=True)}
             for row in trials)
    files = {"csv": atomic_write_text(out / "tune.csv", csv_text(TUNE_COLUMNS, cells))}
    budget = f"{tune.timesteps:,} timesteps" if tune.timesteps else f"{tune.episodes:,} episodes"
    rule = {"lcb": "the lower end of the 95 % t-interval of the mean over seeds", "iqm": "the interquartile mean over seeds",
            "mean": "the mean over seeds"}[tune.select]
    lines = [f"Best setting per algorithm ({tune.search} search on {tune.backend}, {budget} per run, seeds "
             f"{list(tune.seeds)}; a run's score is its final return on the eval domain; the best setting has the "
             f"highest {rule}).", "",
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


__all__ = ["CURVE_COLUMNS", "SUMMARY_COLUMNS", "RunRecord", "benchmark_records", "csv_cell", "csv_text", "fmt",
           "interval", "load_runs", "plot_curves", "summarize", "summary_markdown", "summary_rows", "table_markdown",
           "tidy_curves_csv", "write_reports", "write_tune_tables"]
