"""The names the kit's parts go by, and the few constants their descriptions state, as pure data.

Nothing here loads torch, an engine or SciPy: the command line builds its options, choices and help from
these before a command runs (``dr-bench --help`` answers at once), and the modules that implement each part
import their names from here, so that each name is defined once.
"""

from __future__ import annotations

#: the learning algorithms, in name order (:data:`dr_bench.agents.AGENTS` maps each to its class)
ALGORITHMS = ("a2c", "ppo", "reinforce")

#: PPO's hyperparameter presets: name -> its entry in the kit's ``dr_bench/agents/hyperparams/ppo.yml``
PPO_PRESETS = {"zoo": "dr_bench/Hopper-v0", "many-env": "dr_bench/Hopper-v0-many-env",
               "many-env-lin": "dr_bench/Hopper-v0-many-env-lin",
               "many-env-lin-64": "dr_bench/Hopper-v0-many-env-lin-64"}
#: the preset of a run with many envs that names none. A preset's name always means the same entry: a
#: results folder records the name, so changing an entry would change what a resumed grid trains.
MANY_ENV_DEFAULT = "many-env-lin"

#: training episodes between two evaluations of a run unless told (the seed report's K)
EVAL_EVERY_EPISODES = 100
#: deterministic episodes of one evaluation unless told (the seed report's E)
EVAL_EPISODES = 50
#: an episode's time limit in control steps, as Gymnasium's Hopper has it
MAX_EPISODE_STEPS = 1000
#: the policies that need no model (:class:`dr_bench.rollout.collection.RandomPolicy`): i.i.d. uniform, AR(1)
BUILTIN_POLICIES = ("random", "smooth")

#: calibration methods and modes (:func:`dr_bench.calibration.calibrate`)
CALIBRATION_METHODS = ("droid", "cmaes")
CALIBRATION_MODES = ("replay", "rollout")
#: which of DROID's iterates is its result (``CalibrationSettings.result``)
DROID_RESULTS = ("best", "last", "average")

#: the share of the budget at the end of training whose evaluations make a run's primary score
LATE_SHARE = 0.2
#: how a finished run is scored (:mod:`dr_bench.experiments.scores`)
PRIMARY_SCORE = "late"
SCORES = ("late", "final")
SCORE_DESCRIPTIONS = {
    "late": f"mean return over the evaluations in the last {100 * LATE_SHARE:.0f} % of training",
    "final": "return of the final evaluation",
}

#: the sim-to-real scenarios (:data:`dr_bench.domain.scenarios.SCENARIOS` defines each)
SCENARIO_NAMES = ("seed", "multi")

#: where an experiment's runs execute (:mod:`dr_bench.experiments.executors`)
EXECUTORS = ("local", "ray")

__all__ = ["ALGORITHMS", "BUILTIN_POLICIES", "CALIBRATION_METHODS", "CALIBRATION_MODES", "DROID_RESULTS", "EVAL_EPISODES", "EVAL_EVERY_EPISODES",
           "EXECUTORS", "LATE_SHARE", "MANY_ENV_DEFAULT", "MAX_EPISODE_STEPS", "PPO_PRESETS", "PRIMARY_SCORE",
           "SCENARIO_NAMES", "SCORES", "SCORE_DESCRIPTIONS"]
