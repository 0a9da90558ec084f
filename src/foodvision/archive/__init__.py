"""Re-inspection of archived shift recordings (a plant's quality audit).

:func:`inspect_archive` runs the poultry inspector of :mod:`foodvision.xray` on every
recording of an archive, locally or one recording per task on a Dask cluster, and
merges the results; each recording's output equals that of ``rig inspect`` on it.
"""

from foodvision.archive.inspect import inspect_archive, merge_detection

__all__ = ["inspect_archive", "merge_detection"]
