"""Calibration: identify domain parameters (by default the four masses) from real transitions.

The distance (as the seed report's DROID): the 1-D Wasserstein distance of each dimension of the data,
standardized by the *real* data's mean and std, summed over the dimensions. The exact multivariate
distance is dominated by sampling noise at these sample sizes: in d dimensions the empirical distance converges
only as n^(-1/d) (Weed and Bach 2019, Bernoulli 25(4A)), against n^(-1/2) for each 1-D one.

Two ways to get the simulated data for a candidate parameter set (``mode``):

``rollout``
    run the policy in the simulator with the candidate parameters, as the seed report's DROID does, and
    compare the (observation, action) distributions: 11 + 3 dimensions. Common random numbers: every
    candidate gets the same reset seeds and the same policy noise, so the finite-difference gradient
    measures the parameters, not the noise. The simulated episodes use their own seeds
    (``ROLLOUT_SEED_BASE + 1000 * seed + k``), not the real file's, because a real robot shares none.
    On an engine with batched rollouts (MuJoCo) all episodes of all candidates step in lockstep: one
    :meth:`dr_bench.rollout.replay.Replayer.rollout_many` call and one batched policy call per control step.
``replay``
    reset the simulator to each real state, apply the real action for one control step (``frame_skip``
    physics steps) and compare the predicted next observations with the real ones. Observations and
    actions are then the real ones by construction (their distance is zero), so the dimensions compared
    are the 11 of the one-step change ``next_observation - observation``, standardized by the real
    change's spread: that spread is 10-100 times smaller than the spread of the observation itself, so
    a mass error moves every dimension by many of its own standard deviations, where standardizing the
    next observation itself would drown it in the state distribution. All candidates of one iteration
    (or one CMA-ES generation) go to one :meth:`dr_bench.rollout.replay.Replayer.predict_many` call
    (on MuJoCo a single ``mujoco.rollout`` call over a list of models). A file without the
    full state is replayed from :func:`dr_bench.envs.hopper.observation_to_state`. Both engines replay
    their own data exactly (PyBullet's backend re-syncs its armature rotors at each control step, so
    (qpos, qvel) is the whole state).

Two optimisers behind :func:`calibrate` (``method``):

``droid``
    the seed report's Algorithm 3: start at the source parameters; each of ``iterations`` iterations,
    for every parameter, perturb it by the probe step, collect simulated data, compute the distance,
    take the finite-difference gradient, update ``theta -= lr * grad`` and clip to [0.01, 10]. The
    gradient of all parameters is taken at the same iterate (then all are updated). Central
    differences by default (two probes per parameter): the summed 1-D Wasserstein distance is
    V-shaped around its minimum (|shift| for a pure shift), so a forward difference keeps a gradient
    of full size at the optimum and fixed-step descent rattles around it, while a central difference
    within one probe step of the optimum is proportional to the error and the iterate settles.
    ``difference="forward"`` (one probe per parameter plus the nominal) is offered too.
``cmaes``
    CMA-ES (package ``cma``) over the same distance, in coordinates relative to the start values,
    one generation evaluated as one batch; the result is the final mean of the search distribution.

Cost is counted in physics steps (``sim_steps``; one control step is ``frame_skip`` = 4 of them).

Modules: :mod:`.distance` (the distance), :mod:`dr_bench.calibration_settings`, :mod:`.objectives`
(replay and rollout, on :mod:`dr_bench.rollout.replay`), :mod:`.optimizers` (DROID, CMA-ES), :mod:`.calibrate`
(the entry point). The replay speed measurement (``dr-bench calibrate --bench``) is
:mod:`dr_bench.perf.calibration_speed`.
"""


from dr_bench.calibration.calibrate import DEFAULT_PARAMETERS, METHODS, MODES, CalibrationResult, calibrate
from dr_bench.calibration.distance import WassersteinDistance, wasserstein_1d
from dr_bench.calibration.objectives import ROLLOUT_SEED_BASE, Objective, ReplayObjective, RolloutObjective
from dr_bench.calibration.optimizers import CLIP
from dr_bench.calibration_settings import CalibrationSettings
from dr_bench.envs.hopper import FRAME_SKIP

__all__ = [
    "CLIP",
    "DEFAULT_PARAMETERS",
    "FRAME_SKIP",
    "METHODS",
    "MODES",
    "ROLLOUT_SEED_BASE",
    "CalibrationResult",
    "CalibrationSettings",
    "Objective",
    "ReplayObjective",
    "RolloutObjective",
    "WassersteinDistance",
    "calibrate",
    "wasserstein_1d",
]
