"""The command-line reference (docs/cli.md), generated from the parsers themselves so that it cannot go stale.

``python -m dr_bench.cli.reference > docs/cli.md`` writes it; a unit test checks that the committed file equals
what this module generates. Each command gets its one-line summary, its usage and a table of its arguments with
the help text that ``--help`` shows (defaults included, as ``--help`` states them).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator

from dr_bench.cli import build_parser

#: the width usage lines are wrapped to (fixed, so that the text does not depend on the terminal)
WIDTH = 100
HEADER = ("# Command-line reference\n\n"
          "Generated from the parsers by `python -m dr_bench.cli.reference > docs/cli.md` (a unit test checks that "
          "this file is what it generates). Every command's `--help` shows the same text.\n")


def _formatter(parser: argparse.ArgumentParser) -> argparse.HelpFormatter:
    return parser.formatter_class(prog=parser.prog, width=WIDTH)


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
             ) -> Iterator[tuple[tuple[str, ...], str, argparse.ArgumentParser]]:
    """(path, summary, parser) of every command and nested subcommand, in the order ``--help`` lists them."""
    sub = _subparsers(parser)
    if sub is None:
        return
    summaries = {a.dest: a.help or "" for a in sub._choices_actions}
    for name, child in sub.choices.items():
        yield (*path, name), summaries.get(name, ""), child
        yield from commands(child, (*path, name))


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _usage(parser: argparse.ArgumentParser) -> str:
    formatter = _formatter(parser)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups, prefix="")
    return formatter.format_help().strip()


def _arguments(parser: argparse.ArgumentParser) -> list[str]:
    """The table rows of a parser's arguments (help and hidden ones left out)."""
    formatter = _formatter(parser)
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)) or action.help == argparse.SUPPRESS:
            continue
        invocation = formatter._format_action_invocation(action)
        text = formatter._expand_help(action) if action.help is not None or action.option_strings else ""
        rows.append(f"| `{_cell(invocation)}` | {_cell(text)} |")
    return rows


def section(path: tuple[str, ...], summary: str, parser: argparse.ArgumentParser) -> str:
    """One command's section: its summary, usage and arguments."""
    lines = [f"## dr-bench {' '.join(path)}", ""]
    if summary:
        lines += [_cell(summary)[:1].upper() + _cell(summary)[1:] + ".", ""]
    lines += ["```", _usage(parser), "```", ""]
    sub = _subparsers(parser)
    if sub is not None:
        lines += ["Subcommands: " + ", ".join(f"`{name}`" for name in sub.choices) + ".", ""]
    rows = _arguments(parser)
    if rows:
        lines += ["| argument | meaning |", "|---|---|", *rows, ""]
    return "\n".join(lines)


def cli_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The Markdown reference of every ``dr-bench`` command."""
    parser = parser or build_parser()
    found = list(commands(parser))
    index = ["| command | what it does |", "|---|---|"]
    index += [f"| [`{' '.join(p)}`](#dr-bench-{'-'.join(p)}) | {_cell(s)} |" for p, s, _ in found]
    body = [section(p, s, c) for p, s, c in found]
    return "\n".join([HEADER, *index, "", *body]).rstrip("\n") + "\n"


__all__ = ["cli_reference", "commands", "section"]

if __name__ == "__main__":
    sys.stdout.write(cli_reference())
