"""Rerun recordings of Hopper rollouts (``.rrd`` files), written and read back without a viewer.

Commands record with ``--rerun FILE.rrd``; any code can do the same without knowing Rerun::

    from dr_bench.recording import EpisodeBuffer, RerunRecorder

    with RerunRecorder("run.rrd") as recorder:          # nothing exists under run.rrd until the end
        for k in range(episodes):
            obs, _ = env.reset(seed=k)
            buffer = EpisodeBuffer.for_env(env, episode=k)   # domain and dt read from the env
            buffer.start(*env.unwrapped.state(), observation=obs)
            done = False
            while not done:
                action = policy(obs)
                obs, reward, terminated, truncated, info = env.step(action)
                buffer.add(action, reward, *env.unwrapped.state(), observation=obs, info=info)
                done = terminated or truncated
            recorder.log_episode(buffer.finish(terminated, truncated), root="episodes")

An evaluation (:class:`dr_bench.rollout.evaluation.Evaluator`) is recorded by its observer
:class:`RecordingObserver`, which does the above for every episode::

    with RerunRecorder("eval.rrd") as recorder:
        evaluator.evaluate(policy, episodes, seed, observer=RecordingObserver(recorder, root="eval"))

``EpisodeBuffer.add`` appends references to Python lists (a few microseconds a step; the arrays are
not copied, so pass ones that are not changed afterwards, as ``env.step`` and ``env.unwrapped.state()``
return); build buffers only when recording is on, e.g. ``recorder = RerunRecorder.open_or_none(path)``
(None without a path) and ``if recorder is not None:`` around the buffer calls, then
``recorder.close()`` in a ``finally`` (or ``close(discard=True)`` on an error). ``log_episode`` only
keeps the :class:`EpisodeLog`; everything is sent when the recorder closes, as columns
(``send_columns``: about a dozen calls per root for the whole run, not one per value), into a
temporary file beside the target that is renamed once Rerun has closed it, so a killed command leaves
no half-written ``.rrd`` under the final name. An exception inside the ``with`` block discards the
recording. A diagnosis logs the same episode numbers under the roots ``real``, ``sim_before`` and
``sim_after`` of one recorder (each root gets its own colour); an ``EpisodeLog`` can also be built
directly from arrays (``EpisodeLog(qpos=..., qvel=..., actions=..., rewards=..., ...)``).

Layout of a recording (``root`` is ``log_episode``'s argument; one recording may hold several roots,
e.g. a diagnosis's ``real``, ``sim_before`` and ``sim_after``):

- timelines ``step`` (sequence), ``sim_time`` (duration, ``step * dt``) and ``episode`` (sequence). The
  episodes of a root follow each other on ``step``: episode k occupies steps ``offset_k .. offset_k +
  T_k``, and the offsets are shared by all roots (each episode gets the room of its longest root), so
  episode k of ``real`` and of ``sim_after`` play at the same time, side by side in the 3D view;
- ``{root}/robot/{torso,thigh,leg,foot}``: one capsule per link (static ``Capsules3D``, sizes from the
  asset), posed every step by a ``Transform3D`` (world frame, z up; planar forward kinematics of qpos);
- ``{root}/qpos`` and ``{root}/qvel`` (6 series each, MuJoCo's order rootx, rootz, rooty, thigh, leg,
  foot), ``{root}/observation`` (11, when recorded), ``{root}/action`` (3, at the step it is applied),
  ``{root}/reward`` and ``{root}/reward_terms/{name}`` (at the step they are received),
  ``{root}/return`` (the running return, 0 at each episode's start): ``Scalars`` in float64, so a
  recording reads back exactly;
- ``{root}/episode_info``: ``AnyValues``, one row per episode at its first step: its domain parameters
  (``domain.NAME``), effects (``effect.NAME.KEY``), return, length, termination, dt and offset, the
  same as JSON for reading back, and ``sha256`` (:meth:`EpisodeLog.sha256` of what is read back, which
  reading checks); ``{root}/domain`` and ``{root}/effects``: static ``AnyValues`` of the
  domain parameters and effects when all the root's episodes share them (the usual case).

Modules: :mod:`~dr_bench.recording.episode` (the arrays and the buffer), :mod:`~dr_bench.recording.writer`
(the recorder and the link geometry it draws), :mod:`~dr_bench.recording.reader` (reading, summary,
comparison) and :mod:`~dr_bench.recording.observer` (recording an evaluation). The overhead of
recording is measured by :func:`dr_bench.perf.recording_speed.benchmark_overhead`.

:func:`read_recording` reads a file back into :class:`RecordedEpisode` objects (per recording, root
and episode) with Rerun's own reader (``rerun.chunk.RrdReader``, which needs only pyarrow);
:func:`compare_recordings` works on them, and :mod:`dr_bench.transitions.recordings` exports them as
transitions. Only rerun-sdk 0.41.0 is
supported: ``.rrd`` files are only readable by neighbouring SDK versions, so the version is pinned.
"""


from dr_bench.recording.episode import (
    ACTION_NAMES, CONTROL_DT, OBSERVATION_NAMES, QPOS_NAMES, QVEL_NAMES, REWARD_TERMS, EpisodeBuffer, EpisodeLog,
    RecordedEpisode,
)
from dr_bench.recording.observer import RecordingObserver
from dr_bench.recording.reader import (
    compare_recordings, read_recording, summarize_recording,
)
from dr_bench.recording.writer import APP_ID, FORMAT, LINKS, RerunRecorder, link_capsules, link_poses

__all__ = [
    "ACTION_NAMES", "APP_ID", "CONTROL_DT", "FORMAT", "LINKS", "OBSERVATION_NAMES", "QPOS_NAMES", "QVEL_NAMES",
    "REWARD_TERMS", "EpisodeBuffer", "EpisodeLog", "RecordedEpisode", "RecordingObserver", "RerunRecorder",
    "compare_recordings", "link_capsules", "link_poses", "read_recording", "summarize_recording",
]
