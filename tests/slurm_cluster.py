"""pytest fixtures for a real, throw-away, single-node Slurm cluster on localhost.

The cluster (munged, MariaDB, slurmdbd, slurmctld, slurmd, with accounting) is
started once per test session by ``scripts/slurm-local.sh up`` in a fresh state
directory and stopped by ``scripts/slurm-local.sh down`` at the end of the
session, also when tests fail or the run is interrupted.

Registering (in ``tests/conftest.py``; this module is importable both as
``slurm_cluster`` and as ``tests.slurm_cluster``)::

    pytest_plugins = ["slurm_cluster"]

Using::

    @pytest.mark.slurm
    def test_sweep(slurm, tmp_path):            # `slurm`: per-test job clean-up
        subprocess.run([sys.executable, "app.py", "--multirun",
                        "hydra/launcher=submitit_slurm", ...],
                       env=slurm.env(), timeout=120, check=True)
        ids = slurm.running_job_ids()            # squeue, RUNNING only

Fixtures:

``slurm_cluster`` (session)
    A :class:`SlurmCluster`. ``os.environ["SLURM_CONF"]`` points at the cluster
    while the session runs, so subprocesses (Hydra with
    ``hydra/launcher=submitit_slurm``, sbatch, squeue, ...) find it.
``slurm`` (function)
    The same object; after the test it cancels the jobs the test left behind
    and waits for the queue to drain, so a failed test cannot block the 2 CPUs
    of the next one.

Skips (with the reason) when Slurm is not installed or the tests do not run
as root. Set ``COEVOLVE_REQUIRE_SLURM=1`` (as CI does after
``scripts/slurm-local.sh install``) to turn those skips into failures. When the
packages are there but the cluster does not come up, the fixture *fails* with
the tails of the daemon logs: a broken cluster must not pass silently.

Environment knobs:

``COEVOLVE_REQUIRE_SLURM=1``
    fail instead of skip when Slurm is missing.
``COEVOLVE_SLURM_STATE_DIR=DIR``
    use DIR as state dir. If a cluster is already up there (e.g. the
    developer's ``scripts/slurm-local.sh up`` of ``.slurm/``) it is reused and
    left running; otherwise it is started and stopped, and DIR is kept.
``SLURM_LOCAL_PORT_BASE`` / ``SLURM_LOCAL_DB_PORT``
    ports; by default 6817-6819/3306, or free random ones when those are taken.
"""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SCRIPT = REPO_ROOT / "scripts" / "slurm-local.sh"

SKIP_REASON = (
    "Slurm not installed: run scripts/slurm-local.sh install (Debian) to enable these tests"
)
REQUIRED_PROGRAMS = (
    "slurmctld", "slurmd", "slurmdbd", "sbatch", "srun", "squeue", "sacct", "scancel",
    "munged", "mariadbd",
)
_SBIN_PATH = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"


def _which(program: str) -> str | None:
    return shutil.which(program) or shutil.which(program, path=_SBIN_PATH)


def slurm_unavailable_reason() -> str | None:
    """Why the local cluster cannot be started here, or None if it can."""
    missing = [p for p in REQUIRED_PROGRAMS if _which(p) is None]
    if missing:
        return f"{SKIP_REASON} (missing: {', '.join(missing)})"
    if os.geteuid() != 0:
        return (
            "Slurm tests need root: the local cluster's daemons run as root/munge/mysql "
            "(run pytest as root, e.g. in the CI container)"
        )
    if not SCRIPT.is_file():
        return f"{SCRIPT} is missing"
    return None


# --------------------------------------------------------------------------- cluster object
@dataclass
class SlurmCluster:
    """A running local cluster. All helpers talk to it through its SLURM_CONF."""

    state_dir: Path

    @property
    def conf(self) -> Path:
        return self.state_dir / "slurm.conf"

    @property
    def log_dir(self) -> Path:
        return self.state_dir / "log"

    def env(self, **extra: str) -> dict[str, str]:
        """os.environ for a subprocess that uses this cluster.

        SLURM_CONF points at the cluster; other inherited SLURM_* variables (say,
        from running pytest inside a job of a real cluster) are dropped.
        """
        env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
        env["SLURM_CONF"] = str(self.conf)
        env["PATH"] = env.get("PATH", "") + ":" + _SBIN_PATH
        env.update(extra)
        return env

    def run(
        self, *cmd: str, check: bool = True, timeout: float = 30
    ) -> subprocess.CompletedProcess:
        """Run a Slurm client (``cluster.run("sinfo", "-h")``); text output captured."""
        return subprocess.run(
            cmd, env=self.env(), capture_output=True, text=True, timeout=timeout, check=check
        )

    def jobs(self, states: str | None = None) -> list[tuple[str, str]]:
        """(job id, state) from squeue; ids as ``123`` or ``123_4`` (array task).

        By default only active jobs (pending, running, completing), as plain
        ``squeue`` lists them; ``states="all"`` adds the recently finished ones.
        """
        out = self.run("squeue", "-h", *(["-t", states] if states else []), "-o", "%i %T").stdout
        return [tuple(line.split(None, 1)) for line in out.splitlines() if line.strip()]

    def running_job_ids(self) -> list[str]:
        """Ids of the jobs that are RUNNING now (squeue)."""
        return [job_id for job_id, _ in self.jobs("RUNNING")]

    def wait_for_running(self, count: int = 1, timeout: float = 60) -> list[str]:
        """Wait until at least `count` jobs are RUNNING; return their ids."""
        deadline = time.monotonic() + timeout
        while True:
            ids = self.running_job_ids()
            if len(ids) >= count:
                return ids
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"{count} running job(s) expected within {timeout}s; squeue: {self.jobs()}"
                )
            time.sleep(0.2)

    def scancel(self, *job_ids: str) -> None:
        if job_ids:
            self.run("scancel", *job_ids)

    def cancel_all(self, timeout: float = 30) -> None:
        """Cancel every active job and wait until none is left."""
        ids = [job_id for job_id, _ in self.jobs()]
        self.scancel(*ids)
        deadline = time.monotonic() + timeout
        while self.jobs() and time.monotonic() < deadline:
            time.sleep(0.2)

    def sacct_states(self, job_id: str) -> dict[str, str]:
        """{job id: state} from accounting (sacct -X), e.g. {"5_0": "COMPLETED"}.

        Rows reach the database 1-2 s after a job ends.
        """
        out = self.run("sacct", "-n", "-X", "-P", "-j", str(job_id), "-o", "JobID,State").stdout
        return dict(line.split("|", 1) for line in out.splitlines() if "|" in line)

    def log_tails(self, lines: int = 40) -> str:
        """The last lines of each daemon log, for failure messages."""
        parts = []
        for name in ("slurmd.log", "slurmctld.log", "slurmdbd.log", "mariadb.log"):
            path = self.log_dir / name
            if path.is_file():
                text = path.read_text(errors="replace").splitlines()[-lines:]
                parts.append(f"----- tail of {path} -----\n" + "\n".join(text))
        return "\n".join(parts) or f"(no logs in {self.log_dir})"


# --------------------------------------------------------------------------- bring-up
def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _choose_ports(env: dict[str, str]) -> None:
    """Keep explicit SLURM_LOCAL_* ports; else the defaults, or free random ones."""
    if "SLURM_LOCAL_PORT_BASE" not in env:
        base = 6817
        rng = random.Random()
        while any(_port_open(base + i) for i in range(3)):
            base = rng.randrange(20000, 40000)
        env["SLURM_LOCAL_PORT_BASE"] = str(base)
    if "SLURM_LOCAL_DB_PORT" not in env:
        port = 3306
        base = int(env["SLURM_LOCAL_PORT_BASE"])
        while _port_open(port) or base <= port <= base + 2:
            port = random.randrange(40001, 60000)
        env["SLURM_LOCAL_DB_PORT"] = str(port)


def _script(*args: str, env: dict[str, str] | None = None, timeout: float = 300):
    return subprocess.run(
        ["bash", str(SCRIPT), *args],
        env=env, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL,
    )


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Let SIGTERM (CI timeouts) unwind like Ctrl-C so `down` still runs."""
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _down(state_dir: Path) -> subprocess.CompletedProcess:
    return _script("down", str(state_dir), timeout=120)


@pytest.fixture(scope="session")
def slurm_cluster() -> Iterator[SlurmCluster]:
    """A running local Slurm cluster with accounting, for the whole session."""
    reason = slurm_unavailable_reason()
    if reason:
        if os.environ.get("COEVOLVE_REQUIRE_SLURM") == "1":
            pytest.fail(f"COEVOLVE_REQUIRE_SLURM=1 but: {reason}", pytrace=False)
        pytest.skip(reason)

    user_dir = os.environ.get("COEVOLVE_SLURM_STATE_DIR")
    if user_dir:
        state_dir = Path(user_dir).resolve()
        if _script("status", str(state_dir), timeout=60).returncode == 0:
            # Someone else's running cluster: use it, leave it running.
            cluster = SlurmCluster(state_dir)
            with _patched_slurm_conf(cluster):
                yield cluster
            return
    else:
        # Not pytest's tmp_path: its parents are mode 0700 and mariadbd runs as mysql.
        state_dir = Path(tempfile.mkdtemp(prefix="coevolve-slurm-"))

    env = dict(os.environ)
    _choose_ports(env)
    cluster = SlurmCluster(state_dir)
    ok = False
    with _sigterm_as_interrupt():
        try:
            try:
                up = _script("up", str(state_dir), env=env)
            except subprocess.TimeoutExpired as exc:
                up = subprocess.CompletedProcess(exc.cmd, -1, exc.stdout or "", exc.stderr or "")
                up.stderr = f"{up.stderr}\n(timed out after {exc.timeout}s)"
            if up.returncode != 0:
                pytest.fail(
                    f"local Slurm cluster did not come up (rc {up.returncode}; "
                    f"state dir {state_dir} kept)\n"
                    f"--- slurm-local.sh up stdout ---\n{up.stdout}\n"
                    f"--- slurm-local.sh up stderr ---\n{up.stderr}\n"
                    + ("" if "----- tail of" in up.stderr else cluster.log_tails()),
                    pytrace=False,
                )
            with _patched_slurm_conf(cluster):
                yield cluster
            ok = True
        finally:
            down = _down(state_dir)
            if down.returncode != 0:
                ok = False
                pytest.fail(
                    f"scripts/slurm-local.sh down {state_dir} failed (rc {down.returncode}):\n"
                    f"{down.stdout}\n{down.stderr}",
                    pytrace=False,
                )
            if ok and not user_dir:
                shutil.rmtree(state_dir, ignore_errors=True)


@contextlib.contextmanager
def _patched_slurm_conf(cluster: SlurmCluster) -> Iterator[None]:
    old = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = str(cluster.conf)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = old


@pytest.fixture
def slurm(slurm_cluster: SlurmCluster) -> Iterator[SlurmCluster]:
    """`slurm_cluster`, plus: jobs a test leaves behind are cancelled after it."""
    yield slurm_cluster
    if slurm_cluster.jobs():
        slurm_cluster.cancel_all()
