"""Running foodvision's batch work on a Dask cluster.

Three kinds of work outgrow one machine: the evaluation protocol of section 5.5 on a
large data set, re-inspecting an archive of shift recordings, and computing texture
features over an image archive.  Each runs locally by default (joblib or a loop) and,
given a ``dask.distributed`` scheduler, as one task per independent unit (a trial, a
recording, a chunk of image paths):

* :func:`open_client` connects to a scheduler address or starts a local cluster of
  worker processes, and closes what it started;
* :func:`map_ordered` runs ``fn(item, *shared)`` for every item, with the shared
  arguments (a feature matrix, a rig calibration, a model) sent once to every worker,
  and returns the results in input order; a task lost with a killed worker is
  retried by the scheduler, a task that fails on its input is reported by that input
  while the others finish.

Data stay where they are: tasks carry paths, never images or recordings, so workers
must see the same files (a shared file system or object store mounted at the same path).
See ``docs/cluster.md``.
"""

from foodvision.cluster.client import ClusterError, open_client
from foodvision.cluster.tasks import TaskFailure, map_ordered

__all__ = ["ClusterError", "TaskFailure", "map_ordered", "open_client"]
