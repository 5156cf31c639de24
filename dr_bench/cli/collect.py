"""``dr-bench collect``: record transitions from any backend and domain, or from any Gymnasium env with
Hopper's layout (``--gym-env``), into one D4RL-style ``.npz``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.cli.common import (backend_options_arg, build, domain_arg, fields_from_args, output_file,
                                 transitions_output)
from dr_bench.cli.options import CLIError
from dr_bench.domain.effects import apply_effects, normalize_effects
from dr_bench.domain.parameters import resolve_domain
from dr_bench.names import BUILTIN_POLICIES
from dr_bench.recording import EpisodeLog, RerunRecorder
from dr_bench.rollout.collection import collect, collect_gym
from dr_bench.rollout.sensor_noise import add_sensor_noise
from dr_bench.rollout_settings import CollectionSettings
from dr_bench.transitions.datasets import write_transitions_as
from dr_bench.transitions.npz import Transitions

#: the collection's meta its recording keeps, beside domain and effects: what an export of the recording
#: needs to name the env that made it (``inspect --export --format minari``, its ``recover_environment``)
_RECORDED_META = ("policy", "backend", "backend_options", "max_episode_steps", "terminate_when_unhealthy")


def cmd_collect(args: argparse.Namespace) -> None:
    settings = build(CollectionSettings, fields_from_args(CollectionSettings, args))
    if args.gym_env:
        _collect_gym(args, settings)
        return
    out, domain, backend_options, effects = _checked_args(args, settings)
    reward_terms: list[dict[str, float]] = []
    on_step = (lambda episode, row: reward_terms.append(
        {k: float(v) for k, v in row["info"].items() if k.startswith("reward_")})) if args.rerun else None
    data = collect(
        backend=settings.backend, domain=domain, policy=settings.policy, episodes=settings.episodes,
        seed=settings.seed, effects=effects, deterministic=not settings.stochastic,
        max_episode_steps=settings.max_episode_steps, backend_options=backend_options, progress=not args.quiet,
        on_step=on_step, trust_model=args.trust_model, terminate_when_unhealthy=not settings.no_termination,
    )
    data = add_sensor_noise(data, settings.sensor_noise, np.random.default_rng(settings.seed + 1))
    data.meta["command"] = args.command_line
    if args.rerun:
        _record(data, reward_terms, Path(args.rerun))
    written, where = write_transitions_as(out, data, args.format)
    print(_summary_line(written, where, settings, effects))


def _checked_args(args: argparse.Namespace, settings: CollectionSettings
                  ) -> tuple[Any, Any, dict[str, Any], dict[str, Any]]:
    """The output, domain, engine options and effects of ``collect``, each refused before any work where it
    is wrong."""
    out = transitions_output(args.out, args.format, "--out")
    domain = domain_arg(settings.domain)
    backend_options = backend_options_arg(settings.backend, args.backend_option)
    effects = normalize_effects(args.effect)  # bad NAME=VALUE: ValueError, one line
    apply_effects(resolve_domain(domain), effects)  # unknown preset or parameter: refused before any work
    if settings.policy not in BUILTIN_POLICIES and not Path(settings.policy).exists():
        raise CLIError(f"--policy {settings.policy!r} is neither a model file nor one of: "
                       f"{', '.join(BUILTIN_POLICIES)}")
    if args.rerun:
        output_file(args.rerun, "--rerun", ".rrd")
    return out, domain, backend_options, effects


def _summary_line(written: Transitions, where: str, settings: CollectionSettings, effects: dict[str, Any]) -> str:
    lengths = [b - a for a, b in written.episode_bounds()]
    effect_text = ", ".join(f"{k}={v}" for k, v in effects.items()) or "none"
    return (f"collected {len(written)} transitions in {len(lengths)} episodes "
            f"(length {sum(lengths) / len(lengths):.1f} mean, {min(lengths)}-{max(lengths)}; "
            f"return {written.meta['return_mean']:.1f} ± {written.meta['return_std']:.1f}) on {settings.backend}, "
            f"domain {settings.domain}, policy {settings.policy}, effects {effect_text}"
            + (f", sensor noise {settings.sensor_noise}" if settings.sensor_noise else "") + f"; wrote {where}")


def _gym_kwargs(text: str) -> dict:
    try:
        kwargs = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CLIError(f"--gym-kwargs is not JSON: {exc}") from None
    if not isinstance(kwargs, dict):
        raise CLIError(f"--gym-kwargs must be a JSON object, got {text}")
    return kwargs


def _collect_gym(args: argparse.Namespace, settings: CollectionSettings) -> None:
    """``collect --gym-env``: a Gymnasium env as the real system (the kit's own options do not apply)."""
    out = transitions_output(args.out, args.format, "--out")
    ignored = [flag for flag, used in (("--effect", args.effect), ("--backend-option", args.backend_option),
                                       ("--stochastic", settings.stochastic), ("--rerun", args.rerun),
                                       ("--trust-model", args.trust_model),
                                       ("--no-termination", settings.no_termination)) if used]
    if ignored:
        raise CLIError(f"{', '.join(ignored)} do not apply to --gym-env (the env is collected as it is)")
    if settings.policy not in BUILTIN_POLICIES:
        raise CLIError(f"--policy with --gym-env must be one of {', '.join(BUILTIN_POLICIES)}, "
                       f"got {settings.policy!r}")
    kwargs = _gym_kwargs(args.gym_kwargs)
    data = collect_gym(args.gym_env, kwargs, policy=settings.policy, episodes=settings.episodes,
                       seed=settings.seed, max_episode_steps=settings.max_episode_steps, progress=not args.quiet)
    # an env without MuJoCo's state: add_sensor_noise refuses it (ValueError, one line, nothing written)
    data = add_sensor_noise(data, settings.sensor_noise, np.random.default_rng(settings.seed + 1))
    data.meta["command"] = args.command_line
    written, where = write_transitions_as(out, data, args.format)
    state = "full state" if data.qpos is not None else "observations only"
    print(f"collected {len(written)} transitions in {len(written.episode_bounds())} episodes from {args.gym_env} "
          f"({state}; return {written.meta['return_mean']:.1f} ± {written.meta['return_std']:.1f}), policy "
          f"{settings.policy}; wrote {where}")


def _record(data: Transitions, reward_terms: list[dict[str, float]], path: Path) -> None:
    """The collected episodes as a Rerun recording, written before the transitions file (both or neither
    on error: a failed recording raises before the .npz is written)."""
    with RerunRecorder(path) as recorder:
        for episode, (a, b) in enumerate(data.episode_bounds()):
            terms = {k: np.array([row[k] for row in reward_terms[a:b]]) for k in reward_terms[a]} if reward_terms else {}
            recorder.log_episode(EpisodeLog(
                qpos=np.vstack([data.qpos[a:b], data.next_qpos[b - 1]]),
                qvel=np.vstack([data.qvel[a:b], data.next_qvel[b - 1]]),
                actions=data.actions[a:b], rewards=data.rewards[a:b], reward_terms=terms,
                observations=np.vstack([data.observations[a:b], data.next_observations[b - 1]]),
                domain=data.meta["domain"], effects=data.meta["effects"], episode=episode,
                terminated=bool(data.terminals[b - 1]), truncated=bool(data.timeouts[b - 1]),
                meta={k: data.meta[k] for k in _RECORDED_META},
            ), root="collect")
