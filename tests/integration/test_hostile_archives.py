"""Hostile files of 1.5 MB read by real commands: decompression bombs (1.5 GB inflated) and a header
that claims 10^12 x 11. Each is one line naming the file, and reading it costs under 200 MB (measured
with getrusage in a process of its own)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import pytest
from hostile_archives import bomb, bomb_npz, deflated, lying_npz, raw_zip, rezipped
from stable_baselines3 import PPO

import dr_bench  # noqa: F401  (registers dr_bench/Hopper-v0)
from dr_bench.agents import make_agent
from dr_bench.cli import main

ROOT = Path(__file__).resolve().parents[2]
MB = 1 << 20
#: reads one file in this process and prints what it cost: {"before": KiB, "after": KiB, "error": ...}
MEASURE = """
import json, resource, sys
kind, path = sys.argv[1:]
if kind == "transitions":
    from dr_bench.transitions.npz import read_transitions as read
else:
    from dr_bench.agents import load_agent as read
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    read(path)
    error = None
except ValueError as exc:
    error = str(exc)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"before": before, "after": after, "error": error}))
"""


@pytest.fixture(scope="module")
def hostile(tmp_path_factory) -> dict[str, Path]:
    """The hostile files: transitions (a bomb, a lying header) and a dr-bench and a plain SB3 model with a bomb."""
    root = tmp_path_factory.mktemp("hostile")
    env = gym.make("dr_bench/Hopper-v0")
    make_agent("reinforce", env).save(root / "kit.zip")
    PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu").save(root / "sb3.zip")
    with zipfile.ZipFile(root / "sb3.zip") as archive:
        sb3 = {name: archive.read(name) for name in archive.namelist()}
    files = {
        "bomb.npz": bomb_npz(),
        "lie.npz": lying_npz(),
        "kit_bomb.zip": rezipped((root / "kit.zip").read_bytes(), add=[bomb("padding.bin", b"", 1_500_000_000)]),
        # SB3's data: its JSON, then 1.5 GB of spaces (which JSON allows)
        "sb3_bomb.zip": raw_zip([bomb("data", sb3.pop("data"), 1_500_000_000, b" "),
                                 *(deflated(name, content) for name, content in sb3.items())]),
    }
    for name, content in files.items():
        (root / name).write_bytes(content)
    return {name: root / name for name in files}


@pytest.mark.parametrize("name, kind", [("bomb.npz", "transitions"), ("lie.npz", "transitions"),
                                        ("kit_bomb.zip", "model"), ("sb3_bomb.zip", "model")])
def test_reading_a_hostile_file_costs_under_200_mb_and_names_it(hostile, name, kind):
    path = hostile[name]
    assert 1000 < path.stat().st_size < 1.6 * MB
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    # Through a shell that forks it: Linux keeps a process's peak RSS across fork and exec, so a child of
    # this (large) process would start from this one's; the shell's is small.
    done = subprocess.run(["/bin/sh", "-c", '"$@"; exit $?', "sh", sys.executable, "-c", MEASURE, kind, str(path)],
                          capture_output=True, text=True, env=env, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    measured = json.loads(done.stdout.strip().splitlines()[-1])
    assert measured["error"] is not None and str(path) in measured["error"] and "\n" not in measured["error"]
    growth = (measured["after"] - measured["before"]) * 1024  # ru_maxrss is in KiB on Linux
    assert growth < 200 * MB, f"reading {name} took {growth / MB:.0f} MB more"
    if kind == "transitions":  # numpy alone: the whole process stays small
        assert measured["after"] * 1024 < 200 * MB


@pytest.mark.parametrize("argv, name", [
    (["diagnose", "{bomb.npz}", "--out", "{out}/r.json"], "bomb.npz"),
    (["calibrate", "--real", "{lie.npz}", "--out", "{out}/p.json"], "lie.npz"),
    (["evaluate", "{kit_bomb.zip}", "--episodes", "1", "--out", "{out}/e.json"], "kit_bomb.zip"),
])
def test_a_command_given_a_hostile_file_says_one_line_and_writes_nothing(hostile, tmp_path, capsys, argv, name):
    values = {**{f"{{{k}}}": str(v) for k, v in hostile.items()}, "{out}": str(tmp_path)}
    for key, value in values.items():
        argv = [a.replace(key, value) for a in argv]
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert (code, len(err)) == (2, 1) and str(hostile[name]) in err[0], err
    assert list(tmp_path.iterdir()) == []
