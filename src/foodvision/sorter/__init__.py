"""The real-time walnut sorter (section 5.5.4).

A stream of line-scan blocks from a backlit belt is segmented and stitched
(:mod:`foodvision.sorter.stream`), every object is classified on the trained
model's selected texture features, fails safe on doubt or error, and shells
are ejected by a nozzle bank timed by encoder count
(:mod:`foodvision.sorter.ejector`), every decision appended to a hash-chained
audit log (:mod:`foodvision.sorter.pipeline`, :class:`foodvision.io.audit.AuditLog`).
The sorter's parts: :mod:`~foodvision.sorter.config` (its parameters),
:mod:`~foodvision.sorter.decision` (one decision), :mod:`~foodvision.sorter.morphology`
(hole filling, solidity, the watershed split of touching fragments),
:mod:`~foodvision.sorter.scoring` (the compiled SVM decision) and
:mod:`~foodvision.sorter.latency` (the latency histogram).
:mod:`foodvision.sorter.simulate` runs it on the simulated line
(:mod:`foodvision.sim.walnut_line`) and accounts for every fragment.
"""

from foodvision.sorter.ejector import EjectorScheduler, FireCommand, NozzleBank, TickClock
from foodvision.sorter.pipeline import Decision, SorterConfig, WalnutSorter
from foodvision.sorter.stream import BadRegion, LineBlock, Segment, StreamSegmenter

__all__ = ["LineBlock", "Segment", "BadRegion", "StreamSegmenter", "NozzleBank", "FireCommand", "EjectorScheduler",
           "TickClock", "SorterConfig", "Decision", "WalnutSorter"]
