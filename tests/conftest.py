"""Shared test setup: the suite computes under the same pinned numerics as `python -m coevolve`
(so in-process results equal command-line ones), and the throw-away local Slurm cluster fixture
(skips when Slurm is absent)."""

from coevolve import numerics

pytest_plugins = ["tests.slurm_cluster" if __package__ else "slurm_cluster"]


def pytest_configure(config) -> None:
    """Re-execute pytest itself under the pinned numerics when it did not start under them."""
    if not numerics.is_pinned():
        capture = config.pluginmanager.getplugin("capturemanager")
        if capture is not None:  # give the new process the terminal, not pytest's capture files
            capture.stop_global_capturing()
        numerics.ensure_pinned()
