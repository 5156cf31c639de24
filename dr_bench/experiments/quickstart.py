"""The quick start: what a few minutes on 2 cores can show, with its uncertainty, and nothing that they cannot.

PPO needs about 1M steps to hop on the Hopper (5-15 minutes a run here, and a benchmark needs several seeds per
configuration), so the quick start trains no policy. It shows the two parts of the kit whose answer a few
minutes do give, on the seed report's gap (real system = target domain, simulator = source domain):

1. DROID's calibration of the four link masses from target-domain data, on each engine, repeated on
   independent data seeds (the spread over seeds is the uncertainty);
2. the gap diagnosis on MuJoCo: which effect explains the gap, its fitted value with its 95 % interval;

and then the committed benchmark's table (primary score, IQM with its interval, P(> lower)), read from the
repository's results folder, with its budget and seeds.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.calibration import calibrate
from dr_bench.diagnosis import diagnose
from dr_bench.domain.parameters import MASS_PARAMETERS, SOURCE, TARGET
from dr_bench.experiments.grid import DEFAULT_CALIBRATION_SETTINGS, DroidSetup
from dr_bench.experiments.scores import PRIMARY_SCORE, SCORE_DESCRIPTIONS
from dr_bench.io import atomic_write_json, atomic_write_text, check_output_folder
from dr_bench.provenance import PROVENANCE_KEY, provenance
from dr_bench.rollout.collection import collect
from dr_bench.transitions.npz import read_transitions, write_transitions

#: the committed benchmarks the quick start shows, newest first (the first with a summary.csv is shown)
BENCHMARK_FOLDERS = ("benchmark_1m_lin", "benchmark_1m")
DIAGNOSIS_EPISODES = 400  # smooth-policy episodes of target data for the diagnosis: about 6,000 transitions
LIMITS = ("This quick start trains no policy: PPO needs about 1M steps to hop (5-15 minutes a run on 2 cores, "
          "and a benchmark several seeds per configuration), and a few thousand steps would only compare policies "
          "that fall. What it shows is computed now, on the seed report's gap (real system = target domain, "
          "simulator = source domain, the torso 1 kg lighter); the benchmark's table comes from the committed "
          "results.")


def _data(out: Path, backend: str, episodes: int, seed: int) -> Any:
    path = out / f"{backend}_target_{episodes}ep_seed{seed}.npz"
    if path.is_file():
        return read_transitions(path)
    return write_transitions(path, collect(backend, "target", policy="smooth", episodes=episodes, seed=seed))


def calibration_spread(out: Path, backends: Sequence[str], seeds: Sequence[int],
                       echo: Callable[[str], None]) -> dict[str, Any]:
    """DROID (the benchmark's setup) on each engine and data seed: the identified masses, their mean and spread
    over seeds, and the torso's error against the truth."""
    setup = DroidSetup()
    results: dict[str, Any] = {}
    for backend in backends:
        found = []
        for seed in seeds:
            real = _data(out, backend, setup.episodes, seed)
            result = calibrate(real, backend=backend, method=setup.method, mode=setup.mode,
                               settings={**DEFAULT_CALIBRATION_SETTINGS, "threads": 2}, seed=seed)
            found.append(result.parameters)
        masses = {name: [f[name] for f in found] for name in MASS_PARAMETERS}
        summary = {name: {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else None,
                          "truth": float(getattr(TARGET, name)), "source": float(getattr(SOURCE, name)), "per_seed": v}
                   for name, v in masses.items()}
        results[backend] = summary
        torso = summary["torso_mass"]
        spread = f" ± {torso['std']:.3f}" if torso["std"] is not None else ""
        echo(f"  {backend}: torso {torso['mean']:.3f}{spread} kg over {len(seeds)} data seeds (truth {torso['truth']:.3f}, "
             f"start {torso['source']:.3f}; error {100 * (torso['mean'] / torso['truth'] - 1):+.1f} %); thigh, leg, "
             f"foot within {_worst_error(summary):.1f} % of theirs")
    return results


def _worst_error(summary: dict[str, Any]) -> float:
    return max(100 * abs(summary[n]["mean"] / summary[n]["truth"] - 1) for n in MASS_PARAMETERS if n != "torso_mass")


def diagnosis_of_the_gap(out: Path, echo: Callable[[str], None]) -> dict[str, Any]:
    """The gap diagnosis of MuJoCo target data against the source domain."""
    real = _data(out, "mujoco", DIAGNOSIS_EPISODES, 0)
    report = diagnose(real, "mujoco", "source")
    atomic_write_json(out / "diagnosis.json", report)
    verdict = report["verdict"]
    text = verdict["status"]
    for name in verdict.get("effects", []):
        value = verdict["params"][name]
        low_high = (verdict.get("intervals") or {}).get(name)
        interval = f" [{low_high[0]:.3f}, {low_high[1]:.3f}]" if low_high else ""
        text += f" by {name} = {value:.3f}{interval}"
    if isinstance(verdict.get("explained"), (int, float)):
        text += f", {100 * verdict['explained']:.0f} % of the held-out gap"
    echo(f"  {len(real):,} transitions: {text} (truth: torso_mass = {TARGET.torso_mass:.3f}, nothing else)")
    return report


def committed_benchmark(results: Path) -> tuple[str, list[str]] | None:
    """The newest committed benchmark's primary-score table as Markdown lines (None where none is found)."""
    for name in BENCHMARK_FOLDERS:
        folder = results / name
        if not (folder / "summary.csv").is_file():
            continue
        with open(folder / "summary.csv") as handle:
            rows = [r for r in csv.DictReader(handle) if r.get("score", PRIMARY_SCORE) == PRIMARY_SCORE]
        with open(folder / "improvement.csv") as handle:
            over_lower = {(r["backend"], r["config"]): r for r in csv.DictReader(handle)
                          if r.get("score", PRIMARY_SCORE) == PRIMARY_SCORE and r["over"] == "lower"}
        grid = json.loads((folder / "benchmark.json").read_text())["grid"]
        head = (f"results/{name}: {int(grid['timesteps']):,} steps per run, PPO; score: "
                f"{SCORE_DESCRIPTIONS[PRIMARY_SCORE]} on the target domain; IQM [95 % CI] over seeds")
        summary = (folder / "summary.md").read_text().splitlines() if (folder / "summary.md").is_file() else []
        held_out = [line for line in summary if line.startswith("Settings")]  # whether its seeds chose its settings
        if held_out:
            head += ". " + held_out[0]
        lines = ["| engine | config | seeds | IQM [95 % CI] | P(> lower) [95 % CI] |", "|---|---|---|---|---|"]
        for r in rows:
            p = over_lower.get((r["backend"], r["config"]))
            p_text = f"{float(p['p']):.2f} [{float(p['p_ci_low']):.2f}, {float(p['p_ci_high']):.2f}]" if p else ""
            lines.append(f"| {r['backend']} | {r['config']} | {r['n']} | {float(r['iqm']):,.0f} "
                         f"[{float(r['iqm_ci_low']):,.0f}, {float(r['iqm_ci_high']):,.0f}] | {p_text} |")
        return head, lines
    return None


def run_quickstart(out: str | Path, backends: Sequence[str] = ("mujoco", "pybullet"), seeds: Sequence[int] = (0, 1, 2),
                   diagnosis: bool = True, results: str | Path = "results",
                   echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the quick start into ``out`` (data, calibrations, the diagnosis, and quickstart.md: all it printed);
    returns its record."""
    out = check_output_folder(out, "quickstart folder")
    out.mkdir(parents=True, exist_ok=True)
    printed: list[str] = []  # what quickstart.md holds

    def say(text: str) -> None:
        printed.append(text)
        echo(text)

    say(LIMITS)
    say("")
    say(f"1. DROID calibration of the link masses from target data (smooth policy, {DroidSetup().episodes} episodes "
        f"per data seed, replay mode, the benchmark's setup):")
    record: dict[str, Any] = {"calibration": calibration_spread(out, backends, seeds, say)}
    if diagnosis:
        say("")
        say("2. Gap diagnosis, MuJoCo (real = target domain, simulator = source domain):")
        record["diagnosis"] = diagnosis_of_the_gap(out, say)["verdict"]
    table = committed_benchmark(Path(results))
    say("")
    if table is None:
        say("3. No committed benchmark found under results/ (run the quick start from the repository root).")
    else:
        head, rows = table
        say(f"3. The committed benchmark ({head}):")
        say("")
        for line in rows:
            say(line)
        record["benchmark"] = head
    # Markdown: each indented result line a list item, the rest paragraphs and the table as printed
    markdown = [("- " + line.strip()) if line.startswith("  ") else line for line in printed]
    atomic_write_text(out / "quickstart.md", "\n".join(markdown) + "\n")
    atomic_write_json(out / "quickstart.json", {**record, PROVENANCE_KEY: provenance()})
    return record


__all__ = ["BENCHMARK_FOLDERS", "LIMITS", "calibration_spread", "committed_benchmark", "diagnosis_of_the_gap",
           "run_quickstart"]
