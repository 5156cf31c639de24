"""``dr-bench diagnose``, ``diagnose-suite``, ``diagnose-bench`` and ``diagnose-cases``: the gap diagnosis."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dr_bench.cli.common import backend_options_arg, domain_arg, output_file
from dr_bench.cli.options import CLIError, parse_settings
from dr_bench.diagnosis import candidate_names
from dr_bench.diagnosis.config import with_settings
from dr_bench.diagnosis.fix import fix_line, write_simulator_fix
from dr_bench.diagnosis.pipeline import diagnose_to_files, plot_paths
from dr_bench.diagnosis.real_world_cases import real_world_cases
from dr_bench.diagnosis.suite import check_kinds, run_suite
from dr_bench.diagnosis.suite.case_tables import BESIDE_FILE, SUITE_FILES, finished_cases
from dr_bench.domain.effects import EFFECTS
from dr_bench.errors import SettingError
from dr_bench.io import check_output_file, check_output_folder
from dr_bench.transitions.datasets import load_transitions


# ------------------------------------------------------------------------------------- helpers
def _names(text: str | None) -> list[str] | None:
    return None if text is None else [t.strip() for t in text.split(",") if t.strip()]


def _params_text(part: dict[str, Any]) -> str:
    """``torso_mass=3.53 [3.52, 3.54]``: fitted values with their 95 % intervals when the report has them."""
    intervals = part.get("intervals") or {}

    def one(name: str, value: float) -> str:
        low_high = intervals.get(name)
        return f"{name}={value:.4g}" + (f" [{low_high[0]:.4g}, {low_high[1]:.4g}]" if low_high else "")

    return ", ".join(one(n, value) for n, value in part["params"].items())


def _ways(name: str, limit: dict[str, Any]) -> list[tuple[str, float | None]]:
    """A detection limit's ("decrease", change) and ("increase", change), each where the parameter has room."""
    low, high = EFFECTS[name].bounds
    return [(word, c) for word, c, room in (("decrease", limit["change"][0], limit["reference"] > low),
                                            ("increase", limit["change"][1], limit["reference"] < high)) if room]


def _change_text(name: str, limit: dict[str, Any]) -> str:
    """``an armature change within -0.055/+0.066 kg m^2``: a detection limit each way the parameter can move
    from its reference (a way where no change up to the effect's bound shows: "of any size")."""
    ways, unit = _ways(name, limit), limit["unit"]
    article = "an" if name[0] in "aeiou" else "a"
    if all(c is not None for _, c in ways):
        return f"{article} {name} change within {'/'.join(f'{c:+.2g}' for _, c in ways)} {unit}"
    return f"{article} {name} " + " or ".join(f"{word} of any size" if c is None else f"{word} below {abs(c):.2g} {unit}"
                                              for word, c in ways)


def _relative(name: str, limit: dict[str, Any]) -> float:
    """A detection limit's size against its reference value, the larger way (infinite where none shows); for
    the delay the steps beyond one (one step is the smallest change there is)."""
    sizes = [math.inf if c is None else abs(c) for _, c in _ways(name, limit)]
    if not sizes:
        return 0.0
    if EFFECTS[name].integer:
        return max(sizes) - 1.0
    return max(sizes) / abs(limit["reference"]) if limit["reference"] else max(sizes)


def limits_line(report: dict[str, Any], count: int = 3) -> str | None:
    """The ``count`` detection limits largest against their reference values, in one line (None: none)."""
    limits = report.get("detection_limits") or {}
    largest = sorted((n for n in limits if _relative(n, limits[n]) > 0), key=lambda n: -_relative(n, limits[n]))[:count]
    if not largest:
        return None
    return "these data would not show: " + ", ".join(_change_text(n, limits[n]) for n in largest)


def _verdict_line(verdict: dict[str, Any]) -> str:
    """The verdict, its effects and values, and how much of the gap they remove."""
    line = f"verdict: {verdict['status']}"
    if verdict["effects"]:
        line += f" by {' + '.join(verdict['effects'])} ({_params_text(verdict)}), "
        share, steps = verdict.get("horizon_explained"), verdict.get("horizon_steps")
        if share is not None:  # the one-step share is noise where only the horizon shows a gap
            line += (f"removes {100 * share:.0f}% of the simulator's {steps}-step error above the noise floor "
                     "(the one-step gap is within the floor's uncertainty)")
        else:
            line += f"explains {100 * verdict['explained']:.0f}% of the held-out gap"
    return line


def _gap_lines(report: dict[str, Any]) -> list[str]:
    """The held-out gap before and after, where it lies and how it grows over the horizon."""
    gap = report["gap"]
    lines = [f"gap (held-out, above the noise floor {gap['noise_floor']:.3g}): {gap['before']:.3g} -> "
             f"{gap['after']:.3g}" + (f" with {' + '.join(gap['after_effects'])}" if gap["after_effects"] else "")]
    where = ", ".join(f"{w['signal']}/{w['phase']} {100 * w['share']:.0f}%" for w in report["where"][:4])
    lines.append(f"where: {where}")
    if report["horizon"]:
        last = report["horizon"][-1]
        lines.append(f"horizon: {last['steps']}-step rollout error {last['before']:.3g} -> {last['after']:.3g}")
    return lines


def _test_lines(report: dict[str, Any]) -> list[str]:
    """The multi-step tests and the four best candidates."""
    lines = []
    for m in report.get("multistep") or []:
        points = ", ".join(f"{p['steps']}: {p['excess']:.3g} ({p['excess'] / p['se'] if p['se'] > 0 else 0.0:.1f} SE)"
                           for p in m["points"])
        lines.append(f"multi-step test, {' + '.join(m['effects']) or 'simulator as given'}: "
                     f"{'passes' if m['passes'] else 'fails'} (excess over the simulated floor by steps: {points})")
    for c in report["candidates"][:4]:
        params = ", ".join(f"{n}={value:.4g}" for n, value in c["params"].items())
        lines.append(f"  candidate {' + '.join(c['effects']):32s} {params:28s} explains {100 * c['explained']:6.1f}%")
    return lines


def summary_lines(report: dict[str, Any]) -> list[str]:
    """What ``diagnose`` prints: the verdict (and a stand-in), the gap, the tests, the return gap, the detection
    limits, a caution about the data, and the time."""
    lines = [_verdict_line(report["verdict"])]
    if report.get("stand_in"):
        s = report["stand_in"]
        lines.append(f"best stand-in (not the cause): {' + '.join(s['effects'])} ({_params_text(s)}) explains "
                     f"{100 * s['explained']:.0f}% but {'; '.join(s['reasons'])}")
    lines += _gap_lines(report) + _test_lines(report)
    if report["return_gap"] is not None:
        rg = report["return_gap"]
        lines.append(f"return gap: {rg['before']:.1f} -> {rg['after']:.1f} (real {rg['real']:.1f})")
    limits = limits_line(report)
    if limits:
        lines.append(limits)
    if report["data"].get("caution"):
        lines.append(f"caution: {report['data']['caution']}")
    t = report["timing"]
    lines.append(f"time: {t['total_s']:.1f} s (simulation {t['simulation_s']:.1f} s, fitting {t['fitting_s']:.1f} s)")
    return lines


# ------------------------------------------------------------------------------------ commands
def _check_seed(args: argparse.Namespace) -> None:
    """--seed as numpy takes it: numpy's own refusal names no option."""
    if args.seed < 0:
        raise CLIError(f"--seed must be a non-negative integer, got {args.seed}")


def cmd_diagnose(args: argparse.Namespace) -> None:
    _check_seed(args)
    out = output_file(args.out, "--out", ".json")
    for plot in plot_paths(out):  # written beside the report
        output_file(plot, "--out's plot")
    rerun = output_file(args.rerun, "--rerun", ".rrd") if args.rerun else None
    fix_path = output_file(args.write_domain, "--write-domain", ".json") if args.write_domain else None
    if fix_path is not None and fix_path.resolve() == out.resolve():
        raise CLIError("--write-domain must name another file than --out")
    try:
        candidate_names(_names(args.effects), _names(args.exclude))
    except ValueError as exc:
        raise CLIError(f"--effects/--exclude: {exc}") from None
    if args.policy and not Path(args.policy).exists():
        raise CLIError(f"policy model {args.policy} does not exist")
    try:
        config = with_settings(parse_settings(args.set))
    except SettingError as exc:
        raise CLIError(f"--set: {exc}") from None
    options = backend_options_arg(args.backend, args.backend_option)
    domain = domain_arg(args.domain)
    real = load_transitions(args.real)
    # the total is not known ahead (selection decides how many sets to fit): a count and a rate; tqdm shows it
    # on a terminal only (disable=None), and clears it when done
    with tqdm(desc="diagnose: replayed", unit=" steps", unit_scale=True, leave=False,
              disable=True if args.quiet else None) as bar:
        report = diagnose_to_files(real, args.backend, domain, out, _names(args.effects), _names(args.exclude),
                                   args.policy, options, args.seed, rerun, command=args.command_line,
                                   trust_model=args.trust_model, progress=bar.update, config=config)
    for line in summary_lines(report):
        print(line)
    written = [str(out), *[str(out.parent / p) for p in report["plots"].values()]]
    if rerun is not None:
        written.append(str(rerun))
    print("wrote " + ", ".join(written))
    if fix_path is not None:
        print(fix_line(write_simulator_fix(report, fix_path), fix_path))



def cmd_suite(args: argparse.Namespace) -> None:
    if args.cases < 1:
        raise CLIError(f"--cases must be >= 1, got {args.cases}")
    _check_seed(args)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()] if args.kinds else None
    try:
        check_kinds(kinds)
    except ValueError as exc:
        raise CLIError(f"--kinds: {exc}") from None
    out = check_output_folder(args.out, "--out")
    if args.beside is not None:
        try:
            finished_cases(Path(args.beside))  # before the first case: a wrong folder costs no work
        except ValueError as exc:
            raise CLIError(f"--beside: {exc}") from None
    if args.results_dir:  # the tables go there at the end: its place is checked before the first case
        for name in SUITE_FILES + ((BESIDE_FILE,) if args.beside is not None else ()):
            check_output_file(Path(args.results_dir) / name, "--results-dir")
    summary = run_suite(args.cases, args.seed, out, args.results_dir or None, progress=not args.quiet, kinds=kinds,
                        drawing=args.drawing, baseline=args.baseline, beside=args.beside,
                        command=args.command_line)
    o = summary["overall"]
    print(f"{summary['cases']} cases (seed {args.seed}): top-1 {o['top1']:.2f}, verdict correct {o['verdict_correct']:.2f}, "
          f"median parameter error {o['param_error_median']:.3f}, median shrinkage {o['shrinkage_median']:.2f}, "
          f"false verdicts withheld {o['withheld_false_rate']:.2f}, clean {o['clean_false_rate']:.2f}, "
          f"{o['seconds_mean']:.1f} s per case")
    print(f"wrote {out / 'suite.md'}, {out / 'suite_cases.csv'}, {out / 'suite_summary.csv'}"
          + (f" (and in {args.results_dir})" if args.results_dir else ""))


def cmd_cases(args: argparse.Namespace) -> None:
    if args.transitions < 1:
        raise CLIError(f"--transitions must be a positive integer, got {args.transitions}")
    _check_seed(args)
    out = check_output_folder(args.out, "--out")
    for name, report in real_world_cases(out, args.transitions, args.seed):
        print(f"== {name}")
        for line in summary_lines(report):
            print(line)
