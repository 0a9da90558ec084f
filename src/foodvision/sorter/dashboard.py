"""Live terminal view of the sorter (rich): throughput, rejects, recent rejected fragments."""

from __future__ import annotations

import time
from typing import Any

from rich.console import Console, Group
from rich.live import Live
from rich.panel import Panel
from rich.table import Table

__all__ = ["Dashboard", "accounting_table"]


def accounting_table(summary: dict[str, Any], title: str = "Sorter accounting") -> Table:
    """A rich table of the main keys of a :func:`foodvision.sorter.simulate.simulate_sort` summary."""
    t = Table(title=title, show_header=True, header_style="bold")
    t.add_column("quantity")
    t.add_column("value", justify="right")

    def fmt(v: Any) -> str:
        if v is None:
            return "n/a"
        if isinstance(v, float):
            return f"{v:,.3g}" if abs(v) >= 1e4 or abs(v) < 1e-2 else f"{v:,.2f}"
        return f"{v:,}" if isinstance(v, int) else str(v)

    rows = [("belt seconds", "belt_seconds"), ("fragments (objects decided)", "fragments"),
            ("fragments on the belt (truth)", "truth_fragments"), ("shells", "shells"),
            ("shell escapes", "shell_escapes"), ("meats", "meats"), ("meat lost", "meat_lost"),
            ("meat lost, mass fraction", "meat_loss_mass_fraction"),
            ("shell pieces per ton of meat", "shell_pieces_per_ton_meat"),
            ("mistimed rejects", "mistimed_rejects"), ("late decisions", "late_decisions"),
            ("unejectable", "unejectable"), ("region rejects (bad blocks)", "region_rejects"),
            ("decisions logged", "decisions_logged"), ("processing throughput, fragments/s", "fragments_per_s"),
            ("realtime factor", "realtime_factor"), ("latency p99, ms", "latency_ms_p99"),
            ("processing s / rendering s", None)]
    for label, key in rows:
        if key is None:
            t.add_row(label, f"{summary.get('processing_seconds', 0):.2f} / {summary.get('render_seconds', 0):.2f}")
        elif key in summary:
            t.add_row(label, fmt(summary[key]))
    return t


class Dashboard:
    """A rich ``Live`` panel refreshed from the sorter's counters (at most ``fps`` times a second).

    Use as the ``on_block`` callback of :func:`~foodvision.sorter.simulate.simulate_sort`.
    """

    def __init__(self, console: Console | None = None, fps: float = 4.0) -> None:
        self.console = console or Console(stderr=True)
        self.period = 1.0 / fps
        self._last = 0.0
        self._live: Live | None = None

    def __enter__(self) -> Dashboard:
        self._live = Live(console=self.console, refresh_per_second=8, transient=False)
        self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.__exit__(*exc)

    def __call__(self, sorter: Any, counts: dict) -> None:
        now = time.perf_counter()
        if self._live is None or now - self._last < self.period:
            return
        self._last = now
        st = sorter.stats
        proc = max(sorter.processing_seconds, 1e-9)
        head = Table.grid(padding=(0, 2))
        head.add_row(f"objects [bold]{st['objects']}", f"rejected [bold red]{st['rejected']}",
                     f"accepted [bold green]{st['accepted']}", f"throughput [bold]{st['objects'] / proc:,.0f}/s",
                     f"p99 latency [bold]{sorter.latency.quantile(0.99):.1f} ms")
        head.add_row(f"shells escaped so far [bold]{counts.get('shell_escapes', 0)}",
                     f"meat lost [bold]{counts.get('meat_lost', 0)}",
                     f"mistimed [bold]{counts.get('mistimed_rejects', 0)}",
                     f"late [bold]{st['late']}", f"bad regions [bold]{st['bad_regions']}")
        rec = Table(title="recent rejects", show_header=True, header_style="bold", expand=False)
        for col in ("id", "tick", "x mm", "score", "reason", "nozzles"):
            rec.add_column(col)
        for d in list(sorter.recent_rejects)[::-1][:8]:
            noz = "-" if d.command is None else f"{d.command.nozzle0}-{d.command.nozzle1}"
            rec.add_row(str(d.fragment_id), str(int(d.centroid[0])), f"{d.centroid[1] * sorter.mm_per_px:.1f}",
                        "-" if d.score is None else f"{d.score:+.2f}", d.reason, noz)
        self._live.update(Panel(Group(head, rec), title="foodvision walnut sort (live)"))
