"""coevolve's analysis: sweeps of run directories → the paper's statistics, figures and report.

Reads only the run-directory contract (docs/run-directory.md). Entry point: ``python -m analysis``;
one module per job: `load` (runs → tidy frames), `grid` (common step grid), `stats` (bootstrap CIs,
Mann–Whitney, Bonferroni, A12), `figures`, `report`, `pipeline` (all of it in one call);
`synthetic` writes fake run directories for tests and the benchmark.
"""
