"""Fingerprint of the kit's behaviour: tiny fixed-seed runs of every learner, a calibration and a diagnosis.

Runs each command of ``JOBS`` into a scratch folder and prints one JSON object: for each job, the SHA-256 of
what it computed (numbers and model tensors), with run times, dates and provenance left out. Two checkouts that
print the same object behave the same on these runs. ``compare.sh`` runs it at two commits side by side.

Usage: python results/behaviour/fingerprint.py [--keep DIR]
"""
from __future__ import annotations

import argparse
import csv
import hashlib
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "diagnosis" / "scripts"))
from effect_values import upgrade  # noqa: E402  (records of either effect format compare by their values)

# Keys whose values change from run to run without the behaviour changing (SB3's saved data: its start time,
# pickles, whose bytes vary with the interpreter's state; the policy's tensors are hashed beside) and the
# diagnosis' timings.
VOLATILE = {"start_time", ":serialized:", "policy_class", "rollout_buffer_class", "ep_info_buffer", "timing",
            "wall_seconds", "provenance", "seconds", "elapsed_seconds", "date", "created", "model_sha256", "threads",
            "openmp", "command", "git", "path", "out", "report", "real", "policy", "rerun"}

TRAIN = ["dr-bench", "train", "--quiet", "--eval-episodes", "2"]
JOBS: dict[str, list[str]] = {
    "reinforce_mujoco": TRAIN + ["--algo", "reinforce", "--timesteps", "3000", "--eval-every", "10",
                                 "--set", "baseline=whitened", "--out", "{d}/reinforce"],
    "a2c_pybullet": TRAIN + ["--algo", "a2c", "--backend", "pybullet", "--timesteps", "3000", "--eval-every", "10",
                             "--out", "{d}/a2c"],
    "ppo_zoo_mujoco": TRAIN + ["--algo", "ppo", "--timesteps", "4096", "--eval-every-timesteps", "2048",
                               "--out", "{d}/ppo_zoo"],
    "ppo_many_env_pybullet": TRAIN + ["--algo", "ppo", "--backend", "pybullet", "--n-envs", "8",
                                      "--timesteps", "4096", "--eval-every-timesteps", "2048",
                                      "--threads", "1", "--out", "{d}/ppo_many"],
    "collect_target": ["dr-bench", "collect", "--quiet", "--policy", "smooth", "--episodes", "8",
                       "--no-termination", "--max-episode-steps", "150",
                       "--effect", "joint_damping=3.0", "--seed", "3", "--out", "{d}/real.npz"],
    "collect_delayed": ["dr-bench", "collect", "--quiet", "--policy", "smooth", "--episodes", "40",
                        "--effect", "actuator_gain=0.8", "--effect", "action_delay=1", "--sensor-noise", "0.01",
                        "--seed", "5", "--out", "{d}/real_delayed.npz"],
    "calibrate_droid": ["dr-bench", "calibrate", "--quiet", "--real", "{d}/real.npz", "--iterations", "3",
                        "--transitions", "300", "--out", "{d}/calibration.json"],
    "diagnose": ["dr-bench", "diagnose", "--quiet", "--domain", "target", "--effects",
                 "joint_damping,actuator_gain,action_delay", "{d}/real.npz", "--out", "{d}/diagnosis.json"],
    "diagnose_library": ["dr-bench", "diagnose", "--quiet", "--domain", "target", "{d}/real_delayed.npz",
                         "--out", "{d}/diagnosis_library.json", "--write-domain", "{d}/fix.json"],
}
OUTPUTS = {"reinforce_mujoco": "reinforce", "a2c_pybullet": "a2c", "ppo_zoo_mujoco": "ppo_zoo",
           "ppo_many_env_pybullet": "ppo_many", "collect_target": "real.npz",
           "calibrate_droid": "calibration.json", "diagnose": "diagnosis.json", "collect_delayed": "real_delayed.npz",
           "diagnose_library": "diagnosis_library.json"}


def _stable(value):
    """``value`` in the current effect format, with its volatile keys dropped, recursively."""
    return _without_volatile(upgrade(value))


def _without_volatile(value):
    if isinstance(value, dict):
        return {k: _without_volatile(v) for k, v in sorted(value.items()) if k not in VOLATILE}
    if isinstance(value, list):
        return [_without_volatile(v) for v in value]
    return value


def _hash_json(path: Path) -> str:
    return hashlib.sha256(json.dumps(_stable(json.loads(path.read_text())), sort_keys=True).encode()).hexdigest()


def _hash_zip(path: Path) -> str:
    """The members' contents, not the archive (whose entries carry their write times)."""
    digest = hashlib.sha256()
    with zipfile.ZipFile(path) as archive:
        for name in sorted(archive.namelist()):
            data = archive.read(name)
            if name.endswith(".json") or name == "data":
                data = json.dumps(_stable(json.loads(data)), sort_keys=True).encode()
            digest.update(name.encode() + hashlib.sha256(data).digest())
    return digest.hexdigest()


def _hash_curve(path: Path) -> str:
    with path.open() as handle:
        rows = [{k: v for k, v in row.items() if k != "wall_seconds"} for row in csv.DictReader(handle)]
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()


def _hash_npz(path: Path) -> str:
    import numpy as np

    digest = hashlib.sha256()
    with np.load(path, allow_pickle=False) as data:
        for key in sorted(data.files):
            values = data[key]
            if key == "meta":
                values = np.array(json.dumps(_stable(json.loads(str(values))), sort_keys=True))
            digest.update(key.encode() + np.ascontiguousarray(values).tobytes())
    return digest.hexdigest()


def fingerprint(output: Path) -> dict[str, str]:
    if output.is_dir():
        return {"curve": _hash_curve(output / "curve.csv"), "metrics": _hash_json(output / "metrics.json"),
                "model": _hash_zip(output / "model.zip")}
    if output.suffix == ".npz":
        return {"transitions": _hash_npz(output)}
    return {"result": _hash_json(output)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="write the runs here (default: a temporary folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        prints = {}
        for name, command in JOBS.items():
            argv = [part.format(d=folder) for part in command]
            subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
            prints[name] = fingerprint(folder / OUTPUTS[name])
            print(f"{name}: done", file=sys.stderr)
    print(json.dumps(prints, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
