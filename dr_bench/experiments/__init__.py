"""Experiments: the benchmark grid (:mod:`.grid`, :mod:`.benchmark`), what its workers run (:mod:`.tasks`) and
where (:mod:`.executors`), its tables (:mod:`.benchmark_report`, :mod:`.tables`), hyperparameter tuning (:mod:`.tune`,
:mod:`.tune_spec`) and engine parity (:mod:`.parity`)."""

from dr_bench.experiments.benchmark import BenchmarkReport, run_benchmark
from dr_bench.experiments.grid import CONFIGS, DroidSetup, Grid, RunKey, read_domain_file, run_folder
from dr_bench.experiments.benchmark_report import CURVE_COLUMNS, summary_markdown, write_reports
from dr_bench.experiments.tasks import execute_calibration, execute_run
from dr_bench.experiments.tune import TuneReport, run_tune
from dr_bench.experiments.tune_spec import METHOD_GRIDS, TUNE_GRIDS, TuneSpec

__all__ = ["CONFIGS", "CURVE_COLUMNS", "METHOD_GRIDS", "TUNE_GRIDS", "BenchmarkReport", "DroidSetup", "Grid", "RunKey",
           "TuneReport", "TuneSpec", "execute_calibration", "execute_run", "read_domain_file", "run_benchmark",
           "run_folder", "run_tune", "summary_markdown", "write_reports"]
