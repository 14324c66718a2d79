"""Shared test setup: the throw-away local Slurm cluster fixture (skips when Slurm is absent)."""

pytest_plugins = ["tests.slurm_cluster" if __package__ else "slurm_cluster"]
