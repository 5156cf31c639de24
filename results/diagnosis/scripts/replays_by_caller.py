"""Where one `dr-bench perf diagnosis` case spends its replayed transitions: each replay's control steps
attributed to the diagnosis steps on its call stack (singles, forward selection, multi-step checks, ...).

    python results/diagnosis/scripts/replays_by_caller.py 1    # 0: the seed gap, 1: the withheld gain
"""

import collections
import sys
import traceback

from dr_bench.diagnosis.core import diagnose
from dr_bench.perf.diagnosis_speed import BENCH_CASES, _case_data
from dr_bench.rollout import replay

STEPS = ("_singles", "_forward_selection", "polish", "screen", "grow", "first_cause", "ok", "_simpler_reading",
         "_scaling_alike", "confidence_intervals", "horizon", "detection_limits", "_floor")


def main(which: int, transitions: int = 10_000) -> None:
    counts: collections.Counter[str] = collections.Counter()
    count = replay.Replayer._count

    def counted(self: replay.Replayer, steps: int) -> None:
        names = [frame.name for frame in traceback.extract_stack()]
        counts["/".join(n for n in names if n in STEPS) or "other"] += steps
        count(self, steps)

    replay.Replayer._count = counted
    label, domain, effects, exclude = BENCH_CASES[which]
    report = diagnose(_case_data(transitions, "mujoco", 0, effects), "mujoco", domain, exclude=exclude, seed=0)
    print(f"{label}: {report['verdict']['status']}, {report['timing']['replayed_transitions']:,} replayed "
          f"(detection limits {report['timing'].get('detection_limits_transitions', 0):,} more)")
    for where, steps in counts.most_common():
        print(f"{steps:>10,}  {where}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1)
