"""Body genes: a gene is squashed to [-1, 1], then mapped linearly to one physical value.

Every morphological parameter of the four robots is affine in its squashed gene
(value = default + s * delta), which is why one small `Gene` record describes them all:
relative ±20 % / ±50 % parameters, joint limits moving about the range midpoint, and the chains'
absolute angles and limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Squash = Literal["tanh", "clip"]
SQUASHES: tuple[str, ...] = ("tanh", "clip")


@dataclass(frozen=True)
class Gene:
    """One morphological parameter: `default` at gene 0, `default ± delta` at squashed ±1."""

    name: str
    default: float
    delta: float
    unit: str = "m"

    @property
    def low(self) -> float:
        return min(self.default - self.delta, self.default + self.delta)

    @property
    def high(self) -> float:
        return max(self.default - self.delta, self.default + self.delta)


def squash(genes: np.ndarray, kind: str) -> np.ndarray:
    """Map raw genes to [-1, 1]: tanh (the paper) or a hard clip (the released code)."""
    if kind == "tanh":
        return np.tanh(genes)
    if kind == "clip":
        return np.clip(genes, -1.0, 1.0)
    raise ValueError(f"unknown body squash {kind!r}; allowed: {', '.join(SQUASHES)}")


def relative(name: str, default: float, rate: float, unit: str = "m") -> Gene:
    """A parameter that varies by ±rate of its hand-designed value."""
    return Gene(name, default, rate * default, unit)


def joint_range(
    name: str, lo: float, hi: float, rate: float, unit: str = "rad"
) -> tuple[Gene, Gene]:
    """The two limits of a joint, each moving by ±rate of the half-range about the midpoint.

    new_lo = mid - (1 + rate*c) * half and new_hi = mid + (1 + rate*c) * half (the released code's
    `computeXmlParams`, docs/fidelity.md).
    """
    half = (hi - lo) / 2.0
    return (
        Gene(f"{name}_lower", lo, -rate * half, unit),
        Gene(f"{name}_upper", hi, rate * half, unit),
    )
