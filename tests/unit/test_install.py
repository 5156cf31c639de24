"""The core install (``pip install -e .``, no extra) holds what the interop the README promises imports:
rl-zoo3's ``enjoy`` (``python -m rl_zoo3.enjoy ... -f RUN/zoo``) imports ``requests`` in
``rl_zoo3/load_from_hub.py``, which neither rl-zoo3 nor anything it requires declares. What only an optional
feature needs is an extra the core leaves out, the ``test`` extra installs them all, and a feature whose extra
is missing says so in one line, having written nothing.

rl-zoo3 is read, never imported: importing it replaces Gymnasium's TimeLimit process-wide with one that does
not truncate an episode that terminates on its last step (``rl_zoo3/gym_patches.py``), which changes every
later test's single env in this process."""

from __future__ import annotations

import ast
import importlib.util
import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from dr_bench.cli import main
from dr_bench.recording import RerunRecorder, read_recording, reader, writer

ROOT = Path(__file__).resolve().parents[2]
#: the modules of rl-zoo3 that ``python -m rl_zoo3.enjoy`` imports at their top
ENJOY_MODULES = ("rl_zoo3.enjoy", "rl_zoo3.load_from_hub")


def _name(text: str) -> str:
    return re.sub(r"[-_.]+", "-", text).lower()


PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _extra(name: str) -> set[str]:
    return {_name(Requirement(text).name) for text in PROJECT["optional-dependencies"][name]}


def _core_closure() -> set[str]:
    """Every distribution the core dependencies bring, following each one's own (non-extra) requirements."""
    todo, seen = [Requirement(text) for text in PROJECT["dependencies"]], set()
    while todo:
        requirement = todo.pop()
        if requirement.marker is not None and not requirement.marker.evaluate({"extra": ""}):
            continue
        name = _name(requirement.name)
        if name in seen:
            continue
        seen.add(name)
        try:
            todo += [Requirement(text) for text in metadata.requires(requirement.name) or []]
        except metadata.PackageNotFoundError:
            pass  # not installed here: its own requirements are unknown
    return seen


def _source(module: str) -> Path:
    """The file of a submodule, found without importing its package: ``find_spec("rl_zoo3.enjoy")`` would
    import rl_zoo3, which patches Gymnasium's TimeLimit for every later test in the process."""
    package, _, name = module.partition(".")
    folder = Path(next(iter(importlib.util.find_spec(package).submodule_search_locations)))
    return folder / f"{name.replace('.', '/')}.py"


def _third_party_imports(module: str) -> set[str]:
    """Top-level names ``module``'s source imports at its top level (not the standard library)."""
    tree = ast.parse(_source(module).read_text())
    names = {alias.name.split(".")[0] for node in tree.body if isinstance(node, ast.Import) for alias in node.names}
    names |= {node.module.split(".")[0] for node in tree.body
              if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module}
    return {n for n in names if n not in sys.stdlib_module_names}


def test_the_core_install_holds_every_package_rl_zoo3_enjoy_imports():
    if importlib.util.find_spec("rl_zoo3") is None:  # found, not imported (see _source)
        pytest.skip("rl_zoo3 is not installed")
    distributions = metadata.packages_distributions()
    closure = _core_closure()
    assert "rl-zoo3" in closure
    missing = sorted(f"{name} ({module})" for module in ENJOY_MODULES for name in _third_party_imports(module)
                     if not {_name(d) for d in distributions.get(name, [name])} & closure)
    assert not missing, f"imported by rl-zoo3's enjoy, brought by no core dependency: {missing}"


def test_the_core_install_leaves_the_recordings_sdk_to_its_extra():
    closure = _core_closure()
    assert not {"rerun-sdk", "pyarrow"} & closure, "the Rerun SDK (and the pyarrow it brings) is the rerun extra's"
    assert _extra("rerun") == {"rerun-sdk"}


def test_the_test_extra_installs_every_other_extra_but_ray():
    """CI installs ``.[test,ray]``: with ``test`` alone every other extra's feature is tested."""
    others = set(PROJECT["optional-dependencies"]) - {"test", "ray"}
    missing = {extra: sorted(_extra(extra) - _extra("test")) for extra in others if _extra(extra) - _extra("test")}
    assert not missing, missing


@pytest.mark.parametrize("argv, feature", [
    (["train", "--algo", "a2c", "--episodes", "1", "--out", "{tmp}/run", "--rerun", "{tmp}/a.rrd"],
     "dr-bench train --rerun"),
    (["evaluate", "{tmp}/model.zip", "--rerun", "{tmp}/a.rrd"], "dr-bench evaluate --rerun"),
    (["collect", "--out", "{tmp}/real.npz", "--rerun", "{tmp}/a.rrd"], "dr-bench collect --rerun"),
    (["diagnose", "{tmp}/real.npz", "--out", "{tmp}/report.json", "--rerun", "{tmp}/a.rrd"],
     "dr-bench diagnose --rerun"),
    (["benchmark", "--out", "{tmp}/bench", "--rerun"], "dr-bench benchmark --rerun"),
    (["inspect", "{tmp}/a.rrd"], "dr-bench inspect"),
    (["perf", "recording", "{tmp}/model.zip", "--out", "{tmp}/recording.json"], "dr-bench perf recording"),
])
def test_a_feature_without_its_extra_says_so_in_one_line_and_writes_nothing(argv, feature, tmp_path, monkeypatch,
                                                                            capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)  # as if not installed: not found, not importable
    assert main([arg.format(tmp=tmp_path) for arg in argv]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"dr-bench: error: {feature} needs the rerun extra: pip install 'dr-bench[rerun]'"]
    assert not any(tmp_path.iterdir())


def test_the_recording_modules_without_the_extra_say_so(tmp_path, monkeypatch):
    monkeypatch.setattr(writer, "rr", None)
    monkeypatch.setattr(reader, "RrdReader", None)
    with pytest.raises(ValueError, match=r"writing a Rerun recording \(.rrd\) needs the rerun extra: pip install"):
        RerunRecorder(tmp_path / "a.rrd")
    with pytest.raises(ValueError, match=r"reading a Rerun recording \(.rrd\) needs the rerun extra: pip install"):
        read_recording(tmp_path / "a.rrd")
