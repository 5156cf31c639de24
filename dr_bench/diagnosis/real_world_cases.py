"""The two real-world-shaped cases (``dr-bench diagnose-cases``): the seed report's gap and the engine gap.

(a) real = MuJoCo target domain, simulator = MuJoCo source domain (the torso 1 kg lighter); (b) the
engine gap, both ways: real = MuJoCo (target), simulator = PyBullet without armature emulation; and
real = PyBullet without armature emulation, simulator = MuJoCo. Each is diagnosed with
:func:`dr_bench.diagnosis.pipeline.diagnose_to_files` (report and plots under the output folder).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dr_bench.diagnosis.pipeline import diagnose_to_files
from dr_bench.io import locked_folder
from dr_bench.rollout.collection import collect
from dr_bench.transitions.npz import Transitions

NO_ARMATURE = {"emulate_armature": False}
#: name, what, (real's backend, domain, options), (simulator's backend, domain, options)
CASES = (
    ("seed_gap", "real = MuJoCo target domain, simulator = MuJoCo source domain (torso 1 kg lighter)",
     ("mujoco", "target", {}), ("mujoco", "source", {})),
    ("engine_gap", "real = MuJoCo target domain, simulator = PyBullet target domain, armature emulation off",
     ("mujoco", "target", {}), ("pybullet", "target", NO_ARMATURE)),
    ("engine_gap_reverse", "real = PyBullet target domain with armature emulation off, simulator = MuJoCo target",
     ("pybullet", "target", NO_ARMATURE), ("mujoco", "target", {})),
)


def collect_transitions(n: int, backend: str = "mujoco", domain: Any = "target", seed: int = 0,
                        backend_options: dict[str, Any] | None = None, policy: str = "smooth") -> Transitions:
    """About ``n`` transitions (whole episodes, at most ``n``) of the smooth random policy."""
    parts, total, k = [], 0, 0
    while total < n:
        batch = collect(backend, domain, policy, episodes=max(5, int((n - total) / 15) + 5), seed=seed + 10_000 * k,
                        backend_options=backend_options)
        parts.append(batch)
        total += len(batch)
        k += 1
    arrays = {key: np.concatenate([getattr(p, key) for p in parts]) for key in (
        "observations", "actions", "next_observations", "rewards", "terminals", "timeouts", "qpos", "qvel",
        "next_qpos", "next_qvel")}
    real = Transitions(**arrays, meta=dict(parts[0].meta))
    ends = [b for _, b in real.episode_bounds() if b <= n]
    return real.select(np.arange(ends[-1]))


def _command(out: Path, transitions: int, seed: int, name: str, real_spec: tuple, sim_spec: tuple) -> str:
    """The command line of a case, and the ``dr-bench diagnose`` it equals."""
    (real_backend, real_domain, real_options), (sim_backend, sim_domain, sim_options) = real_spec, sim_spec
    opts = " ".join(f"--backend-option {k}={str(v).lower()}" for k, v in sim_options.items())
    return (f"dr-bench diagnose-cases --transitions {transitions} --seed {seed} --out {out}  "
            f"(case {name}: real from {real_backend} {real_domain}"
            f"{' ' + str(real_options) if real_options else ''}; equivalent to "
            f"dr-bench diagnose REAL.npz --backend {sim_backend} --domain {sim_domain} "
            f"{opts} --out {out / (name + '.json')})")


def real_world_cases(out: str | Path, transitions: int, seed: int) -> list[tuple[str, dict[str, Any]]]:
    """Collect and diagnose every case of :data:`CASES`; (name, report) of each, the report with
    ``case`` (what the case is) added after it was written."""
    out = Path(out)
    done = []
    with locked_folder(out):  # a second run on this folder is refused, naming this one
        for name, what, real_spec, sim_spec in CASES:
            real_backend, real_domain, real_options = real_spec
            sim_backend, sim_domain, sim_options = sim_spec
            real = collect_transitions(transitions, real_backend, real_domain, seed, real_options)
            report = diagnose_to_files(real, sim_backend, sim_domain, out / f"{name}.json", backend_options=sim_options,
                                       seed=seed, command=_command(out, transitions, seed, name, real_spec, sim_spec))
            report["case"] = what
            done.append((name, report))
    return done
