"""The optimisers: ask/tell searches over the genome, registered under a name (entry-point group
`coevolve.optimisers`), the paper's OpenAI-ES exactly as a plugin registers its own.

An optimiser is its settings (a frozen dataclass whose fields, with their defaults, are the
config's `es.<field>` keys when `es=<name>`; it validates itself and says how many candidates a
generation has) and a `search(x0, settings, seed=, salt=)` that starts a `Search`. The engine
evaluates a generation's candidates and its centroid, tells the search their returns, applies the
condition's gene mask, and checkpoints the search's `state_dict()` (arrays only: `.npz`, no
pickle). A search's random draws are a function of (seed, salt, generation), so a state of
arrays resumes it bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from coevolve.evolution.cmaes import SepCMAES, SepCMASettings
from coevolve.evolution.es import ESSettings, OpenAIES
from coevolve.registry import Registry

DEFAULT = "openai_es"  # the paper's; a run recorded before optimisers were registered used it


class Search(Protocol):
    """One run's optimiser: what the engine asks of it."""

    @property
    def population(self) -> int: ...  # candidates per generation
    @property
    def generation(self) -> int: ...  # generations told so far
    @property
    def centroid(self) -> np.ndarray: ...  # a copy of the search's centre (evaluated too)
    def ask(self) -> np.ndarray: ...  # (population, n): the same rows until the next tell
    def tell(self, fitness: np.ndarray) -> None: ...  # one return per candidate, higher better
    def set_mask(self, mask: np.ndarray | None) -> None: ...  # genes that move (None: all)
    def state_dict(self) -> dict[str, np.ndarray]: ...  # arrays, with an int "generation"
    def load_state_dict(self, state: Mapping[str, np.ndarray]) -> None: ...


@dataclass(frozen=True)
class Optimiser:
    """A registered optimiser: its name (the config's es=<name>), settings class and search."""

    name: str
    settings: type  # a frozen dataclass: every field has a default, and `population` a property
    search: Callable[..., Search]  # search(x0, settings, *, seed, salt) -> Search
    label: str  # in tables and figures: 'OpenAI-ES'

    def configured(self, options: Mapping[str, Any] | None = None) -> Any:
        """The settings with these `es.<key>` values (the rest at their defaults), or one
        message naming the optimiser and the key."""
        options = dict(options or {})
        fields = {f.name for f in dataclasses.fields(self.settings)}
        unknown = sorted(set(options) - fields)
        if unknown:
            raise ValueError(f"optimiser {self.name} has no setting {', '.join(unknown)}; its "
                             f"settings: {', '.join(sorted(fields))}")
        try:
            return self.settings(**options)
        except (TypeError, ValueError) as err:
            raise ValueError(f"optimiser {self.name}: {err}") from None

    def start(self, x0: np.ndarray, settings: Any, seed: int,
              salt: tuple[int, ...] = ()) -> Search:
        """A fresh search from x0."""
        if not isinstance(settings, self.settings):
            raise TypeError(f"optimiser {self.name} takes {self.settings.__name__}, not "
                            f"{type(settings).__name__}")
        return self.search(x0, settings, seed=seed, salt=salt)


def _lacks(optimiser: Optimiser) -> list[str]:
    settings = optimiser.settings
    if not (isinstance(settings, type) and dataclasses.is_dataclass(settings)):
        return [f"has settings {settings!r}, not a dataclass"]
    out = [f"has a setting {f.name!r} without a default" for f in dataclasses.fields(settings)
           if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if "name" in {f.name for f in dataclasses.fields(settings)}:
        out.append("has a setting named 'name' (es.name is the optimiser's own name)")
    if out:
        return out
    try:
        population = settings().population
    except Exception as err:  # noqa: BLE001 - said in the registry's message
        return [f"has settings whose defaults do not give a population ({err})"]
    if not isinstance(population, int) or population < 1:
        out.append(f"has settings whose population is {population!r}, not an integer >= 1")
    if not callable(optimiser.search):
        out.append(f"has search {optimiser.search!r}, which is not callable")
    if not optimiser.label:
        out.append("has no label (its name in tables)")
    return out


OPTIMISERS: Registry[Optimiser] = Registry("optimiser", "coevolve.optimisers", Optimiser, _lacks)


optimiser = OPTIMISERS.get  # the optimiser registered under a name, or one message listing them
names = OPTIMISERS.names


def settings_of(es: Mapping[str, Any]) -> tuple[Optimiser, Any]:
    """The optimiser a config's `es` section names (none named: OpenAI-ES, as every run made
    before optimisers were registered) and its settings."""
    options = dict(es)
    chosen = optimiser(options.pop("name", None) or DEFAULT)
    return chosen, chosen.configured(options)


# ---------------------------------------------------------------------- the shipped optimisers
OPENAI_ES = Optimiser("openai_es", ESSettings, OpenAIES.from_settings, label="OpenAI-ES")
SEP_CMAES = Optimiser("sep_cmaes", SepCMASettings, SepCMAES, label="sep-CMA-ES")
