"""The feed-forward controller of Pagliuca & Nolfi: inputs -> 50 tanh units -> linear outputs.

The flat parameter layout is the one of the authors' ``evonet.cpp`` (docs/evolution.md) so that a
genome can be compared with, or converted from, the released code's files:

1. hidden biases ``b_h[0..H-1]``, then output biases ``b_o[0..O-1]``;
2. ``W1[j, i]`` row-major by receiving hidden unit ``j`` (``H * N`` values);
3. ``W2[k, j]`` row-major by receiving output unit ``k`` (``O * H`` values).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

HIDDEN = 50
"""Hidden units of the paper's single hidden layer."""

HIDDEN_ROW_NORM = 1.0
"""normc: L2 norm of each hidden unit's incoming weight row (docs/evolution.md)."""

OUTPUT_ROW_NORM = 0.01
"""normc: L2 norm of each (linear) output unit's incoming weight row, so initial actions are ~0."""


def n_params(n_in: int, n_out: int, hidden: int = HIDDEN) -> int:
    """Number of network parameters: biases of hidden and output units plus both weight blocks."""
    return (hidden + n_out) + n_in * hidden + hidden * n_out


class Weights(NamedTuple):
    """The network's parameters as arrays; from :meth:`Network.unpack` they are views."""

    b_h: np.ndarray  # (H,)
    b_o: np.ndarray  # (O,)
    W1: np.ndarray  # (H, N), row j = incoming weights of hidden unit j
    W2: np.ndarray  # (O, H), row k = incoming weights of output unit k


@dataclass(frozen=True)
class Network:
    """Shape of one feed-forward controller; holds no parameters, so one instance serves a run."""

    n_in: int
    n_out: int
    hidden: int = HIDDEN

    def __post_init__(self) -> None:
        for name in ("n_in", "n_out", "hidden"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1:
                raise ValueError(f"Network.{name} = {value!r}: must be a positive integer")

    @property
    def n_params(self) -> int:
        """Length of the flat parameter vector."""
        return n_params(self.n_in, self.n_out, self.hidden)

    def unpack(self, params: np.ndarray) -> Weights:
        """Split a flat float64 vector into views; done once per episode, never per step.

        The views share memory with ``params``: writing to them changes ``params`` (the tests use
        this to check the layout) and vice versa.
        """
        params = np.asarray(params)
        if params.dtype != np.float64 or params.ndim != 1 or not params.flags.c_contiguous:
            raise ValueError(
                f"network parameters must be a contiguous 1-D float64 array, got dtype "
                f"{params.dtype} and shape {params.shape}"
            )
        if params.shape[0] != self.n_params:
            raise ValueError(
                f"network {self.n_in}->{self.hidden}->{self.n_out} needs {self.n_params} "
                f"parameters, got {params.shape[0]}"
            )
        n, h, o = self.n_in, self.hidden, self.n_out
        w1_start = h + o
        w2_start = w1_start + n * h
        return Weights(
            b_h=params[:h],
            b_o=params[h:w1_start],
            W1=params[w1_start:w2_start].reshape(h, n),
            W2=params[w2_start:].reshape(o, h),
        )

    def pack(self, weights: Weights) -> np.ndarray:
        """Inverse of :meth:`unpack`: a new flat vector in the reference order."""
        b_h, b_o, w1, w2 = (np.asarray(a, dtype=np.float64) for a in weights)
        h, n, o = self.hidden, self.n_in, self.n_out
        expected = [(h,), (o,), (h, n), (o, h)]
        for name, array, shape in zip(Weights._fields, (b_h, b_o, w1, w2), expected, strict=True):
            if array.shape != shape:
                raise ValueError(f"{name} has shape {array.shape}, expected {shape}")
        return np.concatenate([b_h, b_o, w1.ravel(), w2.ravel()])

    def init_params(self, rng: np.random.Generator) -> np.ndarray:
        """The "normc" initialisation of Salimans et al., as the released code does it
        (docs/evolution.md).

        Biases are 0; every unit's incoming weights are N(0, 1) rescaled to a fixed L2 norm: 1.0
        into hidden units, 0.01 into the linear outputs (so the first actions are almost only the
        action noise). W1 is drawn before W2, as in the reference.
        """
        w1 = rng.standard_normal((self.hidden, self.n_in))
        w2 = rng.standard_normal((self.n_out, self.hidden))
        w1 *= HIDDEN_ROW_NORM / np.linalg.norm(w1, axis=1, keepdims=True)
        w2 *= OUTPUT_ROW_NORM / np.linalg.norm(w2, axis=1, keepdims=True)
        return self.pack(Weights(np.zeros(self.hidden), np.zeros(self.n_out), w1, w2))

    def forward(self, weights: Weights, x: np.ndarray) -> np.ndarray:
        """Noise-free output for already normalised inputs ``x`` of shape (N,) or (batch, N).

        A plain, allocating implementation for analysis and tests; :class:`~coevolve.brain.Policy`
        has the allocation-free per-step version (same arithmetic).
        """
        x = np.asarray(x, dtype=np.float64)
        h = np.tanh(x @ weights.W1.T + weights.b_h)
        return h @ weights.W2.T + weights.b_o
