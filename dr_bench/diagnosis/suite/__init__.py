"""Blind validation of the diagnosis: generated cases with known answers, scored.

Each case is a "real" dataset made in one engine with zero to four effects of random size added to
the engine's nominal (``target``) domain, optionally with sensor noise on the recorded states, an
observation-only file, a short file or an effect near the limit of what the data shows; it is then
diagnosed against that nominal domain, seeing only the data. Kinds:

- ``single`` / ``pair`` / ``multi`` (2 to 4 effects at once): the effects are in the candidate
  library; the right answer is that set;
- ``withheld``: the true effect is excluded from the library (``exclude``); the right answer is
  ``unexplained``, not some other effect;
- ``multi_withheld``: 2 to 4 effects at once, one of them excluded; the right answer is ``unexplained``
  (the others alone are not the cause);
- ``clean``: no effect; the right answer is ``no_gap``.

Case ``i`` of seed ``S`` is the same whatever the number of cases, so a suite can be extended or
resumed: each finished case is a JSON file under ``DIR/cases`` and is not run again.

Modules: :mod:`.cases` (what a case is, its data, its score), :mod:`.runner` (running and resuming a
suite), :mod:`.tables` (the tables).
"""

from dr_bench.diagnosis.suite.cases import (CASE_ENGINES, IN_LIBRARY, NOISE_LEVELS, SCHEDULE, WEAK, WITHHELD,
                                            CaseSpec, case_data, make_case, make_case_by_size, observation_only,
                                            score_case)
from dr_bench.diagnosis.suite.runner import check_kinds, run_case, run_suite
from dr_bench.diagnosis.suite.case_tables import case_rows, summarize, write_tables

__all__ = [
    "CASE_ENGINES",
    "IN_LIBRARY",
    "NOISE_LEVELS",
    "SCHEDULE",
    "WEAK",
    "WITHHELD",
    "CaseSpec",
    "case_data",
    "case_rows",
    "check_kinds",
    "make_case",
    "make_case_by_size",
    "observation_only",
    "run_case",
    "run_suite",
    "score_case",
    "summarize",
    "write_tables",
]
