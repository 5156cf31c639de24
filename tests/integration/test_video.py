"""``dr-bench evaluate MODEL --video out.mp4``: a video of the first episode(s), read back with imageio."""

from __future__ import annotations

import json

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
from conftest import no_gl_for

from dr_bench import HOPPER_ENV_ID
from dr_bench.agents import make_agent
from dr_bench.cli import main
from dr_bench.rollout.evaluation import Evaluator
from dr_bench.rollout.video import VideoObserver


@pytest.fixture
def model(tmp_path):
    """An untrained A2C saved by the kit (its episodes are short: a few dozen frames)."""
    env = gym.make(HOPPER_ENV_ID, backend="pybullet")
    make_agent("a2c", env, seed=0).save(tmp_path / "a2c.zip")
    env.close()
    return tmp_path / "a2c.zip"


def test_evaluate_writes_a_frame_per_step_of_the_first_episodes(backend, model, tmp_path, capsys):
    if no_gl_for(backend):
        pytest.skip("no OpenGL library (libEGL or libOSMesa) for MuJoCo's offscreen renderer")
    video, out = tmp_path / "eval.mp4", tmp_path / "eval.json"
    args = ["evaluate", str(model), "--backend", backend, "--episodes", "1", "--video", str(video), "--out", str(out)]
    assert main(args) == 0
    assert str(video) in capsys.readouterr().out
    length = json.loads(out.read_text())["length_max"]
    frames = iio.imread(video, plugin="FFMPEG")
    assert frames.shape == (length + 1, 480, 480, 3)  # the reset, then one frame per step
    assert np.abs(frames[-1].astype(int) - frames[0]).mean() > 0.5  # the robot moved
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a2c.zip", "eval.json", "eval.mp4"]  # no temp file


def test_episodes_follow_one_another_in_the_video(model, tmp_path):
    evaluator = Evaluator("pybullet", "target", pool_size=3)
    agent_policy = make_agent("a2c", evaluator.envs[0], seed=0)
    try:
        with VideoObserver(tmp_path / "three.mp4", episodes=2) as video:
            result = evaluator.evaluate(lambda obs: agent_policy.act(obs), 3, seed=0, observer=video)
    finally:
        evaluator.close()
    assert video.frames_written == int(result.lengths[:2].sum()) + 2
    assert len(iio.imread(tmp_path / "three.mp4", plugin="FFMPEG")) == video.frames_written


def test_a_failed_evaluation_leaves_no_video(tmp_path):
    evaluator = Evaluator("pybullet", "target", pool_size=1)

    def breaks(obs):
        raise RuntimeError("policy broke")

    try:
        with pytest.raises(RuntimeError, match="policy broke"), VideoObserver(tmp_path / "v.mp4") as video:
            evaluator.evaluate(breaks, 1, seed=0, observer=video)
    finally:
        evaluator.close()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("video, extra, message", [
    ("out.avi", [], "--video must name an .mp4 file"),
    ("folder.mp4", [], "is a folder, not a file"),
    ("out.mp4", ["--video-episodes", "0"], "--video-episodes must be >= 1"),
])
def test_bad_video_arguments_get_one_line_and_exit_2(model, tmp_path, capsys, video, extra, message):
    (tmp_path / "folder.mp4").mkdir()
    before = set(tmp_path.iterdir())
    args = ["evaluate", str(model), "--episodes", "1", "--video", str(tmp_path / video),
            "--out", str(tmp_path / "eval.json"), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert set(tmp_path.iterdir()) == before  # nothing written
