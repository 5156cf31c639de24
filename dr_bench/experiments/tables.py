"""Summaries of finished training runs: tables over seeds and learning-curve plots.

A run folder (see :mod:`dr_bench.training`) holds ``spec.json``, ``curve.csv`` and ``metrics.json``.
Runs are grouped by spec fields (dotted names reach into ``config``: ``config.baseline``); each group
is reported as mean, standard deviation and a 95 % Student-t interval over its seeds.

A benchmark folder (:mod:`dr_bench.experiments.benchmark`) gets its tables from its grid's complete runs
(:func:`write_reports`)::

    curves.csv                every curve point: config, backend, algo, seed, episodes, timesteps, eval_mean, ...
    summary.csv, summary.md   final target return per (algo, engine, config): mean, std, 95 % t-interval over
                              seeds, IQM with its 95 % stratified-bootstrap interval, and the same policies on
                              the other engine's target domain; summary.md adds the probabilities of improvement
    improvement.csv           P(config > lower) and P(config > udr) per (algo, engine), with bootstrap intervals
    curves_<algo>.png         one panel per engine, one line per configuration, band = min-max over seeds
    intervals_<algo>.png      IQM and its interval per configuration, one panel per engine
    profiles_<algo>.png       performance profiles (fraction of runs above each return), one panel per engine

Every complete run in the folder counts, whichever command ran it (the folder holds one set of settings), so
grids with other seeds or engines run into the same folder add up.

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

from dr_bench.experiments.grid import ALL_CONFIGS, Grid, RunKey, is_complete, run_folder
from dr_bench.experiments.statistics import improvement_probability, iqm, iqm_ratio, plot_intervals, plot_profiles
from dr_bench.io import atomic_write, atomic_write_text
from dr_bench.training import read_curve

CURVE_COLUMNS = ("config", "backend", "algo", "seed", "episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std")
SUMMARY_COLUMNS = ("algo", "backend", "config", "n", "target_mean", "target_std", "target_ci_low", "target_ci_high",
                   "iqm", "iqm_ci_low", "iqm_ci_high", "of_upper", "of_upper_ci_low", "of_upper_ci_high",
                   "cross_backend", "cross_mean", "cross_std", "cross_ci_low", "cross_ci_high", "timesteps_mean",
                   "episodes_mean", "seeds", "target_per_seed")
IMPROVEMENT_COLUMNS = ("algo", "backend", "config", "over", "p", "p_ci_low", "p_ci_high", "n", "n_over")
#: configurations every other one is compared with (upper: does X stay at or below the upper bound?)
IMPROVEMENT_BASELINES = ("lower", "udr", "upper")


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
def folder_keys(out: Path) -> list[RunKey]:
    """The runs a benchmark folder holds (``runs/<config>_<engine>_<algo>_s<seed>``), in a stable order."""
    keys = []
    for folder in sorted((out / "runs").glob("*_*_*_s*")) if (out / "runs").is_dir() else []:
        config, backend, algo, seed = folder.name.split("_")
        if seed[1:].isdigit():
            keys.append(RunKey(config, backend, algo, int(seed[1:])))
    order = {c: i for i, c in enumerate(ALL_CONFIGS)}
    return sorted(keys, key=lambda k: (k.algo, k.backend, order.get(k.config, len(order)), k.seed))


def benchmark_records(out: Path, grid: Grid | None = None) -> list[tuple[RunKey, RunRecord, dict[str, Any]]]:
    """(key, record, cross evaluation) of each complete run in the folder (only the grid's, given one); the
    record's spec gains its configuration."""
    records = []
    for key in grid.runs() if grid is not None else folder_keys(out):
        folder = run_folder(out, key)
        if not is_complete(folder):
            continue
        spec = json.loads((folder / "spec.json").read_text())
        record = RunRecord(folder, {**spec, "configuration": key.config}, json.loads((folder / "metrics.json").read_text()),
                           read_curve(folder / "curve.csv"))
        records.append((key, record, json.loads((folder / "cross.json").read_text())))
    return records


def _groups(records: Sequence[tuple[RunKey, RunRecord, dict[str, Any]]]) -> dict[tuple[str, str, str], list]:
    groups: dict[tuple[str, str, str], list] = {}
    for member in records:
        key = member[0]
        groups.setdefault((key.algo, key.backend, key.config), []).append(member)
    return groups


def summary_rows(out: Path) -> list[dict[str, Any]]:
    """One row per (algo, engine, config): the final target return (mean, t-interval, IQM and its bootstrap
    interval) and the other engine's, over seeds."""
    rows = []
    for (algo, backend, config), members in _groups(benchmark_records(out)).items():
        finals = [r.metrics["final_eval_mean"] for _, r, _ in members]
        final = interval(finals)
        row = {"algo": algo, "backend": backend, "config": config, "seeds": [k.seed for k, _, _ in members],
               "n": final["n"], "target_mean": final["mean"], "target_std": final["std"],
               "target_ci_low": final["ci_low"], "target_ci_high": final["ci_high"], **iqm(finals),
               "target_per_seed": finals,
               "timesteps_mean": sum(r.metrics["timesteps"] for _, r, _ in members) / len(members),
               "episodes_mean": sum(r.metrics["episodes"] for _, r, _ in members) / len(members)}
        for other in sorted({o for _, _, c in members for o in c}):
            cross = interval([c[other]["return_mean"] for _, _, c in members if other in c])
            row.update({"cross_backend": other, "cross_mean": cross["mean"], "cross_std": cross["std"],
                        "cross_ci_low": cross["ci_low"], "cross_ci_high": cross["ci_high"]})
        rows.append(row)
    uppers = {(r["algo"], r["backend"]): r["target_per_seed"] for r in rows if r["config"] == "upper"}
    for row in rows:  # the share of the upper bound each configuration reaches (issue: DROID >= 95 % of it)
        upper = uppers.get((row["algo"], row["backend"]))
        if upper is not None and row["config"] != "upper":
            share = iqm_ratio(row["target_per_seed"], upper)
            row.update(of_upper=share["ratio"], of_upper_ci_low=share["ratio_ci_low"],
                       of_upper_ci_high=share["ratio_ci_high"])
    return rows


def improvement_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """P(a run of each configuration beats a run of ``lower``, of ``udr`` and of ``upper``), per algorithm and
    engine."""
    found = {(r["algo"], r["backend"], r["config"]): r for r in rows}
    out = []
    for (algo, backend, config), row in found.items():
        for over in IMPROVEMENT_BASELINES:
            base = found.get((algo, backend, over))
            if base is None or over == config:
                continue
            out.append({"algo": algo, "backend": backend, "config": config, "over": over, "n": row["n"],
                        "n_over": base["n"], **improvement_probability(row["target_per_seed"], base["target_per_seed"])})
    return out


def summary_markdown(rows: Sequence[Mapping[str, Any]], grid: Grid,
                     improvements: Sequence[Mapping[str, Any]] = ()) -> str:
    budget = f"{grid.timesteps:,} timesteps" if grid.timesteps else f"{grid.episodes:,} episodes"
    final = f"{grid.final_episodes} episodes at the end, " if grid.final_episodes else ""
    lines = [f"Final return on the target domain ({budget} per run; evaluation every {grid.eval_every} episodes, "
             f"{grid.eval_episodes} deterministic episodes, {final}over seeds: mean ± std and 95 % t-interval; IQM "
             "and its 95 % stratified-bootstrap interval, rliable). The last two columns: the same policies on "
             "the other engine's target domain.", "",
             "| algo | engine | config | seeds | target return | 95 % t-interval | IQM | IQM 95 % CI | per seed | "
             "other engine | other engine's target | 95 % interval |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['algo']} | {r['backend']} | {r['config']} | {r['n']} | {fmt(r['target_mean'])} ± {fmt(r['target_std'])} "
            f"| [{fmt(r['target_ci_low'])}, {fmt(r['target_ci_high'])}] | {fmt(r['iqm'])} | "
            f"[{fmt(r['iqm_ci_low'])}, {fmt(r['iqm_ci_high'])}] | "
            f"{', '.join(fmt(v) for v in r['target_per_seed'])} | {r.get('cross_backend', '')} | "
            f"{fmt(r.get('cross_mean'))} ± {fmt(r.get('cross_std'))} | "
            f"[{fmt(r.get('cross_ci_low'))}, {fmt(r.get('cross_ci_high'))}] |")
    shares = [r for r in rows if "of_upper" in r]
    if shares:
        lines += ["", "Share of the upper bound: IQM(X) / IQM(upper) of the same engine and algorithm, with its 95 % "
                  "stratified-bootstrap interval (the runs of X and of upper resampled independently).", "",
                  "| algo | engine | X | IQM(X) / IQM(upper) | 95 % CI | runs X, upper |", "|---|---|---|---|---|---|"]
        n_upper = {(r["algo"], r["backend"]): r["n"] for r in rows if r["config"] == "upper"}
        for r in shares:
            lines.append(f"| {r['algo']} | {r['backend']} | {r['config']} | {r['of_upper']:.2f} | "
                         f"[{r['of_upper_ci_low']:.2f}, {r['of_upper_ci_high']:.2f}] | "
                         f"{r['n']}, {n_upper[(r['algo'], r['backend'])]} |")
    if improvements:
        lines += ["", "Probability of improvement P(X > Y): the chance that a run of X ends with a higher target return "
                  "than a run of Y (0.5: no difference), with its 95 % bootstrap interval (rliable).", "",
                  "| algo | engine | X | Y | P(X > Y) | 95 % CI | runs X, Y |", "|---|---|---|---|---|---|---|"]
        for r in improvements:
            lines.append(f"| {r['algo']} | {r['backend']} | {r['config']} | {r['over']} | {r['p']:.2f} | "
                         f"[{r['p_ci_low']:.2f}, {r['p_ci_high']:.2f}] | {r['n']}, {r['n_over']} |")
    return "\n".join(lines) + "\n"


def _interval_plots(out: Path, rows: Sequence[Mapping[str, Any]], algo: str) -> dict[str, Path]:
    mine = [r for r in rows if r["algo"] == algo]
    panels: dict[str, list[dict[str, Any]]] = {}
    groups: dict[str, dict[str, list[float]]] = {}
    for r in mine:
        panels.setdefault(r["backend"], []).append({"label": r["config"], "mean": r["target_mean"],
                                                    **{k: r[k] for k in ("iqm", "iqm_ci_low", "iqm_ci_high")}})
        groups.setdefault(r["backend"], {})[r["config"]] = r["target_per_seed"]
    title = f"{algo.upper()}: final return on the target domain"
    return {f"intervals_{algo}": plot_intervals(panels, out / f"intervals_{algo}.png", title),
            f"profiles_{algo}": plot_profiles(groups, out / f"profiles_{algo}.png", title)}


def write_reports(out: Path, grid: Grid, rows: list[dict[str, Any]] | None = None) -> dict[str, Path]:
    """curves.csv, summary.csv, summary.md, improvement.csv and the plots, from every complete run in the folder
    (``rows``: its :func:`summary_rows`, when the caller has them; each costs a bootstrap)."""
    records = benchmark_records(out)
    points = ({"config": key.config, "backend": key.backend, "algo": key.algo, "seed": key.seed,
               **{k: int(v) if k in ("episodes", "timesteps") else v for k, v in point.items()}}
              for key, record, _ in records for point in record.curve)
    files = {"curves": atomic_write_text(out / "curves.csv", csv_text(CURVE_COLUMNS, points))}
    rows = summary_rows(out) if rows is None else rows
    improvements = improvement_rows(rows)
    cells = ({k: csv_cell(row.get(k, "")) for k in SUMMARY_COLUMNS} for row in rows)
    files["summary_csv"] = atomic_write_text(out / "summary.csv", csv_text(SUMMARY_COLUMNS, cells))
    files["improvement_csv"] = atomic_write_text(out / "improvement.csv", csv_text(
        IMPROVEMENT_COLUMNS, ({k: csv_cell(r.get(k, "")) for k in IMPROVEMENT_COLUMNS} for r in improvements)))
    files["summary_md"] = atomic_write_text(out / "summary.md", summary_markdown(rows, grid, improvements))
    for algo in sorted({k.algo for k, _, _ in records}):
        members = [r for k, r, _ in records if k.algo == algo]
        files[f"plot_{algo}"] = plot_curves(members, panel_by="backend", line_by=["configuration"],
                                            out=out / f"curves_{algo}.png",
                                            # the budget's unit: every seed's curve reaches its end
                                            x="timesteps" if grid.timesteps else "episodes",
                                            title=f"{algo.upper()}: return on the target domain",
                                            ylabel="return on the target domain")
        files.update(_interval_plots(out, rows, algo))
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
    rule = {"lcb": "lower end of the 95 % t-interval of the mean over seeds", "iqm": "interquartile mean over seeds",
            "mean": "mean over seeds"}[tune.select]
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
