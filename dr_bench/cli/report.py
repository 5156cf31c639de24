"""``dr-bench report``: tables over seeds and learning-curve plots from finished run folders."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dr_bench.cli.options import CLIError
from dr_bench.experiments.benchmark_report import write_reports
from dr_bench.experiments.grid import folder_grid
from dr_bench.names import SCORE_DESCRIPTIONS
from dr_bench.experiments.statistics import plot_intervals
from dr_bench.experiments.tables import (
    add_improvements,
    check_fields,
    load_runs,
    plot_curves,
    summarize,
    table_markdown,
    tidy_curves_csv,
)
from dr_bench.io import atomic_write_json, atomic_write_text, check_output_file, written_together
from dr_bench.provenance import PROVENANCE_KEY, provenance

#: the files report --out PREFIX writes, by what follows PREFIX's name
REPORT_SUFFIXES = (".md", ".json", "_curves.csv", ".png", "_intervals.png")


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
    prefix = Path(args.out)
    names = {suffix: prefix.name + suffix for suffix in REPORT_SUFFIXES}
    for name in names.values():  # before any run is read
        check_output_file(prefix.with_name(name), "--out")
    records = load_runs(args.runs)
    if not records:
        raise CLIError(f"none of the {len(args.runs)} folders holds a finished run (metrics.json)")
    by = [k for k in args.by.split(",") if k]
    for flag, fields in (("--by", by), ("--panel", [args.panel] if args.panel else [])):
        try:
            check_fields(records, fields)
        except ValueError as exc:
            raise CLIError(f"{flag}: {exc}") from None
    rows = summarize(records, by, args.score)
    if args.against:
        field, sep, value = args.against.partition("=")
        if not sep:
            raise CLIError(f"--against takes FIELD=VALUE, got {args.against!r}")
        try:
            add_improvements(rows, by, field, value)
        except ValueError as exc:
            raise CLIError(f"--against: {exc}") from None
    table = (f"Score `{args.score}`: {SCORE_DESCRIPTIONS[args.score]}.\n\n"
             + table_markdown(rows, by, label=f"{args.score} score", against=args.against))
    with written_together(prefix.parent, label=prefix.name) as stage:  # all five files or none
        _write_report(stage, names, args, records, rows, by, table)
    print(table, end="")
    print(f"wrote {prefix}.md, .json, _curves.csv, .png, _intervals.png ({len(records)} runs)")


def _write_report(stage: Callable[[str], Path], names: dict[str, str], args: argparse.Namespace, records: list,
                  rows: list[dict[str, Any]], by: list[str], table: str) -> None:
    atomic_write_text(stage(names[".md"]), table)
    atomic_write_json(stage(names[".json"]), {"runs": [str(r.path) for r in records], "score": args.score,
                                              "rows": rows, PROVENANCE_KEY: provenance()})
    atomic_write_text(stage(names["_curves.csv"]), tidy_curves_csv(records, by))
    line_by = [k for k in by if k != args.panel]
    plot_curves(records, args.panel, line_by, stage(names[".png"]), x=args.x, title=args.title)
    panels: dict[str, list[dict[str, object]]] = {}
    for row in rows:
        label = ", ".join(str(row[k]) for k in line_by) or "all"
        panels.setdefault(str(row.get(args.panel, "")), []).append({"label": label, "mean": row["mean"],
                                                                   **{k: row[k] for k in ("iqm", "iqm_ci_low", "iqm_ci_high")}})
    plot_intervals(panels, stage(names["_intervals.png"]), args.title or f"{args.score} score")
