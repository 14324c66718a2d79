"""The body file: pybullet loads MJCF only from a file, so every new body is written to one first.

It goes to memory-backed /dev/shm where the machine has one that takes it, else to the temporary
directory ($TMPDIR, /tmp). A /dev/shm that is missing, full or refuses the file (containers and
some clusters give 64 MB or none) costs a little speed, said once per process, never the run.
The file lives only while pybullet reads it, so a killed process leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import tempfile
from collections.abc import Iterator

log = logging.getLogger("coevolve")

SHM = "/dev/shm"
_numbers = itertools.count()  # one file name per simulator of this process
_on_disk = False  # this process has left /dev/shm (said once)


def _leave_shm(why: str) -> None:
    global _on_disk
    if not _on_disk:
        log.warning("%s; body files go to %s instead (a little slower)", why,
                    tempfile.gettempdir())
    _on_disk = True


class BodyFile:
    """One simulator's body file (named for its robot), written for each load."""

    def __init__(self, robot: str) -> None:
        self.name = f"coevolve-body-{os.getpid()}-{next(_numbers)}-{robot}.xml"

    def _dir(self) -> str:
        if not _on_disk and not (os.path.isdir(SHM) and os.access(SHM, os.W_OK)):
            _leave_shm(f"{SHM} is missing or not writable")
        return tempfile.gettempdir() if _on_disk else SHM

    @contextlib.contextmanager
    def written(self, mjcf: str) -> Iterator[str]:
        """The path of a file holding `mjcf` while the caller loads it; removed after."""
        path = os.path.join(self._dir(), self.name)
        try:
            _write(path, mjcf)
        except OSError as err:
            if _on_disk:
                raise
            _leave_shm(f"{SHM} cannot take the body file ({err.strerror or err})")
            path = os.path.join(self._dir(), self.name)
            _write(path, mjcf)
        try:
            yield path
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.remove(path)


def _write(path: str, text: str) -> None:
    try:
        with open(path, "w") as f:
            f.write(text)
    except OSError:
        with contextlib.suppress(OSError):  # a full disk may leave the file cut short
            os.remove(path)
        raise
