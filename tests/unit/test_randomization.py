"""Domain randomization: the draws, their bounds and seeds, and their use during training on both engines."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import train_killed_after, train_killed_between_writes

from dr_bench.domain.parameters import SOURCE, TARGET
from dr_bench.envs.hopper import HopperEnv
from dr_bench.domain.randomization import (
    UDR_PARAMETERS,
    RandomizedDomain,
    UniformRandomizer,
    make_randomizer,
    randomizer_generator,
    udr,
)
from dr_bench.learning_curve import read_curve
from dr_bench.training import RunSpec, train


def test_udr_draws_within_bounds_with_the_torso_fixed():
    r = udr(0.5)
    rng = np.random.default_rng(0)
    draws = [r.draw(rng) for _ in range(500)]
    for name in UDR_PARAMETERS:
        m0 = getattr(SOURCE, name)
        values = np.array([getattr(d, name) for d in draws])
        assert values.min() >= 0.5 * m0 and values.max() <= 1.5 * m0
        assert values.min() < 0.6 * m0 and values.max() > 1.4 * m0  # the whole interval is used
        assert abs(values.mean() - m0) < 0.05 * m0
    assert {d.torso_mass for d in draws} == {SOURCE.torso_mass}
    others = [n for n in SOURCE.names() if n not in UDR_PARAMETERS]
    assert all(getattr(d, n) == getattr(SOURCE, n) for d in draws for n in others)


def test_draws_are_seeded():
    r = udr(0.25)
    g1, g2, g3 = randomizer_generator(3), randomizer_generator(3), randomizer_generator(4)
    first = [r.draw(g1) for _ in range(3)]
    assert first == [r.draw(g2) for _ in range(3)]
    assert first != [r.draw(g3) for _ in range(3)]
    assert len(set(first)) == 3


@pytest.mark.parametrize("phi", [0, 1, 1.5, -0.1, float("nan"), "half", True])
def test_phi_outside_the_open_unit_interval_is_refused(phi):
    with pytest.raises(ValueError, match=r"must be a number in \(0, 1\)"):
        udr(phi)


def test_any_parameter_can_be_randomized_and_descriptions_round_trip():
    r = UniformRandomizer({"joint_damping": 0.3, "ground_friction": 0.2, "action_delay": 0.5},
                          base={"preset": "target", "action_delay": 2})
    rng = np.random.default_rng(1)
    draws = [r.draw(rng) for _ in range(200)]
    assert all(0.7 <= d.joint_damping <= 1.3 and 0.8 <= d.ground_friction <= 1.2 for d in draws)
    assert {d.action_delay for d in draws} <= {1, 2, 3} and all(isinstance(d.action_delay, int) for d in draws)
    assert all(d.torso_mass == TARGET.torso_mass for d in draws)
    again = make_randomizer(json.loads(json.dumps(r.describe())))
    assert again.describe() == r.describe() and again.bounds == r.bounds
    with pytest.raises(ValueError, match="unknown domain parameter 'wing_span'"):
        UniformRandomizer({"wing_span": 0.1})
    with pytest.raises(ValueError, match="unknown randomizer kind"):
        make_randomizer({"kind": "gaussian"})
    with pytest.raises(ValueError, match=r"\(0, 1\)"):
        RunSpec(algo="reinforce", episodes=2, randomizer={"kind": "uniform", "spreads": {"foot_mass": 2}})


def test_a_randomizer_that_would_draw_outside_a_parameter_s_bounds_is_refused():
    with pytest.raises(ValueError, match=r"^domain parameter action_delay randomized with phi 0.5 around 40 is "
                                         r"drawn in \[20.0, 60.0\], outside its bounds \[0, 50\] control steps$"):
        UniformRandomizer({"action_delay": 0.5}, base={"action_delay": 40})
    with pytest.raises(ValueError, match=r"domain parameter foot_mass .* outside its bounds \(0, 100\] kg"):
        udr(0.5, base={"foot_mass": 80.0})
    assert udr(0.25, base={"foot_mass": 80.0}).bounds["foot_mass"] == (60.0, 100.0)


def _domains_per_env(monkeypatch) -> dict[int, list]:
    """Record the domain of every episode of every HopperEnv (keyed by env)."""
    seen: dict[int, list] = {}
    original = HopperEnv.reset

    def reset(self, *, seed=None, options=None):
        result = original(self, seed=seed, options=options)
        seen.setdefault(id(self), []).append(self.domain)
        return result

    monkeypatch.setattr(HopperEnv, "reset", reset)
    return seen


def test_training_draws_a_new_domain_every_episode(backend, tmp_path, monkeypatch):
    seen = _domains_per_env(monkeypatch)
    spec = RunSpec(algo="a2c", backend=backend, episodes=4, eval_every=2, eval_episodes=1, seed=5,
                   randomizer=udr(0.5).describe())
    train(spec, tmp_path / "run", progress=False)
    randomized = [d for d in seen.values() if len({x.thigh_mass for x in d}) > 1]
    assert len(randomized) == 1  # the training env; the evaluation envs stay in the target domain
    episodes = randomized[0]
    assert len(episodes) == 4 and len({(d.thigh_mass, d.leg_mass, d.foot_mass) for d in episodes}) == 4
    assert all(d.torso_mass == SOURCE.torso_mass for d in episodes)
    evaluation = [d for d in seen.values() if d is not episodes]
    assert evaluation and all(x == TARGET for d in evaluation for x in d)
    # the draws are the run seed's draws, in order
    expected = [udr(0.5).draw(g) for g in [randomizer_generator(5)] for _ in range(4)]
    assert episodes == expected
    assert json.loads((tmp_path / "run" / "spec.json").read_text())["randomizer"]["spreads"]["foot_mass"] == 0.5
    assert json.loads((tmp_path / "run" / "progress.json").read_text())["randomizer_state"]["draws"] == 4


def test_ppo_gets_a_new_domain_every_episode_despite_auto_reset(tmp_path, monkeypatch):
    seen = _domains_per_env(monkeypatch)
    config = {"overrides": {"n_steps": 64, "batch_size": 32, "n_epochs": 1}}
    spec = RunSpec(algo="ppo", backend="mujoco", timesteps=200, eval_every=1000, eval_episodes=1,
                   config=config, randomizer=udr(0.5).describe())
    metrics = train(spec, tmp_path / "ppo", progress=False)
    episodes = max(seen.values(), key=len)
    assert metrics["episodes"] >= 3
    assert len({d.foot_mass for d in episodes}) == len(episodes)  # every reset (auto-resets included) drew anew


def test_resume_draws_exactly_what_the_whole_run_draws(tmp_path, monkeypatch):
    spec = RunSpec(algo="reinforce", backend="mujoco", episodes=6, eval_every=2, eval_episodes=2, seed=2,
                   randomizer=udr(0.5).describe())
    train(spec, tmp_path / "whole", progress=False)
    train_killed_after(monkeypatch, spec, tmp_path / "killed", points=3)
    resumed = train(spec, tmp_path / "killed", progress=False)
    assert resumed["resumed_from_episode"] == 4
    whole = read_curve(tmp_path / "whole" / "curve.csv")
    again = read_curve(tmp_path / "killed" / "curve.csv")
    assert [(r["timesteps"], r["eval_mean"]) for r in again] == [(r["timesteps"], r["eval_mean"]) for r in whole]


def test_a_kill_between_a_checkpoint_and_its_progress_resumes_from_the_pair_before(tmp_path, monkeypatch):
    spec = RunSpec(algo="reinforce", backend="mujoco", episodes=6, eval_every=2, eval_episodes=2, seed=2,
                   randomizer=udr(0.5).describe())
    train(spec, tmp_path / "whole", progress=False)
    train_killed_between_writes(monkeypatch, spec, tmp_path / "killed", points=3)
    names = {p.name for p in (tmp_path / "killed").iterdir()}
    assert {"checkpoint.zip", "checkpoint.previous.zip", "progress.json"} <= names  # point 3 written, not committed
    resumed = train(spec, tmp_path / "killed", progress=False)
    assert resumed["resumed_from_episode"] == 2  # from point 2, the last committed pair
    whole = read_curve(tmp_path / "whole" / "curve.csv")
    again = read_curve(tmp_path / "killed" / "curve.csv")
    assert [(r["timesteps"], r["eval_mean"]) for r in again] == [(r["timesteps"], r["eval_mean"]) for r in whole]
    assert not (tmp_path / "killed" / "checkpoint.previous.zip").exists()


def test_wrapper_rewinds_a_reset_that_was_never_stepped():
    env = RandomizedDomain(HopperEnv(backend="mujoco"), udr(0.5), seed=0)
    env.reset(seed=0)
    env.step(np.zeros(3))
    after_one = env.state()
    env.reset(seed=1)  # e.g. a vectorized env's auto-reset just before a checkpoint
    assert env.state() == after_one  # a resumed agent resets afresh and must draw that episode's domain again
    env.close()


def test_spec_without_randomizer_keeps_its_json():
    assert "randomizer" not in RunSpec(algo="reinforce", episodes=2).as_dict()
