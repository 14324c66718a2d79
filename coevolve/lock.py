"""A run directory's lock: one process runs a run at a time.

The run layer holds `<run>/.lock` (flock) while it runs and writes who it is into it
(`pid N on HOST since T`), so a second command on the same run (a sweep re-launched while the
first still runs, two Slurm arrays, two machines on a shared file system) is refused with the
name of the one running it. The kernel drops the lock when its process dies: a killed run never
leaves a stale lock. `coevolve.status` and a stopping sweep read the kernel's lock table
(/proc/locks) instead, which never touches the lock itself.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from coevolve import provenance, rundir

FileId = tuple[int, int, int]  # (major, minor, inode), as /proc/locks names a file


@dataclass(frozen=True)
class Holder:
    """Who holds a run's lock, as its lock file says."""

    pid: int
    host: str
    since: str

    def __str__(self) -> str:
        return f"pid {self.pid} on {self.host} since {self.since}"

    @classmethod
    def parse(cls, text: str) -> Holder | None:
        words = text.split()
        if len(words) != 6 or (words[0], words[2], words[4]) != ("pid", "on", "since"):
            return None
        try:
            return cls(int(words[1]), words[3], words[5])
        except ValueError:
            return None


class Busy(Exception):
    """Another process runs this run now."""

    def __init__(self, run_dir: Path, holder: Holder | None) -> None:
        super().__init__(f"{run_dir} is being run by {holder or 'another process'}; "
                         "not starting it twice")
        self.holder = holder


@contextlib.contextmanager
def holding(run_dir: Path) -> Iterator[None]:
    """Hold `run_dir`'s lock for the block, or raise Busy naming who holds it."""
    path = Path(run_dir) / rundir.LOCK
    with rundir.writing(path):
        f = open(path, "a+")  # noqa: SIM115 - closed by the with below, around the run
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            raise Busy(run_dir, Holder.parse(f.read())) from None
        with rundir.writing(path):  # a full disk: one line, not a traceback
            f.seek(0)
            f.truncate()
            f.write(f"{Holder(os.getpid(), socket.gethostname(), provenance.now())}\n")
            f.flush()
        try:
            yield
        finally:
            f.seek(0)
            f.truncate()
            fcntl.flock(f, fcntl.LOCK_UN)


def holder(run_dir: Path) -> Holder | None:
    """Who the lock file names (also when the lock is no longer held: check `held`)."""
    try:
        return Holder.parse((Path(run_dir) / rundir.LOCK).read_text(errors="replace"))
    except OSError:
        return None


def file_id(path: Path) -> FileId:
    st = Path(path).stat()
    return os.major(st.st_dev), os.minor(st.st_dev), st.st_ino


def held() -> dict[FileId, int]:
    """Every file locked on this host, with the pid of the process holding it (Linux's
    /proc/locks; empty where there is none)."""
    try:
        text = Path("/proc/locks").read_text()
    except OSError:
        return {}
    locks: dict[FileId, int] = {}
    for line in text.splitlines():
        parts = line.split()
        at = next((i for i, p in enumerate(parts) if p.count(":") == 2), None)
        if at is None or at == 0:
            continue
        major, minor, inode = parts[at].split(":")
        try:
            locks[(int(major, 16), int(minor, 16), int(inode))] = int(parts[at - 1])
        except ValueError:
            continue
    return locks


__all__ = ["Busy", "Holder", "file_id", "held", "holder", "holding"]
