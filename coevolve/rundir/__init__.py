"""The run directory (docs/run-directory.md) in code: the one owner of its files.

- `names`: the file names, the tables' columns, the sweep layout, RunDirError and WriteError;
- `writers`: every file written atomically, the tables row by row, the run's log file;
- `readers`: the records (provenance.json, config, final.json, best.npz, checkpoints) checked;
- `tables`: generations.csv and variation.csv, checked row by row;
- `sweepdir`: a sweep directory's records (.jobs/, multirun.yaml) and finding its runs;
- `summary`: `run_summary`, a run's identity, state, last row, flat config and code versions,
  on which status, provenance review, analysis and tracking each put only their own rule.

Everything is handed on here, so `from coevolve import rundir; rundir.read_final(...)` reads.
"""

from coevolve.rundir.names import *  # noqa: F403
from coevolve.rundir.readers import *  # noqa: F403
from coevolve.rundir.summary import *  # noqa: F403
from coevolve.rundir.sweepdir import *  # noqa: F403
from coevolve.rundir.tables import *  # noqa: F403
from coevolve.rundir.writers import *  # noqa: F403
