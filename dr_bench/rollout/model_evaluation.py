"""A saved agent evaluated deterministically (:func:`evaluate_model`), and an evaluation recorded to a Rerun
file or a video while it runs (:func:`record_evaluation`): what ``dr-bench evaluate``, a benchmark's cross
evaluation and a run's ``--rerun`` do."""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dr_bench.agents import Agent, load_agent
from dr_bench.domain.parameters import resolve_domain
from dr_bench.names import EVAL_EPISODES
from dr_bench.recording import RecordingObserver, RerunRecorder
from dr_bench.rollout.evaluation import EpisodeObserver, Evaluator, Observers, Policy
from dr_bench.rollout.video import VideoObserver


def deterministic(agent: Agent) -> Policy:
    """``agent``'s policy mean, as the evaluator calls it."""
    return lambda obs: agent.act(obs, deterministic=True)


def record_evaluation(evaluator: Evaluator, agent: Agent, episodes: int, seed: int, rerun: str | Path | None,
                      meta: Mapping[str, Any], video: VideoObserver | None = None) -> Any:
    """Evaluate ``agent`` as usual while recording every episode to ``rerun`` (root ``eval``), and the first
    ones to ``video``."""
    with contextlib.ExitStack() as stack:
        observers: list[EpisodeObserver] = []
        if rerun is not None:
            observers.append(RecordingObserver(stack.enter_context(RerunRecorder(rerun)), root="eval", meta=meta))
        if video is not None:
            observers.append(stack.enter_context(video))
        return evaluator.evaluate(deterministic(agent), episodes, seed=seed, observer=Observers(observers))


def evaluate_model(
    model: str | Path,
    backend: str,
    domain: str | Mapping[str, float] = "target",
    episodes: int = EVAL_EPISODES,
    seed: int = 0,
    backend_options: Mapping[str, Any] | None = None,
    rerun: str | Path | None = None,
    trust_model: bool = False,
    video: str | Path | None = None,
    video_episodes: int = 1,
) -> dict[str, Any]:
    """Load a saved agent (a dr-bench model, an SB3 PPO zip or an rl-zoo3 folder) and evaluate it
    deterministically; returns the summary figures.

    ``rerun``: also record every episode to this ``.rrd`` file (root ``eval``, episodes 0..N-1).
    ``trust_model``: the model's pickled parts may be read (see :func:`dr_bench.agents.load_agent`).
    ``video``: also write the first ``video_episodes`` episodes to this ``.mp4`` file, one after the other."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if rerun is not None:
        RerunRecorder(rerun)  # checks the path before any work
    video_observer = VideoObserver(video, video_episodes) if video is not None else None  # checks the path
    evaluator = Evaluator(backend, domain, backend_options, pool_size=min(episodes, 10))
    try:
        agent = load_agent(model, env=evaluator.envs[0], trust_model=trust_model)
        if rerun is None and video_observer is None:
            result = evaluator.evaluate(deterministic(agent), episodes, seed=seed)
        else:
            result = record_evaluation(evaluator, agent, episodes, seed, rerun,
                                       {"model": str(model), "algo": agent.algo}, video_observer)
    finally:
        evaluator.close()
    return {"model": str(model), "algo": agent.algo, "backend": backend,
            "domain": resolve_domain(domain).as_dict(), "seed": seed, **result.summary()}
