"""The compiled episode loop (`_bullet.c`): whether this process can run it, and if not, why.

`_bullet` is a C extension built at install where a C compiler is present (setup.py). It steps an
episode through Bullet's C client API on the pybullet client a Simulator opened, computing what
the Python loop computes, bit for bit (tests/test_world.py compares the two). Where it cannot
run, episodes run the Python loop and the process says why in one log line: no compiler at
install, a build older than its source, a pybullet build without the symbol table the extension
reads its client table from, or a task with rules the compiled loop does not implement.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import logging
from pathlib import Path
from types import ModuleType

from coevolve.world.physics import pb
from coevolve.world.tasks import Task

log = logging.getLogger(__name__)

LOOPS = ("compiled", "python")
SOURCE = Path(__file__).with_name("_bullet.c")
# the Task fields whose rules _bullet.c implements (it reads them through episode.py's _Rules)
TASK_FIELDS = frozenset({
    "robot", "power", "motor_coefs", "contact_links", "fall_links", "min_height", "max_pitch",
    "limit_penalty", "floor_penalty", "energy_coef", "body_speed_penalty"})


@functools.cache
def extension() -> ModuleType | str:
    """The extension, bound to this process's pybullet, or why there is none."""
    try:
        from coevolve.world import _bullet  # type: ignore[attr-defined]
    except ImportError as err:
        return (f"the compiled loop is not built ({err}); `make install` builds it where a C "
                "compiler is present")
    built_from = _bullet.SOURCE_DIGEST  # the SHA-256 of the source it was compiled from
    if SOURCE.exists() and hashlib.sha256(SOURCE.read_bytes()).hexdigest() != built_from:
        return "the compiled loop was built from another version of _bullet.c: run make install"
    try:
        _bullet.bind(pb.__file__)
    except (ImportError, OSError) as err:
        return f"the compiled loop cannot drive this pybullet: {err}"
    return _bullet


def unavailable(task: Task) -> str | None:
    """Why episodes of `task` cannot run the compiled loop here (None: they can)."""
    ext = extension()
    if isinstance(ext, str):
        return ext
    unknown = {f.name for f in dataclasses.fields(task)} - TASK_FIELDS
    if unknown:
        return (f"the task of {task.robot} has rules the compiled loop does not implement: "
                f"{', '.join(sorted(unknown))}")
    return None


@functools.cache
def say(reason: str) -> None:
    """One log line per reason and process."""
    log.warning("episodes run the Python loop (world.loop=python): %s", reason)
