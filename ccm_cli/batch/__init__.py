"""`ccm batch`: a whole library of rigs and animations, on this machine or a
Dask cluster, each job written exactly as `ccm deform` or `ccm compare`
writes it.

- `jobsfile`: JOBS.toml, its job tables, globs and folder names.
- `client`: the `Batch` (validation, the two phases, manifests, batch.json).
- `tasks`: what a worker does with a frame range, and how jobs are cut.
- `schedulers`: the local process pool and a Dask cluster.
"""

from ccm_cli.batch.client import Batch, JobError, Report
from ccm_cli.batch.jobsfile import JobsError, JobSpec
from ccm_cli.batch.schedulers import connect

__all__ = ["Batch", "JobError", "JobSpec", "JobsError", "Report", "connect"]
