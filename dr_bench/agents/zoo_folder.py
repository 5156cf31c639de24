"""A trained PPO agent as an rl-zoo3 experiment folder, so rl-zoo3's own tools run it
(``python -m rl_zoo3.enjoy --algo ppo --env dr_bench/Hopper-v0 --gym-packages dr_bench -f FOLDER --exp-id 1``).

rl-zoo3's layout (``rl_zoo3/exp_manager.py``; ``rl_zoo3/utils.py::get_model_path``, ``get_saved_hyperparams``)::

    FOLDER/ppo/<env>_1/<env>.zip                    the model (the kit's SB3-native model file)
    FOLDER/ppo/<env>_1/<env>/config.yml             the hyperparameter entry trained with
    FOLDER/ppo/<env>_1/<env>/args.yml               the arguments; rl-zoo3 reads its env_kwargs
    FOLDER/ppo/<env>_1/<env>/vecnormalize.pkl       the observation statistics, when the entry normalizes

``<env>`` is the env id with "/" as "-" (huggingface_sb3's ``EnvironmentName``). vecnormalize.pkl is SB3's
pickle (``VecNormalize.save``), the only form rl-zoo3 reads: the kit writes it for rl-zoo3 and reads it only
when told to trust the file (its own copy is the arrays inside the model file).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from dr_bench import HOPPER_ENV_ID
from dr_bench.agents.ppo import PPOAgent
from dr_bench.io import folder_built_beside

ZOO_EXPERIMENT_ID = 1


def zoo_env_name(env_id: str = HOPPER_ENV_ID) -> str:
    return env_id.replace("/", "-")


def zoo_run_folder(folder: str | Path, env_id: str = HOPPER_ENV_ID) -> Path:
    """Where :func:`write_zoo_folder` puts the experiment (what rl-zoo3's ``-f FOLDER --exp-id 1`` opens)."""
    return Path(folder) / "ppo" / f"{zoo_env_name(env_id)}_{ZOO_EXPERIMENT_ID}"


def zoo_env_kwargs(backend: str, domain: str | Mapping[str, float], backend_options: Mapping[str, Any] | None
                   ) -> dict[str, Any]:
    """What rl-zoo3 makes the env with to run an exported agent (args.yml's env_kwargs)."""
    kwargs: dict[str, Any] = {"backend": backend, "domain": domain if isinstance(domain, str) else dict(domain)}
    if backend_options:
        kwargs["backend_options"] = dict(backend_options)
    return kwargs


def write_zoo_folder(agent: PPOAgent, model_file: str | Path, folder: str | Path, env_kwargs: Mapping[str, Any],
                     seed: int = 0, env_id: str = HOPPER_ENV_ID, replace: bool = False) -> Path:
    """Write ``agent`` (saved as ``model_file``) as an rl-zoo3 experiment under ``folder``; its run folder.
    Built in a temporary folder beside it and renamed into place, so a failure leaves nothing; an experiment
    already there is refused, or with ``replace`` (a run folder rewriting its own) replaced."""
    folder = Path(folder)
    target = zoo_run_folder(folder, env_id)
    if target.exists() and not replace:
        raise ValueError(f"{target} exists already; choose another folder for the rl-zoo3 experiment")
    name = zoo_env_name(env_id)
    with folder_built_beside(target, replace=True) as building:
        shutil.copyfile(model_file, building / f"{name}.zip")
        stats = building / name
        stats.mkdir()
        hyperparams = agent.config.entry()
        (stats / "config.yml").write_text(yaml.safe_dump({k: hyperparams[k] for k in sorted(hyperparams)}))
        args = {"algo": "ppo", "env": env_id, "env_kwargs": dict(env_kwargs), "gym_packages": ["dr_bench"],
                "seed": seed}
        (stats / "args.yml").write_text(yaml.safe_dump(args))
        if agent.vec_normalize is not None:
            agent.vec_normalize.save(str(stats / "vecnormalize.pkl"))
    return target

