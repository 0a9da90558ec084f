"""Prometheus exposition of a live line: the page's figures under Prometheus names.

Each server has its own :class:`prometheus_client.CollectorRegistry` (never the global
one), holding one collector that reads the :class:`~foodvision.web.state.LiveState` at
scrape time: the values are the page's, so a scrape and the page always agree, and at
the end of a run both equal the run's summary.  Names follow the Prometheus
conventions (``foodvision_`` prefix, base units, ``_total`` for counters); the table is
:data:`METRICS` and ``docs/web.md``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["METRICS", "make_registry", "render"]

#: (summary key, metric name without _total, kind, help); kind "counter" or "gauge"
METRICS: list[tuple[str, str, str, str]] = [
    ("fragments", "foodvision_walnut_fragments", "counter", "Walnut objects decided."),
    ("truth_fragments", "foodvision_walnut_truth_fragments", "counter", "Fragments fed (simulator's truth)."),
    ("shells", "foodvision_walnut_shells", "counter", "Shell fragments accounted."),
    ("shells_ejected", "foodvision_walnut_shells_ejected", "counter", "Shell fragments ejected."),
    ("shell_escapes", "foodvision_walnut_shell_escapes", "counter", "Shell fragments not ejected."),
    ("meats", "foodvision_walnut_meats", "counter", "Meat pieces accounted."),
    ("meat_kept", "foodvision_walnut_meat_kept", "counter", "Meat pieces kept."),
    ("meat_lost", "foodvision_walnut_meat_lost", "counter", "Meat pieces ejected."),
    ("jets", "foodvision_walnut_jets", "counter", "Air jets executed and settled."),
    ("mistimed_rejects", "foodvision_walnut_mistimed_rejects", "counter", "Jets that fired at empty belt."),
    ("off_centre_jets", "foodvision_walnut_off_centre_jets", "counter", "Jets that covered no fragment centroid."),
    ("decisions_logged", "foodvision_walnut_decisions_logged", "counter", "Decisions written to the audit log."),
    ("fragments_per_s", "foodvision_walnut_fragments_per_second", "gauge", "Throughput, fragments per second."),
    ("belt_seconds", "foodvision_walnut_belt_seconds", "gauge", "Belt time imaged, seconds."),
    ("shell_pieces_per_ton_meat", "foodvision_walnut_shell_pieces_per_ton_meat", "gauge",
     "Shell escapes per tonne of meat kept."),
    ("products", "foodvision_poultry_products", "counter", "Poultry products decided."),
    ("bad_ticks", "foodvision_poultry_bad_ticks", "counter", "Encoder ticks with a bad line."),
    ("products_per_s", "foodvision_poultry_products_per_second", "gauge", "Throughput, products per second."),
    ("max_belt_speed_m_s", "foodvision_poultry_max_belt_speed_meters_per_second", "gauge",
     "Fastest belt the inspector keeps up with, m/s."),
    ("realtime_factor", "foodvision_realtime_factor", "gauge", "Line time over processing time (>1: keeps up)."),
]


def _collector(state: Any, clients: Any):
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily

    class _LineCollector:
        def collect(self):
            line = state.line or "none"
            f = state.figures()
            g = GaugeMetricFamily("foodvision_line_state", "Line state (1 for the current one).",
                                  labels=["line", "state"])
            for s in ("waiting", "running", "fail-safe", "stalled", "finished"):
                g.add_metric([line, s], 1.0 if state.state == s else 0.0)
            yield g
            info = GaugeMetricFamily("foodvision_run_info", "The run being shown (value 1).",
                                     labels=["line", "run_id", "model_sha256", "rig_sha256"])
            info.add_metric([line, str(state.run_id or ""), str(state.meta.get("model_sha256") or ""),
                             str(state.meta.get("rig_sha256") or "")], 1.0)
            yield info
            for key, name, kind, doc in METRICS:
                v = f.get(key)
                if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
                    continue
                fam = (CounterMetricFamily if kind == "counter" else GaugeMetricFamily)(name, doc, labels=["line"])
                fam.add_metric([line], float(v))
                yield fam
            dec = CounterMetricFamily("foodvision_decisions", "Decisions by outcome.", labels=["line", "decision"])
            for k, d in (("accepted", "accept"), ("rejected", "reject")):
                if isinstance(f.get(k), (int, float)):
                    dec.add_metric([line, d], float(f[k]))
            yield dec
            rr = CounterMetricFamily("foodvision_rejects", "Rejects by reason.", labels=["line", "reason"])
            for k, v in f.items():
                if k.startswith("reject_reasons."):
                    rr.add_metric([line, k.split(".", 1)[1]], float(v))
            yield rr
            lat = state.latency()
            counts = lat["counts"]
            if counts:
                name = ("foodvision_poultry_product_interval_seconds" if state.line == "poultry"
                        else "foodvision_walnut_decision_latency_seconds")
                doc = ("Wall time between finished products." if state.line == "poultry"
                       else "Decision latency: last line of the object to its decision.")
                buckets, acc = [], 0
                for b, c in zip(lat["bounds"] + [float("inf")], counts):
                    acc += int(c)
                    buckets.append((repr(b * lat["to_seconds"]) if b != float("inf") else "+Inf", acc))
                h = HistogramMetricFamily(name, doc, labels=["line"])
                h.add_metric([line], buckets, sum_value=lat.get("sum_seconds") or 0.0)
                yield h
            ch = state.channel
            c = CounterMetricFamily("foodvision_web_events", "Events offered to the live view.", labels=["line"])
            c.add_metric([line], float(ch.offered))
            yield c
            c = CounterMetricFamily("foodvision_web_events_dropped", "Events the live view skipped (lossy channel).",
                                    labels=["line"])
            c.add_metric([line], float(ch.dropped))
            yield c
            g = GaugeMetricFamily("foodvision_web_clients", "Browsers connected to the live stream.")
            g.add_metric([], float(clients()))
            yield g

    return _LineCollector()


def make_registry(state: Any, clients: Any = lambda: 0):
    """A new registry holding the collector of ``state`` (a :class:`~foodvision.web.state.LiveState`).

    Parameters
    ----------
    state : LiveState
    clients : callable() -> int
        Number of connected live streams.
    """
    from prometheus_client import CollectorRegistry

    reg = CollectorRegistry(auto_describe=False)
    reg.register(_collector(state, clients))
    return reg


def render(registry) -> tuple[bytes, str]:
    """Text exposition of ``registry`` and its content type."""
    from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

    return generate_latest(registry), CONTENT_TYPE_LATEST
