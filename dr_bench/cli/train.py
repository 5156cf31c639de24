"""``dr-bench train`` and ``dr-bench evaluate``."""

from __future__ import annotations

import argparse
from pathlib import Path

from dr_bench.cli.common import build, domain_arg, fields_from_args, many_env_config, threads_arg
from dr_bench.cli.options import parse_settings
from dr_bench.cli.parsers.train import TRAIN_BY_HAND
from dr_bench.io import atomic_write_json, check_output_file
from dr_bench.rollout.video import check_video_path
from dr_bench.rollout.model_evaluation import evaluate_model
from dr_bench.rollout_settings import EvaluationSettings
from dr_bench.run_fields import RunSpecFields
from dr_bench.training import RunSpec, train


def cmd_train(args: argparse.Namespace) -> None:
    config = many_env_config(args.algo, parse_settings(args.set), args.n_envs, args.preset)
    threads = threads_arg(args.threads)
    values = fields_from_args(RunSpecFields, args, skip=TRAIN_BY_HAND)
    values.update(train_domain=domain_arg(args.train_domain), eval_domain=domain_arg(args.eval_domain))
    spec = build(RunSpec, {**values, "config": config}, TRAIN_BY_HAND)
    metrics = train(spec, args.out, progress=not args.quiet, rerun=args.rerun, threads=threads,
                    trust_model=args.trust_model)
    print(f"{spec.algo} on {spec.backend}, seed {spec.seed}: {metrics['episodes']} episodes, "
          f"{metrics['timesteps']} steps, final eval {metrics['final_eval_mean']:.1f} ± {metrics['final_eval_std']:.1f} "
          f"(best {metrics['best_eval_mean']:.1f}); wrote {args.out}")


def cmd_evaluate(args: argparse.Namespace) -> None:
    settings = build(EvaluationSettings, fields_from_args(EvaluationSettings, args))
    out = (Path(args.out) if args.out
           else Path(args.model).with_name(f"eval_{settings.backend}_{Path(settings.domain).stem}.json"))
    check_output_file(out, "--out" if args.out else "output file (beside the model; choose another with --out)")
    if args.rerun:
        check_output_file(args.rerun, "--rerun")
    if args.video:
        check_video_path(args.video, "--video")
    result = evaluate_model(args.model, settings.backend, domain_arg(settings.domain), settings.episodes,
                            settings.seed, rerun=args.rerun, trust_model=args.trust_model, video=args.video,
                            video_episodes=settings.video_episodes)
    atomic_write_json(out, result)
    wrote = ", ".join(str(path) for path in (out, args.rerun, args.video) if path)
    print(f"return {result['return_mean']:.1f} ± {result['return_std']:.1f} (min {result['return_min']:.1f}, "
          f"max {result['return_max']:.1f}), length {result['length_mean']:.0f} over {result['episodes']} episodes; "
          f"wrote {wrote}")
