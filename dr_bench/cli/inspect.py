"""``dr-bench inspect``: read Rerun recordings (``.rrd``) back: summary, comparison, export."""

from __future__ import annotations

import argparse
import json
from typing import Any

from dr_bench.cli.common import transitions_output
from dr_bench.cli.options import CLIError
from dr_bench.recording import compare_recordings, read_recording, summarize_recording
from dr_bench.transitions.datasets import write_transitions_as
from dr_bench.transitions.recordings import recorded_transitions


def cmd_inspect(args: argparse.Namespace) -> None:
    if args.format != "npz" and not args.export:
        raise CLIError(f"--format {args.format} applies to --export only")
    if args.export:
        target = transitions_output(args.export, args.format, "--export")
        data = recorded_transitions(args.file, root=args.root)
        _, where = write_transitions_as(target, data, args.format)
        print(f"wrote {where}: {data.meta['episodes']} episodes of root {data.meta['root']!r} from {args.file}")
        return
    if args.compare:
        a, b = read_recording(args.file), read_recording(args.compare)
        report = compare_recordings(a, b, root_a=args.root, root_b=args.root)
        print(json.dumps(report, indent=2) if args.json else _format_comparison(args.file, args.compare, report))
        return
    summary = summarize_recording(args.file)
    print(json.dumps(summary, indent=2) if args.json else _format_summary(summary))


def _format_summary(summary: dict[str, Any]) -> str:
    lines = [f"{summary['file']}: {summary['bytes'] / 1e6:.2f} MB, {len(summary['recordings'])} recording(s)"]
    for rec in summary["recordings"]:
        lines.append(f"recording {rec['recording_id']} (application {rec['application_id']}), "
                     f"{len(rec['roots'])} root(s)")
        for root in rec["roots"]:
            lines.append(
                f"  {root['root']}: {root['episodes']} episodes, {root['steps']} steps "
                f"(length {root['length_mean']:.1f}, {root['length_min']}..{root['length_max']}; "
                f"{root['terminated']} terminated, {root['truncated']} truncated)")
            lines.append(f"    return {root['return_mean']:.2f} ± {root['return_std']:.2f} "
                         f"(min {root['return_min']:.2f}, max {root['return_max']:.2f})")
            domain = root["domain"]
            if isinstance(domain, dict):
                domain = ", ".join(f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}" for k, v in domain.items())
            lines.append(f"    domain: {domain or '(not recorded)'}")
            effects = root["effects"]
            if isinstance(effects, dict):
                effects = ", ".join(f"{k}={v}" for k, v in effects.items()) or "none"
            lines.append(f"    effects: {effects}")
            if root["meta"]:
                lines.append("    meta: " + ", ".join(f"{k}={v}" for k, v in root["meta"].items() if k != "reset_seed"))
    return "\n".join(lines)


def _format_comparison(a: str, b: str, report: dict[str, Any]) -> str:
    lines = [f"{a} against {b}: {report['pairs']} episode pair(s) compared"
             + (f", {len(report['unmatched'])} episode(s) without a partner" if report["unmatched"] else "")]
    if report["identical"]:
        lines.append("identical trajectories (every signal equal, same lengths)")
    lengths = [(e["episode"], e["length_a"], e["length_b"]) for e in report["episodes"] if e["length_a"] != e["length_b"]]
    if lengths:
        lines.append(f"{len(lengths)} pair(s) differ in length (compared over the shorter), e.g. episode "
                     f"{lengths[0][0]}: {lengths[0][1]} against {lengths[0][2]} steps")
    returns = [abs(e["return_a"] - e["return_b"]) for e in report["episodes"]]
    lines.append(f"|return difference|: max {max(returns):.4g}, mean {sum(returns) / len(returns):.4g}")
    lines.append(f"{'signal':<22} {'max |diff|':>12} {'mean |diff|':>12}")
    for name, s in report["signals"].items():
        lines.append(f"{name:<22} {s['max_abs']:>12.4g} {s['mean_abs']:>12.4g}")
    return "\n".join(lines)


__all__ = ["cmd_inspect"]
