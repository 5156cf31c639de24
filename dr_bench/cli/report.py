"""``dr-bench report``: tables over seeds and learning-curve plots from finished run folders."""

from __future__ import annotations

import argparse
from pathlib import Path

from dr_bench.cli.common import CLIError
from dr_bench.experiments.scores import PRIMARY_SCORE, SCORE_DESCRIPTIONS, SCORES
from dr_bench.experiments.benchmark_report import write_reports
from dr_bench.experiments.grid import folder_grid
from dr_bench.experiments.statistics import plot_intervals
from dr_bench.experiments.tables import (
    add_improvements,
    load_runs,
    plot_curves,
    summarize,
    table_markdown,
    tidy_curves_csv,
)
from dr_bench.io import atomic_write_json, atomic_write_text
from dr_bench.provenance import PROVENANCE_KEY, provenance


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="summarize finished runs over seeds: table (md, json), tidy curves (csv), plot (png); "
                                      "or write a benchmark folder's tables again (--benchmark)")
    p.add_argument("runs", nargs="*", help="run folders (written by dr-bench train); unfinished ones are skipped")
    p.add_argument("--benchmark", metavar="DIR",
                   help="instead: write the tables and figures of this benchmark folder again from its runs (both "
                        "scores, the primary first), training nothing")
    p.add_argument("--by", default="algo,backend,train_domain,eval_domain",
                   help="spec fields that define a group, comma-separated (dotted names reach into config)")
    p.add_argument("--panel", default="backend", help="spec field with one plot panel per value")
    p.add_argument("--score", default=PRIMARY_SCORE, choices=SCORES,
                   help="a run's score: " + "; ".join(f"{k}: {v}" for k, v in SCORE_DESCRIPTIONS.items()).replace("%", "%%"))
    p.add_argument("--x", default="timesteps", choices=("timesteps", "episodes", "wall_seconds"), help="plot x axis")
    p.add_argument("--title", default="", help="plot title")
    p.add_argument("--against", metavar="FIELD=VALUE",
                   help="also give each group's probability of improvement over the group equal in the other --by "
                        "fields whose FIELD is VALUE (e.g. config.baseline=none)")
    p.add_argument("--out", help="output prefix: writes PREFIX.md, PREFIX.json, PREFIX_curves.csv, PREFIX.png")
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> None:
    if args.benchmark is not None:
        if args.runs or args.out:
            raise CLIError("--benchmark writes into its own folder: give no run folders and no --out")
        try:
            files = write_reports(Path(args.benchmark), folder_grid(Path(args.benchmark)))
        except ValueError as exc:
            raise CLIError(f"--benchmark: {exc}") from None
        print(Path(files["summary_md"]).read_text(), end="")
        print(f"wrote {args.benchmark}: " + ", ".join(Path(p).name for p in files.values()))
        return
    if not args.runs or not args.out:
        raise CLIError("give run folders and --out PREFIX (or --benchmark DIR)")
    records = load_runs(args.runs)
    if not records:
        raise CLIError(f"none of the {len(args.runs)} folders holds a finished run (metrics.json)")
    by = [k for k in args.by.split(",") if k]
    rows = summarize(records, by, args.score)
    if args.against:
        field, sep, value = args.against.partition("=")
        if not sep:
            raise CLIError(f"--against takes FIELD=VALUE, got {args.against!r}")
        try:
            add_improvements(rows, by, field, value)
        except ValueError as exc:
            raise CLIError(f"--against: {exc}") from None
    prefix = Path(args.out)
    table = (f"Score `{args.score}`: {SCORE_DESCRIPTIONS[args.score]}.\n\n"
             + table_markdown(rows, by, label=f"{args.score} score", against=args.against))
    atomic_write_text(prefix.with_name(prefix.name + ".md"), table)
    atomic_write_json(prefix.with_name(prefix.name + ".json"), {"runs": [str(r.path) for r in records],
                                                                  "score": args.score, "rows": rows,
                                                                  PROVENANCE_KEY: provenance()})
    atomic_write_text(prefix.with_name(prefix.name + "_curves.csv"), tidy_curves_csv(records, by))
    line_by = [k for k in by if k != args.panel]
    plot_curves(records, args.panel, line_by, prefix.with_name(prefix.name + ".png"), x=args.x, title=args.title)
    panels: dict[str, list[dict[str, object]]] = {}
    for row in rows:
        label = ", ".join(str(row[k]) for k in line_by) or "all"
        panels.setdefault(str(row.get(args.panel, "")), []).append({"label": label, "mean": row["mean"],
                                                                   **{k: row[k] for k in ("iqm", "iqm_ci_low", "iqm_ci_high")}})
    plot_intervals(panels, prefix.with_name(prefix.name + "_intervals.png"), args.title or f"{args.score} score")
    print(table, end="")
    print(f"wrote {prefix}.md, .json, _curves.csv, .png, _intervals.png ({len(records)} runs)")
