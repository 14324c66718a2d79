"""One registry per kind of thing (robots, conditions, optimisers), filled from entry points.

A package registers a thing by naming it in its own metadata, under the kind's entry-point group:

    [project.entry-points."coevolve.robots"]
    hexapod = "my_package.robot:HEXAPOD"

coevolve registers the paper's robots, conditions and optimiser (and sep-CMA-ES) the same way (its
pyproject.toml).
Entry points are read from the installed metadata, so every process sees the same registry: the
run's, and each evaluation worker's (they start by spawn and inherit no registration made at run
time). A registry is read on first use, once per process.

A package's config group files (say `robot/hexapod.yaml`) join Hydra's search path through the
`coevolve.conf` group (its value: the package holding them), read by hydra_plugins/coevolve_conf.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from importlib.metadata import EntryPoint, entry_points
from typing import Generic, TypeVar

T = TypeVar("T")
CONF_GROUP = "coevolve.conf"  # entry points naming a package of config group files
DIST = "coevolve"


class PluginError(ValueError):
    """A registration that cannot be used, or a name nothing registers: says which and why."""


def origin(ep: EntryPoint) -> str:
    """'coevolve-hexapod (entry point coevolve.robots: hexapod = my_package:HEXAPOD)'."""
    dist = ep.dist.name if ep.dist is not None else "an unknown package"
    return f"{dist} (entry point {ep.group}: {ep.name} = {ep.value})"


class Registry(Generic[T]):
    """The things of one kind, by name, from the entry points of `group`.

    `check(thing)` returns what the thing lacks (empty when it is usable); `unique` names the
    attributes no two things may share (a condition's seed salt). A registration that does not
    load, is not a `kind`, lacks something, shares a unique value or is registered twice stops
    with one message naming the package and the entry point.
    """

    def __init__(self, kind: str, group: str, cls: type[T],
                 check: Callable[[T], list[str]] | None = None,
                 unique: tuple[str, ...] = ()) -> None:
        self.kind, self.group, self.cls = kind, group, cls
        self._check = check or (lambda thing: [])
        self._unique = unique
        self._things: dict[str, T] | None = None
        self._origins: dict[str, str] = {}

    def _load(self) -> dict[str, T]:
        if self._things is not None:
            return self._things
        things: dict[str, T] = {}
        for ep in sorted(entry_points(group=self.group), key=lambda e: e.name):
            where = origin(ep)
            if ep.name in things:
                raise PluginError(f"{self.kind} {ep.name!r} is registered twice: by "
                                  f"{self._origins[ep.name]} and by {where}")
            try:
                thing = ep.load()
            except Exception as err:
                raise PluginError(f"{where} does not load: {type(err).__name__}: {err}") from err
            if not isinstance(thing, self.cls):
                raise PluginError(f"{where} is a {type(thing).__name__}, not a coevolve "
                                  f"{self.kind} ({self.cls.__module__}.{self.cls.__name__})")
            name = getattr(thing, "name", None)
            if name != ep.name:
                raise PluginError(f"{where} registers a {self.kind} named {name!r}; the entry "
                                  f"point's name must be the {self.kind}'s name")
            lacks = self._check(thing)
            if lacks:
                raise PluginError(f"{where}: the {self.kind} {ep.name!r} " + "; ".join(lacks))
            for attr in self._unique:
                same = [n for n, t in things.items() if getattr(t, attr) == getattr(thing, attr)]
                if same:
                    raise PluginError(f"{where}: the {self.kind} {ep.name!r} has {attr} "
                                      f"{getattr(thing, attr)!r}, as {same[0]!r} of "
                                      f"{self._origins[same[0]]} has; each needs its own")
            things[ep.name] = thing
            self._origins[ep.name] = where
        if not things:
            raise PluginError(f"no {self.kind} is registered (entry-point group {self.group}): "
                              f"the installed {DIST} metadata is older than its code (or a stale "
                              f"{DIST}.egg-info in the current directory shadows it); install it "
                              "again (make install, or pip install -e .)")
        self._things = things
        return things

    def names(self) -> tuple[str, ...]:
        """Every registered name, sorted."""
        return tuple(self._load())

    def get(self, name: str) -> T:
        """The thing registered as `name`, or one message listing what is registered."""
        things = self._load()
        if name not in things:
            raise PluginError(f"unknown {self.kind} {name!r}; registered: "
                              f"{', '.join(self.names())} (a plugin registers one under the "
                              f"entry-point group {self.group})")
        return things[name]

    def origin(self, name: str) -> str:
        """Which package registered `name` (for messages)."""
        self.get(name)
        return self._origins[name]

    def __contains__(self, name: object) -> bool:
        return name in self._load()

    def __iter__(self) -> Iterator[T]:
        things = self._load()
        return iter([things[n] for n in self.names()])


def config_packages() -> list[str]:
    """The packages whose config group files join Hydra's search path (group coevolve.conf)."""
    return [ep.value.strip() for ep in sorted(entry_points(group=CONF_GROUP),
                                              key=lambda e: e.name)]
