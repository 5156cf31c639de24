"""The calibration's distance: the 1-D Wasserstein distance of each dimension, standardized by the real data.

As the seed report's DROID: each dimension of the data is standardized by the *real* data's mean and
std, and the 1-D Wasserstein-1 distances of the dimensions are summed. The exact multivariate
distance is dominated by sampling noise at these sample sizes: in d dimensions the empirical distance converges
only as n^(-1/d) (Weed and Bach 2019, Bernoulli 25(4A)), against n^(-1/2) for each 1-D one.
"""

from __future__ import annotations

import numpy as np


def wasserstein_1d(u: np.ndarray, v: np.ndarray, presorted: bool = False) -> float:
    """The 1-D Wasserstein-1 distance between two samples (equal weights).

    Equal sizes: the mean absolute difference of the sorted samples. Otherwise the exact integral of
    |F_u - F_v| over the merged sample points (scipy's formula, vectorized).
    """
    u = np.asarray(u, dtype=np.float64).ravel()
    v = np.asarray(v, dtype=np.float64).ravel()
    if len(u) == 0 or len(v) == 0:
        raise ValueError("wasserstein_1d needs two non-empty samples")
    if not presorted:
        u, v = np.sort(u), np.sort(v)
    if len(u) == len(v):
        return float(np.mean(np.abs(u - v)))
    values = np.sort(np.concatenate((u, v)))
    deltas = np.diff(values)
    u_cdf = np.searchsorted(u, values[:-1], side="right") / len(u)
    v_cdf = np.searchsorted(v, values[:-1], side="right") / len(v)
    return float(np.sum(np.abs(u_cdf - v_cdf) * deltas))


class WassersteinDistance:
    """Sum over dimensions of the 1-D Wasserstein distance, each dimension standardized by the real data.

    Built once from the real sample [N, D] (its mean and std, and its sorted standardized columns);
    calling it on a simulated sample [M, D] gives the distance. A dimension with (near) zero spread in
    the real data is standardized by 1 instead.
    """

    def __init__(self, real: np.ndarray) -> None:
        real = np.asarray(real, dtype=np.float64)
        if real.ndim != 2 or len(real) < 2:
            raise ValueError(f"the real sample must be [N >= 2, D], got shape {real.shape}")
        self.mean = real.mean(axis=0)
        std = real.std(axis=0)
        self.std = np.where(std > 1e-12, std, 1.0)
        self.sorted_real = np.sort((real - self.mean) / self.std, axis=0)

    @property
    def dims(self) -> int:
        return self.sorted_real.shape[1]

    def per_dimension(self, sim: np.ndarray) -> np.ndarray:
        sim = np.asarray(sim, dtype=np.float64)
        if sim.ndim != 2 or sim.shape[1] != self.dims or len(sim) == 0:
            raise ValueError(f"the simulated sample must be [M, {self.dims}], got shape {sim.shape}")
        z = np.sort((sim - self.mean) / self.std, axis=0)
        if len(z) == len(self.sorted_real):
            return np.mean(np.abs(z - self.sorted_real), axis=0)
        return np.array([wasserstein_1d(self.sorted_real[:, d], z[:, d], presorted=True) for d in range(self.dims)])

    def __call__(self, sim: np.ndarray) -> float:
        return float(np.sum(self.per_dimension(sim)))
