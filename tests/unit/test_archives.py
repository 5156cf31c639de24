"""dr_bench.archives: what a zip or .npz declares is checked before anything is inflated, and every
damaged archive is one ValueError naming the file."""

from __future__ import annotations

import io
import re
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from hostile_archives import (
    bomb, bomb_npz, corrupt_deflate_npz, deflated, lying_npz, method_npz, npy, npy_header, raw_zip, rezipped,
    transitions_members, with_box_shape,
)
from stable_baselines3 import PPO

import dr_bench  # noqa: F401  (registers dr_bench/Hopper-v0)
from dr_bench.agents import load_agent, make_agent
from dr_bench.archives import JSON_LIMIT, LIMIT_VARIABLE, MAX_SPACE_SIZE, ArchiveError, read_npz
from dr_bench.transitions.npz import read_transitions


@pytest.mark.parametrize("make, words", [
    (bomb_npz, r"it would inflate to 1\.5 GB, more than the 4\d\.\d MB a transitions file of 1\.\d MB may"),
    (lying_npz, r"its array 'observations\.npy' declares shape \(1000000000000, 11\) of float64 \(88\.0 TB\), "
                "more than the 64 bytes its member holds"),
    (corrupt_deflate_npz, r"it is corrupt \(member 'observations\.npy': error: Error -3 while decompressing data"),
    (method_npz, r"it uses compression method 6 \(member 'observations\.npy'\), which cannot be read"),
])
def test_a_hostile_transitions_file_is_one_error_naming_it(tmp_path, make, words):
    path = tmp_path / "hostile.npz"
    path.write_bytes(make())
    with pytest.raises(ValueError) as info:
        read_transitions(path)
    message = str(info.value)
    assert message.startswith(f"{path}: not a readable .npz transitions file: ") and "\n" not in message
    assert re.search(words, message), message


def test_the_limit_can_be_raised_for_a_file_one_trusts(tmp_path, monkeypatch):
    rows = (64 << 20) // 88  # 64 MiB of observations in a file of about 70 kB
    path = tmp_path / "zeros.npz"
    path.write_bytes(raw_zip([bomb("observations.npy", npy_header((rows, 11)), rows * 88),
                              *(deflated(n, d) for n, d in transitions_members().items() if n != "observations.npy")]))
    with pytest.raises(ValueError, match=f"set {LIMIT_VARIABLE} to a number of GiB"):
        read_transitions(path)
    monkeypatch.setenv(LIMIT_VARIABLE, "1")
    with pytest.raises(ValueError, match=f"'actions' has 4 rows but 'observations' has {rows}"):
        read_transitions(path)  # read whole, then checked as usual
    monkeypatch.setenv(LIMIT_VARIABLE, "lots")
    with pytest.raises(ValueError, match=f"{LIMIT_VARIABLE} must be a positive number of GiB, got 'lots'"):
        read_transitions(path)


def test_good_npz_files_read_as_numpy_reads_them():
    arrays = {"a": np.arange(12.0).reshape(3, 4), "f": np.asfortranarray(np.ones((2, 3), np.float32)),
              "b": np.array([True, False]), "s": np.array('{"x": 1}'), "e": np.zeros((0, 11))}
    for save in (np.savez, np.savez_compressed):
        buffer = io.BytesIO()
        save(buffer, **arrays)
        read = read_npz(buffer.getvalue(), "transitions")
        assert list(read) == list(arrays)
        for key, value in arrays.items():
            assert read[key].dtype == value.dtype and np.array_equal(read[key], value)


def test_arrays_of_python_objects_and_encrypted_members_are_refused():
    objects = raw_zip([deflated("o.npy", npy_header((2,), "|O") + bytes(16))])
    with pytest.raises(ArchiveError, match="holds Python objects in 'o.npy'"):
        read_npz(objects, "transitions")
    entry = deflated("a.npy", npy(np.zeros(3)))
    data = bytearray(raw_zip([entry]))
    data[6] |= 1  # the local header's flag: encrypted
    central = data.rindex(b"PK\x01\x02")
    data[central + 8] |= 1
    with pytest.raises(ArchiveError, match="is encrypted"):
        read_npz(bytes(data), "transitions")


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, bytes]:
    """A dr-bench REINFORCE model and a plain SB3 PPO zip, as bytes."""
    env = gym.make("dr_bench/Hopper-v0")
    plain = io.BytesIO()
    PPO("MlpPolicy", env, n_steps=64, batch_size=32, device="cpu").save(plain)
    kit = tmp_path_factory.mktemp("models") / "kit.zip"
    make_agent("reinforce", env).save(kit)
    return {"kit": kit.read_bytes(), "plain": plain.getvalue()}


@pytest.mark.parametrize("name, hostile, words", [
    ("kit", lambda m: rezipped(m, add=[bomb("padding.bin", b"", 1_500_000_000)]), r"would inflate to 1\.5 GB"),
    ("plain", lambda m: rezipped(m, add=[bomb("extra.pth", b"", 1_500_000_000)]), r"would inflate to 1\.5 GB"),
    ("plain", lambda m: rezipped(m, {"data": zipfile.ZipFile(io.BytesIO(m)).read("data") + b" " * 2 * JSON_LIMIT}),
     r"its data would inflate to 16\.8 MB, more than the 8\.4 MB a JSON member may"),
    ("plain", lambda m: rezipped(m, {"policy.pth": raw_zip([bomb("archive/data/0", b"", 200_000_000)])}),
     r"would inflate to 200\.0 MB, more than the 33\.6 MB a model file of \d+\.\d kB may"),  # the .pth's own zip
    ("plain", lambda m: with_box_shape(m, "observation_space", [10**10]),
     rf"declares a space of shape \(10000000000,\), more than the {MAX_SPACE_SIZE} numbers"),
    ("plain", lambda m: with_box_shape(m, "action_space", [-3]), r"declares a space of shape \(-3,\)"),
])
def test_a_hostile_model_is_one_error_naming_it(tmp_path, models, name, hostile, words):
    path = tmp_path / "model.zip"
    path.write_bytes(hostile(models[name]))
    with pytest.raises(ValueError) as info:
        load_agent(path)
    message = str(info.value)
    assert message.startswith(f"cannot load model: '{path}' ") and "\n" not in message
    assert re.search(words, message), message
