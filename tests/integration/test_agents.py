"""Tests of dr_bench.agents: tiny budgets only (the whole file runs in seconds on 2 cores)."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable

import gymnasium
import numpy as np
import pytest
import torch
import yaml
from gymnasium import spaces

from dr_bench.agents import AGENTS, Agent, Budget, TrainingProgress, load_agent, make_agent
from dr_bench.agents.a2c import A2CAgent, td_target
from dr_bench.agents.ppo_settings import PPOConfig, zoo_hyperparams_path
from dr_bench.agents.reinforce import ReinforceAgent, ReinforceConfig, reinforce_weights

EnvFactory = Callable[[], gymnasium.Env]

# PPO with the zoo's n_steps=512 needs > 512 steps per update; smaller rollouts keep tests short.
SMALL_PPO = {"overrides": {"n_steps": 128, "batch_size": 64, "n_epochs": 2}}


class ToyEnv(gymnasium.Env):
    """2-D observation, 1-D action in [-2, 2]; ends after `length` steps by termination or truncation."""

    def __init__(self, length: int = 3, terminate: bool = True) -> None:
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.action_space = spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.length, self.terminate, self.t = length, terminate, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0, self.np_random.uniform()]), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        assert self.action_space.contains(action)
        self.t += 1
        done = self.t >= self.length
        obs = np.array([float(self.t), float(action[0])])
        return obs, 1.0 - float(action[0]) ** 2, done and self.terminate, done and not self.terminate, {}


def weights_of(agent: Agent) -> dict[str, torch.Tensor]:
    if isinstance(agent, ReinforceAgent):
        return {k: v.clone() for k, v in agent.policy.state_dict().items()}
    if isinstance(agent, A2CAgent):
        return {f"actor.{k}": v.clone() for k, v in agent.actor.state_dict().items()} | {
            f"critic.{k}": v.clone() for k, v in agent.critic.state_dict().items()
        }
    return {k: v.clone() for k, v in agent.model.policy.state_dict().items()}  # type: ignore[attr-defined]


def assert_same_weights(a: Agent, b: Agent) -> None:
    wa, wb = weights_of(a), weights_of(b)
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k


def sample_observations(env: gymnasium.Env, n: int = 20) -> np.ndarray:
    obs, _ = env.reset(seed=123)
    out = [obs]
    for _ in range(n - 1):
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        out.append(obs if not (term or trunc) else env.reset()[0])
    return np.stack(out)


# ----------------------------------------------------------------------------- registry and budget


def test_unknown_algorithm(make_env: EnvFactory) -> None:
    with pytest.raises(ValueError, match=r"^unknown algorithm 'x'; valid: a2c, ppo, reinforce$"):
        make_agent("x", make_env())
    assert list(AGENTS) == ["a2c", "ppo", "reinforce"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({}, "exactly one"),
        ({"timesteps": 10, "episodes": 2}, "exactly one"),
        ({"timesteps": 0}, "positive"),
        ({"episodes": -3}, "positive"),
        ({"episodes": 2.5}, "positive integer"),
        ({"timesteps": True}, "positive integer"),
    ],
)
def test_bad_budget(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Budget(**kwargs)


def test_bad_config(make_env: EnvFactory) -> None:
    with pytest.raises(ValueError, match="unknown REINFORCE baseline 'mean'"):
        make_agent("reinforce", make_env(), {"baseline": "mean"})
    with pytest.raises(ValueError, match="unknown a2c config key"):
        make_agent("a2c", make_env(), {"lr": 0.1})
    with pytest.raises(ValueError, match="must be a A2CConfig"):
        make_agent("a2c", make_env(), ReinforceConfig())
    with pytest.raises(ValueError, match="PPOConfig.learning_rate"):
        PPOConfig(overrides={"learning_rate": 1e-3})
    with pytest.raises(ValueError, match="not PPO arguments"):
        make_agent("ppo", make_env(), {"overrides": {"n_stepz": 3}})


def test_rejects_non_box_spaces() -> None:
    with pytest.raises(ValueError, match="Box action"):
        make_agent("reinforce", gymnasium.make("CartPole-v1"))


# ----------------------------------------------------------------------------- REINFORCE arithmetic


def test_reinforce_weights_by_hand() -> None:
    rewards = [1.0, 2.0, 3.0]
    g = np.array([2.75, 3.5, 3.0])  # 1 + .5*2 + .25*3, 2 + .5*3, 3
    np.testing.assert_allclose(reinforce_weights(rewards, 0.5, "none", 20.0), g)
    np.testing.assert_allclose(reinforce_weights(rewards, 0.5, "constant", 20.0), g - 20.0)
    whitened = reinforce_weights(rewards, 0.5, "whitened", 20.0)
    np.testing.assert_allclose(whitened, (g - g.mean()) / (g.std() + 1e-8))
    assert abs(whitened.mean()) < 1e-12 and abs(whitened.std() - 1.0) < 1e-6
    with pytest.raises(ValueError, match="unknown REINFORCE baseline"):
        reinforce_weights(rewards, 0.5, "other", 20.0)


def test_reinforce_variants_differ(make_env: EnvFactory) -> None:
    rewards = [1.0, 2.0, 3.0]
    w = {b: reinforce_weights(rewards, 0.5, b, 20.0) for b in ("none", "constant", "whitened")}
    assert not np.allclose(w["none"], w["constant"]) and not np.allclose(w["none"], w["whitened"])
    assert not np.allclose(w["constant"], w["whitened"])
    # ... and the variants train differently from the same seed.
    trained = []
    for baseline in ("none", "constant", "whitened"):
        agent = make_agent("reinforce", make_env(), {"baseline": baseline}, seed=0)
        agent.learn(Budget(episodes=3))
        trained.append(weights_of(agent)["mean.0.weight"])
    assert not torch.equal(trained[0], trained[1]) and not torch.equal(trained[1], trained[2])


# ----------------------------------------------------------------------------- A2C bootstrapping


def test_td_target_bootstraps_on_truncation_only() -> None:
    r, v_next = torch.tensor([1.0, 1.0]), torch.tensor([10.0, 10.0])
    out = td_target(r, v_next, torch.tensor([0.0, 1.0]), 0.9)  # truncated/ongoing, terminated
    torch.testing.assert_close(out, torch.tensor([10.0, 1.0]))


@pytest.mark.parametrize("terminate", [True, False])
def test_a2c_stores_termination_not_truncation(terminate: bool) -> None:
    agent = make_agent("a2c", ToyEnv(length=3, terminate=terminate), {"batch_size": 1000})
    agent.learn(Budget(episodes=1))
    assert isinstance(agent, A2CAgent)
    flags = [float(x) for x in agent.buffer.data["terminated"]]
    assert flags == ([0.0, 0.0, 1.0] if terminate else [0.0, 0.0, 0.0])
    last_next_obs = agent.buffer.data["next_obs"][-1]
    assert last_next_obs[0] == 3.0  # the true final observation, not a reset one


# ----------------------------------------------------------------------------- train, save, load, act


@pytest.mark.parametrize(
    "name, config, budget",
    [
        ("reinforce", None, Budget(episodes=4)),
        ("a2c", None, Budget(episodes=4)),
        ("ppo", None, Budget(timesteps=600)),  # the zoo's own entry: one update of n_steps=512
    ],
)
def test_train_save_load_act(make_env: EnvFactory, tmp_path, name: str, config: dict | None, budget: Budget) -> None:
    env = make_env()
    agent = make_agent(name, env, config, seed=3)
    progress: list[TrainingProgress] = []
    agent.learn(budget, callback=progress.append)
    assert agent.timesteps > 0 and agent.episodes == len(progress) > 0
    assert [p.episodes for p in progress] == list(range(1, len(progress) + 1))
    assert all(np.isfinite(p.episode_return) for p in progress)
    if budget.timesteps is not None:
        assert agent.timesteps == budget.timesteps
    else:
        assert agent.episodes == budget.episodes and progress[-1].timesteps == agent.timesteps

    path = tmp_path / f"{name}.drb"
    agent.save(path)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temp file left behind
    loaded = load_agent(path, make_env())
    assert type(loaded) is type(agent) and loaded.config == agent.config
    assert (loaded.episodes, loaded.timesteps) == (agent.episodes, agent.timesteps)
    assert_same_weights(agent, loaded)

    obs = sample_observations(make_env())
    det = agent.act(obs[0])
    assert det.shape == (3,) and det.dtype == np.float32
    np.testing.assert_array_equal(agent.act(obs), loaded.act(obs))
    np.testing.assert_array_equal(det, loaded.act(obs[0]))
    # The RNG state travels with the file, so stochastic actions match too ...
    stochastic = agent.act(obs, deterministic=False)
    np.testing.assert_array_equal(stochastic, loaded.act(obs, deterministic=False))
    assert stochastic.dtype == np.float32 and np.all(np.abs(stochastic) <= 1.0)
    assert not np.array_equal(stochastic, agent.act(obs))
    # ... and after reseeding both with the same seed.
    agent.reseed(7)
    loaded.reseed(7)
    np.testing.assert_array_equal(agent.act(obs, deterministic=False), loaded.act(obs, deterministic=False))
    # Loaded without an env, the model still acts, but cannot train.
    bare = load_agent(path)
    np.testing.assert_array_equal(bare.act(obs), agent.act(obs))
    with pytest.raises(ValueError, match="no env"):
        bare.learn(Budget(episodes=agent.episodes + 1))


@pytest.mark.parametrize("name", ["reinforce", "a2c"])
def test_any_box_env(name: str, tmp_path) -> None:
    agent = make_agent(name, ToyEnv(length=5, terminate=False), seed=1)
    agent.learn(Budget(timesteps=23))
    assert agent.timesteps == 23 and agent.episodes == 5  # the last episode is cut at the budget
    actions = agent.act(np.zeros((50, 2)), deterministic=False)
    assert actions.shape == (50, 1) and np.all(np.abs(actions) <= 2.0)
    with pytest.raises(ValueError, match="observation of shape"):
        agent.act(np.zeros(3))


@pytest.mark.parametrize("name, config", [("reinforce", None), ("a2c", None), ("ppo", SMALL_PPO)])
def test_same_seed_same_training(make_env: EnvFactory, name: str, config: dict | None) -> None:
    budget = Budget(timesteps=300) if name == "ppo" else Budget(episodes=3)
    runs = []
    for _ in range(2):
        agent = make_agent(name, make_env(), config, seed=5)
        returns: list[float] = []
        agent.learn(budget, callback=lambda p: returns.append(p.episode_return))
        runs.append((agent, returns))
    assert_same_weights(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]
    other = make_agent(name, make_env(), config, seed=6)
    key = next(iter(weights_of(other)))
    assert not torch.equal(weights_of(other)[key], weights_of(runs[0][0])[key])


def test_callback_stops_early(make_env: EnvFactory) -> None:
    agent = make_agent("a2c", make_env())
    agent.learn(Budget(episodes=50), callback=lambda p: p.episodes < 2)
    assert agent.episodes == 2


# ----------------------------------------------------------------------------- resume


@pytest.mark.parametrize(
    "name, config", [("reinforce", {"batch_episodes": 2}), ("reinforce", None), ("a2c", None)]
)
def test_resume_is_exact(make_env: EnvFactory, tmp_path, name: str, config: dict | None) -> None:
    one_go = make_agent(name, make_env(), config, seed=11)
    one_go.learn(Budget(episodes=5))

    first = make_agent(name, make_env(), config, seed=11)
    first.learn(Budget(episodes=3))  # with batch_episodes=2 (reinforce) or 32-step batches (a2c) data is pending
    first.save(tmp_path / "m.drb")
    resumed = load_agent(tmp_path / "m.drb", make_env())
    resumed.learn(Budget(episodes=5))

    assert (resumed.episodes, resumed.timesteps) == (one_go.episodes, one_go.timesteps)
    assert_same_weights(one_go, resumed)
    opt_a = one_go.optimizer.state_dict()["state"]  # type: ignore[attr-defined]
    opt_b = resumed.optimizer.state_dict()["state"]  # type: ignore[attr-defined]
    for k in opt_a:
        assert torch.equal(opt_a[k]["exp_avg"], opt_b[k]["exp_avg"])


def test_ppo_resume_reaches_the_same_budget(make_env: EnvFactory, tmp_path) -> None:
    agent = make_agent("ppo", make_env(), SMALL_PPO, seed=2)
    agent.learn(Budget(timesteps=300))
    assert agent.timesteps == 300
    episodes = agent.episodes
    agent.save(tmp_path / "p.drb")
    resumed = load_agent(tmp_path / "p.drb", make_env())
    assert (resumed.timesteps, resumed.episodes) == (300, episodes)
    np.testing.assert_array_equal(
        resumed.vec_normalize.obs_rms.mean, agent.vec_normalize.obs_rms.mean  # type: ignore[attr-defined]
    )
    resumed.learn(Budget(timesteps=700))
    assert resumed.timesteps == 700 and resumed.episodes > episodes
    assert resumed.model.num_timesteps == 700  # type: ignore[attr-defined]
    # An episodes budget also continues from the saved counter.
    target = resumed.episodes + 2
    resumed.learn(Budget(episodes=target))
    assert resumed.episodes == target
    resumed.save(tmp_path / "p.drb")
    again = load_agent(tmp_path / "p.drb", make_env())
    again.learn(Budget(episodes=target + 1))
    assert again.episodes == target + 1 and again.timesteps > resumed.timesteps


# ----------------------------------------------------------------------------- PPO from the zoo


def test_ppo_uses_zoo_hyperparameters(make_env: EnvFactory) -> None:
    with open(zoo_hyperparams_path()) as handle:
        entry = yaml.safe_load(handle)["Hopper-v4"]
    agent = make_agent("ppo", make_env())
    model = agent.model  # type: ignore[attr-defined]
    assert model.gamma == entry["gamma"]
    assert model.n_steps == entry["n_steps"] and model.batch_size == entry["batch_size"]
    assert model.learning_rate == entry["learning_rate"]
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(entry["learning_rate"])
    assert model.n_epochs == entry["n_epochs"] and model.gae_lambda == entry["gae_lambda"]
    assert model.ent_coef == entry["ent_coef"] and model.vf_coef == entry["vf_coef"]
    assert model.max_grad_norm == entry["max_grad_norm"] and model.clip_range(1.0) == entry["clip_range"]
    assert model.n_envs == entry["n_envs"] == 1
    kwargs = eval(entry["policy_kwargs"], {"nn": torch.nn})
    assert model.policy_kwargs["activation_fn"] is kwargs["activation_fn"]
    assert model.policy_kwargs["net_arch"] == kwargs["net_arch"]
    assert torch.all(model.policy.log_std == kwargs["log_std_init"])
    vn = agent.vec_normalize  # type: ignore[attr-defined]
    assert entry["normalize"] is True and vn is not None
    assert vn.norm_obs and vn.norm_reward and vn.gamma == entry["gamma"]


def test_learning_rate_override(make_env: EnvFactory) -> None:
    agent = make_agent("ppo", make_env(), PPOConfig(learning_rate=3e-4))
    assert agent.model.learning_rate == 3e-4  # type: ignore[attr-defined]
    assert agent.model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(3e-4)  # type: ignore[attr-defined]
    for name in ("reinforce", "a2c"):
        other = make_agent(name, make_env(), {"learning_rate": 5e-4})
        assert other.optimizer.param_groups[0]["lr"] == 5e-4  # type: ignore[attr-defined]


def test_ppo_zoo_linear_schedule(make_env: EnvFactory) -> None:
    agent = make_agent("ppo", make_env(), {"overrides": {"clip_range": "lin_0.4", "n_steps": 64}})
    clip = agent.model.clip_range  # type: ignore[attr-defined]
    assert clip(1.0) == pytest.approx(0.4) and clip(0.5) == pytest.approx(0.2)
    assert agent.model.n_steps == 64  # type: ignore[attr-defined]


# ----------------------------------------------------------------------------- load errors


def test_load_errors(make_env: EnvFactory, tmp_path) -> None:
    with pytest.raises(ValueError, match="no such file"):
        load_agent(tmp_path / "missing.drb")

    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(ValueError, match="not a dr-bench model"):
        load_agent(text)

    other_zip = tmp_path / "other.zip"
    with zipfile.ZipFile(other_zip, "w") as z:
        z.writestr("meta.json", json.dumps({"format": "something-else"}))
    with pytest.raises(ValueError, match="not a dr-bench model"):
        load_agent(other_zip)

    agent = make_agent("reinforce", make_env())
    good = tmp_path / "good.drb"
    agent.save(good)
    data = good.read_bytes()
    truncated = tmp_path / "truncated.drb"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="corrupt") as info:
        load_agent(truncated)
    assert "\n" not in str(info.value)

    bad_payload = tmp_path / "bad_payload.drb"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad_payload, "w") as dst:
        for item in src.namelist():
            dst.writestr(item, src.read(item) if item != "state.pt" else b"garbage")
    with pytest.raises(ValueError, match="corrupt") as info:
        load_agent(bad_payload)
    assert "\n" not in str(info.value)

    with pytest.raises(ValueError, match=r"\(11,\).*\(3,\).*\(2,\).*\(1,\)"):
        load_agent(good, ToyEnv())
    with pytest.raises(ValueError, match="holds a reinforce model, not a2c"):
        A2CAgent.load(good)
