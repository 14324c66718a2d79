"""Running observation normaliser of OpenAI-ES ("ObStat", eps 0.01), as the released code's
``salimans.py`` keeps it (docs/fidelity.md E4).

The paper says "virtual batch normalisation"; the released code, which we follow because the paper
gives no numbers, keeps running sums of raw observations over the whole run and turns them into a
mean and a floored standard deviation once per generation.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

EPS = 0.01
"""Initial ``sumsq`` and ``count``, and the floor of the variance (so ``std >= 0.1``)."""

_KEYS = ("sum", "sumsq", "count")


class Normaliser:
    """Accumulated observation statistics of one run.

    Starts at ``sum = 0``, ``sumsq = 0.01``, ``count = 0.01``, which gives mean 0 and std 1 before
    any data. Floating-point sums depend on the order of additions: for results that do not
    depend on the number of workers, the caller must :meth:`add` episodes in a fixed order (e.g.
    candidate index).
    """

    def __init__(self, n_obs: int) -> None:
        if not isinstance(n_obs, int | np.integer) or isinstance(n_obs, bool) or n_obs < 1:
            raise ValueError(f"n_obs = {n_obs!r}: must be a positive integer")
        self._sum = np.zeros(n_obs)
        self._sumsq = np.full(n_obs, EPS)
        self._count = EPS

    @property
    def n_obs(self) -> int:
        return self._sum.shape[0]

    @property
    def count(self) -> float:
        """Number of observations added so far, plus the initial 0.01."""
        return self._count

    def add(self, obs_sum: np.ndarray, obs_sumsq: np.ndarray, count: float) -> None:
        """Merge the raw-observation sums of one or more episodes (see ``Policy.collected``)."""
        s = np.asarray(obs_sum, dtype=np.float64)
        sq = np.asarray(obs_sumsq, dtype=np.float64)
        c = float(count)
        for name, array in (("sum", s), ("sumsq", sq)):
            if array.shape != self._sum.shape:
                raise ValueError(
                    f"normaliser {name} has shape {array.shape}, expected {self._sum.shape}"
                )
            bad = np.flatnonzero(~np.isfinite(array))
            if bad.size:
                raise ValueError(f"normaliser {name}[{bad[0]}] = {array[bad[0]]} is not finite")
        if not np.isfinite(c) or c < 0:
            raise ValueError(f"normaliser count = {c} must be finite and >= 0")
        if np.any(sq < 0):
            raise ValueError("normaliser sumsq has negative entries")
        self._sum += s
        self._sumsq += sq
        self._count += c

    def stats(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) from all data so far: var = max(sumsq/count - mean^2, 0.01)."""
        mean = self._sum / self._count
        var = np.maximum(self._sumsq / self._count - mean * mean, EPS)
        return mean, np.sqrt(var)

    def state_dict(self) -> dict[str, np.ndarray]:
        """Plain float64 arrays (``count`` 0-d) that ``np.savez`` stores without pickle."""
        return {
            "sum": self._sum.copy(),
            "sumsq": self._sumsq.copy(),
            "count": np.array(self._count, dtype=np.float64),
        }

    @classmethod
    def from_state(cls, state: Mapping[str, np.ndarray]) -> Normaliser:
        """Rebuild exactly the normaliser that :meth:`state_dict` described."""
        missing = [k for k in _KEYS if k not in state]
        if missing:
            raise ValueError(f"normaliser state lacks {missing}; expected keys {list(_KEYS)}")
        s = np.asarray(state["sum"], dtype=np.float64)
        sq = np.asarray(state["sumsq"], dtype=np.float64)
        count = np.asarray(state["count"], dtype=np.float64)
        if s.ndim != 1 or sq.shape != s.shape or count.shape != ():
            raise ValueError(
                f"normaliser state shapes sum {s.shape}, sumsq {sq.shape}, count {count.shape}: "
                "expected (N,), (N,), ()"
            )
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(sq)) and np.isfinite(count)):
            raise ValueError("normaliser state contains non-finite values")
        if float(count) <= 0:
            raise ValueError(f"normaliser count = {float(count)} must be > 0")
        norm = cls(s.shape[0])
        norm._sum = s.copy()
        norm._sumsq = sq.copy()
        norm._count = float(count)
        return norm
