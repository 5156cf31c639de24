"""Sim-to-real gap diagnosis: where the simulator departs from real transitions, which unmodelled effect
causes it, and how far the gap shrinks once that effect is added.

    from dr_bench.diagnosis import diagnose
    report = diagnose(real_transitions, backend="mujoco", domain="source")
    report["verdict"]   # {"status": "explained", "effects": ["torso_mass"], "params": {...}, ...}

Modules: :mod:`.config` (settings), :mod:`.data` (start states, split), :mod:`.context` (data, split,
replayer and contact phase of one diagnosis; simulation goes through :mod:`dr_bench.rollout.replay`),
:mod:`.noise` (the data's noise floor), :mod:`.fit` (fitting effects), :mod:`.scoring` (the gap
against the floor), :mod:`.search` (singles, forward selection, verdict), :mod:`.horizon`, :mod:`.returns`,
:mod:`.summary` and :mod:`.report` (the typed report and its generated schema), :mod:`.schema`
(checking a report), :mod:`.core` (the diagnosis), :mod:`.outputs` (plots, Rerun recording),
:mod:`.pipeline` (a diagnosis with its files), :mod:`.real_world_cases` (two real-world-shaped cases),
:mod:`.suite` (blind validation), :mod:`.power` (lambda: how strongly data show a change, and an oracle's
power), :mod:`.limits` (the report's detection limits). Speed and memory: :mod:`dr_bench.perf.diagnosis_speed`.
"""

from dr_bench.diagnosis.config import (GAP_METRIC, DataSettings, DiagnosisConfig, FitSettings, LimitsSettings,
                                       NoiseSettings, ScalingSettings, with_settings)
from dr_bench.diagnosis.core import Diagnosis, candidate_names, diagnose, run_diagnosis
from dr_bench.diagnosis.data import Dataset, prepare, split_episodes
from dr_bench.diagnosis.report import REPORT_SCHEMA, Report
from dr_bench.diagnosis.schema import validate_report

__all__ = [
    "GAP_METRIC",
    "REPORT_SCHEMA",
    "DataSettings",
    "Dataset",
    "Diagnosis",
    "DiagnosisConfig",
    "FitSettings",
    "LimitsSettings",
    "NoiseSettings",
    "Report",
    "ScalingSettings",
    "candidate_names",
    "diagnose",
    "prepare",
    "run_diagnosis",
    "split_episodes",
    "validate_report",
    "with_settings",
]
