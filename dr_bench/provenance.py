"""Where a result came from: package versions, the code's git commit, the command line and the machine.

Every result file the kit writes (a run's spec.json and metrics.json, benchmark.json, calibration
outputs, reports) carries this record under ``"provenance"``, so a figure can be traced to what made it.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

#: the distributions whose versions decide the kit's numbers
PACKAGES = ("dr-bench", "mujoco", "pybullet", "gymnasium", "stable-baselines3", "rl-zoo3", "torch", "numpy", "scipy",
            "cma", "rerun-sdk")
PROVENANCE_KEY = "provenance"


@functools.cache
def _versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@functools.cache
def _git() -> dict[str, Any]:
    """The commit of the checkout the kit runs from (None outside a git checkout) and whether its code differs."""
    return git_state(Path(__file__).resolve().parent.parent)


def git_state(root: Path) -> dict[str, Any]:
    """``{"commit", "dirty"}`` of the git checkout at ``root``; dirty: a tracked file outside results/ differs."""
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        # results/ is left out: a long run rewrites its own tracked tables there, which is not a change of the code
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                 ".", ":(exclude)results"],
                                capture_output=True, text=True, timeout=10, check=True).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit or None, "dirty": bool(status.strip())}


def command_line(argv: list[str] | None = None, cwd: Path | None = None) -> list[str]:
    """The command as a reader reruns it: the program by its name (``dr-bench`` for the installed script or
    ``python -m dr_bench``), paths inside the working directory relative to it (a result names no folder of
    the machine it was made on)."""
    argv = list(sys.argv if argv is None else argv)
    cwd = Path.cwd() if cwd is None else cwd
    if not argv:
        return []
    program = Path(argv[0])
    head = ["dr-bench"] if program.name in ("dr-bench", "__main__.py") else [program.name]
    rest = []
    for arg in argv[1:]:
        name, sep, value = arg.partition("=") if arg.startswith("--") else ("", "", arg)
        path = Path(value)
        if path.is_absolute() and path.is_relative_to(cwd):
            value = str(path.relative_to(cwd)) or "."
        rest.append(f"{name}{sep}{value}")
    return head + rest


def provenance() -> dict[str, Any]:
    """The record for a result written now."""
    return {
        "packages": dict(_versions()),
        "git": dict(_git()),
        "command": command_line(),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
    }


def without_provenance(record: dict[str, Any]) -> dict[str, Any]:
    """The record without its provenance (what decides whether two results are the same run)."""
    return {k: v for k, v in record.items() if k != PROVENANCE_KEY}
