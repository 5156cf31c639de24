"""The command line shortens how long torch's OpenMP threads spin (``dr_bench/openmp.py``), set before torch
loads libgomp, which reads it only then; a wait policy or spin count the user set is kept."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

LIBGOMP_DEFAULT_SPINS = "300000"


def _environment(**variables: str) -> dict[str, str]:
    """This process's environment without the settings under test, libgomp told to print its own, plus these."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    return {**env, "OMP_DISPLAY_ENV": "verbose", **variables}


def _spin_count(**variables: str) -> str:
    """libgomp's spin count in a fresh ``dr-bench agents`` process (a command that loads torch; ``--version``
    no longer does), as its OMP_DISPLAY_ENV prints it."""
    done = subprocess.run([sys.executable, "-m", "dr_bench", "agents"], env=_environment(**variables),
                          capture_output=True, text=True, check=True, timeout=120)
    for line in (done.stderr + done.stdout).splitlines():
        if "GOMP_SPINCOUNT" in line:
            return line.split("=", 1)[1].strip().strip("'")
    pytest.skip("torch's OpenMP runtime is not libgomp: it prints no GOMP_SPINCOUNT")


def test_the_command_line_shortens_the_spin_before_torch_loads() -> None:
    assert _spin_count() == "1000"


@pytest.mark.parametrize(("variables", "spins"), [
    ({"OMP_WAIT_POLICY": "PASSIVE"}, "0"),
    ({"OMP_WAIT_POLICY": "ACTIVE"}, "30000000000"),
    ({"GOMP_SPINCOUNT": "50000"}, "50000"),
])
def test_a_setting_the_user_made_is_kept(variables: dict[str, str], spins: str) -> None:
    assert _spin_count(**variables) == spins


def test_the_default_is_libgomps_own_without_the_command_line() -> None:
    done = subprocess.run([sys.executable, "-c", "import torch"], env=_environment(), capture_output=True,
                          text=True, check=True, timeout=120)
    if "GOMP_SPINCOUNT" not in done.stderr:
        pytest.skip("torch's OpenMP runtime is not libgomp")
    assert f"GOMP_SPINCOUNT = '{LIBGOMP_DEFAULT_SPINS}'" in done.stderr  # what the module changes
