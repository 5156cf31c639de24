"""dr-bench: the sim-to-real gap of robot RL, studied on one Hopper in two physics engines.

Importing the package registers ``dr_bench/Hopper-v0`` with Gymnasium::

    import gymnasium, dr_bench
    env = gymnasium.make("dr_bench/Hopper-v0", backend="pybullet", domain="source")

and, as the same env, the id of each other PPO preset's entry in the kit's ``agents/hyperparams/ppo.yml``
(``dr_bench/Hopper-v0-many-env``, ...): rl-zoo3 picks an entry by its ``--env`` id and trains only on a
registered one, so ``python -m rl_zoo3.train --env dr_bench/Hopper-v0-many-env ...`` trains with that preset.
"""

from gymnasium.envs.registration import register, registry

from dr_bench.names import MAX_EPISODE_STEPS, PPO_PRESETS

__version__ = "0.1.0"

HOPPER_ENV_ID = "dr_bench/Hopper-v0"

for _env_id in dict.fromkeys([HOPPER_ENV_ID, *PPO_PRESETS.values()]):
    if _env_id not in registry:
        register(id=_env_id, entry_point="dr_bench.envs.hopper:HopperEnv",
                 vector_entry_point="dr_bench.envs.vector:make_vector_env",
                 max_episode_steps=MAX_EPISODE_STEPS)
del _env_id
