"""``dr-bench perf WHAT``'s options."""

from __future__ import annotations

import argparse

from dr_bench.cli.options import RESULTS_DIR, add_agent_arguments, add_engine_arguments, seed
from dr_bench.names import EVAL_EPISODES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("perf", help="speed and memory measurements, side by side in interleaved rounds")
    what = p.add_subparsers(dest="what", required=True, parser_class=type(p))
    _engines(what)
    _agents(what)
    _vector(what)
    _recording(what)
    _pool(what)
    _calibration(what)
    _diagnosis(what)
    _cli(what)


def _engines(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("engines", help="env and engine step rates (the kit on each engine, Gymnasium's Hopper-v5)")
    add_engine_arguments(q)
    q.set_defaults(run="dr_bench.cli.perf:cmd_engines")


def _agents(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("agents", help="training steps/s of the one-env agents against plain SB3")
    add_agent_arguments(q)
    q.set_defaults(run="dr_bench.cli.perf:cmd_agents")


def _vector(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("vector", help="vector env steps/s against Gymnasium's and SB3's vector envs; many-env PPO")
    q.add_argument("--n-envs", default="16,64", help="comma-separated env counts")
    q.add_argument("--env-steps", type=int, default=20_000, help="env steps per env candidate and round")
    q.add_argument("--ppo-timesteps", type=int, default=40_960, help="training steps of the many-env PPOs per round")
    q.add_argument("--zoo-timesteps", type=int, default=10_240, help="training steps of the one-env zoo preset per round")
    q.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    q.add_argument("--threads", type=int, help="cores of the kit's vector env and PPO (default: all)")
    q.add_argument("--no-processes", action="store_true", help="leave out the one-process-per-env candidates")
    q.add_argument("--out", default=str(RESULTS_DIR / "vector_speed.json"), help="output JSON")
    q.set_defaults(run="dr_bench.cli.perf:cmd_vector")


def _recording(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("recording", help="evaluation with and without a Rerun recording: time ratio and file size")
    q.add_argument("model", help="a saved model to evaluate")
    q.add_argument("--backend", default="mujoco")
    q.add_argument("--domain", default="target", help="preset or a parameters JSON file")
    q.add_argument("--episodes", type=int, default=EVAL_EPISODES)
    q.add_argument("--seed", type=seed, default=0)
    q.add_argument("--repeats", type=int, default=5, help="timed runs of each kind")
    q.add_argument("--out", default=str(RESULTS_DIR / "recording.json"), help="output JSON")
    q.set_defaults(run="dr_bench.cli.perf:cmd_recording", needs=((None, "dr-bench perf recording", "rerun"),))


def _pool(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("pool", help="the local process pool against running the same runs one after another")
    q.add_argument("--runs", type=int, default=4, help="equal training runs per measurement")
    q.add_argument("--timesteps", type=int, default=4000, help="training steps per run")
    q.add_argument("--rounds", type=int, default=3, help="pool and sequential alternate this many times")
    q.add_argument("--workers", type=int, default=2, help="runs at a time in the pool")
    q.add_argument("--algo", default="ppo", help="the runs' algorithm")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.add_argument("--out", default=str(RESULTS_DIR / "pool_speed.json"), help="output JSON")
    q.set_defaults(run="dr_bench.cli.perf:cmd_pool")


def _calibration(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("calibration", help="calibration's replay: batched against the engine seam's plain loop")
    q.add_argument("--real", help="a transitions file to replay (default: collected, target domain, smooth policy)")
    q.add_argument("--backend", default="mujoco")
    q.add_argument("--transitions", type=int, default=2000, help="transitions to collect when --real is not given")
    q.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    q.add_argument("--threads", type=int, help="rollout threads (default: the engine's)")
    q.add_argument("--out", default=str(RESULTS_DIR / "calibration_speed.json"), help="output JSON")
    q.set_defaults(run="dr_bench.cli.perf:cmd_calibration")


def _diagnosis(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("diagnosis", help="time and memory of diagnosing N transitions over the full effect library")
    q.add_argument("--transitions", type=int, default=10_000)
    q.add_argument("--backend", default="mujoco")
    q.add_argument("--seed", type=seed, default=0)
    q.add_argument("--out", default=str(RESULTS_DIR / "diagnosis" / "speed.json"), help="output JSON")
    q.set_defaults(run="dr_bench.cli.perf:cmd_diagnosis")


def _cli(what: argparse._SubParsersAction) -> None:
    q = what.add_parser("cli", help="CPU seconds of --help, --version and every CMD --help, each a fresh process")
    q.add_argument("--repeats", type=int, default=3, help="interleaved rounds (medians)")
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    q.add_argument("--out", default=str(RESULTS_DIR / "cli_speed.json"), help="output JSON")
    q.set_defaults(run="dr_bench.cli.perf:cmd_cli")
