"""The surface every body offers: gene names, defaults, ranges, genes -> physical values -> MJCF."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from coevolve.body.genes import SQUASHES, Gene, squash


@dataclass(frozen=True)
class BodyPlan:
    """A body built from genes: what the world needs to load and judge it."""

    robot: str
    physical: dict[str, float]
    mjcf: str
    height_offset: float  # added to the termination height (taller robots must stay taller)


class Body(ABC):
    """A robot whose morphology is a fixed-length vector of genes (all zeros = hand-designed)."""

    robot: ClassVar[str]
    genes: tuple[Gene, ...]

    def __init__(self, squash: str = "tanh") -> None:
        if squash not in SQUASHES:
            raise ValueError(f"unknown body squash {squash!r}; allowed: {', '.join(SQUASHES)}")
        self.squash = squash
        self.genes = self.make_genes()
        self._defaults = np.array([g.default for g in self.genes])
        self._deltas = np.array([g.delta for g in self.genes])

    @property
    def n_genes(self) -> int:
        return len(self.genes)

    @property
    def gene_names(self) -> tuple[str, ...]:
        return tuple(g.name for g in self.genes)

    @property
    def defaults(self) -> dict[str, float]:
        return {g.name: g.default for g in self.genes}

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        return {g.name: (g.low, g.high) for g in self.genes}

    def zeros(self) -> np.ndarray:
        """The genes of the hand-designed body."""
        return np.zeros(self.n_genes)

    def check(self, genes: np.ndarray | list[float]) -> np.ndarray:
        """Genes as a float vector, or one clear error naming the robot and what was expected."""
        arr = np.asarray(genes, dtype=float)
        if arr.ndim != 1 or arr.shape[0] != self.n_genes:
            raise ValueError(
                f"{self.robot}: expected {self.n_genes} body genes, received shape {arr.shape}"
            )
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{self.robot}: body gene {i} ({self.genes[i].name}) is {arr[i]};"
                " genes must be finite"
            )
        return arr

    def physical(self, genes: np.ndarray | list[float]) -> dict[str, float]:
        """Gene name -> physical value (SI units, radians), always inside the gene's range."""
        s = squash(self.check(genes), self.squash)
        values = self._defaults + s * self._deltas
        return {g.name: float(v) for g, v in zip(self.genes, values, strict=True)}

    def plan(self, genes: np.ndarray | list[float]) -> BodyPlan:
        values = self.physical(genes)
        mjcf, offset = self.build(values)
        return BodyPlan(self.robot, values, mjcf, offset)

    def mjcf(self, genes: np.ndarray | list[float]) -> str:
        return self.plan(genes).mjcf

    @abstractmethod
    def make_genes(self) -> tuple[Gene, ...]:
        """The robot's genes, in genome order, with this body's variation ranges."""

    @abstractmethod
    def build(self, values: dict[str, float]) -> tuple[str, float]:
        """Physical values -> (MJCF text, termination-height offset)."""
