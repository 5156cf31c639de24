"""SB3-native PPO models: the kit's files open with plain ``PPO.load``, plain SB3 zips and rl-zoo3 folders
are evaluated, collected with and diagnosed with, and nothing is unpickled unless --trust-model."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C, PPO, SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from torch import nn

from dr_bench.agents import UntrustedModelError, load_agent, make_agent
from dr_bench.agents.ppo import PPOAgent
from dr_bench.agents.ppo_settings import HYPERPARAMS_FILE, PRESETS
from dr_bench.archives import zip_bytes
from dr_bench.cli import main
from dr_bench.training import RunSpec, train

from conftest import train_killed_after

TINY_PPO = {"n_steps": 64, "batch_size": 32, "n_epochs": 1}
OBS = np.array([1.25, 0.01, -0.02, -0.03, 0.02, 0.1, -0.2, 0.05, 0.3, -0.1, 0.2])


class WritesMarker:
    """Unpickling this object creates the file ``marker`` (code run from the file)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _one_line_error(capsys, code: int, *needles: str) -> str:
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dr-bench: error:"), lines
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def sb3_models(tmp_path_factory) -> dict[str, Path]:
    """A plain SB3 PPO trained 256 steps on Gymnasium's Hopper-v5 (VecNormalize, ReLU policy_kwargs), saved as a
    plain zip and as an rl-zoo3 folder (``Hopper-v5.zip`` + ``Hopper-v5/vecnormalize.pkl``), and one without
    statistics."""
    root = tmp_path_factory.mktemp("sb3")
    venv = VecNormalize(DummyVecEnv([lambda: gymnasium.make("Hopper-v5")]), gamma=0.99)
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": [32, 32], "vf": [32, 32]}, "activation_fn": nn.ReLU})
    model.learn(256)
    model.save(root / "plain.zip")
    zoo, bare = root / "zoo", root / "bare"
    (zoo / "Hopper-v5").mkdir(parents=True)
    bare.mkdir()
    model.save(zoo / "Hopper-v5.zip")
    venv.save(str(zoo / "Hopper-v5" / "vecnormalize.pkl"))
    model.save(bare / "best_model.zip")
    expected_plain = model.predict(OBS, deterministic=True)[0]
    expected_zoo = model.predict(venv.normalize_obs(OBS), deterministic=True)[0]
    np.save(root / "expected.npy", np.stack([expected_plain, expected_zoo]))
    return {"root": root, "plain": root / "plain.zip", "zoo": zoo, "bare": bare}


# ----------------------------------------------------------------------------- the kit's own files


def test_the_kits_ppo_files_open_with_plain_sb3_load(tmp_path):
    spec = RunSpec(algo="ppo", timesteps=128, eval_every=1000, eval_episodes=1, config=TINY_PPO)
    train(spec, tmp_path / "run", progress=False)
    for name in ("model.zip", "checkpoint.zip"):
        path = tmp_path / "run" / name
        model = PPO.load(path, device="cpu")  # plain SB3, as anyone would open it
        assert model.num_timesteps == 128
        agent = load_agent(path)
        obs = agent.vec_normalize.normalize_obs(OBS)
        assert np.array_equal(model.predict(obs, deterministic=True)[0], agent.act(OBS))
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            stats = np.load(io.BytesIO(archive.read("vecnormalize.npz")), allow_pickle=False)
            assert np.array_equal(stats["obs_rms_mean"], agent.vec_normalize.obs_rms.mean)
        assert {"data", "policy.pth", "meta.json", "vecnormalize.npz"} <= names
        assert not any(n.endswith(".pkl") for n in names)


@pytest.mark.parametrize("algo", ["ppo", "a2c", "reinforce"])
def test_every_kit_model_file_names_its_format_and_how_to_load_it(algo, tmp_path):
    path = tmp_path / "model.zip"
    make_agent(algo, gymnasium.make("dr_bench/Hopper-v0"), {"n_steps": 64} if algo == "ppo" else None).save(path)
    with zipfile.ZipFile(path) as archive:  # the archive's comment: what `unzip -l` and `zipinfo` print first
        comment = archive.comment.decode()
        assert json.loads(archive.read("meta.json"))["format"] == "dr-bench-model"
    assert comment.startswith(f"dr-bench-model v1, {algo}:") and "dr_bench.agents.load_agent" in comment
    assert load_agent(path).algo == algo
    if algo == "ppo":
        assert "a Stable-Baselines3 PPO file" in comment and PPO.load(path, device="cpu").n_steps == 64
        return
    assert "not a Stable-Baselines3 file" in comment
    with pytest.raises(AssertionError, match="No data found in the saved file"):  # SB3's, as docs/formats.md says
        A2C.load(path, device="cpu")


def test_load_sb3_model_gives_plain_sb3_the_models_observation_normalization(backend, tmp_path, recwarn):
    from stable_baselines3.common.evaluation import evaluate_policy

    from dr_bench.agents import load_sb3_model

    spec = RunSpec(algo="ppo", backend=backend, timesteps=128, eval_every=1000, eval_episodes=1, config=TINY_PPO)
    train(spec, tmp_path / "run", progress=False)
    path = tmp_path / "run" / "model.zip"
    agent = load_agent(path)
    env = gymnasium.make("dr_bench/Hopper-v0", backend=backend, domain="target")
    model, venv = load_sb3_model(path, env)
    assert isinstance(model, PPO) and isinstance(venv, VecNormalize) and not venv.training and not venv.norm_reward
    assert np.array_equal(venv.obs_rms.mean, agent.vec_normalize.obs_rms.mean)
    venv.seed(3)
    normalized = venv.reset()
    raw = venv.get_original_obs()
    assert np.array_equal(model.predict(normalized, deterministic=True)[0][0], agent.act(raw[0]))
    rewards, lengths = evaluate_policy(model, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2 and not [w for w in recwarn if "Monitor" in str(w.message)]
    assert np.array_equal(venv.obs_rms.mean, agent.vec_normalize.obs_rms.mean)  # frozen while evaluating
    # plain PPO.load alone acts on raw observations: another action than the trained policy's
    plain = PPO.load(path, device="cpu")
    assert not np.allclose(plain.predict(raw, deterministic=True)[0][0], agent.act(raw[0]))
    alone, no_env = load_sb3_model(path)
    assert isinstance(alone, PPO) and no_env is None
    reinforce = make_agent("reinforce", env)
    reinforce.save(tmp_path / "r.drb")
    with pytest.raises(ValueError, match="is a reinforce model; only PPO models"):
        load_sb3_model(tmp_path / "r.drb", env)
    venv.close()


def test_linear_schedules_come_back_without_unpickling(tmp_path):
    env = gymnasium.make("dr_bench/Hopper-v0")
    agent = make_agent("ppo", env, {"overrides": {**TINY_PPO, "clip_range": "lin_0.4"}})
    agent.save(tmp_path / "m.zip")
    loaded = load_agent(tmp_path / "m.zip", env)
    assert loaded.model.clip_range(0.5) == agent.model.clip_range(0.5) == 0.2
    assert loaded.model.lr_schedule(0.5) == agent.model.lr_schedule(0.5)


def _as_older_format(path: Path) -> None:
    """Rewrite a kit PPO file in the layout before SB3-native files: SB3's zip nested, the statistics pickled."""
    agent = load_agent(path, gymnasium.make("dr_bench/Hopper-v0"))  # with an env: VecNormalize pickles only so
    with zipfile.ZipFile(path) as archive:
        files = {n: archive.read(n) for n in archive.namelist()}
    sb3 = {n: c for n, c in files.items() if n not in ("meta.json", "rng.pt", "vecnormalize.npz")}
    with zipfile.ZipFile(path, "w") as archive:
        for name in ("meta.json", "rng.pt"):
            archive.writestr(name, files[name])
        archive.writestr("sb3_model.zip", zip_bytes(sb3))
        archive.writestr("vecnormalize.pkl", pickle.dumps(agent.vec_normalize))


def test_the_kits_older_files_read_their_pickle_only_when_trusted(tmp_path):
    env = gymnasium.make("dr_bench/Hopper-v0")
    agent = make_agent("ppo", env, TINY_PPO)
    agent.save(tmp_path / "old.zip")
    _as_older_format(tmp_path / "old.zip")
    with pytest.raises(UntrustedModelError, match="vecnormalize.pkl"):
        load_agent(tmp_path / "old.zip", env)
    assert np.array_equal(load_agent(tmp_path / "old.zip", env, trust_model=True).act(OBS), agent.act(OBS))


def test_a_run_with_an_older_checkpoint_resumes_with_trust_model(tmp_path, monkeypatch, capsys):
    spec = RunSpec(algo="ppo", timesteps=192, eval_every=2, eval_episodes=1, config=TINY_PPO)
    out = tmp_path / "run"
    train_killed_after(monkeypatch, spec, out, points=2)
    _as_older_format(out / "checkpoint.zip")
    progress = json.loads((out / "progress.json").read_text())
    progress["checkpoint_sha256"] = hashlib.sha256((out / "checkpoint.zip").read_bytes()).hexdigest()
    (out / "progress.json").write_text(json.dumps(progress))
    with pytest.raises(UntrustedModelError, match="checkpoint.zip"):
        train(spec, out, progress=False)
    assert train(spec, out, progress=False, trust_model=True)["timesteps"] == 192
    with zipfile.ZipFile(out / "checkpoint.zip") as archive:
        assert "vecnormalize.npz" in archive.namelist() and "vecnormalize.pkl" not in archive.namelist()


# ----------------------------------------------------------------------------- plain SB3 and rl-zoo3 models


def test_plain_and_zoo_models_act_as_sb3_predicts(sb3_models):
    expected_plain, expected_zoo = np.load(sb3_models["root"] / "expected.npy")
    assert np.array_equal(load_agent(sb3_models["plain"]).act(OBS), expected_plain)
    assert np.array_equal(load_agent(sb3_models["bare"]).act(OBS), expected_plain)
    with pytest.raises(UntrustedModelError, match="vecnormalize.pkl"):
        load_agent(sb3_models["zoo"])
    assert np.array_equal(load_agent(sb3_models["zoo"], trust_model=True).act(OBS), expected_zoo)


def test_a_plain_hopper_v5_model_evaluates_on_both_engines(sb3_models, backend, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(sb3_models["plain"]), "--backend", backend, "--episodes", "2",
                 "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["backend"] == backend and result["episodes"] == 2 and result["algo"] == "ppo"


def test_zoo_folders_evaluate_and_pickles_need_trust(sb3_models, tmp_path, capsys):
    out = tmp_path / "eval.json"
    code = main(["evaluate", str(sb3_models["zoo"]), "--episodes", "1", "--out", str(out)])
    _one_line_error(capsys, code, "vecnormalize.pkl", "--trust-model")
    assert not out.exists()
    assert main(["evaluate", str(sb3_models["zoo"]), "--episodes", "1", "--out", str(out), "--trust-model"]) == 0
    assert main(["evaluate", str(sb3_models["bare"]), "--episodes", "1", "--out", str(out)]) == 0


def test_a_model_of_other_spaces_is_refused(tmp_path, capsys):
    PPO("MlpPolicy", "Pendulum-v1", n_steps=64, device="cpu").save(tmp_path / "pendulum.zip")
    code = main(["evaluate", str(tmp_path / "pendulum.zip"), "--episodes", "1", "--out", str(tmp_path / "e.json")])
    _one_line_error(capsys, code, "observation shape (3,)", "(11,)")
    SAC("MlpPolicy", "Pendulum-v1", device="cpu").save(tmp_path / "sac.zip")
    code = main(["evaluate", str(tmp_path / "sac.zip"), "--episodes", "1", "--out", str(tmp_path / "e.json")])
    _one_line_error(capsys, code, "is not a PPO model (its policy is SACPolicy")
    (tmp_path / "folder").mkdir()
    code = main(["evaluate", str(tmp_path / "folder"), "--episodes", "1", "--out", str(tmp_path / "e.json")])
    _one_line_error(capsys, code, "not an rl-zoo3 model folder")
    assert not (tmp_path / "e.json").exists()


def _with_entry(source: Path, target: Path, name: str, content: bytes, drop: str = "") -> Path:
    with zipfile.ZipFile(source) as archive:
        files = {n: archive.read(n) for n in archive.namelist() if n != drop}
    files[name] = content
    with zipfile.ZipFile(target, "w") as archive:
        for n, c in files.items():
            archive.writestr(n, c)
    return target


def _hostile_models(sb3_models, tmp_path: Path, marker: Path) -> dict[str, Path]:
    """Models whose pickled parts would create ``marker`` if unpickled."""
    payload = base64.b64encode(pickle.dumps(WritesMarker(marker))).decode()
    with zipfile.ZipFile(sb3_models["plain"]) as archive:
        data = json.loads(archive.read("data"))
    swapped = dict(data)  # a known entry: rebuilt from its plain attributes, its pickle never read
    swapped["observation_space"] = {**data["observation_space"], ":serialized:": payload}
    extra = {**data, "payload": {":type:": "<class 'WritesMarker'>", ":serialized:": payload}}
    buffer = io.BytesIO()
    torch.save(WritesMarker(marker), buffer)
    zoo = tmp_path / "zoo"
    (zoo / "Hopper-v5").mkdir(parents=True)
    (zoo / "Hopper-v5.zip").write_bytes(sb3_models["plain"].read_bytes())
    (zoo / "Hopper-v5" / "vecnormalize.pkl").write_bytes(pickle.dumps(WritesMarker(marker)))
    kit = tmp_path / "kit.zip"
    agent = make_agent("ppo", gymnasium.make("dr_bench/Hopper-v0"), TINY_PPO)
    agent.save(kit)
    return {
        "swapped": _with_entry(sb3_models["plain"], tmp_path / "swapped.zip", "data", json.dumps(swapped).encode()),
        "extra": _with_entry(sb3_models["plain"], tmp_path / "extra.zip", "data", json.dumps(extra).encode()),
        "pth": _with_entry(sb3_models["plain"], tmp_path / "pth.zip", "policy.pth", buffer.getvalue()),
        "zoo": zoo,
        "kit_pkl": _with_entry(kit, tmp_path / "kit_pkl.zip", "vecnormalize.pkl", pickle.dumps(WritesMarker(marker)),
                               drop="vecnormalize.npz"),
    }


def test_loading_runs_no_code_from_the_file(sb3_models, tmp_path, capsys):
    marker = tmp_path / "MARKER"
    models = _hostile_models(sb3_models, tmp_path, marker)
    real = tmp_path / "real.npz"
    assert main(["collect", "--policy", "random", "--episodes", "2", "--out", str(real), "--quiet"]) == 0
    capsys.readouterr()
    commands = {
        "evaluate": lambda m: ["evaluate", m, "--episodes", "1", "--out", str(tmp_path / "e.json")],
        "collect": lambda m: ["collect", "--policy", m, "--episodes", "1", "--out", str(tmp_path / "c.npz"), "--quiet"],
        "diagnose": lambda m: ["diagnose", str(real), "--policy", m, "--effects", "torso_mass",
                               "--out", str(tmp_path / "d.json")],
    }
    for command, argv in commands.items():
        # a pickle in place of a known entry: the entry is rebuilt from its plain attributes, the model loads
        if command == "evaluate":
            assert main(argv(str(models["swapped"]))) == 0
            capsys.readouterr()
        for name in ("extra", "zoo", "kit_pkl"):
            _one_line_error(capsys, main(argv(str(models[name]))), "unpickling", "--trust-model")
        _one_line_error(capsys, main(argv(str(models["pth"]))), "not a usable SB3 PPO model")
        assert not marker.exists(), f"{command} ran code from a model file"
    assert not (tmp_path / "c.npz").exists() and not (tmp_path / "d.json").exists()
    # --trust-model does unpickle (and the object found is refused)
    _one_line_error(capsys, main(commands["evaluate"](str(models["zoo"])) + ["--trust-model"]), "not a VecNormalize")
    assert marker.exists()


# ----------------------------------------------------------------------------- rl-zoo3's own tools


def test_a_ppo_run_leaves_an_rl_zoo3_experiment_that_rl_zoo3_runs(tmp_path):
    spec = RunSpec(algo="ppo", timesteps=128, eval_every=1000, eval_episodes=1, config=TINY_PPO, seed=3)
    train(spec, tmp_path / "run", progress=False)
    zoo = tmp_path / "run" / "zoo"
    experiment = zoo / "ppo" / "dr_bench-Hopper-v0_1"
    assert (experiment / "dr_bench-Hopper-v0.zip").read_bytes() == (tmp_path / "run" / "model.zip").read_bytes()
    stats = VecNormalize.load(str(experiment / "dr_bench-Hopper-v0" / "vecnormalize.pkl"),
                              DummyVecEnv([lambda: gymnasium.make("dr_bench/Hopper-v0")]))
    model = PPO.load(experiment / "dr_bench-Hopper-v0.zip", device="cpu")
    agent = load_agent(tmp_path / "run" / "model.zip")
    # what rl-zoo3 loads acts as the kit's agent does
    assert np.array_equal(model.predict(stats.normalize_obs(OBS), deterministic=True)[0], agent.act(OBS))
    result = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", "dr_bench/Hopper-v0", "--gym-packages",
         "dr_bench", "-f", str(zoo), "--exp-id", "1", "-n", "20", "--no-render", "--deterministic"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "Loading" in result.stdout and str(experiment / "dr_bench-Hopper-v0.zip") in result.stdout


# ----------------------------------------------------------------------------- rl-zoo3's own trainer

#: rl-zoo3's train, for each entry of a hyperparameter file: its check that the env id is registered
#: (rl_zoo3/train.py), then ExperimentManager.setup_experiment, which reads the entry, preprocesses it and
#: builds the entry's envs and PPO model. In a subprocess: importing rl_zoo3 patches Gymnasium's TimeLimit.
_ZOO_SETUP = """
import argparse, sys
import gymnasium, yaml
import dr_bench
from rl_zoo3.exp_manager import ExperimentManager
conf, out = sys.argv[1:]
for env_id in yaml.safe_load(open(conf)):
    if env_id not in gymnasium.envs.registry:
        sys.exit(f"{env_id} not found in gym registry")
    manager = ExperimentManager(argparse.Namespace(), "ppo", env_id, out, config=conf, eval_freq=-1, device="cpu")
    model, _ = manager.setup_experiment()
    print(env_id, model.n_envs, model.n_steps, model.n_epochs)
    model.env.close()
"""


def test_rl_zoo3_sets_up_every_entry_of_the_kits_hyperparameter_file(tmp_path):
    result = subprocess.run([sys.executable, "-c", _ZOO_SETUP, HYPERPARAMS_FILE, str(tmp_path)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    made = [line.split() for line in result.stdout.splitlines() if line.startswith("dr_bench/")]
    assert made == [[PRESETS[p], str(e["n_envs"]), str(e["n_steps"]), str(e["n_epochs"])]
                    for p, e in ((p, PPOAgent.hyperparameters({"preset": p})) for p in PRESETS)]



def test_rl_zoo3_trains_with_the_kits_hyperparameter_file(tmp_path, capsys):
    result = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "dr_bench/Hopper-v0",
         "--gym-packages", "dr_bench", "--conf-file", HYPERPARAMS_FILE, "-n", "128", "--seed", "0",
         "-params", "n_steps:64", "batch_size:32", "n_epochs:1", "--eval-freq", "-1", "-f", str(tmp_path)],
        capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    folder = tmp_path / "ppo" / "dr_bench-Hopper-v0_1"
    assert (folder / "dr_bench-Hopper-v0.zip").is_file()
    assert (folder / "dr_bench-Hopper-v0" / "vecnormalize.pkl").is_file()  # the zoo entry normalizes
    out = tmp_path / "eval.json"
    _one_line_error(capsys, main(["evaluate", str(folder), "--episodes", "1", "--out", str(out)]), "--trust-model")
    assert main(["evaluate", str(folder), "--episodes", "1", "--out", str(out), "--trust-model"]) == 0
    assert json.loads(out.read_text())["episodes"] == 1
    # without its statistics, a folder whose config.yml normalizes is refused (it would act on raw observations)
    (folder / "dr_bench-Hopper-v0" / "vecnormalize.pkl").unlink()
    _one_line_error(capsys, main(["evaluate", str(folder), "--episodes", "1", "--out", str(out)]),
                    "normalizes observations (its config.yml)")
