"""The per-episode controller the simulator calls once per control step.

One :class:`Policy` lives for exactly one episode. Everything random about it (the action noise) is
drawn from its own seed, as one stream of ``max_steps`` rows, so an episode is a pure function of
(parameters, normalisation statistics, noise seed, world seed), whichever worker runs it, and the
per-step cost is a handful of small in-place numpy calls (this runs ~1e8 times per run). The rows
are drawn NOISE_BLOCK at a time as the episode needs them: the same numbers as one draw of all
``max_steps`` (the generator's stream does not depend on how it is cut), without drawing 1000 rows
for an episode that falls after 30 steps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from coevolve.brain.network import Network

ACTION_NOISE_STD = 0.01
"""Std of the Gaussian noise added to every output at every step, in every rollout
(docs/evolution.md)."""

OBS_CLIP = 5.0
"""Normalised observations are clipped to [-OBS_CLIP, OBS_CLIP] (the reference's CLIP_VALUE)."""

MAX_STEPS = 1000
"""Episode length limit of the reference; the action noise is drawn for this many steps."""

NOISE_BLOCK = 64
"""Steps of action noise drawn at a time (most early-evolution episodes end within one block)."""

SeedLike = int | Sequence[int] | np.random.SeedSequence
_FLOAT64 = np.dtype(np.float64)


def _check_finite(name: str, array: np.ndarray) -> None:
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] = {array.flat[bad[0]]} is not finite")


class Policy:
    """Observation -> action for one episode: normalise, clip, tanh hidden layer, linear + noise.

    ``policy(obs)`` returns a new float64 array of ``network.n_out`` unclipped actions (the
    simulator clips them to [-1, 1]). With ``collect=True`` the raw observations are summed for
    the run's :class:`~coevolve.brain.Normaliser`; read them from :attr:`collected` after the
    episode.
    """

    __slots__ = (
        "network",
        "max_steps",
        "collect",
        "_b_h",
        "_w1",
        "_w2",
        "_mean",
        "_std",
        "_bias_noise",
        "_b_o",
        "_noise_std",
        "_noise",
        "_drawn",
        "_obs",
        "_x",
        "_h",
        "_sq",
        "_sum",
        "_sumsq",
        "_obs_shape",
        "_hi",
        "_lo",
        "_t",
    )

    def __init__(
        self,
        network: Network,
        params: np.ndarray,
        mean: np.ndarray,
        std: np.ndarray,
        *,
        noise_seed: SeedLike,
        collect: bool = False,
        action_noise_std: float = ACTION_NOISE_STD,
        max_steps: int = MAX_STEPS,
    ) -> None:
        n, o = network.n_in, network.n_out
        # Own copy: the episode must not change if the caller reuses its genome buffer.
        params = np.array(params, dtype=np.float64, copy=True).ravel()
        weights = network.unpack(params)
        _check_finite("network parameters", params)
        mean = np.array(mean, dtype=np.float64, copy=True)
        std = np.array(std, dtype=np.float64, copy=True)
        for name, array in (("normaliser mean", mean), ("normaliser std", std)):
            if array.shape != (n,):
                raise ValueError(f"{name} has shape {array.shape}, expected ({n},)")
            _check_finite(name, array)
        if np.any(std <= 0):
            raise ValueError(f"normaliser std must be > 0, got min {std.min()}")
        if not math.isfinite(action_noise_std) or action_noise_std < 0:
            raise ValueError(f"action_noise_std = {action_noise_std}: must be finite and >= 0")
        if (
            isinstance(max_steps, bool)
            or not isinstance(max_steps, int | np.integer)
            or max_steps < 1
        ):
            raise ValueError(f"max_steps = {max_steps!r}: must be a positive integer")

        seq = noise_seed
        if not isinstance(seq, np.random.SeedSequence):
            seq = np.random.SeedSequence(seq)
        self._noise = np.random.Generator(np.random.PCG64(seq))
        # Output bias and each step's noise are added in one go: one numpy call less per step.
        self._bias_noise = np.empty((max_steps, o))
        self._b_o, self._noise_std = weights.b_o, action_noise_std
        self._drawn = 0  # steps whose row of _bias_noise is filled

        self.network = network
        self.max_steps = int(max_steps)
        self.collect = bool(collect)
        self._b_h, self._w1, self._w2 = weights.b_h, weights.W1, weights.W2
        self._mean, self._std = mean, std
        self._obs = np.empty(n)
        self._x = np.empty(n)
        self._h = np.empty(network.hidden)
        self._sq = np.empty(n)
        self._sum = np.zeros(n)
        self._sumsq = np.zeros(n)
        self._obs_shape = (n,)
        self._hi = np.full(n, OBS_CLIP)  # array bounds: faster than scalar ones in the ufunc
        self._lo = np.full(n, -OBS_CLIP)
        self._t = 0

    def _draw(self, t: int) -> None:
        """Fill the rows of the next block of steps (from step `t`, the first unfilled one)."""
        if t >= self.max_steps:
            raise RuntimeError(
                f"policy called for step {t + 1} but its action noise was drawn for "
                f"max_steps = {self.max_steps}; build the Policy with a larger max_steps"
            )
        end = min(t + NOISE_BLOCK, self.max_steps)
        noise = self._noise.standard_normal((end - t, self.network.n_out))
        self._bias_noise[t:end] = self._b_o + self._noise_std * noise
        self._drawn = end

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        t = self._t
        if t >= self._drawn:
            self._draw(t)
        if obs.shape != self._obs_shape:
            raise ValueError(f"observation has shape {obs.shape}, expected {self._obs_shape}")
        if obs.dtype is _FLOAT64:  # read in place (it is never written to)
            o = obs
        else:  # e.g. float32: computed in float64 all the same
            o = self._obs
            o[...] = obs
        if not math.isfinite(np.dot(o, o)):  # one cheap test catches any NaN or inf
            _check_finite(f"observation at step {t}", o)
        if self.collect:  # raw observation, before normalisation and clipping
            self._sum += o
            np.multiply(o, o, out=self._sq)
            self._sumsq += self._sq
        x = self._x
        np.subtract(o, self._mean, out=x)
        np.divide(x, self._std, out=x)
        np.minimum(x, self._hi, out=x)
        np.maximum(x, self._lo, out=x)
        h = self._h
        np.dot(self._w1, x, out=h)
        np.add(h, self._b_h, out=h)
        np.tanh(h, out=h)
        y = np.dot(self._w2, h)
        y += self._bias_noise[t]
        self._t = t + 1
        return y

    @property
    def steps(self) -> int:
        """Control steps taken so far in this episode."""
        return self._t

    @property
    def collected(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(sum, sumsq, count) of the raw observations seen while collecting, for Normaliser.add.

        All zeros when ``collect`` is False, so adding them is harmless.
        """
        count = float(self._t) if self.collect else 0.0
        return self._sum.copy(), self._sumsq.copy(), count
