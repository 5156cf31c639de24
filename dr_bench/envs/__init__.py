"""Gymnasium environments of the kit."""

from dr_bench.envs.hopper import CONTROL_DT, FRAME_SKIP, OBSERVATION_NAMES, HopperEnv

__all__ = ["CONTROL_DT", "FRAME_SKIP", "OBSERVATION_NAMES", "HopperEnv"]
