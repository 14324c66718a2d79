"""The config schema: Hydra structured configs, so a typo'd key, a wrong type or an unknown
choice is refused before anything runs, with Hydra's message naming the key.

Every number the paper or the released code fixes has a key here, with the paper's value as its
default (docs/fidelity.md says where each comes from).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import math
import os
import typing
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hydra.core.config_store import ConfigStore
from hydra.errors import CompactHydraException
from hydra.experimental.callback import Callback
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

from coevolve.evolution import optimisers
from coevolve.evolution.es import ESSettings
from coevolve.world.settings import WorldSettings

if TYPE_CHECKING:
    from coevolve.evolution.engine import EvolutionSettings

CONFIG_DIR = Path(__file__).resolve().parent / "conf"  # the app's config groups (package data)


class Squash(Enum):
    tanh = "tanh"
    clip = "clip"


class Decay(Enum):
    l1 = "l1"
    l2 = "l2"


class Energy(Enum):
    torque = "torque"
    output = "output"


class Loop(Enum):
    compiled = "compiled"  # Bullet's C API from compiled code (coevolve/world/_bullet.c)
    python = "python"  # the reference loop; the same results


class Tracker(Enum):
    none = "none"  # no tracking: the run directory is the whole record
    mlflow = "mlflow"


class Seeding(Enum):
    independent = "independent"  # the seed salted with the condition: independent samples
    paired = "paired"  # the released code: seed s shared by every condition


@dataclass
class RobotConfig:
    name: str = MISSING  # a registered robot (a plain string: it names run directories)
    change_rate: float = 0.2  # ± fraction of the hand-designed value (chains: 0.5)
    angle_range: float | None = None  # chains: ± default angle of an element, rad (135°)
    limit_range: float | None = None  # chains: ± each joint limit, rad (180°)
    start_lift: float | None = None  # walker: extra start height, m (the code: 0.1 co-evolving)
    power: float = MISSING
    motor_coefs: list[float] = MISSING
    min_height: float | None = None  # torso height below which the episode ends, m
    max_pitch: float | None = None  # |pitch| above which the episode ends, rad
    fall_links: list[str] = field(default_factory=list)  # floor contact ends the episode
    limit_penalty: float = 0.0  # per joint at a limit, per step
    floor_penalty: float = 0.0  # per element on the floor, per step
    energy_coef: float = 0.0  # per N·m of summed absolute torque, per step
    # a plugin body's own options (its constructor's keywords beyond the ones above)
    options: dict[str, float] | None = None


@dataclass
class ConditionConfig:
    name: str = MISSING  # a registered condition
    source: str | None = None  # pre_evolved: a finished co-evolving run directory
    # pre_evolved in a sweep: takes <source_sweep>/<robot>/coevolving/seed_<seed>
    source_sweep: str | None = None
    options: dict[str, Any] | None = None  # a plugin condition's own settings


@dataclass
class BudgetConfig:
    name: str = MISSING
    steps: int = MISSING  # environment steps, every episode counted


@dataclass
class EvaluationConfig:
    workers: int = "${coevolve_cores:}"  # type: ignore[assignment]  # default: all cores
    post_eval_episodes: int = 3
    final_episodes: int = 10


def _plain(hint: Any) -> Any:
    """A Literal of strings is typed as str (OmegaConf types no Literal): the settings' own
    check refuses a value outside it, naming the key (an Enum made here would not survive the
    pickling a joblib or submitit job gets)."""
    if typing.get_origin(hint) is typing.Literal and all(isinstance(a, str) for a in
                                                          typing.get_args(hint)):
        return str
    return hint


def _twin(settings: type, name: str, leading: tuple[tuple[str, type, Any], ...] = (),
          **typed: tuple[type, Any]) -> type:
    """A structured-config twin of a frozen settings dataclass: the same fields with the same
    defaults, so each number lives in one place; `typed` swaps a field's type and default (an
    Enum, so Hydra refuses an unknown choice and names the key); `leading` fields come first."""
    hints = typing.get_type_hints(settings)
    spec = [*leading, *((f.name, *typed.get(f.name, (_plain(hints[f.name]), f.default)))
                        for f in dataclasses.fields(settings))]
    twin = dataclasses.make_dataclass(name, [(n, t, field(default=d)) for n, t, d in spec])
    twin.__module__ = __name__
    return twin


@functools.cache
def optimiser_schema(optimiser: optimisers.Optimiser) -> type:
    """The config schema of `es=<optimiser>`: its name, then its settings (es.sigma, ...)."""
    typed = {"decay": (Decay, Decay.l2)} if optimiser.settings is ESSettings else {}
    return _twin(optimiser.settings, f"{optimiser.settings.__name__}Config",
                 (("name", str, optimiser.name),), **typed)


def __getattr__(name: str) -> type:
    """An optimiser's schema by its class name (`coevolve.config.SepCMASettingsConfig`): how a
    config pickled for a joblib or submitit job finds its type again in that process."""
    for optimiser in optimisers.OPTIMISERS:
        schema = optimiser_schema(optimiser)
        if schema.__name__ == name:
            return schema
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass
class BrainConfig:
    hidden: int = 50
    action_noise: float = 0.01
    normaliser_fraction: float = 0.01  # share of episodes whose observations feed the normaliser


@dataclass
class BodyConfig:
    squash: Squash = Squash.tanh  # the paper; clip is what the released code does


WorldConfig = _twin(WorldSettings, "WorldConfig", energy_from=(Energy, Energy.torque),
                    loop=(Loop, Loop(WorldSettings.loop)))


@dataclass
class RunConfig:
    checkpoint_seconds: float = 60.0  # checkpoint once this much time has passed (and at the end)
    variation_every: int = 100_000  # steps between rows of variation.csv


@dataclass
class LoggerConfig:
    """Where runs are also logged as they go (coevolve.tracking); nothing a run computes."""

    name: Tracker = Tracker.none
    tracking_uri: str | None = None  # None: MLflow's own default (MLFLOW_TRACKING_URI, ./mlflow.db)
    experiment: str = "coevolve-${budget.name}"


@dataclass
class Config:
    robot: RobotConfig = MISSING
    condition: ConditionConfig = MISSING
    budget: BudgetConfig = MISSING
    seed: int = 0
    seeding: Seeding = Seeding.independent
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    es: Any = MISSING  # es=<a registered optimiser>: its name and settings (optimiser_schema)
    brain: BrainConfig = field(default_factory=BrainConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    run: RunConfig = field(default_factory=RunConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)


# keys where inf means something: checkpoint only at the end
INFINITE_OK = ("run.checkpoint_seconds",)

# keys that change how fast a run goes or where it is also logged, never what it computes: a run
# may resume with others (`logger` itself too: runs made before it existed have none)
NON_RESULT_KEYS = ("evaluation.workers", "world.loop", "run.checkpoint_seconds", "logger",
                   *(f"logger.{f.name}" for f in dataclasses.fields(LoggerConfig)))


def available_cores() -> int:
    """CPUs this job may use: Slurm's allocation, else the affinity mask."""
    slurm = os.environ.get("SLURM_CPUS_PER_TASK")
    if slurm and slurm.isdigit():
        return int(slurm)
    return len(os.sched_getaffinity(0))


def default_workers() -> int:
    """All the cores this job may use, shared among the jobs a launcher runs at once, so a
    parallel sweep does not oversubscribe the machine: Slurm's allocation as it is; else the
    launcher's cpus_per_task (submitit_local); else the cores split among joblib's n_jobs."""
    cores = available_cores()
    if "SLURM_CPUS_PER_TASK" in os.environ:
        return max(1, cores)
    try:
        from hydra.core.hydra_config import HydraConfig

        launcher = HydraConfig.get().launcher
    except ValueError:  # not inside a Hydra job
        return max(1, cores)
    cpus = OmegaConf.select(launcher, "cpus_per_task", default=None)
    if cpus is not None and cpus >= 1:
        return int(cpus)
    n_jobs = OmegaConf.select(launcher, "n_jobs", default=1)
    jobs = cores if n_jobs is None or n_jobs < 1 else int(n_jobs)
    return max(1, cores // jobs)


def register() -> None:
    if not OmegaConf.has_resolver("coevolve_cores"):
        OmegaConf.register_new_resolver("coevolve_cores", default_workers)
    if not OmegaConf.has_resolver("coevolve_jobs"):  # the local launcher preset's n_jobs
        OmegaConf.register_new_resolver("coevolve_jobs", available_cores)
    store = ConfigStore.instance()
    store.store(name="schema", node=Config)
    for optimiser in optimisers.OPTIMISERS:  # es=<name>: each optimiser's own keys, typed
        store.store(group="es", name=optimiser.name, node=optimiser_schema(optimiser))


class ConfigError(CompactHydraException, ValueError):
    """A composed config with a value outside what is allowed (Hydra prints just the message)."""


def typed(cfg: DictConfig) -> DictConfig:
    """`cfg` merged onto the schema: a config that did not come through the defaults list (a run
    repeated from its saved .hydra/config.yaml, a `+key=...` override) is type-checked too, and
    a key the schema does not know is refused, named."""
    # as plain values: a typed node merges its own (forced-in) keys past the struct check
    task = {k: v for k, v in OmegaConf.to_container(cfg, resolve=False).items()  # type: ignore
            if k != "hydra"}
    es = task.pop("es", None) or {}
    try:
        schema = optimiser_schema(optimisers.optimiser(es.get("name") or optimisers.DEFAULT))
    except ValueError as err:  # an unknown optimiser: the registered ones, listed
        raise ConfigError(f"es.name: {err}") from None
    try:
        base = OmegaConf.structured(Config)
        base.es = OmegaConf.structured(schema)  # es: the schema of the optimiser it names
        return OmegaConf.merge(base, {**task, "es": es})  # type: ignore[return-value]
    except OmegaConfBaseException as err:  # its message names the key (full_key: ...)
        raise ConfigError(f"config does not fit the schema: {err}") from None


def validate(cfg: DictConfig) -> None:
    """Range checks a schema cannot express; one message naming the key and what is allowed.
    Whatever else goes wrong while checking (a key left at ???, a plugin that does not load, a
    robot its registry lacks) is a ConfigError too: a refused config is one line and creates
    nothing."""
    from coevolve.registry import PluginError

    try:
        _check_ranges(cfg)
    except (ConfigError, PluginError) as err:
        raise ConfigError(str(err)) from None
    except MissingMandatoryValue as err:
        raise ConfigError(f"{err.full_key} has no value (???): set it, e.g. "
                          f"{err.full_key}=...") from None
    except Exception as err:  # noqa: BLE001 - any of them: one line naming it
        raise ConfigError(f"the config could not be checked: {type(err).__name__}: {err}") \
            from None


def _check_ranges(cfg: DictConfig) -> None:
    from coevolve import robots  # the registries: load the plugins, so only when validating
    from coevolve.evolution import conditions

    for key, allowed_names in (("robot.name", robots.names()),
                               ("condition.name", conditions.names())):
        if OmegaConf.select(cfg, key) not in allowed_names:
            raise ConfigError(f"{key}={OmegaConf.select(cfg, key)} is not allowed: it must be "
                              f"one of {', '.join(allowed_names)}")
    checks: list[tuple[str, bool, str]] = [
        ("budget.steps", cfg.budget.steps > 0, "> 0"),
        ("evaluation.workers", cfg.evaluation.workers >= 1, ">= 1"),
        ("evaluation.post_eval_episodes", cfg.evaluation.post_eval_episodes >= 1, ">= 1"),
        ("evaluation.final_episodes", cfg.evaluation.final_episodes >= 1, ">= 1"),
        ("brain.hidden", cfg.brain.hidden >= 1, ">= 1"),
        ("world.max_steps", cfg.world.max_steps >= 1, ">= 1"),
        ("world.substeps", cfg.world.substeps >= 1, ">= 1"),
        ("world.timestep", cfg.world.timestep > 0, "> 0"),
        ("run.variation_every", cfg.run.variation_every >= 1, ">= 1"),
        ("seed", 0 <= cfg.seed < 2**63, "an integer in [0, 2^63)"),
    ]
    for key, ok, allowed in checks:
        if not ok:
            raise ConfigError(f"{key}={OmegaConf.select(cfg, key)} is not allowed: it must be "
                              f"{allowed}")
    for key, value in _numbers(plain(cfg)):  # a NaN or inf anywhere would poison a run silently
        if not math.isfinite(value) and not (key in INFINITE_OK and value == math.inf):
            raise ConfigError(f"{key}={value} is not allowed: it must be a finite number"
                              + (" (or inf)" if key in INFINITE_OK else ""))
    try:  # the optimiser's own ranges (es.pairs >= 1, es.sigma > 0, ...)
        optimisers.settings_of(plain(cfg)["es"])
    except ValueError as err:
        raise ConfigError(f"es: {err}") from None
    fraction = cfg.brain.normaliser_fraction
    if not 0 <= fraction <= 1:
        raise ConfigError(f"brain.normaliser_fraction={fraction} is not allowed: it must be in "
                          "[0, 1]")
    robot = robots.robot(cfg.robot.name)
    if len(cfg.robot.motor_coefs) != robot.n_motors:
        raise ConfigError(f"robot.motor_coefs has {len(cfg.robot.motor_coefs)} values; "
                          f"{robot.name} has {robot.n_motors} motors")
    options = dict(robots.body_options(plain(cfg)["robot"]))
    try:
        robot.make_body(**options)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"robot: the body options {options} are not allowed: {err}") from None
    cond = conditions.condition(cfg.condition.name)
    if cond.needs_source:
        if (cfg.condition.source is None) == (cfg.condition.source_sweep is None):
            source = conditions.condition(str(cond.source)).label
            raise ConfigError(f"condition={cond.name} needs exactly one of condition.source=<a "
                              f"{source} run dir> or condition.source_sweep=<a {source} sweep "
                              "dir>")
    elif cfg.condition.source is not None or cfg.condition.source_sweep is not None:
        takes = [c.name for c in conditions.CONDITIONS if c.needs_source]
        raise ConfigError(f"condition.source is only for condition={'|'.join(takes)}, not "
                          f"{cfg.condition.name}")
    try:
        cond.configured(plain(cfg)["condition"].get("options"))
    except ValueError as err:
        raise ConfigError(f"condition.options: {err}") from None
    if cfg.logger.name == Tracker.mlflow and importlib.util.find_spec("mlflow") is None:
        raise ConfigError("logger=mlflow needs the mlflow package: pip install -e '.[mlflow]' "
                          "(or logger=none)")


class ValidateConfig(Callback):
    """Hydra callback: refuse a bad config before Hydra makes a run or sweep directory.

    A sweep checks its base config here; swept values are checked by each job, which then fails
    alone and is named in the sweep summary. (Hydra turns a callback's exception into a warning,
    so this exits instead.)"""

    def _check(self, config: DictConfig) -> None:
        from coevolve.registry import PluginError

        try:
            validate(typed(config))
        except (ConfigError, PluginError) as err:
            raise SystemExit(f"coevolve: {err}") from None

    @staticmethod
    def _check_writable(directory: str, must_exist_writable: bool) -> None:
        """A directory Hydra would fail to make (or, for a sweep, to write multirun.yaml in)
        is refused in one line. An existing run directory is left to the run layer: a finished
        run in a read-only directory still says so."""
        from coevolve import rundir

        path = Path(directory)
        blocked = rundir.unwritable(path) if must_exist_writable or not path.exists() else None
        if blocked is not None:
            raise SystemExit(f"coevolve: {rundir.unwritable_message(path, blocked)}")

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._check(config)
        self._check_writable(config.hydra.run.dir, must_exist_writable=False)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._check(config)
        self._check_writable(config.hydra.sweep.dir, must_exist_writable=True)


def _numbers(node: Any, key: str = "") -> list[tuple[str, float]]:
    """(dotted key, value) of every float in a plain config, list items included."""
    if isinstance(node, dict):
        return [kv for k, v in node.items() for kv in _numbers(v, f"{key}.{k}" if key else k)]
    if isinstance(node, list):
        return [kv for i, v in enumerate(node) for kv in _numbers(v, f"{key}[{i}]")]
    return [(key, node)] if isinstance(node, float) else []


def plain(cfg: DictConfig) -> dict[str, Any]:
    """The resolved config as plain Python values (enums as their names)."""
    return OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)  # type: ignore[return-value]


# ------------------------------------------------------------- config -> the engine's settings
def settings_from(cfg: dict[str, Any],
                  source: dict[str, Any] | None = None) -> EvolutionSettings:
    """Plain resolved config (and a pre-evolved source) -> the engine's settings."""
    from coevolve import robots
    from coevolve.evolution.engine import EvolutionSettings  # the simulator: only to build a run

    robot = cfg["robot"]
    optimiser, es = optimisers.settings_of(cfg["es"])
    task = dataclasses.replace(
        robots.robot(robot["name"]).task, power=robot["power"],
        motor_coefs=tuple(robot["motor_coefs"]),
        min_height=robot["min_height"], max_pitch=robot["max_pitch"],
        fall_links=tuple(robot["fall_links"]), limit_penalty=robot["limit_penalty"],
        floor_penalty=robot["floor_penalty"], energy_coef=robot["energy_coef"])
    return EvolutionSettings(
        robot=robot["name"], condition=cfg["condition"]["name"], seed=cfg["seed"],
        budget_steps=cfg["budget"]["steps"], workers=cfg["evaluation"]["workers"],
        optimiser=optimiser.name, es=es, hidden=cfg["brain"]["hidden"],
        action_noise=cfg["brain"]["action_noise"],
        normaliser_fraction=cfg["brain"]["normaliser_fraction"],
        post_eval_episodes=cfg["evaluation"]["post_eval_episodes"],
        final_episodes=cfg["evaluation"]["final_episodes"],
        variation_every=cfg["run"]["variation_every"],
        checkpoint_seconds=cfg["run"]["checkpoint_seconds"],
        squash=source["squash"] if source else cfg["body"]["squash"],
        world=WorldSettings(**cfg["world"]),
        source_body=tuple(source["genes"]) if source else None,
        condition_options=tuple((cfg["condition"].get("options") or {}).items()),
        task=task, body_options=robots.body_options(robot), seeding=cfg["seeding"])
