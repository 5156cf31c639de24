"""Rewrite records made before effects took their parameters' names and plain values.

Before, an effect's value was wrapped in a one-key mapping (``{"torso_mass": {"mass": 3.53}}``) and the hinge
armature's effect was named ``armature`` (its parameter: ``joint_armature``). Now an effect is its parameter,
under the same name, with a plain value (``{"torso_mass": 3.53}``, ``joint_armature``). This script rewrites
the structured parts of JSON records to that form; prose (reasons, notes, recorded command lines) is left as
it was written. Running it again changes nothing.

    python results/diagnosis/scripts/effect_values.py FILE_OR_FOLDER ...   # rewrites *.json in place

:func:`upgrade` is the rewrite of one decoded record; results/behaviour/fingerprint.py uses it so that a
comparison with a commit from before the change compares values, not the format.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

#: the old name -> key of every effect (the old library)
OLD_KEYS = {"torso_mass": "mass", "thigh_mass": "mass", "leg_mass": "mass", "foot_mass": "mass",
            "joint_damping": "damping", "armature": "armature", "actuator_gain": "gain",
            "ground_friction": "friction", "action_delay": "steps", "observation_noise": "std"}
RENAMED = {"armature": "joint_armature"}
NEW_NAMES = {RENAMED.get(name, name) for name in OLD_KEYS}
_NAME = "|".join(sorted(OLD_KEYS, key=len, reverse=True))
_NAMES_TEXT = re.compile(rf"^(?:{_NAME})(?:\+(?:{_NAME}))*$")  # "armature+torso_mass"
_VALUES_TEXT = re.compile(rf"^(?:{_NAME})=[^+]+(?:\+(?:{_NAME})=[^+]+)*$")  # "armature=0.83+torso_mass=2.9"
_LIMIT_KEYS = {"parameter", "unit", "reference", "change"}


def _name(name: str) -> str:
    return RENAMED.get(name, name)


def _text(value: str) -> str:
    if _NAMES_TEXT.match(value):
        return "+".join(_name(part) for part in value.split("+"))
    if _VALUES_TEXT.match(value):
        return "+".join(_name(n) + "=" + v for n, v in (part.split("=", 1) for part in value.split("+")))
    return value


def _wrapped(name: str, value: Any) -> bool:
    key = OLD_KEYS[name]
    return isinstance(value, dict) and list(value) == [key] and isinstance(value[key], (int, float))


def upgrade(record: Any, key: str | None = None) -> Any:
    """``record`` in the current effect format (module docstring); ``key``: the key it sits under."""
    if isinstance(record, dict):
        if record and all(k in OLD_KEYS and _wrapped(k, v) for k, v in record.items()):
            return {_name(k): v[OLD_KEYS[k]] for k, v in record.items()}  # {name: {key: value}} -> {name: value}
        out = {}
        for k, v in record.items():
            new_key = _name(k) if k in OLD_KEYS else k
            out[new_key] = upgrade(v, new_key)
        if _LIMIT_KEYS <= set(out) and key in NEW_NAMES:
            out["parameter"] = key  # a detection limit: its parameter is the effect's own name
        return out
    if isinstance(record, list):
        return [upgrade(v) for v in record]
    if isinstance(record, str) and key not in ("reason", "note", "notes", "command", "method", "metric"):
        return _text(record)
    return record


def main(paths: list[str]) -> int:
    files = [f for p in map(Path, paths) for f in ([p] if p.is_file() else sorted(p.rglob("*.json")))]
    changed = 0
    for path in files:
        text = path.read_text()
        record = json.loads(text)
        new = upgrade(record)
        if new != record:
            indent = 2 if text.startswith("{\n  ") else None
            path.write_text(json.dumps(new, indent=indent) + ("\n" if text.endswith("\n") else ""))
            changed += 1
    print(f"{changed} of {len(files)} files rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
