"""One training run: train in one domain, evaluate in another every K episodes, checkpoint, resume.

A run lives in one folder::

    spec.json        what the run is (algorithm, engine, domains, budget, seed, settings)
    curve.csv        the learning curve: episodes, timesteps, wall_seconds, eval_mean, eval_std
    checkpoint.zip   the agent at the last evaluation, with progress.json beside it
    model.zip        the final agent
    zoo/             PPO: the final agent as an rl-zoo3 experiment (``python -m rl_zoo3.enjoy ... -f zoo``)
    metrics.json     final figures and model.zip's SHA-256 (written last: its presence means the run is
                     complete; a complete run found again is checked against it: dr_bench.run_files)
    logs/            SB3's logger output (progress.csv, TensorBoard) and a Monitor CSV of the training
                     episodes (dr_bench.run_logs); a resumed run appends to them

With ``rerun=FILE.rrd`` the final agent's evaluation (``eval_episodes`` deterministic episodes in the
evaluation domain, the same seeds as every curve point) is recorded under the root ``eval``, episodes
numbered 0..E-1; a run that is already complete is evaluated again from ``model.zip`` to record it.

Every evaluation point is followed by a checkpoint, so a killed run restarted with the same spec
resumes from its last point: no curve point is lost or repeated and it ends at the same budget.
progress.json is the commit point of a checkpoint: it names the SHA-256 of the checkpoint it belongs to,
and the checkpoint before it is kept as checkpoint.previous.zip until that write is done, so a run killed
between the two writes resumes from the pair that matches.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import gymnasium as gym
from tqdm import tqdm

from dr_bench import HOPPER_ENV_ID
from dr_bench.agents import Agent, Budget, TrainingProgress, agent_class, load_agent, make_agent
from dr_bench.agents.ppo import PPOAgent
from dr_bench.agents.zoo_folder import write_zoo_folder, zoo_env_kwargs
from dr_bench.domain.parameters import resolve_domain
from dr_bench.domain.randomization import DomainSampler, RandomizedDomain, make_randomizer
from dr_bench.errors import SettingError
from dr_bench.io import (
    LOCK_FILE, atomic_write_json, atomic_write_text, check_output_file, check_output_folder, locked_folder,
)
from dr_bench.learning_curve import LATE_SHARE, curve_csv, late_eval_mean, non_finite_score
from dr_bench.provenance import PROVENANCE_KEY, provenance, without_provenance
from dr_bench.recording import RerunRecorder
from dr_bench.rollout.evaluation import Evaluator
from dr_bench.rollout.model_evaluation import deterministic, evaluate_model, record_evaluation
from dr_bench.run_fields import RunSpecFields
from dr_bench.run_files import (
    CHECKPOINT, PREVIOUS_CHECKPOINT, PROGRESS, RESTART_HINT, check_model, committed_progress, file_sha256,
    read_run_file,
)
from dr_bench.run_logs import LOGS_FOLDER, RunLogs
from dr_bench.seeds import check_seed

EVAL_SEED_OFFSET = 1_000_000  # evaluation resets never reuse training reset seeds
DIVERGED_HINT = "lower the learning rate or check the domain"
ZOO_FOLDER = "zoo"  # a PPO run's final agent as an rl-zoo3 experiment: zoo/ppo/dr_bench-Hopper-v0_1/
#: what only a run writes in its folder: temporaries of theirs a killed write left are removed at the next start
RUN_FILES = (CHECKPOINT, PROGRESS, "curve.csv", "spec.json", "metrics.json", "model.zip", ZOO_FOLDER)


@dataclass(frozen=True)
class RunSpec(RunSpecFields):
    """Everything that defines a training run (and so whether a folder can be resumed): the fields of
    :class:`~dr_bench.run_fields.RunSpecFields`, checked as the spec is made."""

    def __post_init__(self) -> None:
        check_seed(self.seed)
        self.budget()  # validates
        for name in ("eval_every", "eval_episodes"):
            if getattr(self, name) < 1:
                raise SettingError(name, f"{name} must be >= 1, got {getattr(self, name)}")
        if self.final_episodes is not None and self.final_episodes < 1:
            raise SettingError("final_episodes", f"final_episodes must be >= 1, got {self.final_episodes}")
        every = self.eval_every_timesteps
        if every is not None and (isinstance(every, bool) or not isinstance(every, int) or every < 1):
            raise SettingError("eval_every_timesteps",
                               f"eval_every_timesteps must be a positive integer, got {every!r}")
        resolve_domain(self.train_domain)
        resolve_domain(self.eval_domain)
        self.settings  # bad hyperparameters: refused before any file
        if self.randomizer is not None:
            make_randomizer(self.randomizer)  # validates

    @cached_property
    def settings(self) -> Any:
        """The algorithm's typed config (PPOConfig, ReinforceConfig or A2CConfig) that ``config`` gives."""
        return agent_class(self.algo).config_from(self.config)

    @property
    def n_envs(self) -> int:
        """Envs the run trains in at once (more than one: a vector env), as its algorithm resolves them."""
        return agent_class(self.algo).env_count(self.settings)

    def budget(self) -> Budget:
        return Budget(timesteps=self.timesteps, episodes=self.episodes)

    def evaluation_due(self, progress: TrainingProgress, last: Mapping[str, float]) -> bool:
        """Whether the episode that just ended is followed by an evaluation (``last``: the last curve point)."""
        if self.eval_every_timesteps is None:
            return progress.episodes % self.eval_every == 0
        every = self.eval_every_timesteps
        return progress.timesteps // every > int(last["timesteps"]) // every

    def as_dict(self) -> dict[str, Any]:
        data = json.loads(json.dumps(asdict(self)))
        for optional in ("randomizer", "final_episodes", "eval_every_timesteps"):
            if data.get(optional) is None:
                data.pop(optional, None)  # spec.json of runs that leave them out stays as before
        return data


class _Run:
    """State of one run while it trains (the callback, the curve, the checkpoints)."""

    def __init__(self, spec: RunSpec, out: Path, progress: bool, threads: int, n_envs: int) -> None:
        self.spec, self.out = spec, out
        self.n_envs = n_envs
        self.threads = threads
        self.randomized: RandomizedDomain | DomainSampler | None = None
        if self.n_envs > 1:
            # Many envs per policy call; UDR draws a domain for every sub-env at each of its resets.
            if spec.randomizer is not None:
                self.randomized = DomainSampler(spec.randomizer, seed=spec.seed)
            self.env = gym.make_vec(HOPPER_ENV_ID, num_envs=self.n_envs, vectorization_mode="vector_entry_point",
                                    backend=spec.backend, domain=spec.train_domain,
                                    backend_options=spec.backend_options, threads=threads,
                                    autoreset_mode="same_step", domain_sampler=self.randomized)
        else:
            self.env = gym.make(HOPPER_ENV_ID, backend=spec.backend, domain=spec.train_domain,
                                backend_options=spec.backend_options)
            if spec.randomizer is not None:
                self.env = self.randomized = RandomizedDomain(self.env, spec.randomizer, seed=spec.seed)
        self.saved = committed_progress(out)
        if self.randomized is not None and self.saved is not None:
            state = self.saved.get("randomizer_state")  # resuming: draw on where it stopped
            if state is not None:
                self.randomized.restore(state)
        self.evaluator = Evaluator(spec.backend, spec.eval_domain, spec.backend_options,
                                   pool_size=min(max(spec.eval_episodes, spec.final_episodes or 0), 10))
        self.rows: list[dict[str, float]] = []
        self.logs: RunLogs | None = None
        self.wall_offset = 0.0
        self.started = time.perf_counter()
        budget = spec.budget()
        self.bar = tqdm(total=budget.timesteps or budget.episodes, disable=not progress, mininterval=1.0,
                        unit="step" if budget.timesteps else "ep", desc=f"{spec.algo} {spec.backend} seed {spec.seed}")

    def wall(self) -> float:
        return self.wall_offset + time.perf_counter() - self.started

    def evaluate_point(self, agent: Agent, episodes: int | None = None) -> None:
        result = self.evaluator.evaluate(deterministic(agent), episodes or self.spec.eval_episodes,
                                         seed=EVAL_SEED_OFFSET + self.spec.seed)
        # NaN actions pass through an engine without an error (PyBullet ends each episode at once): the
        # evaluation is where a diverged policy shows on every engine and algorithm
        if not math.isfinite(float(result.returns.mean())):
            raise ValueError(f"training diverged after {agent.timesteps} steps: the evaluation return is "
                             f"{float(result.returns.mean())}; {DIVERGED_HINT}")
        row = {"episodes": agent.episodes, "timesteps": agent.timesteps, "wall_seconds": round(self.wall(), 3),
               "eval_mean": float(result.returns.mean()), "eval_std": float(result.returns.std())}
        self.rows.append(row)
        self.bar.set_postfix(eval=f"{row['eval_mean']:.0f}")
        atomic_write_text(self.out / "curve.csv", curve_csv(self.rows))
        # Keep the committed checkpoint until progress.json names the new one (see the module docstring).
        if (self.out / CHECKPOINT).exists():
            os.replace(self.out / CHECKPOINT, self.out / PREVIOUS_CHECKPOINT)
        agent.save(self.out / CHECKPOINT)
        saved = {"rows": self.rows, "wall_seconds": self.wall(), "checkpoint_sha256": file_sha256(self.out / CHECKPOINT)}
        if self.randomized is not None:
            saved["randomizer_state"] = self.randomized.state()
        atomic_write_json(self.out / PROGRESS, saved)
        (self.out / PREVIOUS_CHECKPOINT).unlink(missing_ok=True)

    def open_logs(self, agent: Agent, resumed: bool) -> None:
        """Start the run's logs (continued from the agent's checkpoint when resumed) and give the agent
        their SB3 logger."""
        self.logs = RunLogs(self.out / LOGS_FOLDER, HOPPER_ENV_ID,
                            resume_at=(agent.episodes, agent.timesteps) if resumed else None)
        agent.set_logger(self.logs.logger)

    def callback(self, agent: Agent):
        budget = self.spec.budget()

        def on_episode(progress: TrainingProgress) -> bool:
            self.bar.update((progress.timesteps if budget.timesteps else progress.episodes) - self.bar.n)
            if self.logs is not None:
                self.logs.episode(progress, self.wall())  # before the checkpoint, which it belongs to
            if self.spec.evaluation_due(progress, self.rows[-1]):
                self.evaluate_point(agent)
            return True

        return on_episode

    def close(self) -> None:
        self.bar.close()
        if self.logs is not None:
            self.logs.close()
        self.env.close()
        self.evaluator.close()


def default_threads(workers: int = 1) -> int:
    """Cores for each of ``workers`` runs side by side: the machine's cores shared out, at least one."""
    return max(1, (os.cpu_count() or 1) // max(1, workers))


def train(spec: RunSpec, out: str | Path, progress: bool = True, rerun: str | Path | None = None,
          threads: int | None = None, trust_model: bool = False) -> dict[str, Any]:
    """Run (or resume, or just report) the training run ``spec`` in folder ``out``; returns the metrics.

    ``rerun``: also record the final agent's evaluation episodes to this ``.rrd`` file. ``threads``: cores
    a many-env run may use (torch and the engine batch; None: all of this machine's); a one-env run
    always uses one, so its results do not depend on the machine. ``trust_model``: read the run's
    checkpoint even where only unpickling reads it (PPO files of the kit before SB3-native ones hold their
    VecNormalize statistics pickled; the next checkpoint is written without).

    The folder is locked while the run writes it (a second command on it is refused, naming this
    process). A run started here that fails with an error leaves the folder as it found it, so a
    corrected command can use it; an interrupted run (or one stopped by an OSError) keeps its
    checkpoint and resumes."""
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    out = check_output_folder(out, "run folder")
    if rerun is not None:
        check_output_file(rerun, "recording file")
        RerunRecorder(rerun)  # checks the path before any training
    before = set(out.iterdir()) if out.is_dir() else set()
    with locked_folder(out, own_files=RUN_FILES):  # another process writing it: refused, nothing touched
        try:
            done = _completed_run(spec, out, rerun, trust_model)
            return done if done is not None else _train(spec, out, progress, rerun, threads, trust_model)
        except Exception as exc:
            # A fresh run that failed stays only when the cause lies outside it (disk full, a file system
            # gone): then resuming is what the user wants. Bad settings or a diverging run fail again.
            if out / "spec.json" not in before and not isinstance(exc, OSError):
                _remove_new_files(out, before)
            raise


def _remove_new_files(out: Path, before: set[Path]) -> None:
    """Remove what this command made in ``out`` (all but the lock, which its release removes): files, and
    folders such as logs/ and zoo/."""
    for path in set(out.iterdir()) - before - {out / LOCK_FILE}:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)


def _train(spec: RunSpec, out: Path, progress: bool, rerun: str | Path | None, threads: int | None,
           trust_model: bool) -> dict[str, Any]:
    n_envs = spec.n_envs
    threads = (threads or default_threads()) if n_envs > 1 else 1
    run = _Run(spec, out, progress, threads, n_envs)  # validates the engine and domains before anything is written
    try:
        atomic_write_json(out / "spec.json", {**spec.as_dict(), PROVENANCE_KEY: provenance()})
        agent, resumed_from = _resume_or_start(run, threads, trust_model)
        run.open_logs(agent, resumed=resumed_from is not None)
        _learn(agent, spec, run)
        _final_point(run, agent)
        agent.save(out / "model.zip")
        if isinstance(agent, PPOAgent):  # rl-zoo3's tools run it too (``zoo/``; see agents/zoo_folder.py)
            zoo_kwargs = zoo_env_kwargs(spec.backend, spec.eval_domain, spec.backend_options)
            write_zoo_folder(agent, out / "model.zip", out / ZOO_FOLDER, zoo_kwargs, seed=spec.seed, replace=True)
        if rerun is not None:
            record_evaluation(run.evaluator, agent, spec.final_episodes or spec.eval_episodes,
                              EVAL_SEED_OFFSET + spec.seed, rerun,
                              {"model": str(out / "model.zip"), "algo": spec.algo})
        metrics = _metrics(run, agent, resumed_from, n_envs, threads)
        atomic_write_json(out / "metrics.json", metrics)
        return metrics
    finally:
        run.close()


def _learn(agent: Agent, spec: RunSpec, run: _Run) -> None:
    """Train to the budget; a run whose numbers blow up (NaN actions, invalid distributions) gets one line."""
    try:
        agent.learn(spec.budget(), run.callback(agent))
    except (ValueError, RuntimeError) as exc:
        text = " ".join(str(exc).split())
        if re.search(r"\bnan\b|\binf\b|invalid values", text, re.IGNORECASE):
            raise ValueError(f"training diverged after {agent.timesteps} steps: the policy's numbers became NaN or "
                             f"infinite ({text[:60]}...); {DIVERGED_HINT}") from None
        raise


def _completed_run(spec: RunSpec, out: Path, rerun: str | Path | None, trust_model: bool) -> dict[str, Any] | None:
    """The metrics of ``out`` when it holds this run complete (recording its final agent's evaluation
    again with ``rerun``); None when the run is still to do. A different run in ``out`` is refused."""
    spec_path = out / "spec.json"
    if not spec_path.exists():
        return None
    existing = without_provenance(read_run_file(spec_path))
    if existing != spec.as_dict():
        raise ValueError(f"{out} holds a different run ({spec_path}); choose another output folder")
    if not (out / "metrics.json").exists():
        return None
    metrics = read_run_file(out / "metrics.json")
    bad = non_finite_score(metrics)
    if bad is not None:
        raise ValueError(f"{out / 'metrics.json'}: {bad}, not a finite score (the run diverged); {RESTART_HINT}")
    check_model(out, metrics)
    if rerun is not None:
        evaluate_model(out / "model.zip", spec.backend, spec.eval_domain, spec.final_episodes or spec.eval_episodes,
                       EVAL_SEED_OFFSET + spec.seed, spec.backend_options, rerun=rerun, trust_model=trust_model)
    return metrics


def _resume_or_start(run: _Run, threads: int, trust_model: bool) -> tuple[Agent, int | None]:
    """The agent of the last checkpoint (and the training episode it resumes from), or a fresh one
    whose untrained policy is the curve's first point (and None)."""
    spec, out, saved = run.spec, run.out, run.saved
    if saved is not None:
        try:
            run.rows, run.wall_offset = list(saved["rows"]), float(saved["wall_seconds"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{out / PROGRESS} is corrupt (a missing or bad entry: {exc}); {RESTART_HINT}") \
                from None
        agent = load_agent(out / CHECKPOINT, env=run.env, threads=threads, trust_model=trust_model)
        return agent, agent.episodes
    agent = make_agent(spec.algo, run.env, spec.settings, seed=spec.seed, threads=threads)
    run.evaluate_point(agent)
    return agent, None


def _final_point(run: _Run, agent: Agent) -> None:
    """The curve ends where training ended; with ``final_episodes`` that point gets its own, larger evaluation."""
    last = run.rows[-1]
    at_end = last["episodes"] == agent.episodes and last["timesteps"] == agent.timesteps
    if run.spec.final_episodes is not None:
        if at_end:
            run.rows.pop()
        run.evaluate_point(agent, run.spec.final_episodes)
    elif not at_end:
        run.evaluate_point(agent)


def _metrics(run: _Run, agent: Agent, resumed_from: int | None, n_envs: int, threads: int) -> dict[str, Any]:
    final = run.rows[-1]
    late, late_points = late_eval_mean(run.rows, run.spec.budget())
    return {
        "spec": run.spec.as_dict(),
        "episodes": agent.episodes,
        "timesteps": agent.timesteps,
        "wall_seconds": run.wall(),
        "final_eval_mean": final["eval_mean"], "final_eval_std": final["eval_std"],
        "late_eval_mean": late, "late_eval_points": late_points, "late_share": LATE_SHARE,
        "best_eval_mean": max(r["eval_mean"] for r in run.rows), "eval_points": len(run.rows),
        "resumed_from_episode": resumed_from, "n_envs": n_envs, "threads": threads,
        "openmp": {name: os.environ.get(name) for name in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")},  # dr_bench/openmp.py
        # what it trained with: PPO's preset entry with the overrides applied (the spec names only the preset)
        "hyperparameters": agent.hyperparameters(agent.config),
        "model_sha256": file_sha256(run.out / "model.zip"),  # checked when the run is found complete again
        PROVENANCE_KEY: provenance(),
    }
