"""dr-bench: the sim-to-real gap of robot RL, studied on one Hopper in two physics engines.

Importing the package registers ``dr_bench/Hopper-v0`` with Gymnasium::

    import gymnasium, dr_bench
    env = gymnasium.make("dr_bench/Hopper-v0", backend="pybullet", domain="source")
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

HOPPER_ENV_ID = "dr_bench/Hopper-v0"

if HOPPER_ENV_ID not in registry:
    register(id=HOPPER_ENV_ID, entry_point="dr_bench.envs.hopper:HopperEnv",
             vector_entry_point="dr_bench.envs.vector:make_vector_env", max_episode_steps=1000)
