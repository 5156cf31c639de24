"""Quiet stderr: one line per error, and no library warning a user cannot act on (PyBullet's C banner at import,
torch's pickle-protocol warning, NumPy's ComplexWarning)."""

from __future__ import annotations

import io
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

import dr_bench  # noqa: F401  (registers dr_bench/Hopper-v0)
from dr_bench.rollout.collection import collect
from dr_bench.transitions.npz import write_transitions

REPO = Path(__file__).resolve().parents[2]


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dr_bench", *args], capture_output=True, text=True, cwd=cwd,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})


def test_pybullet_imports_without_its_banner(tmp_path):
    done = subprocess.run([sys.executable, "-c", "import backends.pybullet"], capture_output=True, text=True,
                          cwd=REPO)
    assert (done.returncode, done.stdout, done.stderr) == (0, "", "")


def test_an_evaluation_on_pybullet_and_a_model_pickled_with_protocol_4_print_no_library_warning(tmp_path):
    env = gym.make("dr_bench/Hopper-v0")
    PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0).save(tmp_path / "plain.zip")
    env.close()
    with zipfile.ZipFile(tmp_path / "plain.zip") as plain, zipfile.ZipFile(tmp_path / "proto4.zip", "w") as out:
        for name in plain.namelist():  # the same weights, pickled with protocol 4 (as some hubs' files are)
            data = plain.read(name)
            if name.endswith(".pth"):
                buffer = io.BytesIO()
                torch.save(torch.load(io.BytesIO(data), weights_only=True), buffer, pickle_protocol=4)
                data = buffer.getvalue()
            out.writestr(name, data)
    good = _cli("evaluate", "plain.zip", "--backend", "pybullet", "--episodes", "1", "--out", "e.json", cwd=tmp_path)
    assert (good.returncode, good.stderr) == (0, "")
    bad = _cli("evaluate", "proto4.zip", "--episodes", "1", "--out", "f.json", cwd=tmp_path)
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(lines) == 1 and "proto4.zip" in lines[0], bad.stderr


def test_complex_transitions_are_refused_in_one_line_without_a_complex_warning(tmp_path):
    write_transitions(tmp_path / "good.npz", collect("mujoco", "target", "smooth", episodes=5, seed=0))
    arrays = dict(np.load(tmp_path / "good.npz"))
    np.savez(tmp_path / "complex.npz", **{**arrays, "observations": arrays["observations"] + 1j})
    done = _cli("calibrate", "--real", "complex.npz", "--iterations", "1", "--out", "p.json", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "dr-bench: error: complex.npz: 'observations' must be real numbers, got dtype complex128"], done.stderr
    assert not (tmp_path / "p.json").exists()
