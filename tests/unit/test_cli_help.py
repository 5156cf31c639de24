"""The command line's own surface: every subcommand's --help runs and states its defaults, --version,
and ``python -m dr_bench``; neither --help nor --version loads a heavy package."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from dr_bench import __version__
from dr_bench.cli import build_parser, command, main, shows_default
from dr_bench.names import ALGORITHMS


def subcommands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(path, parser) of every command and nested subcommand (``perf engines``, ...)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*path, name), sub
                yield from subcommands(sub, (*path, name))


COMMANDS = dict(subcommands(build_parser()))


def test_the_walk_finds_nested_subcommands():
    assert {("train",), ("evaluate",), ("perf", "engines"), ("perf", "recording")} <= set(COMMANDS)


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=" ".join)
def test_every_subcommand_help_runs_and_states_its_defaults(path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([*path, "--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # help wraps lines anywhere
    assert text.startswith(f"usage: dr-bench {' '.join(path)}")
    for action in COMMANDS[path]._actions:
        if shows_default(action) and "default" not in (action.help or "").lower():
            assert f"(default: {action.default})" in text, (path, action.option_strings)


def test_defaults_that_say_nothing_are_left_out(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 50)" in text and "(default: mujoco)" in text  # --episodes and --backend have no help text
    assert "(default: None)" not in text and "(default: False)" not in text


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"dr-bench {__version__}"


def test_python_m_dr_bench_runs_the_command_line():
    result = subprocess.run([sys.executable, "-m", "dr_bench", "--version"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == f"dr-bench {__version__}"
    result = subprocess.run([sys.executable, "-m", "dr_bench", "no-such-command"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2 and result.stderr.count("\n") == 1


#: what no --help or --version needs: each costs a large share of a second to import
HEAVY = ("torch", "scipy", "rerun", "pandas", "stable_baselines3", "mujoco")
PROBE = """
import contextlib, io, sys
from dr_bench.cli import command_paths, main
{imports}
for argv in [["--help"], ["--version"], *([*path, "--help"] for path in command_paths())]:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        main(argv)
print(" ".join(sorted({{name.split(".")[0] for name in sys.modules}})))
"""


def _loaded_by_every_help(imports: str = "") -> set[str]:
    """The top-level packages a fresh process holds after every --help and --version (and ``imports``)."""
    result = subprocess.run([sys.executable, "-c", PROBE.format(imports=imports)], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


def test_help_and_version_import_no_heavy_package():
    assert not _loaded_by_every_help() & set(HEAVY)
    # the same probe sees them once the commands' implementations are imported
    implementations = "import dr_bench.cli.train, dr_bench.cli.perf"
    assert set(HEAVY) <= _loaded_by_every_help(implementations)


def test_every_command_names_a_function_that_runs_it():
    for path, parser in COMMANDS.items():
        if parser.get_default("run") is not None:
            args = argparse.Namespace(run=parser.get_default("run"))
            assert callable(command(args)), path


def test_the_algorithms_the_command_line_offers_are_the_registered_agents():
    from dr_bench.agents import AGENTS, Agent

    assert tuple(AGENTS) == ALGORITHMS and set(Agent.registry) == set(ALGORITHMS)


#: commands whose features need more than 20 flags: a benchmark's and a tuning's grid, executors, scenario,
#: budgets and scoring; calibrate's two methods with their data and optimizer settings
MANY_FLAGS = {("benchmark",): 33, ("tune",): 33, ("calibrate",): 21}


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=" ".join)
def test_a_command_has_at_most_20_flags_unless_its_feature_needs_more(path):
    flags = [a for a in COMMANDS[path]._actions if a.option_strings and a.dest != "help"]
    assert len(flags) <= MANY_FLAGS.get(path, 20), [a.option_strings[0] for a in flags]
