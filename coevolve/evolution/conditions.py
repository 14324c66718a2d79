"""The conditions: which genes evolve, from which body, under which seed salt (docs/evolution.md:
conditions differ only in this), registered under a name (entry-point group
`coevolve.conditions`), the paper's three exactly as a plugin registers its own.

A condition's own settings are its dataclass fields; the config's `condition.options` sets them
(say `condition.options.body_steps=2000000` for a condition whose body evolves only that long).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from coevolve.registry import Registry


@dataclass(frozen=True)
class Condition:
    """What one condition of an experiment is.

    The optimiser's vector is the brain, followed by the body genes when `evolves_body`;
    `mask(steps)` says which of its genes move in a generation that starts after `steps`
    environment steps (None: all of them), and the optimiser leaves the others where they are.
    """

    name: str  # the config's condition.name and the run directories' second level
    salt: int  # salts the run seed (seeding=independent): fixed forever, unique per condition
    label: str  # in figures and tables: 'co-evolving'
    colour: str | None = None  # in figures ('#d55e00'); None: one of the palette's spare ones
    evolves_body: bool = False  # the body genes are in the optimiser's vector
    source: str | None = None  # the condition of the finished run whose best body this one takes

    @property
    def needs_source(self) -> bool:
        return self.source is not None

    @property
    def masks_vary(self) -> bool:
        """Whether `mask` ever returns anything but None (the engine then keeps each
        generation's episodes apart: the next generation's mask waits for this one's steps)."""
        return type(self).mask is not Condition.mask

    def initial_body(self, n_body: int, source_body: np.ndarray | None = None) -> np.ndarray:
        """The body genes of generation 0: the hand-designed body (zeros), or the source's."""
        if not self.needs_source:
            return np.zeros(n_body)
        if source_body is None:
            raise ValueError(f"condition {self.name} needs the body genes of a finished "
                             f"{self.source} run")
        return np.array(source_body, dtype=float)

    def mask(self, steps: int, n_brain: int, n_body: int) -> np.ndarray | None:
        """Which genes of the optimiser's vector evolve after `steps` environment steps."""
        return None

    def configured(self, options: Mapping[str, Any] | None) -> Condition:
        """This condition with its own settings from `condition.options`."""
        if not options:
            return self
        fields = {f.name for f in dataclasses.fields(self)} - {f.name for f in
                                                                dataclasses.fields(Condition)}
        unknown = sorted(set(options) - fields)
        if unknown:
            raise ValueError(f"condition {self.name} has no option {', '.join(unknown)}; its "
                             f"options: {', '.join(sorted(fields)) or 'none'}")
        return dataclasses.replace(self, **dict(options))


def _lacks(condition: Condition) -> list[str]:
    out = []
    if not isinstance(condition.salt, int) or isinstance(condition.salt, bool) or not (
            0 <= condition.salt < 2**32):
        out.append(f"has salt {condition.salt!r}, not an integer in [0, 2^32)")
    if not condition.label:
        out.append("has no label (its name in figures)")
    return out


CONDITIONS: Registry[Condition] = Registry("condition", "coevolve.conditions", Condition, _lacks,
                                           unique=("salt",))


condition = CONDITIONS.get  # the condition registered under a name, or one message listing them
names = CONDITIONS.names


# ---------------------------------------------------------------------- the paper's conditions
# the salts are fixed forever: changing one changes every result of that condition
FIXED = Condition("fixed", salt=1, label="fixed", colour="#0173b2")
COEVOLVING = Condition("coevolving", salt=2, label="co-evolving", colour="#d55e00",
                       evolves_body=True)
PRE_EVOLVED = Condition("pre_evolved", salt=3, label="pre-evolved", colour="#029e73",
                        source="coevolving")
