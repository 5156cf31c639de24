"""How long torch's OpenMP threads spin before they sleep, set for the processes the command line starts.

libgomp (the OpenMP runtime torch's Linux wheels bundle) reads its settings once, when torch loads it, so this
module is imported before torch. By default a thread that reaches a barrier spins 300,000 times before it
sleeps. When another process's threads share the cores (two ``dr-bench`` commands side by side, each sized to
all cores), the spinning thread holds the core its partner needs to reach that barrier, and every small
parallel op of a gradient step waits out a scheduler slice. ``GOMP_SPINCOUNT`` 1,000 keeps the short spin
that the gaps between one process's ops need and gives the core up soon after; ``OMP_WAIT_POLICY=PASSIVE``
(no spin) would slow a command that runs alone. The measurements: results/openmp_spincount/README.md. A wait
policy or spin count the user set is kept.
"""

from __future__ import annotations

import os

SPIN_COUNT = "1000"
_USER_SETTINGS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")

if not any(name in os.environ for name in _USER_SETTINGS):
    os.environ["GOMP_SPINCOUNT"] = SPIN_COUNT
