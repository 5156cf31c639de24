"""A benchmark folder's tables and figures, from its complete runs (:func:`write_reports`)::

    curves.csv                every curve point: config, backend, algo, seed, episodes, timesteps, eval_mean, ...
    summary.csv, summary.md   per score (the primary ``late`` first, then ``final``) and (algo, engine, config):
                              mean, std, 95 % t-interval over seeds, IQM with its 95 % stratified-bootstrap interval,
                              the share of the upper bound, and the same policies on the other engine's target;
                              summary.md adds the probabilities of improvement and which tuning chose the settings
    improvement.csv           P(config > lower, udr, droid, upper) per score and (algo, engine), bootstrap intervals
    curves_<algo>.png         one panel per engine, one line per configuration (mean, 95 % band over seeds)
    intervals_<algo>.png      the primary score's IQM and its interval per configuration, one panel per engine
    profiles_<algo>.png       performance profiles of the primary score, one panel per engine

Every complete run in the folder counts, whichever command ran it (the folder holds one set of settings), so
grids with other seeds or engines run into the same folder add up. A configuration has one colour in every panel
and file (:data:`CONFIG_COLORS`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from dr_bench.experiments.grid import ALL_CONFIGS, Grid, RunKey, is_complete, run_folder
from dr_bench.experiments.scores import PRIMARY_SCORE, SCORE_DESCRIPTIONS, SCORES, run_score
from dr_bench.experiments.statistics import improvement_probability, iqm, iqm_ratio, plot_intervals, plot_profiles
from dr_bench.experiments.tables import RunRecord, csv_cell, csv_text, fmt, interval, plot_curves
from dr_bench.io import atomic_write_text, written_together
from dr_bench.learning_curve import read_curve

CURVE_COLUMNS = ("config", "backend", "algo", "seed", "episodes", "timesteps", "wall_seconds", "eval_mean", "eval_std")
SUMMARY_COLUMNS = ("score", "algo", "backend", "config", "n", "target_mean", "target_std", "target_ci_low",
                   "target_ci_high", "iqm", "iqm_ci_low", "iqm_ci_high", "of_upper", "of_upper_ci_low",
                   "of_upper_ci_high", "cross_backend", "cross_mean", "cross_std", "cross_ci_low", "cross_ci_high",
                   "timesteps_mean", "episodes_mean", "seeds", "target_per_seed")
IMPROVEMENT_COLUMNS = ("score", "algo", "backend", "config", "over", "p", "p_ci_low", "p_ci_high", "n", "n_over")
#: configurations every other one is compared with (upper: does X stay at or below the upper bound?)
IMPROVEMENT_BASELINES = ("lower", "udr", "droid", "upper")
#: one colour per configuration, in every panel and file
CONFIG_COLORS = {"lower": "tab:red", "upper": "tab:green", "udr": "tab:orange", "udr-torso": "tab:brown",
                 "droid": "tab:blue", "droid-rollout": "tab:cyan", "diagnosed": "tab:purple",
                 "diagnosed-dr": "tab:pink"}
#: the hidden folder the report files are written in before they are renamed into place (``.summary.*.tmp``)
REPORT_STAGING = "summary"
TUNING_FILE = "tuning.json"  # which tunings chose the folder's settings, on which seeds (write_tuning)


# ------------------------------------------------------------------------------------ the folder's runs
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


# ------------------------------------------------------------------------------------ rows
def summary_rows(out: Path) -> list[dict[str, Any]]:
    """Per score (primary first) and (algo, engine, config): the target return over seeds (mean, t-interval, IQM
    and its bootstrap interval), its share of the upper bound, and the other engine's target return."""
    rows = []
    groups = _groups(benchmark_records(out))
    for score in SCORES:
        mine = []
        for (algo, backend, config), members in groups.items():
            values = [run_score(r.spec, r.metrics, r.curve, score) for _, r, _ in members]
            summary = interval(values)
            row = {"score": score, "algo": algo, "backend": backend, "config": config,
                   "seeds": [k.seed for k, _, _ in members], "n": summary["n"], "target_mean": summary["mean"],
                   "target_std": summary["std"], "target_ci_low": summary["ci_low"],
                   "target_ci_high": summary["ci_high"], **iqm(values), "target_per_seed": values,
                   "timesteps_mean": sum(r.metrics["timesteps"] for _, r, _ in members) / len(members),
                   "episodes_mean": sum(r.metrics["episodes"] for _, r, _ in members) / len(members)}
            for other in sorted({o for _, _, c in members for o in c}):  # the final model on the other engine
                cross = interval([c[other]["return_mean"] for _, _, c in members if other in c])
                row.update({"cross_backend": other, "cross_mean": cross["mean"], "cross_std": cross["std"],
                            "cross_ci_low": cross["ci_low"], "cross_ci_high": cross["ci_high"]})
            mine.append(row)
        uppers = {(r["algo"], r["backend"]): r["target_per_seed"] for r in mine if r["config"] == "upper"}
        for row in mine:  # the share of the upper bound each configuration reaches
            upper = uppers.get((row["algo"], row["backend"]))
            if upper is not None and row["config"] != "upper":
                share = iqm_ratio(row["target_per_seed"], upper)
                row.update(of_upper=share["ratio"], of_upper_ci_low=share["ratio_ci_low"],
                           of_upper_ci_high=share["ratio_ci_high"])
        rows += mine
    return rows


def improvement_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """P(a run of each configuration beats a run of each of :data:`IMPROVEMENT_BASELINES`), per score, algorithm
    and engine."""
    found = {(r["score"], r["algo"], r["backend"], r["config"]): r for r in rows}
    out = []
    for (score, algo, backend, config), row in found.items():
        for over in IMPROVEMENT_BASELINES:
            base = found.get((score, algo, backend, over))
            if base is None or over == config:
                continue
            out.append({"score": score, "algo": algo, "backend": backend, "config": config, "over": over,
                        "n": row["n"], "n_over": base["n"],
                        **improvement_probability(row["target_per_seed"], base["target_per_seed"])})
    return out


# ------------------------------------------------------------------------------------ which tuning chose the settings
def write_tuning(out: Path, tunings: Sequence[Mapping[str, Any]]) -> Path:
    """Record the tunings that chose the grid's settings (each ``{"folder", "seeds", "best"}``, read from its
    tune.json), so that the summary can say whether the benchmark's seeds were held out from them."""
    return atomic_write_text(out / TUNING_FILE, json.dumps(list(tunings), indent=2) + "\n")


def read_tuning(out: Path) -> list[dict[str, Any]]:
    path = out / TUNING_FILE
    return json.loads(path.read_text()) if path.is_file() else []


def tuning_lines(tunings: Sequence[Mapping[str, Any]], seeds: Sequence[int]) -> list[str]:
    """What the summary says of the settings' selection: the tunings, their seeds, and any overlap."""
    if not tunings:
        return ["Settings: no tuning is recorded for this folder (benchmark --tuned-in names one), so nothing says "
                "whether its seeds were held out from the choice of its settings."]
    lines = []
    for tuning in tunings:
        overlap = sorted(set(tuning["seeds"]) & set(seeds))
        best = "; ".join(f"{algo}: {json.dumps(row['setting'], sort_keys=True)}" for algo, row in tuning["best"].items())
        held = (f"**its seeds {overlap} are also reported here: those cells are not held out from the selection**"
                if overlap else "none of them is reported here (held out)")
        lines.append(f"Settings chosen by the tuning in `{tuning['folder']}` ({tuning.get('backend', '?')}, seeds "
                     f"{list(tuning['seeds'])}; best {best}): {held}.")
    return lines


# ------------------------------------------------------------------------------------ summary.md
def _score_tables(rows: Sequence[Mapping[str, Any]], improvements: Sequence[Mapping[str, Any]], score: str) -> list[str]:
    mine = [r for r in rows if r["score"] == score]
    lines = ["| algo | engine | config | seeds | target return | 95 % t-interval | IQM | IQM 95 % CI | per seed | "
             "other engine | its target (final model) | 95 % interval |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in mine:
        lines.append(
            f"| {r['algo']} | {r['backend']} | {r['config']} | {r['n']} | {fmt(r['target_mean'])} ± {fmt(r['target_std'])} "
            f"| [{fmt(r['target_ci_low'])}, {fmt(r['target_ci_high'])}] | {fmt(r['iqm'])} | "
            f"[{fmt(r['iqm_ci_low'])}, {fmt(r['iqm_ci_high'])}] | "
            f"{', '.join(fmt(v) for v in r['target_per_seed'])} | {r.get('cross_backend', '')} | "
            f"{fmt(r.get('cross_mean'))} ± {fmt(r.get('cross_std'))} | "
            f"[{fmt(r.get('cross_ci_low'))}, {fmt(r.get('cross_ci_high'))}] |")
    shares = [r for r in mine if "of_upper" in r]
    if shares:
        n_upper = {(r["algo"], r["backend"]): r["n"] for r in mine if r["config"] == "upper"}
        lines += ["", f"Share of the upper bound ({score} score): IQM(X) / IQM(upper) of the same engine and algorithm, "
                  "with its 95 % stratified-bootstrap interval (the runs of X and of upper resampled independently).", "",
                  "| algo | engine | X | IQM(X) / IQM(upper) | 95 % CI | runs X, upper |", "|---|---|---|---|---|---|"]
        for r in shares:
            lines.append(f"| {r['algo']} | {r['backend']} | {r['config']} | {r['of_upper']:.2f} | "
                         f"[{r['of_upper_ci_low']:.2f}, {r['of_upper_ci_high']:.2f}] | "
                         f"{r['n']}, {n_upper[(r['algo'], r['backend'])]} |")
    pairs = [r for r in improvements if r["score"] == score]
    if pairs:
        lines += ["", f"Probability of improvement P(X > Y) ({score} score): the chance that a run of X scores higher "
                  "than a run of Y (0.5: no difference), with its 95 % bootstrap interval (rliable).", "",
                  "| algo | engine | X | Y | P(X > Y) | 95 % CI | runs X, Y |", "|---|---|---|---|---|---|---|"]
        for r in pairs:
            lines.append(f"| {r['algo']} | {r['backend']} | {r['config']} | {r['over']} | {r['p']:.2f} | "
                         f"[{r['p_ci_low']:.2f}, {r['p_ci_high']:.2f}] | {r['n']}, {r['n_over']} |")
    return lines


def summary_markdown(rows: Sequence[Mapping[str, Any]], grid: Grid, improvements: Sequence[Mapping[str, Any]] = (),
                     tunings: Sequence[Mapping[str, Any]] = ()) -> str:
    budget = f"{grid.timesteps:,} timesteps" if grid.timesteps else f"{grid.episodes:,} episodes"
    every = (f"every {grid.eval_every_timesteps:,} steps" if grid.eval_every_timesteps
             else f"every {grid.eval_every} episodes")
    final = f"{grid.final_episodes}" if grid.final_episodes else f"{grid.eval_episodes}"
    seeds = sorted({s for r in rows for s in r["seeds"]})
    lines = [f"Return on the target domain ({budget} per run; an evaluation of {grid.eval_episodes} deterministic "
             f"episodes {every}, {final} episodes at the end). Over seeds: mean ± std and 95 % t-interval; IQM and its "
             "95 % stratified-bootstrap interval (rliable). The last columns: each run's final model on the other "
             "engine's target domain.", "", *tuning_lines(tunings, seeds)]
    for score in SCORES:
        title = "Primary score" if score == PRIMARY_SCORE else "Secondary score"
        lines += ["", f"## {title} `{score}`: {SCORE_DESCRIPTIONS[score]}", ""]
        lines += _score_tables(rows, improvements, score)
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------ the files
def _interval_plots(stage: Callable[[str], Path], rows: Sequence[Mapping[str, Any]], algo: str) -> dict[str, Path]:
    mine = [r for r in rows if r["algo"] == algo and r["score"] == PRIMARY_SCORE]
    panels: dict[str, list[dict[str, Any]]] = {}
    groups: dict[str, dict[str, list[float]]] = {}
    for r in mine:
        panels.setdefault(r["backend"], []).append({"label": r["config"], "mean": r["target_mean"],
                                                    "color": CONFIG_COLORS.get(r["config"]),
                                                    **{k: r[k] for k in ("iqm", "iqm_ci_low", "iqm_ci_high")}})
        groups.setdefault(r["backend"], {})[r["config"]] = r["target_per_seed"]
    title = f"{algo.upper()}: {SCORE_DESCRIPTIONS[PRIMARY_SCORE]} on the target domain"
    return {f"intervals_{algo}": plot_intervals(panels, stage(f"intervals_{algo}.png"), title),
            f"profiles_{algo}": plot_profiles(groups, stage(f"profiles_{algo}.png"), title, colors=CONFIG_COLORS)}


def write_reports(out: Path, grid: Grid, rows: list[dict[str, Any]] | None = None) -> dict[str, Path]:
    """curves.csv, summary.csv, summary.md, improvement.csv and the plots, from every complete run in the folder
    (``rows``: its :func:`summary_rows`, when the caller has them; each costs a bootstrap). They are written
    all or none (:func:`dr_bench.io.written_together`): a failure, a full disk say, leaves the last set."""
    records = benchmark_records(out)
    rows = summary_rows(out) if rows is None else rows
    improvements = improvement_rows(rows)
    with written_together(out, REPORT_STAGING) as stage:
        files = _write_tables(stage, records, rows, improvements, read_tuning(out), grid)
        for algo in sorted({k.algo for k, _, _ in records}):
            members = [r for k, r, _ in records if k.algo == algo]
            files[f"plot_{algo}"] = plot_curves(members, panel_by="backend", line_by=["configuration"],
                                                out=stage(f"curves_{algo}.png"),
                                                # the budget's unit: every seed's curve reaches its end
                                                x="timesteps" if grid.timesteps else "episodes",
                                                title=f"{algo.upper()}: return on the target domain",
                                                ylabel="return on the target domain", colors=CONFIG_COLORS,
                                                order=ALL_CONFIGS)
            files.update(_interval_plots(stage, rows, algo))
    return {key: out / Path(path).name for key, path in files.items()}


def _write_tables(stage: Callable[[str], Path], records: Sequence[tuple[RunKey, RunRecord, dict[str, Any]]],
                  rows: list[dict[str, Any]], improvements: list[dict[str, Any]], tuning: list[dict[str, Any]],
                  grid: Grid) -> dict[str, Path]:
    """curves.csv, summary.csv, improvement.csv and summary.md at the paths ``stage`` gives."""
    points = ({"config": key.config, "backend": key.backend, "algo": key.algo, "seed": key.seed,
               **{k: int(v) if k in ("episodes", "timesteps") else v for k, v in point.items()}}
              for key, record, _ in records for point in record.curve)
    files = {"curves": atomic_write_text(stage("curves.csv"), csv_text(CURVE_COLUMNS, points))}
    cells = ({k: csv_cell(row.get(k, "")) for k in SUMMARY_COLUMNS} for row in rows)
    files["summary_csv"] = atomic_write_text(stage("summary.csv"), csv_text(SUMMARY_COLUMNS, cells))
    files["improvement_csv"] = atomic_write_text(stage("improvement.csv"), csv_text(
        IMPROVEMENT_COLUMNS, ({k: csv_cell(r.get(k, "")) for k in IMPROVEMENT_COLUMNS} for r in improvements)))
    files["summary_md"] = atomic_write_text(stage("summary.md"), summary_markdown(rows, grid, improvements, tuning))
    return files


__all__ = ["CONFIG_COLORS", "CURVE_COLUMNS", "IMPROVEMENT_BASELINES", "REPORT_STAGING", "SUMMARY_COLUMNS",
           "benchmark_records", "folder_keys", "improvement_rows", "read_tuning", "summary_markdown", "summary_rows",
           "write_reports", "write_tuning"]
