"""Shared test setup: the suite computes under the same pinned numerics as `python -m coevolve`
(so in-process results equal command-line ones), and the throw-away local Slurm cluster fixture
(skips when Slurm is absent); under pytest-xdist (`make test` runs two workers), which tests
share a worker."""

import pytest

from coevolve import numerics

pytest_plugins = ["tests.slurm_cluster" if __package__ else "slurm_cluster"]


def pytest_configure(config) -> None:
    """Re-execute pytest itself under the pinned numerics when it did not start under them."""
    if not numerics.is_pinned():
        capture = config.pluginmanager.getplugin("capturemanager")
        if capture is not None:  # give the new process the terminal, not pytest's capture files
            capture.stop_global_capturing()
        numerics.ensure_pinned()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Group the tests for `--dist loadgroup`: every Slurm test on one worker (one local cluster
    at a time: a second would compete for the same two cores and its timers), and each other
    module on one worker (its module-scoped fixtures, often real runs, computed once)."""
    for item in items:
        group = "slurm" if item.get_closest_marker("slurm") else item.module.__name__
        item.add_marker(pytest.mark.xdist_group(group))
    # the Slurm tests first: one worker goes through them, mostly waiting on Slurm's timers,
    # while the other takes the modules; last, they would run alone
    items.sort(key=lambda item: item.get_closest_marker("slurm") is None)
