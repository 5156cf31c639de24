"""``dr-bench agents``: list the algorithms and their hyperparameters; benchmark their training speed."""

from __future__ import annotations

import argparse
import dataclasses

from dr_bench.cli.common import RESULTS_DIR, CLIError, report_ratios_and_write, threads_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("agents", help="list the algorithms and their settings; benchmark training speed")
    p.add_argument("--bench", action="store_true", help="measure training steps/s against plain SB3, write results/agents_speed.json")
    p.add_argument("--timesteps", type=int, default=4096, help="training steps per candidate and round (bench)")
    p.add_argument("--repeats", type=int, default=3, help="interleaved rounds (bench)")
    p.add_argument("--bench-vector", action="store_true",
                   help="measure env steps/s of the vector env against Gymnasium's and SB3's, and many-env PPO's "
                        "training steps/s; write results/vector_speed.json")
    p.add_argument("--n-envs", default="16,64", help="bench-vector: comma-separated env counts")
    p.add_argument("--env-steps", type=int, default=20_000, help="bench-vector: env steps per env candidate")
    p.add_argument("--ppo-timesteps", type=int, default=40_960, help="bench-vector: training steps of the many-env PPOs")
    p.add_argument("--zoo-timesteps", type=int, default=10_240, help="bench-vector: training steps of the zoo preset")
    p.add_argument("--threads", type=int, help="bench-vector: cores of the kit's vector env and PPO (default: all)")
    p.add_argument("--out", help="bench output JSON (default results/agents_speed.json or results/vector_speed.json)")
    p.set_defaults(func=cmd_agents)


def cmd_agents(args: argparse.Namespace) -> None:
    from dr_bench.agents import AGENTS

    if args.bench_vector:
        return _bench_vector(args)
    if not args.bench:
        for name in AGENTS:
            config_class = AGENTS[name].config_class
            print(f"{name}  ({config_class.__name__}; set with --set KEY=VALUE)")
            for field in dataclasses.fields(config_class):
                default = field.default if field.default is not dataclasses.MISSING else field.default_factory()  # type: ignore[misc]
                print(f"    {field.name} = {default!r}")
        return
    from dr_bench.perf.agents import run_agent_benchmark

    try:
        result = run_agent_benchmark(timesteps=args.timesteps, repeats=args.repeats)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    print(f"{'candidate':32s} {'steps/CPU s':>12s} {'steps/wall s':>13s}")
    for label, rate in result["train_steps_per_cpu_s"].items():
        print(f"{label:32s} {rate:12,.0f} {result['train_steps_per_wall_s'][label]:13,.0f}")
    report_ratios_and_write(result, RESULTS_DIR / "agents_speed.json", args.out)


def _bench_vector(args: argparse.Namespace) -> None:
    from dr_bench.perf.vector import run_vector_benchmark

    try:
        ns = tuple(int(v) for v in args.n_envs.split(","))
    except ValueError:
        raise CLIError(f"--n-envs takes comma-separated integers, got {args.n_envs!r}") from None
    if any(n < 1 for n in ns) or args.env_steps < 1 or args.ppo_timesteps < 1 or args.zoo_timesteps < 1 or args.repeats < 1:
        raise CLIError("--n-envs, --env-steps, --ppo-timesteps, --zoo-timesteps and --repeats must be >= 1")
    threads = threads_arg(args.threads)
    result = run_vector_benchmark(ns, args.env_steps, args.ppo_timesteps, args.zoo_timesteps, args.repeats, threads)
    print(f"{'candidate':40s} {'env steps/s':>12s}")
    for label, rate in result["env_steps_per_s"].items():
        print(f"{label:40s} {rate:12,.0f}")
    print(f"{'candidate':40s} {'train steps/s':>12s}")
    for label, rate in result["train_steps_per_s"].items():
        print(f"{label:40s} {rate:12,.0f}")
    report_ratios_and_write(result, RESULTS_DIR / "vector_speed.json", args.out)
