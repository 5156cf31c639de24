"""A run folder's files that say where the run stands, and their checks: the committed checkpoint
(``progress.json`` names the SHA-256 of ``checkpoint.zip``), a finished run's final agent (``metrics.json``
names the SHA-256 of ``model.zip``), and the folder's JSON files read with a one-line error naming a corrupt
one. :mod:`dr_bench.training` writes them (its docstring has the whole folder)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dr_bench.io import atomic_write, note

RESTART_HINT = "remove the run folder (or that file and checkpoint.zip) to start the run over"
CHECKPOINT, PREVIOUS_CHECKPOINT, PROGRESS = "checkpoint.zip", "checkpoint.previous.zip", "progress.json"


def read_run_file(path: Path) -> Any:
    """A run folder's JSON file; a corrupt one is named in a one-line ValueError."""
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is corrupt (not valid JSON: {exc}); {RESTART_HINT}") from None


def check_model(out: Path, metrics: Mapping[str, Any]) -> None:
    """The final agent of a complete run is there as it was written (the SHA-256 metrics.json records); a
    deleted one is put back from checkpoint.zip, which holds the same bytes (the last evaluation point is
    the final agent), when it matches. Refused naming the file otherwise."""
    model, wanted = out / "model.zip", metrics.get("model_sha256")
    if model.exists():
        if wanted is not None and file_sha256(model) != wanted:
            raise ValueError(f"{model} does not match the checksum metrics.json records (it changed after the run "
                             f"ended); {RESTART_HINT}")
        return
    checkpoint = out / CHECKPOINT
    if wanted is None or not checkpoint.exists() or file_sha256(checkpoint) != wanted:
        raise ValueError(f"{model} is missing and {checkpoint} is not the final agent it could be rebuilt from; "
                         f"{RESTART_HINT}")
    atomic_write(model, lambda tmp: shutil.copyfile(checkpoint, tmp))
    note(f"rebuilt {model} from its last checkpoint ({checkpoint}), which holds the final agent")


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, as hex (what progress.json and metrics.json record)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def committed_progress(out: Path) -> dict[str, Any] | None:
    """progress.json, with checkpoint.zip made the checkpoint it names; None for a run that starts over.

    A kill between a checkpoint's two writes leaves progress.json naming checkpoint.previous.zip; that one is
    put back. progress.json from before checkpoints were named (no ``checkpoint_sha256``) goes with
    checkpoint.zip as it is.
    """
    progress, current, previous = out / PROGRESS, out / CHECKPOINT, out / PREVIOUS_CHECKPOINT
    if not progress.exists():
        current.unlink(missing_ok=True)  # a checkpoint never committed
        previous.unlink(missing_ok=True)
        return None
    saved = read_run_file(progress)
    wanted = saved.get("checkpoint_sha256") if isinstance(saved, dict) else None
    if wanted is not None and not (current.exists() and file_sha256(current) == wanted):
        if not (previous.exists() and file_sha256(previous) == wanted):
            raise ValueError(f"{progress} names a checkpoint that is not in {out}; {RESTART_HINT}")
        os.replace(previous, current)
    previous.unlink(missing_ok=True)
    if not current.exists():
        raise ValueError(f"{progress} has no {CHECKPOINT} beside it; {RESTART_HINT}")
    return saved
