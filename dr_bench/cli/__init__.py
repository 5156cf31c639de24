"""The ``dr-bench`` command line. Only this package knows about argv, printing and exit codes.

Each command has a parser module in :mod:`dr_bench.cli.parsers` whose ``register(subparsers)`` adds its
options and sets ``run``, the ``"module:function"`` that implements it; adding a command means adding its
parser module to ``COMMAND_MODULES``. The parsers load nothing heavy; a command's implementation (torch,
the engines, SciPy, ...) is imported only when that command runs, so that ``--help`` answers at once.
"""

from __future__ import annotations

import argparse
import copy
import importlib
import shlex
import signal
import sys
import threading
from collections.abc import Callable, Sequence

import dr_bench.openmp  # noqa: F401  (first of the kit: sets OpenMP's spin count before torch loads)
from dr_bench import __version__
from dr_bench.cli.options import CLIError
from dr_bench.extras import has_extra, needs_extra
from dr_bench.io import UntrustedModelError
from dr_bench.provenance import command_line

COMMAND_MODULES = (
    "dr_bench.cli.parsers.backends",
    "dr_bench.cli.parsers.train",
    "dr_bench.cli.parsers.collect",
    "dr_bench.cli.parsers.calibrate",
    "dr_bench.cli.parsers.benchmark",
    "dr_bench.cli.parsers.agents",
    "dr_bench.cli.parsers.report",
    "dr_bench.cli.parsers.inspect",
    "dr_bench.cli.parsers.diagnose",
    "dr_bench.cli.parsers.perf",
)


def shows_default(action: argparse.Action) -> bool:
    """Whether ``--help`` states this option's default: options whose default says something (not None,
    not a flag's False, not an empty list)."""
    default = action.default
    return (bool(action.option_strings) and default is not None and default is not False
            and default != argparse.SUPPRESS and default != [])


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """ArgumentDefaultsHelpFormatter that also states the default of an option given no help text (argparse
    formats the help text only, so such an option's default would go unsaid), and leaves out the defaults
    that say nothing ("(default: None)") or that the help text states itself."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text.lower() or not shows_default(action):
            return text
        return f"{text} (default: %(default)s)"

    def _format_action(self, action: argparse.Action) -> str:
        if action.help is None and shows_default(action):
            action = copy.copy(action)
            action.help = "(default: %(default)s)"
        return super()._format_action(action)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line and shows every default in ``--help``."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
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


def command(args: argparse.Namespace) -> Callable[[argparse.Namespace], object]:
    """The function that runs the parsed command (``args.run``, ``"module:function"``), its module imported now."""
    module, _, name = args.run.partition(":")
    return getattr(importlib.import_module(module), name)


def missing_extra(args: argparse.Namespace) -> str | None:
    """The line that says which extra the parsed command needs and lacks, else None. A parser lists what its
    command needs as ``needs``: (option's dest, or None for the whole command; the feature's name; the extra)."""
    for dest, feature, extra in getattr(args, "needs", ()):
        if (dest is None or getattr(args, dest, None)) and not has_extra(extra):
            return needs_extra(feature, extra)
    return None


def command_paths(parser: argparse.ArgumentParser | None = None, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every command and nested subcommand (``("train",)``, ``("perf", "engines")``, ...) of the command line."""
    found: list[tuple[str, ...]] = []
    for action in (parser or build_parser())._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found += [(*path, name), *command_paths(sub, (*path, name))]
    return found


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, so that its ``finally`` blocks stop its workers. A kind of
    KeyboardInterrupt, which extensions that check signals (Ray's wait) pass on; ``received`` tells it
    apart where they pass on a plain KeyboardInterrupt in its place."""

    received = False


def _on_sigterm(signum: int, frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
    Terminated.received = True
    raise Terminated


def _os_error(exc: OSError) -> str:
    """An output-path error as one line: the path and the reason."""
    if exc.filename is None:
        return " ".join(str(exc).split())
    where = f"{exc.filename} -> {exc.filename2}" if exc.filename2 else str(exc.filename)
    return f"{where}: {(exc.strerror or str(exc)).lower()}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    given = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(given)
    # the command as given, which the files a command writes record (paths inside the working folder relative)
    args.command_line = shlex.join(command_line(["dr-bench", *given]))
    main_thread = threading.current_thread() is threading.main_thread()  # signal handlers live there only
    Terminated.received = False
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        missing = missing_extra(args)  # before the command is imported: nothing written, no work lost
        if missing is not None:
            raise CLIError(missing)
        command(args)(args)
    except UntrustedModelError as exc:
        print(f"dr-bench: error: {exc}; pass --trust-model to read it (only for a file from a source you trust)",
              file=sys.stderr)
        return 2
    except (CLIError, ValueError, FileNotFoundError) as exc:
        print(f"dr-bench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if Terminated.received:
            print("dr-bench: terminated", file=sys.stderr)
            return 143
        print("dr-bench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (dr-bench ... | head): nothing more to say
        sys.stderr.close()
        return 0
    except OSError as exc:  # an output path that failed despite the checks (disk full, a race, ...)
        print(f"dr-bench: error: {_os_error(exc)}", file=sys.stderr)
        return 2
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    return 0


__all__ = ["CLIError", "build_parser", "command", "command_paths", "main"]

if __name__ == "__main__":
    sys.exit(main())
