"""The core install (``pip install -e .``, no extra) holds what the interop the README promises imports:
rl-zoo3's ``enjoy`` (``python -m rl_zoo3.enjoy ... -f RUN/zoo``) imports ``requests`` in
``rl_zoo3/load_from_hub.py``, which neither rl-zoo3 nor anything it requires declares.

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

ROOT = Path(__file__).resolve().parents[2]
#: the modules of rl-zoo3 that ``python -m rl_zoo3.enjoy`` imports at their top
ENJOY_MODULES = ("rl_zoo3.enjoy", "rl_zoo3.load_from_hub")


def _name(text: str) -> str:
    return re.sub(r"[-_.]+", "-", text).lower()


def _core_closure() -> set[str]:
    """Every distribution the core dependencies bring, following each one's own (non-extra) requirements."""
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    todo, seen = [Requirement(text) for text in declared], set()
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
    """The file of ``module``, a submodule of an installed package, found without importing the package
    (``find_spec`` of a submodule imports its parent)."""
    package, *parts = module.split(".")
    folder = Path(importlib.util.find_spec(package).submodule_search_locations[0])
    return folder.joinpath(*parts).with_suffix(".py")


def _third_party_imports(module: str) -> set[str]:
    """Top-level names ``module``'s source imports at its top level (not the standard library)."""
    tree = ast.parse(_source(module).read_text())
    names = {alias.name.split(".")[0] for node in tree.body if isinstance(node, ast.Import) for alias in node.names}
    names |= {node.module.split(".")[0] for node in tree.body
              if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module}
    return {n for n in names if n not in sys.stdlib_module_names}


def test_the_core_install_holds_every_package_rl_zoo3_enjoy_imports():
    if importlib.util.find_spec("rl_zoo3") is None:
        pytest.skip("rl_zoo3 is not installed")
    distributions = metadata.packages_distributions()
    closure = _core_closure()
    assert "rl-zoo3" in closure
    missing = sorted(f"{name} ({module})" for module in ENJOY_MODULES for name in _third_party_imports(module)
                     if not {_name(d) for d in distributions.get(name, [name])} & closure)
    assert not missing, f"imported by rl-zoo3's enjoy, brought by no core dependency: {missing}"
