"""A training run's logs, in Stable-Baselines3's formats, in the run folder's ``logs/``::

    progress.csv               SB3's CSV logger: one row per dump (PPO: per rollout; REINFORCE and A2C: per
                               finished training episode), SB3's scalar names (train/policy_loss,
                               rollout/ep_rew_mean, time/total_timesteps, ...)
    monitor.csv                SB3's Monitor format: a ``#{json}`` header line, then r,l,t for every
                               training episode the agent counts (t: the run's wall seconds)
    events.out.tfevents.*      the same scalars for TensorBoard, when tensorboard is installed

A resumed run keeps the rows up to its checkpoint and appends after them; the rows the killed process
wrote past its checkpoint are dropped, since the resumed run trains that stretch again. TensorBoard's
event files are not cut: a resumed run adds its own file, so TensorBoard shows that stretch twice. The
kit's agents start their rollout/ep_*_mean window (the last 100 episodes) afresh at a resume.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import shutil
import time
from pathlib import Path

from stable_baselines3.common.logger import CSVOutputFormat, KVWriter, Logger, TensorBoardOutputFormat
from stable_baselines3.common.monitor import ResultsWriter

from dr_bench.agents import TrainingProgress
from dr_bench.io import atomic_write_text

LOGS_FOLDER = "logs"
PROGRESS_CSV = "progress.csv"
MONITOR_CSV = "monitor.csv"
TIMESTEPS_KEY = "time/total_timesteps"  # the column that places a progress.csv row in the run (SB3's name)
MONITOR_FIELDS = "r,l,t"


def tensorboard_available() -> bool:
    """Whether SB3's TensorBoardOutputFormat can run (it needs the tensorboard package)."""
    return importlib.util.find_spec("tensorboard") is not None


class _ContinuedCSV(CSVOutputFormat):
    """SB3's CSV output that goes on from the rows already in its file (SB3's opens it 'w+', truncating)."""

    def __init__(self, filename: str) -> None:
        if not os.path.exists(filename):
            super().__init__(filename)
            return
        self.file = open(filename, "r+")  # noqa: SIM115 - closed by CSVOutputFormat.close
        header = self.file.readline().rstrip("\n")
        self.keys = header.split(",") if header else []
        self.file.seek(0, os.SEEK_END)
        self.separator, self.quotechar = ",", '"'


def _progress_rows_up_to(text: str, timesteps: int) -> str:
    """progress.csv without its rows past ``timesteps`` (total_timesteps column)."""
    lines = text.splitlines(keepends=True)
    if not lines:
        return ""
    header = next(csv.reader([lines[0]]))
    if TIMESTEPS_KEY not in header:
        return lines[0]
    column = header.index(TIMESTEPS_KEY)
    kept = [lines[0]]
    for line in lines[1:]:
        values = next(csv.reader([line]), [])
        if column < len(values) and values[column] and float(values[column]) <= timesteps:
            kept.append(line)
    return "".join(kept)


def _monitor_rows_up_to(text: str, episodes: int) -> str | None:
    """monitor.csv with its first ``episodes`` episodes; None when the file is not in Monitor's format."""
    lines = text.splitlines(keepends=True)
    if len(lines) < 2 or not lines[0].startswith("#") or lines[1].strip() != MONITOR_FIELDS:
        return None
    return "".join(lines[: 2 + episodes])


class RunLogs:
    """The SB3 logger and the episode monitor of one training run (see the module docstring).

    ``resume_at``: (episodes, timesteps) of the checkpoint a resumed run starts from; None starts the
    logs over."""

    def __init__(self, folder: str | Path, env_id: str, resume_at: tuple[int, int] | None = None) -> None:
        self.folder = Path(folder)
        progress, monitor = self.folder / PROGRESS_CSV, self.folder / MONITOR_CSV
        continue_monitor = False
        if resume_at is None:
            shutil.rmtree(self.folder, ignore_errors=True)  # a run started over: its old logs go too
        else:
            episodes, timesteps = resume_at
            if progress.exists():
                atomic_write_text(progress, _progress_rows_up_to(progress.read_text(), timesteps))
            if monitor.exists():
                kept = _monitor_rows_up_to(monitor.read_text(), episodes)
                if kept is not None:
                    atomic_write_text(monitor, kept)
                    continue_monitor = True
        self.folder.mkdir(parents=True, exist_ok=True)
        formats: list[KVWriter] = [_ContinuedCSV(str(progress))]
        if tensorboard_available():
            formats.append(TensorBoardOutputFormat(str(self.folder)))
        self.logger = Logger(folder=str(self.folder), output_formats=formats)
        self._monitor = ResultsWriter(str(monitor), header={"t_start": time.time(), "env_id": env_id},
                                      override_existing=not continue_monitor)

    def episode(self, progress: TrainingProgress, wall_seconds: float) -> None:
        """One monitor row for a finished training episode."""
        self._monitor.write_row({"r": round(progress.episode_return, 6), "l": progress.episode_length,
                                 "t": round(wall_seconds, 6)})

    def close(self) -> None:
        self.logger.close()
        self._monitor.close()
