"""The interleaved-rounds timer that every speed measurement of the kit goes through."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from tqdm import tqdm

from dr_bench.errors import SettingError

#: a candidate measures itself and returns a rate (units per second), timing only its hot section; or several
#: named rates at once (e.g. {"wall": ..., "cpu": ...})
Candidate = Callable[[], "float | Mapping[str, float]"]


def interleaved_rounds(candidates: Mapping[str, Candidate], rounds: int, desc: str = "rounds",
                       progress: bool = True) -> dict[str, list[Any]]:
    """Run every candidate once per round, ``rounds`` times; what each returned, in round order."""
    if rounds < 1:
        raise SettingError("rounds", f"rounds must be >= 1, got {rounds}")
    rates: dict[str, list[Any]] = {name: [] for name in candidates}
    for _ in tqdm(range(rounds), desc=desc, disable=not progress):
        for name, measure in candidates.items():
            value = measure()
            rates[name].append({k: float(v) for k, v in value.items()} if isinstance(value, Mapping) else float(value))
    return rates


def medians(rates: Mapping[str, list[float]]) -> dict[str, float]:
    return {name: float(np.median(values)) for name, values in rates.items()}


def split_rates(rates: Mapping[str, list[Mapping[str, float]]], key: str) -> dict[str, list[float]]:
    """One of the named rates of candidates that return several: name -> its values by round."""
    return {name: [round_[key] for round_ in values] for name, values in rates.items()}


class Stopwatch:
    """Wall and process-CPU seconds of a block (``with Stopwatch() as w: ...; w.wall, w.cpu``)."""

    def __enter__(self) -> Stopwatch:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall, self.cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu


def ratio_table(median: Mapping[str, float], pairs: Mapping[str, tuple[str, str]]) -> dict[str, float]:
    """label -> median[a] / median[b] for each (a, b) in ``pairs`` whose candidates were measured."""
    return {label: median[a] / median[b] for label, (a, b) in pairs.items() if a in median and b in median}


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
            "load_average_at_end": list(load) if load else None}
