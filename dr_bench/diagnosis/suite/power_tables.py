"""The suite's accuracy against signal strength: verdict accuracy, set accuracy and false verdicts binned by
each case's weakest lambda (:mod:`dr_bench.diagnosis.power`), with Wilson intervals, beside an oracle's
power at the report's level, per engine and per sensor-noise level (``suite_power.md``), and the figure of
them (``suite_power.png``).

How far the kit is from the oracle, per bin: the lambda an oracle needs for the kit's accuracy there,
(z_alpha + Phi^-1(accuracy))^2, against the bin's median lambda; a ratio of 1 is an oracle's power, the
goal is at most 2. A bin the kit gets all right bounds it with the accuracy's lower Wilson limit ("<="), one it
gets all wrong with the upper (">=").
"""

from __future__ import annotations

import math
from statistics import NormalDist
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.power import oracle_power, report_alpha
from dr_bench.diagnosis.suite.cases import IN_LIBRARY, WITHHELD

#: bin edges of the weakest lambda
LAMBDA_EDGES = (0.0, 1.0, 3.0, 10.0, 30.0, 100.0, 1e3, math.inf)
NOISE_GROUPS = (("no noise", lambda n: n == 0), ("noise <= 1 %", lambda n: 0 < n <= 0.01),
                ("noise 2 %", lambda n: n == 0.02), ("noise 5 %", lambda n: n == 0.05))


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of k successes in n (Wilson 1927, "Probable inference, the law of
    succession, and statistical inference", JASA 22)."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # at k = 0 and k = n the limits are 0 and 1 exactly; rounding would leave them a hair inside
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def oracle_lambda(accuracy: float, alpha: float) -> float:
    """The lambda at which an oracle's one-sided test at level ``alpha`` has power ``accuracy``."""
    if accuracy <= alpha:
        return 0.0
    return (NormalDist().inv_cdf(1 - alpha) + NormalDist().inv_cdf(min(accuracy, 1 - 1e-9))) ** 2


def _scored(row: dict[str, Any]) -> bool:
    """Counted in the verdict's accuracy: not a clean case (no lambda), not a withheld effect too weak to show."""
    return row["weakest_lambda"] != "" and not row.get("below_limit")


def _as(row: dict[str, Any], who: str) -> dict[str, Any]:
    """The row with ``who``'s verdict ("kit", or "baseline": the joint-fit baseline's columns)."""
    if who == "kit":
        return row
    return {**row, **{key: row[f"baseline_{key}"] for key in ("status", "correct", "false_verdict")}}


def lambda_bin(rows: list[dict[str, Any]], alpha: float) -> dict[str, Any]:
    """Counts, rates with Wilson intervals, the oracle's mean power and the verdicts' distance from it."""
    lib = [r for r in rows if r["kind"] in IN_LIBRARY]
    wrong = [r for r in rows if r["kind"] in WITHHELD]
    k, n = sum(bool(r["correct"]) for r in rows), len(rows)
    lams = [float(r["weakest_lambda"]) for r in rows]
    named, wrongly = sum(bool(r["correct"]) for r in lib), sum(bool(r["false_verdict"]) for r in wrong)
    out: dict[str, Any] = {
        "cases": n, "verdict_right": [k, n, *wilson(k, n)],
        "set_named": [named, len(lib), *wilson(named, len(lib))],
        "false_verdicts": [wrongly, len(wrong), *wilson(wrongly, len(wrong))],
        "median_lambda": float(np.median(lams)) if lams else math.nan,
        "oracle_power": float(np.mean([oracle_power(x, alpha) for x in lams])) if lams else math.nan,
    }
    if n:
        # all right: the accuracy is at least its lower Wilson limit, so the oracle's lambda and the ratio are
        # bounds; none right: the same with the upper limit
        accuracy, bound = ((k / n, "") if 0 < k < n else (wilson(k, n)[0], "<=") if k == n
                           else (wilson(k, n)[1], ">="))
        needed = oracle_lambda(accuracy, alpha)
        out["oracle_lambda"] = needed
        out["lambda_ratio"] = [bound, out["median_lambda"] / needed if needed > 0 else math.inf]
    return out


def power_summary(rows: list[dict[str, Any]], z: float | None = None, who: str = "kit") -> dict[str, Any]:
    """The binned table of every case with a lambda, per engine and per noise group, and the cases apart;
    ``who="baseline"``: of the joint-fit baseline's verdicts, on the cases it was run on."""
    alpha = report_alpha(DiagnosisConfig().z if z is None else z)
    if who != "kit":
        rows = [_as(r, who) for r in rows if r.get("baseline_status")]
    scored = [r for r in rows if _scored(r)]
    groups: dict[str, list[dict[str, Any]]] = {"all": scored}
    for engine in sorted({r["backend"] for r in scored}):
        groups[engine] = [r for r in scored if r["backend"] == engine]
    for name, test in NOISE_GROUPS:
        groups[name] = [r for r in scored if test(r["noise"])]
    bins: dict[str, list[dict[str, Any]]] = {}
    for name, subset in groups.items():
        bins[name] = []
        for low, high in zip(LAMBDA_EDGES, LAMBDA_EDGES[1:]):
            inside = [r for r in subset if low <= float(r["weakest_lambda"]) < high]
            if inside:
                bins[name].append({"lambda": [low, high], **lambda_bin(inside, alpha)})
    clean = [r for r in rows if r["kind"] == "clean"]
    below = [r for r in rows if r.get("below_limit")]
    unmeasured = [r for r in rows if r["kind"] != "clean" and r["weakest_lambda"] == ""]
    return {"alpha": alpha, "who": who, "bins": bins,
            "no_lambda": {"cases": len(unmeasured), "right": sum(bool(r["correct"]) for r in unmeasured)},
            "clean": {"cases": len(clean), "false_verdicts": sum(not r["correct"] for r in clean)},
            "withheld_below_limit": {"cases": len(below), "explained": sum(r["status"] == "explained" for r in below)}}


def _cell(counts: list[float]) -> str:
    k, n, low, high = counts
    return f"{k}/{n} ({k / n:.2f} [{low:.2f}, {high:.2f}])" if n else "–"


def power_markdown(summary: dict[str, Any]) -> str:
    alpha = summary["alpha"]
    lines = ["# The suite's accuracy against signal strength", "",
             f"Cases binned by their weakest effect's lambda (the expected squared t-statistic of an oracle's paired "
             f"test of it on the held-out rows, dr_bench/diagnosis/power.py). Oracle: its power at the report's "
             f"one-sided level alpha = {alpha:.5f}, averaged over the bin. Counts (rate [Wilson 95 %]). "
             "'oracle lambda': what an oracle needs for the kit's verdict accuracy; ratio: the bin's median lambda "
             "over it (1 = an oracle's power; '<=' where the kit got every case and '>=' where it got none: bounds from "
             "the Wilson limits).",
             "", f"Clean cases (no effect, no lambda): {summary['clean']['false_verdicts']} false verdicts in "
             f"{summary['clean']['cases']}. Withheld effects that no test can tell from the named set (their own lambda, "
             f"or the named set's against the truth, below 10): {summary['withheld_below_limit']['cases']} cases, "
             f"{summary['withheld_below_limit']['explained']} named another effect; reported here, not counted as "
             "false verdicts. Cases whose effects are only the observation noise, which is not replayed and has no "
             f"lambda: {summary['no_lambda']['cases']}, {summary['no_lambda']['right']} right.", ""]
    for name, rows in summary["bins"].items():
        lines += [f"## {name}", "", "| lambda | cases | verdict right | set named (in-library) | false verdicts "
                  "(withheld) | median lambda | oracle power | oracle lambda | ratio |", "|---|---|---|---|---|---|---|---|---|"]
        for b in rows:
            low, high = b["lambda"]
            span = f"{low:g}–{high:g}" if math.isfinite(high) else f">= {low:g}"
            ratio = b.get("lambda_ratio", ["", math.nan])
            lines.append(f"| {span} | {b['cases']} | {_cell(b['verdict_right'])} | {_cell(b['set_named'])} | "
                         f"{_cell(b['false_verdicts'])} | {b['median_lambda']:.3g} | {b['oracle_power']:.2f} | "
                         f"{b.get('oracle_lambda', math.nan):.3g} | {ratio[0]}{ratio[1]:.2g} |")
        lines.append("")
    return "\n".join(lines)


def baseline_comparison(rows: list[dict[str, Any]], z: float | None = None) -> dict[str, Any] | None:
    """The kit's and the joint-fit baseline's binned tables on the cases both were scored on (None if none)."""
    both = [r for r in rows if r.get("baseline_status")]
    if not both:
        return None
    return {"kit": power_summary(both, z), "baseline": power_summary(both, z, who="baseline")}


def baseline_markdown(comparison: dict[str, Any] | None) -> str:
    """The kit's and the baseline's rates side by side, per lambda bin ("" without a baseline)."""
    if not comparison:
        return ""
    lines = ["## The joint-fit baseline beside the kit", "",
             "The baseline (dr_bench/diagnosis/baseline.py) fits every library effect at once and names those whose "
             "95 % interval excludes the simulator's value; it has no 'unexplained', so it is never right on a "
             "withheld case. Same cases, same lambda bins.", "",
             "| lambda | cases | verdict right: kit | baseline | set named: kit | baseline | false verdicts: kit | "
             "baseline |", "|---|---|---|---|---|---|---|---|"]
    kit = {tuple(b["lambda"]): b for b in comparison["kit"]["bins"].get("all", [])}
    for b in comparison["baseline"]["bins"].get("all", []):
        low, high = b["lambda"]
        span = f"{low:g}–{high:g}" if math.isfinite(high) else f">= {low:g}"
        k = kit[(low, high)]
        lines.append(f"| {span} | {b['cases']} | {_cell(k['verdict_right'])} | {_cell(b['verdict_right'])} | "
                     f"{_cell(k['set_named'])} | {_cell(b['set_named'])} | {_cell(k['false_verdicts'])} | "
                     f"{_cell(b['false_verdicts'])} |")
    clean_kit, clean_base = comparison["kit"]["clean"], comparison["baseline"]["clean"]
    lines += ["", f"Clean cases: the kit {clean_kit['false_verdicts']} false verdicts in {clean_kit['cases']}, the "
              f"baseline {clean_base['false_verdicts']} in {clean_base['cases']}."]
    return "\n".join(lines) + "\n"


def _overlap(a: list[float], b: list[float]) -> str:
    """Whether two rates' Wilson intervals overlap ("yes", "no", or "" where either has no case)."""
    if not a[1] or not b[1]:
        return ""
    return "yes" if a[2] <= b[3] and b[2] <= a[3] else "no"


def beside_markdown(summaries: dict[str, dict[str, Any]]) -> str:
    """Two suites' binned rates side by side (all cases), by name (a development and a test seed): for each
    rate, whether the two Wilson intervals overlap, which a test figure within its development one's shows."""
    (first, a), (second, b) = summaries.items()
    lines = [f"# {first} and {second}, side by side", "",
             "Each rate with its Wilson 95 % interval, per lambda bin of the weakest effect (all engines and noise "
             "levels); 'overlap': whether the two intervals overlap.", "",
             f"| lambda | verdict right: {first} | {second} | overlap | set named: {first} | {second} | overlap "
             f"| false verdicts: {first} | {second} | overlap |", "|---|---|---|---|---|---|---|---|---|---|"]
    bins_a = {tuple(x["lambda"]): x for x in a["bins"].get("all", [])}
    bins_b = {tuple(x["lambda"]): x for x in b["bins"].get("all", [])}
    empty = {key: [0, 0, 0.0, 1.0] for key in ("verdict_right", "set_named", "false_verdicts")}
    for low, high in sorted(set(bins_a) | set(bins_b)):
        x, y = bins_a.get((low, high), empty), bins_b.get((low, high), empty)
        span = f"{low:g}–{high:g}" if math.isfinite(high) else f">= {low:g}"
        cells = [f"{_cell(x[key])} | {_cell(y[key])} | {_overlap(x[key], y[key])}"
                 for key in ("verdict_right", "set_named", "false_verdicts")]
        lines.append(f"| {span} | " + " | ".join(cells) + " |")
    lines += ["", f"Clean cases: {first} {a['clean']['false_verdicts']} false verdicts in {a['clean']['cases']}, "
              f"{second} {b['clean']['false_verdicts']} in {b['clean']['cases']}."]
    return "\n".join(lines) + "\n"


def power_figure(summary: dict[str, Any], path: Any) -> None:
    """Per engine: the kit's verdict and set accuracy and false-verdict rate by lambda bin, with Wilson
    intervals, beside the oracle's power curve (and at half its lambda: the goal's 2x)."""
    engines = [g for g in summary["bins"] if g in ("mujoco", "pybullet")] or ["all"]
    fig = Figure(figsize=(5.5 * len(engines), 4))
    axes = fig.subplots(1, len(engines), squeeze=False, sharey=True)
    grid = np.logspace(-0.5, 4.5, 200)
    for ax, engine in zip(axes[0], engines):
        ax.plot(grid, [oracle_power(x, summary["alpha"]) for x in grid], color="black", label="oracle")
        ax.plot(grid, [oracle_power(x / 2, summary["alpha"]) for x in grid], color="black", ls=":",
                label="oracle at half the lambda")
        for key, label, color, shift in (("verdict_right", "verdict right", "tab:blue", 1.0),
                                         ("set_named", "set named (in-library)", "tab:green", 1.08),
                                         ("false_verdicts", "false verdict (withheld)", "tab:red", 0.93)):
            pts = [(b["median_lambda"] * shift, *b[key]) for b in summary["bins"][engine] if b[key][1]]
            if pts:
                x, k, n, low, high = (np.array(v, dtype=float) for v in zip(*pts))
                rate = k / n  # Wilson's limits can cross the rate by rounding at 0 and 1
                ax.errorbar(x, rate, yerr=[np.clip(rate - low, 0, None), np.clip(high - rate, 0, None)], fmt="o",
                            color=color, label=label, capsize=3)
        ax.set_xscale("log")
        ax.set_xlabel("weakest effect's lambda")
        ax.set_title(engine)
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("rate (Wilson 95 %)")
    axes[0][-1].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
