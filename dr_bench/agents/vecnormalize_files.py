"""VecNormalize statistics as arrays, not pickles.

The kit keeps them as arrays (:func:`vecnormalize_to_npz`, read back with ``allow_pickle=False``) instead of
SB3's ``VecNormalize.save`` pickle; that pickle (``vecnormalize.pkl``, which rl-zoo3 writes too) is read only
when the caller trusts the file (:func:`vecnormalize_from_pickle`).
"""

from __future__ import annotations

import io
import pickle
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from dr_bench.archives import read_npz

VECNORMALIZE_NPZ = "vecnormalize.npz"
VECNORMALIZE_PKL = "vecnormalize.pkl"  #: SB3's and rl-zoo3's pickle of the statistics


def vecnormalize_to_npz(vec_normalize: VecNormalize) -> bytes:
    """VecNormalize's statistics and settings as arrays (its ``__getstate__`` without the spaces, which
    the model holds, and the last observation, which a reset replaces)."""
    if isinstance(vec_normalize.observation_space, spaces.Dict):
        raise ValueError("dr-bench stores VecNormalize statistics of Box observations only")
    arrays = {
        "ret_rms_mean": vec_normalize.ret_rms.mean, "ret_rms_var": vec_normalize.ret_rms.var,
        "ret_rms_count": np.float64(vec_normalize.ret_rms.count),
        "clip_obs": np.float64(vec_normalize.clip_obs), "clip_reward": np.float64(vec_normalize.clip_reward),
        "gamma": np.float64(vec_normalize.gamma), "epsilon": np.float64(vec_normalize.epsilon),
        "norm_obs": np.bool_(vec_normalize.norm_obs), "norm_reward": np.bool_(vec_normalize.norm_reward),
        "training": np.bool_(vec_normalize.training), "old_reward": np.asarray(vec_normalize.old_reward),
    }
    if vec_normalize.norm_obs:
        obs_rms = vec_normalize.obs_rms
        arrays |= {"obs_rms_mean": obs_rms.mean, "obs_rms_var": obs_rms.var, "obs_rms_count": np.float64(obs_rms.count)}
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _running_mean_std(arrays: Mapping[str, np.ndarray], prefix: str, shape: tuple[int, ...]) -> RunningMeanStd:
    rms = RunningMeanStd(shape=shape)
    mean, var = np.asarray(arrays[f"{prefix}_mean"], np.float64), np.asarray(arrays[f"{prefix}_var"], np.float64)
    if mean.shape != shape or var.shape != shape:
        raise ValueError(f"its VecNormalize {prefix} has shape {mean.shape}, the observations {shape}")
    rms.mean, rms.var, rms.count = mean, var, float(arrays[f"{prefix}_count"])
    return rms


def vecnormalize_from_npz(content: bytes, observation_space: spaces.Box, action_space: spaces.Box,
                          venv: VecEnv | None) -> VecNormalize:
    """The VecNormalize that :func:`vecnormalize_to_npz` wrote, rebuilt the way ``VecNormalize.load``
    rebuilds its pickle (the state, then ``set_venv`` when there is an env)."""
    arrays = read_npz(content, "model")
    try:
        norm_obs = bool(arrays["norm_obs"])
        state = {
            "observation_space": observation_space, "action_space": action_space,
            "norm_obs": norm_obs, "norm_obs_keys": None, "norm_reward": bool(arrays["norm_reward"]),
            "training": bool(arrays["training"]), "ret_rms": _running_mean_std(arrays, "ret_rms", ()),
            "clip_obs": float(arrays["clip_obs"]), "clip_reward": float(arrays["clip_reward"]),
            "gamma": float(arrays["gamma"]), "epsilon": float(arrays["epsilon"]),
            "old_reward": np.asarray(arrays["old_reward"], np.float64), "render_mode": None,
        }
        if norm_obs:
            state["obs_rms"] = _running_mean_std(arrays, "obs_rms", tuple(observation_space.shape))
    except KeyError as exc:
        raise ValueError(f"its {VECNORMALIZE_NPZ} has no {exc.args[0]}") from None
    vec_normalize = VecNormalize.__new__(VecNormalize)
    vec_normalize.__setstate__(state)
    if venv is not None:
        vec_normalize.set_venv(venv)
    return vec_normalize


def vecnormalize_from_pickle(content: bytes, venv: VecEnv | None) -> VecNormalize:
    """SB3's own pickle (``VecNormalize.save``); only for files the caller trusts."""
    vec_normalize = pickle.loads(content)  # noqa: S301 - the caller trusts the file (trust_model)
    if not isinstance(vec_normalize, VecNormalize):
        raise ValueError(f"its {VECNORMALIZE_PKL} holds a {type(vec_normalize).__name__}, not a VecNormalize")
    if venv is not None:
        vec_normalize.set_venv(venv)
    return vec_normalize
