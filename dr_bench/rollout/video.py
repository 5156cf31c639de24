"""Videos of evaluation episodes: an :class:`EpisodeObserver` that draws the env (``env.render()``, its
rgb_array mode) at every reset and step of the first episodes and writes them, one after the other, to an
MP4 file (H.264) through imageio-ffmpeg, imageio's ffmpeg backend, which ships the ffmpeg binary.

The video is written to a temporary file beside its path and renamed onto it only when the evaluation
ends well, so a failed or interrupted one leaves nothing. Episodes of an evaluation run interleaved: the
first unfinished one is streamed to the file, the frames of later ones wait in memory for their turn
(width x height x 3 bytes a frame).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import imageio_ffmpeg
import numpy as np

from dr_bench.io import check_output_file, temp_file_beside
from dr_bench.rollout.evaluation import EpisodeObserver

VIDEO_SUFFIX = ".mp4"


def check_video_path(path: str | Path, what: str = "video file") -> Path:
    """A writable ``.mp4`` path that is not a folder; ValueError naming it otherwise. Writes nothing."""
    path = Path(path)
    if path.suffix.lower() != VIDEO_SUFFIX:
        raise ValueError(f"{what} must name an {VIDEO_SUFFIX} file, got {path}")
    return check_output_file(path, what)


class VideoObserver(EpisodeObserver):
    """Frames of episodes 0..``episodes``-1 of an evaluation, in that order, to ``path`` (MP4, H.264).

    Use as a context manager around ``evaluator.evaluate(..., observer=video)``: the file appears on a
    clean exit only. The frame rate is the env's ``metadata["render_fps"]`` (one frame per control step)."""

    def __init__(self, path: str | Path, episodes: int = 1) -> None:
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"video episodes must be a positive integer, got {episodes!r}")
        self.path = check_video_path(path)
        self.episodes = episodes
        self.frames_written = 0
        self._tmp: Path | None = None
        self._writer: Any = None
        self._streaming = 0  # the episode whose frames go straight to the file
        self._waiting: dict[int, list[np.ndarray]] = {}
        self._ended: set[int] = set()

    def __enter__(self) -> VideoObserver:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(keep=exc_type is None)

    def on_reset(self, episode: int, env: gym.Env, observation: np.ndarray, reset_seed: int) -> None:
        self._frame(episode, env)

    def on_step(self, episode: int, env: gym.Env, action: np.ndarray, observation: np.ndarray, reward: float,
                terminated: bool, truncated: bool, info: Mapping[str, Any]) -> None:
        self._frame(episode, env)

    def on_end(self, episode: int, env: gym.Env, terminated: bool, truncated: bool) -> None:
        if episode >= self.episodes:
            return
        self._ended.add(episode)
        while self._streaming in self._ended:  # the next episode's waiting frames go out, then it streams
            self._streaming += 1
            for frame in self._waiting.pop(self._streaming, []):
                self._write(frame)

    def _frame(self, episode: int, env: gym.Env) -> None:
        if episode >= self.episodes:
            return
        frame = env.render()
        if self._writer is None:
            self._open(env, frame)
        if episode == self._streaming:
            self._write(frame)
        else:
            self._waiting.setdefault(episode, []).append(frame)

    def _open(self, env: gym.Env, frame: np.ndarray | None) -> None:
        if frame is None or np.ndim(frame) != 3:
            raise ValueError("the env draws no rgb_array frames; make it with render_mode='rgb_array'")
        height, width = frame.shape[:2]
        if width % 2 or height % 2:  # H.264's yuv420p needs even sizes
            raise ValueError(f"video frames need an even width and height, got {width}x{height}")
        self._tmp = temp_file_beside(self.path)
        # ffmpeg picks the container from the name; the temporary file's is not .mp4, so say it.
        writer = imageio_ffmpeg.write_frames(str(self._tmp), (width, height), fps=env.metadata["render_fps"],
                                             codec="libx264", macro_block_size=2, output_params=["-f", "mp4"],
                                             ffmpeg_log_level="error")
        try:
            writer.send(None)  # starts ffmpeg
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        self._writer = writer

    def _write(self, frame: np.ndarray) -> None:
        self._writer.send(np.ascontiguousarray(frame, dtype=np.uint8))
        self.frames_written += 1

    def close(self, keep: bool = True) -> None:
        """Finish the file and rename it onto ``path`` (``keep``), or remove it."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.close()
            if keep:
                if self._waiting:
                    raise ValueError(f"episodes {sorted(self._waiting)} of the video never ended")
                os.replace(self._tmp, self.path)
        finally:
            if self._tmp is not None:
                self._tmp.unlink(missing_ok=True)
