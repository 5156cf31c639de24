"""How long an agent trains (:class:`Budget`) and what it reports after every training episode
(:class:`TrainingProgress`, passed to an :data:`EpisodeCallback`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dr_bench.errors import SettingError


@dataclass(frozen=True)
class Budget:
    """How long to train, as a *total* counted from the agent's own counters.

    Exactly one of the two fields is set, to a positive integer. ``learn`` stops as soon
    as the agent's ``timesteps`` (or ``episodes``) counter reaches the value, so a resumed
    agent trained with the same budget ends at the same total.
    """

    timesteps: int | None = None  #: total environment steps to reach
    episodes: int | None = None  #: total finished training episodes to reach

    def __post_init__(self) -> None:
        given = [(n, v) for n, v in (("timesteps", self.timesteps), ("episodes", self.episodes)) if v is not None]
        if len(given) != 1:
            raise SettingError("budget", "Budget needs exactly one of timesteps or episodes, "
                                         f"got timesteps={self.timesteps!r}, episodes={self.episodes!r}")
        name, value = given[0]
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise SettingError(name, f"{name} must be a positive integer, got {value!r}")
        object.__setattr__(self, name, int(value))

    def reached(self, episodes: int, timesteps: int) -> bool:
        """True once the given counters meet the budget."""
        if self.timesteps is not None:
            return timesteps >= self.timesteps
        assert self.episodes is not None
        return episodes >= self.episodes


@dataclass(frozen=True)
class TrainingProgress:
    """Passed to the episode callback after every finished training episode."""

    episodes: int  #: episodes finished so far (this one included), over the agent's whole life
    timesteps: int  #: environment steps taken so far, over the agent's whole life
    episode_return: float  #: undiscounted sum of the rewards of the episode just finished
    episode_length: int  #: environment steps of the episode just finished


#: Called after every finished training episode; returning ``False`` stops training.
EpisodeCallback = Callable[[TrainingProgress], "bool | None"]
