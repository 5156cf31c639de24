"""docs/cli.md is the reference generated from the parsers, so that it cannot go stale."""

from __future__ import annotations

import argparse
from pathlib import Path

from dr_bench.cli import build_parser
from dr_bench.cli.reference import cli_reference, commands

DOC = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def test_docs_cli_md_is_what_the_parsers_generate():
    assert DOC.read_text() == cli_reference(), (
        "docs/cli.md is stale: regenerate it with python -m dr_bench.cli.reference > docs/cli.md")


def test_the_reference_has_a_section_and_every_option_of_every_command():
    text = cli_reference()
    for path, _, parser in commands(build_parser()):
        assert f"\n## dr-bench {' '.join(path)}\n" in text
        for action in parser._actions:
            for option in action.option_strings:
                if option not in ("-h", "--help") and action.help != argparse.SUPPRESS:
                    assert f"`{option}" in text or f", {option}" in text, (path, option)
