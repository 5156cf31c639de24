"""The one-step fits that the multi-step polish of `dr-bench perf diagnosis`'s withheld case starts from, and what the
polish makes of them: how close a joint fit of the set comes to the exact common scaling (every mass, the damping and
the armature 1/0.75 times the simulator's) that stands in for the withheld motor gain of 0.75.

    python results/diagnosis/speed_experiments/polish_starts.py
"""

from dr_bench.diagnosis import multistep_fit
from dr_bench.diagnosis.core import diagnose
from dr_bench.perf.diagnosis_speed import BENCH_CASES, _case_data

polish = multistep_fit.HorizonFitter.polish


def printed(self: multistep_fit.HorizonFitter, fit):
    out = polish(self, fit)
    start = ", ".join(f"{n} {v:.4f}" for n, v in fit.values.items())
    end = ", ".join(f"{n} {v:.4f}" for n, v in out.values.items())
    print(f"one-step fit: {start}\n  polished ({self.evals} replays so far): {end}")
    return out


multistep_fit.HorizonFitter.polish = printed
label, domain, effects, exclude = BENCH_CASES[1]
report = diagnose(_case_data(10_000, "mujoco", 0, effects), "mujoco", domain, exclude=exclude, seed=0)
print(f"{label}: {report['verdict']['status']}, {report['timing']['replayed_transitions']:,} replayed")
