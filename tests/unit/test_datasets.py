"""Minari datasets without physics: ids told from paths, where a dataset goes, and synthetic transitions
(with and without the full state) that come back from Minari identical."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dr_bench.transitions.datasets import is_dataset_id, load_transitions, minari_target, write_minari
from dr_bench.transitions.npz import validate


@pytest.fixture(autouse=True)
def datasets_root(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


def synthetic(lengths=(5, 3, 4), state=True, meta=None):
    """Episodes of random rows, each continuous (a row's next observation is the following row's)."""
    rng = np.random.default_rng(0)
    parts = {k: [] for k in ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts",
                             "infos/qpos", "infos/qvel", "infos/next_qpos", "infos/next_qvel")}
    for i, t in enumerate(lengths):
        obs, qpos, qvel = rng.normal(size=(t + 1, 11)), rng.normal(size=(t + 1, 6)), rng.normal(size=(t + 1, 6))
        ends = np.zeros(t, dtype=bool)
        ends[-1] = True
        for key, value in (("observations", obs[:-1]), ("next_observations", obs[1:]), ("actions", rng.uniform(-1, 1, (t, 3))),
                           ("rewards", rng.normal(size=t)), ("terminals", ends & (i % 2 == 0)), ("timeouts", ends & (i > 0)),
                           ("infos/qpos", qpos[:-1]), ("infos/next_qpos", qpos[1:]),
                           ("infos/qvel", qvel[:-1]), ("infos/next_qvel", qvel[1:])):
            parts[key].append(value)
    arrays = {k: np.concatenate(v) for k, v in parts.items() if state or not k.startswith("infos/")}
    return validate({**arrays, "meta": np.array(json.dumps(meta or {"source": "test", "reset_seeds": [3, None, 9]}))})


def test_ids_are_told_from_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "here-v0").mkdir()
    for text in ("name-v0", "ns/name-v12", "a/b/c_d-v1"):
        assert is_dataset_id(text), text
    for text in ("name", "ns/name", "./ns/name-v0", "/abs/name-v0", "~/name-v0", "real.npz", "here-v0"):
        assert not is_dataset_id(text), text


def test_where_a_dataset_goes(tmp_path, datasets_root):
    assert minari_target("ns/run-v2") == (datasets_root / "ns" / "run-v2", "ns/run-v2")
    assert minari_target(tmp_path / "my data") == (tmp_path / "my data", "my_data-v0")
    assert minari_target(tmp_path / "run-v4") == (tmp_path / "run-v4", "run-v4")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(ValueError, match="already exists"):
        minari_target(tmp_path / "full")


@pytest.mark.parametrize("state", [True, False])
def test_synthetic_transitions_come_back_identical(state, tmp_path):
    data = synthetic(state=state)
    folder, _ = write_minari(tmp_path / "ds", data)
    back = load_transitions(folder)
    assert back.has_state is state and back.meta == data.meta
    for key, value in data.arrays().items():
        np.testing.assert_array_equal(back.arrays()[key], value, err_msg=key)
    assert back.arrays().keys() == data.arrays().keys()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_a_failed_write_leaves_nothing(tmp_path, datasets_root, monkeypatch):
    import dr_bench.transitions.datasets as datasets

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(datasets, "_episode_buffers", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_minari("ns/deep/run-v0", synthetic())
    assert not datasets_root.exists() or not any(datasets_root.rglob("*"))
