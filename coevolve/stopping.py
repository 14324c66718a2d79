"""Stopping well: what SIGTERM and SIGINT do to a run.

SIGTERM (scancel, a Slurm time limit or pre-emption, `docker stop`, a shutdown) and SIGINT
(Ctrl-C) raise `Interrupted` in the run at once, wherever it is. That is safe: every file of a
run directory is written atomically (a run survives SIGKILL at any moment), the engine keeps its
last completed generation in its checkpoint on the way out, and the run layer records the run as
`interrupted`; the process then exits with 128 + the signal number. Later signals are ignored
while the run winds down (a second Ctrl-C, the SIGTERM that follows a Slurm requeue), so the
winding down is never cut short by one of them.

A process whose runs are its descendants (a joblib or submitit_local sweep's driver) passes the
signal on to each of them that holds a run's lock and waits for them to record it (at most
`PASS_ON_SECONDS`) before it stops itself: joblib kills its workers outright once the driver
stops.

A job system's own handler of a user signal (submitit checkpoints and requeues a job on USR2
before its time limit) stays in charge of that signal: the run only learns that it is stopping,
and whether the job was requeued.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import FrameType
from typing import Any

from coevolve import lock

log = logging.getLogger("coevolve")

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
# what job systems warn a job with before its end (submitit: USR2, or $SUBMITIT_PREEMPT_SIGNAL)
REQUEUE_SIGNALS = (signal.SIGUSR1, signal.SIGUSR2)

Handler = Callable[[int, FrameType | None], Any]
PASS_ON_SECONDS = 30.0  # how long a sweep's driver waits for its jobs' runs to stop


class Interrupted(BaseException):
    """A stop signal ended the run. A BaseException, like KeyboardInterrupt: no `except
    Exception` (a sweep's one-failed-job rule) takes it for a failed run."""

    def __init__(self, signum: int, requeued: bool = False) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.requeued = requeued  # the job system put the job back in its queue

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """The shell's convention for a process ended by a signal."""
        return 128 + self.signum


class _Stopper:
    """The handlers, one per process: the first stop raises, the rest find the process already
    stopping (also once the run's block has ended: a sweep unwinding after its job stopped)."""

    def __init__(self) -> None:
        self.stopping: int | None = None
        self.depth = 0  # nested blocks (a job of the basic launcher inside its sweep's)

    def stop(self, signum: int, frame: FrameType | None) -> None:
        if self.stopping is not None:
            return
        self.stopping = signum
        pass_on(signum)
        raise Interrupted(signum)

    def around(self, theirs: Handler) -> Handler:
        """`theirs` (submitit's requeue), telling the run it stops: submitit ends the process
        with SystemExit once it has requeued the job, or raises its error when it does not
        requeue (timed out too many times), which the run records as its failure."""
        def requeue(signum: int, frame: FrameType | None) -> None:
            if self.stopping is not None:
                return
            self.stopping = signum
            try:
                theirs(signum, frame)
            except SystemExit:
                raise Interrupted(signum, requeued=True) from None
            self.stopping = None  # it only took note (submitit on a secondary task): go on
        return requeue


_stopper = _Stopper()


def stopped_by() -> str | None:
    """The stop signal this process is stopping for (None: it is not stopping)."""
    return None if _stopper.stopping is None else signal.Signals(_stopper.stopping).name


def _parent(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat[stat.rindex(")") + 2:].split()[1])  # after "pid (comm) state"


def _descends_from(pid: int, ancestor: int) -> bool:
    for _ in range(32):  # a job's process is a child (joblib) or a grandchild (submitit_local)
        parent = _parent(pid)
        if parent is None or parent <= 1:
            return False
        if parent == ancestor:
            return True
        pid = parent
    return False


def _child_runs() -> set[int]:
    """The processes under this one that run a run now (they hold a lock: a run directory's)."""
    me = os.getpid()
    return {pid for pid in lock.held().values() if pid != me and _descends_from(pid, me)}


def pass_on(signum: int, patience: float = PASS_ON_SECONDS) -> None:
    """Send `signum` to the processes under this one that run a run, and wait until they have
    stopped it (released its lock), at most `patience` seconds."""
    children = _child_runs()
    for pid in children:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signum)
    deadline = time.monotonic() + patience
    while children and time.monotonic() < deadline:
        time.sleep(0.05)
        children &= _child_runs()
    if children:
        log.warning("%d job(s) did not stop within %.0f s of %s", len(children), patience,
                    signal.Signals(signum).name)


@contextlib.contextmanager
def stop_signals() -> Iterator[None]:
    """While the block runs, SIGTERM and SIGINT raise `Interrupted` in it (see the module
    docstring). A signal the process was started ignoring stays ignored (`nohup`, a background
    job of a script); outside the main thread, where Python cannot take signals, nothing
    changes. The handlers before are restored on the way out, but for a process that is
    stopping: it ignores further stop signals to its end (its exit handlers, a sweep's summary)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _stopper.depth == 0:
        _stopper.stopping = None
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS + REQUEUE_SIGNALS}
    for s in STOP_SIGNALS:
        if before[s] is not signal.SIG_IGN:
            signal.signal(s, _stopper.stop)
    for s in REQUEUE_SIGNALS:
        if callable(before[s]) and before[s] != _stopper.stop:
            signal.signal(s, _stopper.around(before[s]))
    _stopper.depth += 1
    try:
        yield
    finally:
        _stopper.depth -= 1
        for s, handler in before.items():
            if handler is not None and not (s in STOP_SIGNALS and _stopper.stopping):
                signal.signal(s, handler)


__all__ = ["Interrupted", "STOP_SIGNALS", "pass_on", "stop_signals", "stopped_by"]
