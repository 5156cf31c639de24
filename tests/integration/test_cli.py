"""The command line: listing, the benchmark's output file, clear errors."""

from __future__ import annotations

import json
import subprocess
import sys

from dr_bench.cli import main


def test_backends_lists_engines_with_versions(capsys):
    assert main(["backends"]) == 0
    out = capsys.readouterr().out
    assert "mujoco" in out and "4.0.1" in out and "pybullet" in out and "3.2.7" in out


def test_bench_writes_ratios(tmp_path, capsys):
    out = tmp_path / "backends.json"
    assert main(["perf", "engines", "--steps", "200", "--repeats", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["env_steps_per_s"]) == {
        "gymnasium_hopper_v5", "kit_mujoco", "kit_pybullet", "kit_pybullet_no_armature",
    }
    assert all(rate > 0 for rate in result["physics_steps_per_s"].values())
    assert "kit_mujoco / gymnasium_hopper_v5" in result["ratios"]
    assert "ratio kit_pybullet / kit_mujoco" in capsys.readouterr().out


def test_parity_writes_report(tmp_path):
    out = tmp_path / "parity.json"
    assert main(["backends", "--parity", "--parity-steps", "10", "--parity-out", str(out)]) == 0
    assert json.loads(out.read_text())["steps"] == 10


def test_bad_arguments_give_one_line_and_nonzero_exit(tmp_path):
    out = tmp_path / "b.json"
    result = subprocess.run(
        [sys.executable, "-m", "dr_bench.cli", "perf", "engines", "--steps", "5", "--out", str(out)],
        capture_output=True, text=True,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == "dr-bench: error: --steps must be >= 100 and --repeats >= 1"
    assert not out.exists()


def test_command_line_values_read_numbers_as_numbers():
    """YAML 1.1 reads "3e-4" as a string; a learning rate given on the command line must be a float."""
    from dr_bench.cli.options import parse_settings

    assert parse_settings(["learning_rate=3e-4", "hidden_size=32", "baseline=whitened", "flag=true"]) == {
        "learning_rate": 3e-4, "hidden_size": 32, "baseline": "whitened", "flag": True}


def test_a_hyperparameter_of_the_wrong_type_is_one_clear_error(tmp_path, capsys):
    assert main(["train", "--algo", "reinforce", "--episodes", "2", "--set", "learning_rate=fast",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "wrong type" in err[0]
    assert not (tmp_path / "run").exists()
