"""The ``dr-bench`` command line. Only this package knows about argv, printing and exit codes.

Each command lives in its own module with a ``register(subparsers)`` function that adds its parser
and sets ``func``; adding a command means adding its module to ``COMMAND_MODULES``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from dr_bench import __version__
from dr_bench.cli.common import CLIError

COMMAND_MODULES = (
    "dr_bench.cli.backends",
    "dr_bench.cli.train",
    "dr_bench.cli.collect",
    "dr_bench.cli.calibrate",
    "dr_bench.cli.benchmark",
    "dr_bench.cli.agents",
    "dr_bench.cli.report",
    "dr_bench.cli.inspect",
    "dr_bench.cli.diagnose",
    "dr_bench.cli.perf",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and shows every default in ``--help``."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"dr-bench: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dr-bench", description="Study the sim-to-real gap of a Hopper on MuJoCo and PyBullet.")
    parser.add_argument("--version", action="version", version=f"dr-bench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except (CLIError, ValueError, FileNotFoundError) as exc:
        print(f"dr-bench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dr-bench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (dr-bench ... | head): nothing more to say
        sys.stderr.close()
        return 0
    return 0


__all__ = ["CLIError", "build_parser", "main"]

if __name__ == "__main__":
    sys.exit(main())
