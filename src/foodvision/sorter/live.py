"""The sorter on a live stream of line blocks (a real camera): decisions, commands, audit; no truth.

:func:`sort_stream` is the loop of a real line: blocks in (from
:class:`foodvision.acquire.CameraBlockSource` or any iterable of
:class:`~foodvision.sorter.stream.LineBlock`), fire commands out (to the observers, e.g. a
PLC link), every decision in the audit log.  Unlike
:func:`foodvision.sorter.simulate.simulate_sort` nothing knows what was on the belt, so the
summary reports decisions, not escapes.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from foodvision.io.jsonfile import to_jsonable
from foodvision.io.observers import ObserverSet

__all__ = ["run_camera", "sort_stream"]


def sort_stream(blocks: Iterable[Any], model: Any, bank: Any, *, line_rate_hz: float, mm_per_px: float,
                sorter_config: Any = None, audit: Any = None, observers: Any = None,
                source_summary: Any = None) -> dict[str, Any]:
    """Sort a stream of line blocks with ``model``; return the decision summary.

    Parameters
    ----------
    blocks : iterable of LineBlock
        In encoder order; a jump in ``tick0`` is a gap (its belt region is rejected).
    model : WalnutModel
    bank : NozzleBank
        The machine's nozzle geometry.
    line_rate_hz : float
        Nominal encoder counts (lines) per second.
    mm_per_px : float
        Belt pixel size, mm.
    sorter_config : SorterConfig, optional
    audit : AuditLog, optional
    observers : iterable of LineObserver, optional
    source_summary : callable() -> dict, optional
        Called at the end; its result goes under ``"source"`` (e.g. the camera's frame
        and gap counts).

    Returns
    -------
    dict
        ``fragments``, ``fragments_per_s``, ``realtime_factor``, ``rejected``,
        ``accepted``, ``reject_reasons``, ``region_rejects``, ``late_decisions``,
        ``latency_ms_p50``/``p99``, ``decisions_logged``, ``commands``, ``blocks``,
        ``belt_seconds``, ``processing_seconds``, ``wall_seconds``, ``source``.
    """
    from foodvision.sorter.pipeline import WalnutSorter

    if not line_rate_hz > 0 or not mm_per_px > 0:
        raise ValueError(f"line_rate_hz and mm_per_px must be > 0, got {line_rate_hz!r}, {mm_per_px!r}")
    sorter = WalnutSorter(model, bank, nominal_ticks_per_s=float(line_rate_hz), mm_per_px=float(mm_per_px),
                          config=sorter_config, audit=audit)
    warmup_s = sorter.warmup()
    obs = ObserverSet(observers)
    obs.run_start({"line": "walnut", "model_sha256": sorter.model_sha256, "threshold": sorter.threshold_,
                   "line_rate_hz": float(line_rate_hz), "source": "stream"})
    n_cmds = 0
    first = last = None
    wall0 = time.perf_counter()
    for block in blocks:
        if first is None:
            first = block.tick0
        last = block
        cmds = sorter.process(block)
        n_cmds += len(cmds)
        if obs:
            obs.decisions(sorter.last_decisions)
            obs.commands(cmds)
            obs.status({"state": "running", "tick": int(block.tick1), "fragments": sorter.stats["objects"],
                        "rejected": sorter.stats["rejected"], "accepted": sorter.stats["accepted"]})
    cmds = sorter.finish(last)
    n_cmds += len(cmds)
    if obs:
        obs.decisions(sorter.last_decisions)
        obs.commands(cmds)
    wall = time.perf_counter() - wall0
    belt_s = ((last.tick1 - first + 1) / float(line_rate_hz)) if last is not None else 0.0
    proc = max(sorter.processing_seconds, 1e-12)
    s = sorter.summary()
    objects = s["objects"]
    out = {"fragments": objects, "fragments_per_s": objects / proc, "realtime_factor": belt_s / proc,
           "rejected": sorter.stats["rejected"], "accepted": sorter.stats["accepted"],
           "reject_reasons": dict(sorter.reject_reasons), "region_rejects": sorter.stats["region_rejects"],
           "unejectable_regions": sorter.stats["unejectable_regions"],
           "late_decisions": sorter.stats["late"], "latency_ms_p50": s["latency_ms_p50"],
           "latency_ms_p99": s["latency_ms_p99"], "decisions_logged": sorter.decisions_logged, "commands": n_cmds,
           "blocks": s["blocks"], "belt_seconds": belt_s, "processing_seconds": sorter.processing_seconds,
           "wall_seconds": wall, "warmup_seconds": warmup_s, "threshold": sorter.threshold_,
           "model_sha256": sorter.model_sha256, "model_features": sorter.feature_names,
           "source": source_summary() if source_summary is not None else None}
    out = to_jsonable(out)      # JSON has no NaN or infinity (e.g. no latency measured): null
    obs.run_end(out)
    return out


def run_camera(uri: str, model: Any, line_config: Any, sorter_config: Any, audit: Any, *, seconds: float,
               lines_per_frame: int = 128, trigger_source: str | None = "Line1", observers: Any = None,
               prefetch: int = 8, settings: Any = None, acquisition: str = "process") -> dict[str, Any]:
    """Sort ``seconds`` of belt from the camera at ``uri`` (configured from the line's geometry).

    The camera is configured with ``Width`` = the line's belt width in pixels, ``Height`` =
    ``lines_per_frame`` and the frame-start trigger ``trigger_source`` (the encoder line;
    ``"Software"`` for an emulated device, triggered here), then acquired by a background
    thread or process (see ``acquisition``).  Lost frames are tick gaps: their belt regions
    are rejected.  The summary's ``source`` has the camera's frame, gap and lost-line counts.
    ``settings`` (a :class:`~foodvision.acquire.CameraSettings`, e.g. from a line
    configuration file) replaces the settings derived from the arguments.
    ``acquisition``: ``"process"`` (default) grabs in a child process that hands the frames
    over through a shared-memory ring of ``4 * prefetch`` frames
    (:class:`~foodvision.acquire.process.ProcessCamera`; a full ring loses frames as gaps),
    ``"thread"`` in a background thread of this process.
    """
    from foodvision.acquire.process import AcquisitionSpec, ProcessCamera
    from foodvision.acquire.pylon import PylonCamera
    from foodvision.acquire.settings import CameraSettings
    from foodvision.acquire.source import CameraBlockSource

    if acquisition not in ("process", "thread"):
        raise ValueError(f"acquisition must be 'process' or 'thread', got {acquisition!r}")
    c = line_config
    if settings is None:
        settings = CameraSettings(width=int(c.width_px), height=int(lines_per_frame), pixel_format="Mono8",
                                  trigger_source=trigger_source)
    n_frames = int(-(-float(seconds) * c.line_rate_hz // int(settings.height)))
    software = settings.trigger_source == "Software"

    def run(src: CameraBlockSource) -> dict[str, Any]:
        return sort_stream(src, model, c.nozzle_bank(), line_rate_hz=c.line_rate_hz, mm_per_px=c.mm_per_px,
                           sorter_config=sorter_config, audit=audit, observers=observers,
                           source_summary=src.summary)

    if acquisition == "process":
        # software triggers (an emulated device) are held back by a full ring; an encoder is not
        spec = AcquisitionSpec(uri, settings, frames=n_frames, software_trigger=software, wait_for_reader=software)
        with ProcessCamera(spec, slots=max(2, prefetch * 4)) as cam:
            return run(CameraBlockSource(cam))
    with PylonCamera(uri) as cam:
        cam.configure(settings)
        cam.start()
        try:
            return run(CameraBlockSource(cam, frames=n_frames, software_trigger=software, prefetch=prefetch))
        finally:
            cam.stop()
