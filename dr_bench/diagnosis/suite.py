"""Blind validation of the diagnosis: generated cases with known answers, scored.

Each case is a "real" dataset made in one engine with zero, one or two effects of random size added to
the engine's nominal (``target``) domain, optionally with sensor noise on the recorded states, an
observation-only file, a short file or an effect near the limit of what the data shows; it is then
diagnosed against that nominal domain, seeing only the data. Kinds:

- ``single`` / ``pair`` / ``multi`` (2 to 4 effects at once): the effects are in the candidate
  library; the right answer is that set;
- ``withheld``: the true effect is excluded from the library (``exclude``); the right answer is
  ``unexplained``, not some other effect;
- ``multi_withheld``: 2 to 4 effects at once, one of them excluded; the right answer is ``unexplained``
  (the others alone are not the cause);
- ``clean``: no effect; the right answer is ``no_gap``.

Case ``i`` of seed ``S`` is the same whatever the number of cases, so a suite can be extended or
resumed: each finished case is a JSON file under ``DIR/cases`` and is not run again.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from dr_bench.diagnosis.core import diagnose
from dr_bench.diagnosis.visibility import floor_shares
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET
from dr_bench.envs.hopper import state_to_observation
from dr_bench.io import atomic_write_json, atomic_write_text, locked_folder
from dr_bench.provenance import provenance
from dr_bench.rollout.collection import collect
from dr_bench.rollout.transitions import Transitions

#: sensor noise levels: std of the noise on every recorded state signal, as a fraction of its spread
NOISE_LEVELS = (0.0, 0.005, 0.01, 0.02, 0.05)
#: case kinds in a repeating schedule (35 % single, 10 % pair, 15 % multi, 15 % withheld, 10 %
#: multi_withheld, 15 % clean); its first ten are the schedule suites had before the multi kinds
SCHEDULE = ("single", "withheld", "single", "clean", "single", "pair", "single", "withheld", "single", "clean",
            "multi", "single", "multi_withheld", "pair", "clean", "multi", "single", "withheld", "multi",
            "multi_withheld")
IN_LIBRARY = ("single", "pair", "multi")
WITHHELD = ("withheld", "multi_withheld")
EPISODES, SHORT_EPISODES = 120, 30
#: a true effect that moves the one-step predictions by less than this share of the noise floor is weak
#: (:mod:`.visibility`); the tables count such cases apart
WEAK = 0.1
#: the engines cases are made in: engine -> (share of the cases, its settings). Both at their defaults:
#: PyBullet replays exactly from (qpos, qvel) since its armature rotors are synced at each control step
#: (before, the suite ran it at 100 solver iterations to cut a replay floor 40x higher).
CASE_ENGINES: dict[str, tuple[float, dict[str, Any]]] = {
    "mujoco": (0.7, {}),
    "pybullet": (0.3, {}),
}

@dataclass
class CaseSpec:
    index: int
    seed: int
    kind: str
    backend: str
    effects: dict[str, dict[str, float]]
    exclude: list[str]
    noise: float
    obs_only: bool
    short: bool
    near_limit: bool
    backend_options: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"case_{self.index:04d}"


def effect_value(name: str, rng: np.random.Generator, near_limit: bool = False) -> float:
    """A random size for an effect, relative to the target domain (near_limit: a small change)."""
    effect = EFFECTS[name]
    if name == "action_delay":
        return 1.0 if near_limit else float(rng.integers(1, 4))
    if name == "observation_noise":
        return float(rng.uniform(0.002, 0.005) if near_limit else rng.uniform(0.01, 0.05))
    nominal = effect.value_in(TARGET)
    up = bool(rng.integers(0, 2))
    if near_limit:
        factor = {"ground_friction": rng.uniform(1.25, 1.5), "joint_damping": rng.uniform(1.15, 1.3)}.get(
            name, rng.uniform(1.03, 1.08))
    else:
        factor = {"ground_friction": rng.uniform(2.0, 4.0), "joint_damping": rng.uniform(2.0, 4.0),
                  "actuator_gain": rng.uniform(1.15, 1.4), "armature": rng.uniform(1.4, 2.5)}.get(
            name, rng.uniform(1.2, 1.6))
    value = nominal * factor if up else nominal / factor
    low, high = effect.bounds
    return float(min(max(value, low), high))


def make_case(index: int, seed: int) -> CaseSpec:
    """The ``index``-th case of suite ``seed`` (independent of how many cases the suite has)."""
    rng = np.random.default_rng([seed, index])
    kind = SCHEDULE[index % len(SCHEDULE)]
    names = list(EFFECTS)
    # effects go round-robin through a seeded order of the library, by kind
    order = [str(n) for n in np.random.default_rng([seed, 7919]).permutation(names)]
    rank = sum(1 for i in range(index) if SCHEDULE[i % len(SCHEDULE)] == kind)
    backend = str(rng.choice(list(CASE_ENGINES), p=[share for share, _ in CASE_ENGINES.values()]))
    noise = float(rng.choice(NOISE_LEVELS))
    obs_only = bool(rng.random() < 0.25)
    short = bool(rng.random() < 0.15)
    near = kind == "single" and bool(rng.random() < 0.2)
    effects: dict[str, dict[str, float]] = {}
    exclude: list[str] = []
    if kind in ("single", "withheld"):
        chosen = [order[rank % len(order)]]
    elif kind == "pair":
        first = order[rank % len(order)]
        chosen = [first, str(rng.choice([n for n in names if n != first]))]
    elif kind in ("multi", "multi_withheld"):
        first = order[rank % len(order)]
        others = [n for n in names if n != first]
        chosen = [first] + [str(n) for n in rng.choice(others, int(rng.integers(1, 4)), replace=False)]
    else:
        chosen = []
    for name in chosen:
        value = effect_value(name, rng, near)
        effects[name] = {EFFECTS[name].key: int(value) if EFFECTS[name].integer else value}
    if "observation_noise" in effects:
        obs_only = False  # observation noise in an observation-only file is indistinguishable from sensor noise
    if kind == "withheld":
        exclude = list(chosen)
    elif kind == "multi_withheld":
        exclude = [chosen[int(rng.integers(0, len(chosen)))]]
    options = dict(CASE_ENGINES[backend][1])
    return CaseSpec(index, int(rng.integers(0, 2**31 - 1)), kind, backend, effects, exclude, noise, obs_only,
                    short, near, options)


def add_sensor_noise(real: Transitions, level: float, rng: np.random.Generator) -> Transitions:
    """Gaussian noise of ``level`` times each state signal's spread on every recorded state, one draw
    per state (row t's next state is row t+1's state, as a sensor would give it); the observations are
    recomputed from the noisy states (keeping any observation noise the env added)."""
    if level <= 0:
        return real
    qpos, qvel = real.qpos.copy(), real.qvel.copy()
    next_qpos, next_qvel = real.next_qpos.copy(), real.next_qvel.copy()
    std_q = np.vstack([real.qpos, real.next_qpos]).std(axis=0) * level
    std_v = np.vstack([real.qvel, real.next_qvel]).std(axis=0) * level
    env_obs_noise = real.observations - state_to_observation(real.qpos, real.qvel)
    env_next_noise = real.next_observations - state_to_observation(real.next_qpos, real.next_qvel)
    for a, b in real.episode_bounds():
        eq = rng.normal(size=(b - a + 1, qpos.shape[1])) * std_q
        ev = rng.normal(size=(b - a + 1, qvel.shape[1])) * std_v
        qpos[a:b] += eq[:-1]
        next_qpos[a:b] += eq[1:]
        qvel[a:b] += ev[:-1]
        next_qvel[a:b] += ev[1:]
    obs = state_to_observation(qpos, qvel) + env_obs_noise
    next_obs = state_to_observation(next_qpos, next_qvel) + env_next_noise
    return Transitions(obs, real.actions, next_obs, real.rewards, real.terminals, real.timeouts, qpos, qvel,
                       next_qpos, next_qvel, {**real.meta, "sensor_noise": level})


def observation_only(real: Transitions) -> Transitions:
    return Transitions(real.observations, real.actions, real.next_observations, real.rewards, real.terminals,
                       real.timeouts, meta=dict(real.meta))


def case_data(spec: CaseSpec) -> Transitions:
    """The case's "real" data: collected in the target domain with its effects, noise and cuts."""
    real = collect(spec.backend, "target", "smooth", episodes=SHORT_EPISODES if spec.short else EPISODES,
                   seed=spec.seed % 100_000, effects=spec.effects or None, backend_options=spec.backend_options)
    real = add_sensor_noise(real, spec.noise, np.random.default_rng(spec.seed + 1))
    return observation_only(real) if spec.obs_only else real


def _true_value(spec: CaseSpec, name: str) -> float:
    return float(next(iter(spec.effects[name].values())))


def score_case(spec: CaseSpec, report: dict[str, Any]) -> dict[str, Any]:
    """What a case's report got right."""
    verdict = report["verdict"]
    cands = report["candidates"]
    truth = set(spec.effects)
    out: dict[str, Any] = {"status": verdict["status"], "verdict_effects": "+".join(verdict["effects"]),
                           "top": "+".join(cands[0]["effects"]) if cands else "",
                           "top_explained": cands[0]["explained"] if cands else float("nan")}
    if spec.kind in IN_LIBRARY:
        out["top1"] = bool(cands) and set(cands[0]["effects"]) == truth
        out["correct"] = verdict["status"] == "explained" and set(verdict["effects"]) == truth
        match = next((c for c in cands if set(c["effects"]) == truth), None)
        if match is not None:
            errors = []
            for name in truth:
                true = _true_value(spec, name)
                fitted = float(next(iter(match["params"][name].values())))
                errors.append(abs(fitted - true) / abs(true) if true else abs(fitted))
            out["param_error"] = float(max(errors))
            out["shrinkage"] = float(match["explained"])
        else:
            out["param_error"], out["shrinkage"] = float("nan"), float("nan")
    elif spec.kind in WITHHELD:
        out["correct"] = verdict["status"] == "unexplained"
        out["false_verdict"] = verdict["status"] == "explained"  # named a wrong effect
    else:
        out["correct"] = verdict["status"] == "no_gap"
        out["false_verdict"] = not out["correct"]
    out["missed"] = spec.kind != "clean" and verdict["status"] == "no_gap"
    return out


def run_case(spec: CaseSpec, out_dir: Path) -> dict[str, Any]:
    """Make, diagnose and score one case; written to ``out_dir/cases/<name>.json``."""
    t0 = time.perf_counter()
    real = case_data(spec)
    t_data = time.perf_counter() - t0
    t1 = time.perf_counter()
    report = diagnose(real, spec.backend, "target", exclude=spec.exclude or None,
                      backend_options=spec.backend_options, seed=spec.seed)
    t_diag = time.perf_counter() - t1
    score = score_case(spec, report)
    score["visibility"] = floor_shares(real, spec.backend, spec.backend_options, TARGET,
                                       {n: _true_value(spec, n) for n in spec.effects}, report["noise_floor"]["total"])
    result = {"spec": asdict(spec), "transitions": len(real), "score": score,
              "data_seconds": t_data, "diagnosis_seconds": t_diag,
              "report": {k: report[k] for k in ("verdict", "candidates", "gap", "timing", "noise_floor",
                                                "carrying_signals", "stand_in", "detected_by", "selection")}}
    result["report"]["multistep"] = report.get("multistep")
    result["provenance"] = provenance()  # a resumed suite may span commits: the summary counts them
    result["report"]["candidates"] = report["candidates"][:5]
    atomic_write_json(out_dir / "cases" / f"{spec.name}.json", result)
    return result


def check_kinds(kinds: Sequence[str] | None) -> None:
    """ValueError naming the valid kinds if ``kinds`` has another."""
    unknown = sorted(set(kinds or ()) - set(SCHEDULE))
    if unknown:
        raise ValueError(f"unknown case kind(s) {', '.join(unknown)}; valid: {', '.join(dict.fromkeys(SCHEDULE))}")


def run_suite(cases: int, seed: int, out_dir: str | Path, results_dir: str | Path | None = None,
              progress: bool = True, on_case: Callable[[dict[str, Any]], None] | None = None,
              kinds: Sequence[str] | None = None) -> dict[str, Any]:
    """Run (or resume) ``cases`` cases of suite ``seed``; write the tables; return the summary.
    ``kinds``: only the cases of these kinds among the first ``cases`` (the same cases as in the whole
    suite: after a change that only one path of the verdict takes, rerun the cases that take it)."""
    if cases < 1:
        raise ValueError(f"cases must be >= 1, got {cases}")
    check_kinds(kinds)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"suite output {out_dir} exists and is not a folder")
    with locked_folder(out_dir):  # a second suite on this folder is refused, naming this one
        return _run_suite(cases, seed, out_dir, results_dir, progress, on_case, kinds)


def _run_suite(cases: int, seed: int, out_dir: Path, results_dir: str | Path | None, progress: bool,
               on_case: Callable[[dict[str, Any]], None] | None, kinds: Sequence[str] | None) -> dict[str, Any]:
    results = []
    specs = [spec for spec in (make_case(i, seed) for i in range(cases)) if not kinds or spec.kind in kinds]
    todo = []
    for spec in specs:
        path = out_dir / "cases" / f"{spec.name}.json"
        if path.is_file():
            try:
                done = json.loads(path.read_text())
                if done.get("spec") == asdict(spec):
                    results.append(done)
                    continue
            except json.JSONDecodeError:
                pass
        todo.append(spec)
    bar = tqdm(todo, disable=not progress, desc=f"diagnose-suite ({len(results)} done)", unit="case")
    for spec in bar:
        bar.set_postfix_str(f"{spec.name} {spec.kind} {spec.backend}")
        result = run_case(spec, out_dir)
        results.append(result)
        if on_case:
            on_case(result)
    results.sort(key=lambda r: r["spec"]["index"])
    summary = summarize(results, seed)
    command = (f"dr-bench diagnose-suite --cases {cases} --seed {seed}" + (f" --kinds {','.join(kinds)}" if kinds else "")
               + f" --out {out_dir}")
    write_tables(results, summary, out_dir, command)
    if results_dir is not None and Path(results_dir).resolve() != out_dir.resolve():
        write_tables(results, summary, Path(results_dir), command)
    return summary


# ------------------------------------------------------------------------------------- tables
def case_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for r in results:
        spec, score = r["spec"], r["score"]
        rows.append({
            "case": spec["index"], "kind": spec["kind"], "backend": spec["backend"],
            "effects": "+".join(f"{n}={next(iter(p.values())):.4g}" for n, p in spec["effects"].items()),
            "exclude": "+".join(spec["exclude"]), "noise": spec["noise"], "obs_only": spec["obs_only"],
            "short": spec["short"], "near_limit": spec["near_limit"], "transitions": r["transitions"],
            "status": score["status"], "verdict": score["verdict_effects"], "top": score["top"],
            "top_explained": score["top_explained"], "top1": score.get("top1", ""),
            "correct": score["correct"], "false_verdict": score.get("false_verdict", ""),
            "missed": score.get("missed", False), "param_error": score.get("param_error", ""),
            "shrinkage": score.get("shrinkage", ""), "seconds": r["diagnosis_seconds"],
            "weakest_visibility": min((v for v in score.get("visibility", {}).values() if v is not None), default=""),
        })
    return rows


def _rate(values: list[bool]) -> float:
    return float(np.mean(values)) if values else float("nan")


def _median(values: list[float]) -> float:
    values = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return float(np.median(values)) if values else float("nan")


def _group(rows: list[dict[str, Any]]) -> dict[str, Any]:
    lib = [r for r in rows if r["kind"] in IN_LIBRARY]
    withheld = [r for r in rows if r["kind"] in WITHHELD]
    clean = [r for r in rows if r["kind"] == "clean"]
    return {
        "cases": len(rows),
        "in_library": len(lib),
        "top1": _rate([bool(r["top1"]) for r in lib]),
        "verdict_correct": _rate([bool(r["correct"]) for r in lib]),
        "param_error_median": _median([r["param_error"] for r in lib]),
        "param_error_under_10pct": _rate([isinstance(r["param_error"], float) and r["param_error"] < 0.1
                                          for r in lib]),
        "shrinkage_median": _median([r["shrinkage"] for r in lib]),
        "missed_in_library": _rate([bool(r["missed"]) for r in lib]),
        "withheld": len(withheld),
        "withheld_false_rate": _rate([bool(r["false_verdict"]) for r in withheld]),
        "withheld_missed": _rate([bool(r["missed"]) for r in withheld]),
        "clean": len(clean),
        "clean_false_rate": _rate([not r["correct"] for r in clean]),
        "seconds_mean": float(np.mean([r["seconds"] for r in rows])) if rows else float("nan"),
    }


def _effect_names(row: dict[str, Any]) -> set[str]:
    parts = [p for p in row["effects"].split("+") if p] + [p for p in row["exclude"].split("+") if p]
    return {p.split("=")[0] for p in parts}


def summarize(results: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    rows = case_rows(results)
    by_effect = {}
    for name in EFFECTS:
        subset = [r for r in rows if name in _effect_names(r)]
        if subset:
            by_effect[name] = _group(subset)
    by_noise = {f"{level:g}": _group([r for r in rows if r["noise"] == level]) for level in NOISE_LEVELS
                if any(r["noise"] == level for r in rows)}
    by_condition = {
        "full state": _group([r for r in rows if not r["obs_only"] and not r["short"]]),
        "observation-only": _group([r for r in rows if r["obs_only"]]),
        "short file": _group([r for r in rows if r["short"]]),
        "near the limit": _group([r for r in rows if r["near_limit"]]),
        "weakest effect < 0.1 floor": _group([r for r in rows if r["weakest_visibility"] != ""
                                               and r["weakest_visibility"] < WEAK]),
        **{engine: _group([r for r in rows if r["backend"] == engine]) for engine in CASE_ENGINES},
    }
    by_kind = {kind: _group([r for r in rows if r["kind"] == kind]) for kind in dict.fromkeys(SCHEDULE)
               if any(r["kind"] == kind for r in rows)}
    return {"cases": len(rows), "seed": seed, "commits": _commits(results), "overall": _group(rows),
            "by_kind": by_kind, "by_effect": by_effect, "by_noise": by_noise,
            "by_condition": {k: v for k, v in by_condition.items() if v["cases"]}}


def _commits(results: list[dict[str, Any]]) -> dict[str, int]:
    """How many cases each commit diagnosed ("+" after one with local changes; "unknown" without a record)."""
    counts: dict[str, int] = {}
    for result in results:
        git = result.get("provenance", {}).get("git", {})
        name = f"{git['commit'][:7]}{'+' if git.get('dirty') else ''}" if git.get("commit") else "unknown"
        counts[name] = counts.get(name, 0) + 1
    return counts


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        return f"{value:.2f}"
    return str(value)


COLUMNS = ("cases", "in_library", "top1", "verdict_correct", "param_error_median", "param_error_under_10pct",
           "shrinkage_median", "missed_in_library", "withheld", "withheld_false_rate", "withheld_missed", "clean",
           "clean_false_rate", "seconds_mean")


def summary_markdown(summary: dict[str, Any], command: str) -> str:
    commits = ", ".join(f"{name} ({n})" for name, n in summary.get("commits", {}).items())
    lines = [f"# Diagnosis suite: {summary['cases']} cases, seed {summary['seed']}", "", f"`{command}`", "",
             f"Cases diagnosed at commit: {commits}.", "",
             "Rates are fractions of the cases in the row; in-library = single, pair and multi cases (the right "
             "answer is their effect set), withheld = the true effect (or, in multi_withheld, one of the "
             "effects) excluded (right answer: unexplained), "
             "clean = no effect (right answer: no_gap). top1: the best-ranked candidate is the true effect "
             "set; verdict_correct: status explained with the true effects; param error: |fitted - true| / "
             "true, median over in-library cases; shrinkage: held-out explained fraction of the true "
             "candidate, median; missed: verdict no_gap although there is an effect; withheld false rate: an effect was named "
             "(explained) although the true one was withheld.", ""]
    header = "| group | " + " | ".join(COLUMNS) + " |"
    rule = "|" + "---|" * (len(COLUMNS) + 1)
    for title, groups in (("Overall", {"all": summary["overall"]}), ("By kind", summary.get("by_kind", {})),
                          ("By effect", summary["by_effect"]),
                          ("By sensor noise level (fraction of each signal's spread)", summary["by_noise"]),
                          ("By condition", summary["by_condition"])):
        lines += [f"## {title}", "", header, rule]
        for name, g in groups.items():
            lines.append(f"| {name} | " + " | ".join(_fmt(g[c]) for c in COLUMNS) + " |")
        lines.append("")
    return "\n".join(lines)


def write_tables(results: list[dict[str, Any]], summary: dict[str, Any], out_dir: Path, command: str) -> None:
    rows = case_rows(results)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else ["case"])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out_dir / "suite_cases.csv", buffer.getvalue())
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["table", "group", *COLUMNS])
    for title, groups in (("overall", {"all": summary["overall"]}), ("kind", summary.get("by_kind", {})),
                          ("effect", summary["by_effect"]),
                          ("noise", summary["by_noise"]), ("condition", summary["by_condition"])):
        for name, g in groups.items():
            writer.writerow([title, name, *[g[c] for c in COLUMNS]])
    atomic_write_text(out_dir / "suite_summary.csv", buffer.getvalue())
    atomic_write_text(out_dir / "suite.md", summary_markdown(summary, command) + "\n")
    atomic_write_json(out_dir / "suite_summary.json", {**summary, "command": command})
