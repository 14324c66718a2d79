"""PyBullet, imported once for every part of coevolve that calls it, and quietly: its import
prints its build time on stderr, in every process (each worker of every run too), which says
nothing a user needs (`provenance.json` records pybullet's version)."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def _stderr_discarded() -> Iterator[None]:
    """The process's stderr (file descriptor 2, which C code writes to) to /dev/null meanwhile."""
    sys.stderr.flush()
    try:
        kept = os.dup(2)
    except OSError:  # no stderr at all: nothing to keep quiet
        yield
        return
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
        yield
    finally:
        os.dup2(kept, 2)
        os.close(kept)


with _stderr_discarded():
    import pybullet as pb

__all__ = ["pb"]
