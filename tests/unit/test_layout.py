"""The shape of the code: imports flow one way, through layers, with no cycles (imports inside functions
count), ``backends`` never imports ``dr_bench``, and no core module knows the command line or a learner
it should not.

Layers, top to bottom (a module imports its own layer or those below it):

    cli -> experiments, perf -> training, calibration, diagnosis -> rollout, recording, transitions
        -> agents, envs, domain, io, provenance -> backends
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("backends", "dr_bench")

#: module prefix -> layer (the longest matching prefix decides)
LAYERS = {
    "backends": 0,
    "dr_bench": 1, "dr_bench.io": 1, "dr_bench.provenance": 1, "dr_bench.domain": 1, "dr_bench.envs": 1,
    "dr_bench.agents": 1,
    "dr_bench.rollout": 2, "dr_bench.recording": 2, "dr_bench.transitions": 2,
    "dr_bench.training": 3, "dr_bench.calibration": 3, "dr_bench.diagnosis": 3,
    "dr_bench.experiments": 4, "dr_bench.perf": 4,
    "dr_bench.cli": 5, "dr_bench.__main__": 5,
}
#: third-party packages a layer must not import (what it must not know about)
FORBIDDEN = {
    "dr_bench.envs": ("stable_baselines3", "torch", "argparse"),
    "dr_bench.domain": ("stable_baselines3", "torch", "argparse", "mujoco", "pybullet"),
}
#: optional extras, imported where they are used so that the kit runs without them
OPTIONAL = ("ray", "optuna", "rliable", "minari", "tensorboard", "imageio", "imageio_ffmpeg",
            "grpc")  # Ray's, to ask a cluster whether it takes a client without a token


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


MODULES = _modules()


def _imports(path: Path) -> list[tuple[str, bool, int]]:
    """(imported module, inside a function?, line) for every import in the file."""
    tree = ast.parse(path.read_text())
    found: list[tuple[str, bool, int]] = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((alias.name, nested, child.lineno) for alias in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                found.append((child.module, nested, child.lineno))
                for alias in child.names:  # "from pkg import module"
                    if f"{child.module}.{alias.name}" in MODULES:
                        found.append((f"{child.module}.{alias.name}", nested, child.lineno))
            visit(child, inner)

    visit(tree, False)
    return found


def _internal(name: str) -> str | None:
    """The kit's module an import names (or the package it falls in), None for third-party ones."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _layer(module: str) -> int:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


GRAPH = {m: sorted({t for name, _, _ in _imports(p) if (t := _internal(name)) and t != m}) for m, p in MODULES.items()}


def test_backends_never_import_dr_bench():
    bad = [f"{m} imports {t}" for m, targets in GRAPH.items() if m.startswith("backends") for t in targets
           if t.startswith("dr_bench")]
    assert not bad, bad


def test_no_import_cycles():
    colour: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(m: str) -> None:
        colour[m] = 1
        stack.append(m)
        for t in GRAPH[m]:
            if t.startswith(m + "."):  # a package importing its own submodules (its face) is not a cycle
                continue
            if colour.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in colour:
                visit(t)
        stack.pop()
        colour[m] = 2

    for m in sorted(GRAPH):
        if m not in colour:
            visit(m)
    assert not cycles, [" -> ".join(c) for c in cycles]


def test_imports_flow_down_the_layers():
    bad = []
    for m, targets in GRAPH.items():
        for t in targets:
            if t.startswith(m + ".") or m == "dr_bench":  # package faces re-export what is below them
                continue
            if _layer(t) > _layer(m):
                bad.append(f"{m} (layer {_layer(m)}) imports {t} (layer {_layer(t)})")
    assert not bad, bad


def test_no_core_module_knows_the_command_line():
    entry_points = ("dr_bench.cli", "dr_bench.__main__")  # python -m dr_bench runs the command line
    bad = [f"{m} imports {t}" for m, targets in GRAPH.items() if not m.startswith(entry_points)
           for t in targets if t.startswith("dr_bench.cli")]
    bad += [f"{m}:{line} imports argparse" for m, p in MODULES.items() if not m.startswith("dr_bench.cli")
            for name, _, line in _imports(p) if name == "argparse"]
    assert not bad, bad


@pytest.mark.parametrize("layer, forbidden", sorted(FORBIDDEN.items()))
def test_layers_do_not_know_what_they_should_not(layer, forbidden):
    bad = [f"{m}:{line} imports {name}" for m, p in MODULES.items() if m == layer or m.startswith(layer + ".")
           for name, _, line in _imports(p) if name.split(".")[0] in forbidden]
    assert not bad, bad


def test_imports_sit_at_module_top():
    """Only optional extras (and ``__main__`` guards) are imported inside functions."""
    bad = [f"{m}:{line} imports {name} inside a function" for m, p in MODULES.items()
           for name, nested, line in _imports(p) if nested and name.split(".")[0] not in OPTIONAL]
    assert not bad, bad


def test_no_module_is_over_400_lines():
    long = {m: n for m, p in MODULES.items() if (n := len(p.read_text().splitlines())) > 400}
    assert not long, long


def test_no_function_is_over_about_60_lines_without_a_reason():
    """A longer function says why in its docstring (a line starting 'Long because')."""
    bad = []
    for m, p in MODULES.items():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                doc = ast.get_docstring(node) or ""
                if length > 70 and "Long because" not in doc:
                    bad.append(f"{m}.{node.name}: {length} lines")
    assert not bad, bad
