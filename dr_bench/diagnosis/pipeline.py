"""A diagnosis with its files: the report, its two plots and an optional Rerun recording, all or nothing.

:func:`diagnose_to_files` is what ``dr-bench diagnose`` and ``dr-bench diagnose-cases`` run: the
diagnosis, the report checked against its schema, then every file written to a temporary name beside
its target and renamed only when all of them succeeded.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from backends.base import PhysicsBackend
from dr_bench.diagnosis.config import DiagnosisConfig
from dr_bench.diagnosis.core import Diagnosis, run_diagnosis
from dr_bench.diagnosis.outputs import plot_horizon, plot_where, record_rerun
from dr_bench.diagnosis.report import Plots
from dr_bench.diagnosis.schema import validate_report
from dr_bench.domain.parameters import DomainParameters
from dr_bench.io import temp_file_beside
from dr_bench.transitions.npz import Transitions


def plot_paths(out: Path) -> tuple[Path, Path]:
    """Where the plots of a report written to ``out`` go: ``<stem>_where.png``, ``<stem>_horizon.png``."""
    stem = out.with_suffix("") if out.suffix == ".json" else out
    return stem.parent / f"{stem.name}_where.png", stem.parent / f"{stem.name}_horizon.png"


class _Staged:
    """Files written to temporary names beside their targets, renamed only when all succeeded."""

    def __init__(self) -> None:
        self.items: list[tuple[Path, Path]] = []

    def add(self, target: Path, write: Callable[[Path], None]) -> None:
        tmp = temp_file_beside(target)
        self.items.append((tmp, target))
        write(tmp)

    def commit(self) -> None:
        for tmp, target in self.items:
            os.replace(tmp, target)
        self.items = []

    def discard(self) -> None:
        for tmp, _ in self.items:
            tmp.unlink(missing_ok=True)
        self.items = []


def _record(tmp: Path, diagnosis: Diagnosis) -> None:
    # RerunRecorder insists on a .rrd name: record beside, then move onto the staged temp name.
    rrd = tmp.with_name(tmp.name + ".rrd")
    try:
        record_rerun(rrd, diagnosis)
        os.replace(rrd, tmp)
    finally:
        rrd.unlink(missing_ok=True)


def diagnose_to_files(real: Transitions | str | os.PathLike[str], backend: str | PhysicsBackend,
                      domain: str | Mapping[str, float] | DomainParameters, out: Path,
                      effects: Iterable[str] | None = None, exclude: Iterable[str] | None = None,
                      policy: str | None = None, backend_options: Mapping[str, Any] | None = None, seed: int = 0,
                      rerun: Path | None = None, command: str = "", trust_model: bool = False,
                      progress: Callable[[int], None] | None = None,
                      config: DiagnosisConfig | None = None) -> dict[str, Any]:
    """Diagnose, then write the report (``out``), its two plots (:func:`plot_paths`) and, with
    ``rerun``, a recording of held-out episodes, all or nothing; returns the report as written.
    ``trust_model``: the policy's pickled parts may be read (see :func:`dr_bench.agents.load_agent`);
    ``progress``, ``config``: see :func:`.core.run_diagnosis`."""
    out = Path(out)
    with run_diagnosis(real, backend, domain, effects=effects, exclude=exclude, policy=policy,
                       backend_options=backend_options, seed=seed, keep_simulator=rerun is not None,
                       trust_model=trust_model, progress=progress, config=config) as diagnosis:
        report = diagnosis.report
        report.command = command or None
        validate_report(report.to_dict())
        where_png, horizon_png = plot_paths(out)
        report.plots = Plots(where_png.name, horizon_png.name)
        if rerun is not None:
            report.rerun = str(rerun)
        written = report.to_dict()
        staged = _Staged()
        try:
            staged.add(where_png, lambda tmp: plot_where(written, tmp))
            staged.add(horizon_png, lambda tmp: plot_horizon(written, tmp))
            if rerun is not None:
                staged.add(Path(rerun), lambda tmp: _record(tmp, diagnosis))
            staged.add(out, lambda tmp: tmp.write_text(json.dumps(written, indent=2) + "\n"))
            staged.commit()
        finally:
            staged.discard()
    return written
