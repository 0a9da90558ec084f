"""The page's model of the line, built in the web server's thread from a lossy channel.

:class:`LiveState` reads what a :class:`~foodvision.web.observer.WebObserver` put in the
channel (latest counters, the final summary, reject pictures, poultry products), encodes
the pictures, keeps the last rejects and the poultry strip, logs every state change, and
builds the JSON *frame* the page shows (:meth:`LiveState.frame`).  Figures are named by
their keys in the run's ``--json`` summary (see ``docs/web.md``).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from pathlib import Path
from typing import Any

from foodvision.web.channel import LossyChannel
from foodvision.web.observer import INTERVAL_BOUNDS_S, LATENCY_BOUNDS_MS

__all__ = ["LiveState", "FIGURES", "FAIL_SAFE_HOLD_S"]

logger = logging.getLogger(__name__)

#: figures shown per line, in page order: (summary key, label, kind) with kind "count" or "rate"
FIGURES: dict[str, list[tuple[str, str, str]]] = {
    "walnut": [
        ("fragments", "fragments decided", "count"), ("accepted", "accepted", "count"),
        ("rejected", "rejected", "count"), ("fragments_per_s", "throughput (fragments/s)", "rate"),
        ("realtime_factor", "real-time factor", "rate"), ("latency_ms_p50", "latency p50 (ms)", "rate"),
        ("latency_ms_p99", "latency p99 (ms)", "rate"), ("belt_seconds", "belt time (s)", "rate"),
        ("truth_fragments", "fragments fed (truth)", "count"), ("shells", "shells", "count"),
        ("shells_ejected", "shells ejected", "count"), ("shell_escapes", "shell escapes", "count"),
        ("meats", "meat pieces", "count"), ("meat_kept", "meat kept", "count"),
        ("meat_lost", "meat lost", "count"), ("jets", "jets", "count"),
        ("mistimed_rejects", "mistimed rejects", "count"), ("off_centre_jets", "off-centre jets", "count"),
        ("shell_pieces_per_ton_meat", "shell pieces per tonne meat", "rate"),
        ("decisions_logged", "decisions logged", "count"),
    ],
    "poultry": [
        ("products", "products decided", "count"), ("accepted", "accepted", "count"),
        ("rejected", "rejected", "count"), ("products_per_s", "throughput (products/s)", "rate"),
        ("realtime_factor", "real-time factor", "rate"), ("max_belt_speed_m_s", "max belt speed (m/s)", "rate"),
        ("bad_ticks", "bad ticks", "count"), ("fillets", "fillets (truth)", "count"),
        ("contaminated_fillets_rejected", "contaminated fillets rejected", "rate"),
        ("false_positive_fillets", "false-positive fillets", "rate"),
    ],
}
#: a fail-safe reject keeps the line state at "fail-safe" this long (s)
FAIL_SAFE_HOLD_S = 2.0
#: no update from a running line for this long (s): "stalled"
STALL_S = 10.0
#: reject reasons that are the classifier's own verdict (every other reject reason is a fail-safe)
_VERDICTS = {"walnut": {"shell"}, "poultry": {"detection"}}


class LiveState:
    """Aggregate a line's channel into the page's frame.

    Parameters
    ----------
    channel : LossyChannel
    assets : dict, optional
        ``{"model": {...}, "calibration": {...}}``: name, sha256, date and report URL of
        what the line uses (shown on the page).
    n_rejects : int
        Rejects (with pictures) kept for the page.
    max_new_rejects : int
        New rejects shown per reading of the channel while the line runs, at most (the
        newest; the others are skipped, which bounds what the browsers fetch).  When the run
        ends the page shows its last ``n_rejects`` rejects.
    """

    def __init__(self, channel: LossyChannel, *, assets: dict[str, Any] | None = None, n_rejects: int = 8,
                 max_new_rejects: int = 1) -> None:
        self.channel = channel
        self.assets = {k: dict(v) for k, v in (assets or {}).items()}
        self.n_rejects = int(n_rejects)
        #: pictures encoded per reading of the channel at most (the newest; older ones are skipped)
        self.max_new_rejects = int(max_new_rejects)
        self.images: dict[str, bytes] = {}
        self.version = 0
        self._gen = 0
        self._reset(None, None)

    # ------------------------------------------------------------------ run lifecycle
    def _reset(self, meta: dict | None, t0: float | None) -> None:
        from foodvision.web.images import Strip

        self.meta = meta or {}
        self.line = self.meta.get("line")
        self.run_id = self.meta.get("run_id")
        self.t0 = t0
        self.state = "waiting" if meta is None else "running"
        self.state_reason = ""
        self.status: dict[str, Any] = {}
        self.summary: dict[str, Any] | None = None
        self.rejects: deque[dict[str, Any]] = deque(maxlen=self.n_rejects)
        self._raw: deque[dict[str, Any]] = deque(maxlen=self.n_rejects)     # walnut reject events, newest
        self.images = {}
        self.strip = Strip()
        self._strip_png: bytes | None = None
        self._strip_version = -1
        self._failsafe_seen: dict[str, int] = {}
        self._last_failsafe = -1e9
        self._failsafe_why = ""
        self._last_status_wall = time.monotonic()
        self._dropped_logged = 0
        self._n_img = 0

    def _log(self, level: int, msg: str, *args: Any) -> None:
        logger.log(level, msg, *args, extra={"run_id": self.run_id})

    def _set_state(self, state: str, reason: str = "") -> None:
        if (state, reason) != (self.state, self.state_reason):
            self._log(logging.WARNING if state in ("fail-safe", "stalled") else logging.INFO,
                      "line %s: %s -> %s%s", self.line, self.state, state, f" ({reason})" if reason else "")
            self.state, self.state_reason = state, reason

    # ------------------------------------------------------------------ pumping (web thread)
    def pump(self) -> bool:
        """Read the channel; True if the frame changed."""
        changed = False
        ch = self.channel
        rs = ch.latest("run_start")
        if rs is not None and rs[0] != self._gen:
            self._gen = rs[0]
            self._reset(rs[1], rs[2])
            self._log(logging.INFO, "run %s started on the %s line", self.run_id, self.line)
            changed = True
        if self.meta == {}:
            return changed
        events = ch.drain()
        rejects = [e for e in events if e[0] == "reject"]
        for kind, ev, _t in events:
            if kind == "product":
                changed |= self._product(ev)
        for _, ev, _t in rejects:
            self._raw.append(ev)                                 # the newest, kept raw (no encoding)
        for _, ev, _t in rejects[-self.max_new_rejects:]:     # lossy: the page shows the newest
            changed |= self._walnut_reject(ev)
        st = ch.latest("status")
        if st is not None and st is not self.status:
            self.status = st
            self._last_status_wall = time.monotonic()
            self._check_failsafe(st.get("reject_reasons") or {})
            changed = True
        sm = ch.latest("summary")
        if sm is not None and self.summary is None:
            self.summary = sm
            if self._raw:                   # at the end, the page shows the run's last rejects exactly
                self.rejects.clear()
                self.images = {}
                for ev in self._raw:
                    self._walnut_reject(ev)
            final = ch.latest("final_latency_counts")
            if final is not None:
                self.status = {**self.status, "latency_counts": final[0], "latency_sum_s": final[1]}
            if self.line == "poultry" and ch.latest("final_reasons") is not None:
                self.status = {**self.status, "reject_reasons": ch.latest("final_reasons")}
            self._check_failsafe(self.status.get("reject_reasons") or sm.get("reject_reasons") or {})
            self._set_state("finished")
            self._log(logging.INFO, "run %s finished: %s", self.run_id,
                      ", ".join(f"{k} {sm.get(k)}" for k in ("fragments", "products", "rejected") if k in sm))
            changed = True
        if self.summary is None and self.state != "waiting":
            now = time.monotonic()
            if now - self._last_status_wall > STALL_S:
                self._set_state("stalled", f"no update for {now - self._last_status_wall:.0f} s")
            elif now - self._last_failsafe < FAIL_SAFE_HOLD_S:
                self._set_state("fail-safe", self._failsafe_why)
            else:
                self._set_state("running")
        if ch.dropped > self._dropped_logged:
            self._log(logging.INFO, "live view skipped %d events (page slower than the line)",
                      ch.dropped - self._dropped_logged)
            self._dropped_logged = ch.dropped
        if changed:
            self.version += 1
        return changed

    def _check_failsafe(self, reasons: dict[str, int]) -> None:
        new = []
        for k, n in reasons.items():
            if k in _VERDICTS.get(self.line, ()):
                continue
            d = int(n) - self._failsafe_seen.get(k, 0)
            if d > 0:
                new.append(k)
                self._log(logging.WARNING, "fail-safe reject: %s (+%d, %d in the run)", k, d, int(n))
                self._failsafe_seen[k] = int(n)
        if new:
            self._last_failsafe = time.monotonic()
            self._failsafe_why = ", ".join(sorted(new))

    def _key(self) -> str:
        self._n_img += 1
        return f"r{self._gen}-{self._n_img}"

    def _keep_reject(self, rec: dict[str, Any], picture: Any) -> None:
        """Keep a reject; ``picture`` is PNG bytes or a callable making them (encoded on first request)."""
        if len(self.rejects) == self.rejects.maxlen:
            self.images.pop(self.rejects[0]["image"].rsplit("/", 1)[-1].removesuffix(".png"), None)
        key = self._key()
        self.images[key] = picture
        rec["image"] = f"img/{key}.png"
        self.rejects.append(rec)

    def image_png(self, key: str) -> bytes | None:
        """PNG of a kept reject (None if it scrolled off); encoded once, when first asked for."""
        pic = self.images.get(key)
        if callable(pic):
            try:
                pic = pic()
            except Exception:  # a bad picture must not stop the view
                self._log(logging.ERROR, "could not encode the picture %s", key, exc_info=True)
                pic = None
            if key in self.images:
                self.images[key] = pic
        return pic

    def _walnut_reject(self, ev: dict[str, Any]) -> bool:
        from foodvision.web.images import walnut_reject_png

        img = ev.get("image")
        if not hasattr(img, "shape") or len(img.shape) != 2:
            self._log(logging.ERROR, "reject %s came without a 2-D picture", ev.get("id"))
            return False
        rec = {k: v for k, v in ev.items() if k != "image"}
        rec["size_px"] = [int(img.shape[0]), int(img.shape[1])]
        self._keep_reject(rec, lambda: walnut_reject_png(img))
        return True

    def _product(self, p: dict[str, Any]) -> bool:
        from foodvision.web.images import poultry_panels, read_crop

        if not p.get("crop") or not self.meta.get("crops_dir"):
            return False
        try:
            crop = read_crop(Path(self.meta["crops_dir"]) / p["crop"])
            self.strip.add(crop, p)
            if p.get("decision") == "reject":
                rec = {"line": "poultry", "id": p["index"], "ticks": p["ticks"], "u_range": p["u_range"],
                       "reasons": p.get("reasons", []),
                       "detections": [{k: d.get(k) for k in ("bbox", "score", "size_mm", "tick", "u")
                                       if k in d} for d in p.get("detections") or []]}
                self._keep_reject(rec, poultry_panels(crop, p))
        except Exception:
            self._log(logging.ERROR, "could not read or draw the crop of product %s", p.get("index"), exc_info=True)
            return False
        return True

    def strip_png(self) -> bytes | None:
        """PNG of the poultry strip (cached per strip version)."""
        if self.strip.version != self._strip_version:
            self._strip_png = self.strip.png()
            self._strip_version = self.strip.version
        return self._strip_png

    # ------------------------------------------------------------------ figures
    def figures(self) -> dict[str, Any]:
        """The page's figures by summary key (the summary's own values once the run is over)."""
        st, sm, meta = self.status, self.summary, self.meta
        f: dict[str, Any] = {}
        keys = [k for k, _, _ in FIGURES.get(self.line or "", [])]
        for k in keys:
            if k in st:
                f[k] = st[k]
        t = st.get("t")
        el = (t - self.t0) if (t is not None and self.t0 is not None) else None
        tick = st.get("tick")
        if self.line == "walnut":
            rate = meta.get("line_rate_hz")
            if tick is not None and rate:
                f["belt_seconds"] = tick / float(rate)
            if el and el > 0:
                f["fragments_per_s"] = st.get("fragments", 0) / el
                if "belt_seconds" in f:
                    f["realtime_factor"] = f["belt_seconds"] / el
            f["latency_ms_p50"] = self._quantile(0.5)
            f["latency_ms_p99"] = self._quantile(0.99)
        elif self.line == "poultry":
            dk = st.get("decisions_by_kind") or {}
            if dk:
                f["accepted"] = dk.get("accept", 0)
            if el and el > 0:
                f["products_per_s"] = st.get("products", 0) / el
                if tick is not None and meta.get("pitch_mm") and meta.get("belt_speed_m_s"):
                    f["realtime_factor"] = (tick * meta["pitch_mm"] / 1000.0 / meta["belt_speed_m_s"]) / el
        if sm is not None:
            for k in keys:
                if k in sm:
                    f[k] = sm[k]
            if self.line == "poultry":
                f["accepted"] = sm.get("products", 0) - sm.get("rejected", 0)
                if sm.get("wall_seconds"):
                    f["products_per_s"] = sm.get("products", 0) / sm["wall_seconds"]
        reasons = dict((sm or {}).get("reject_reasons") or st.get("reject_reasons") or {})
        for k, n in reasons.items():
            f[f"reject_reasons.{k}"] = n
        return f

    def _bounds(self) -> tuple[tuple[float, ...], str, float]:
        if self.line == "poultry":
            return INTERVAL_BOUNDS_S, "time between finished products (s)", 1.0
        return LATENCY_BOUNDS_MS, "decision latency (ms)", 1e-3

    def latency(self) -> dict[str, Any]:
        b, label, to_s = self._bounds()
        counts = list(self.status.get("latency_counts") or [0] * (len(b) + 1))
        return {"bounds": list(b), "counts": counts, "label": label, "to_seconds": to_s,
                "sum_seconds": self.status.get("latency_sum_s")}

    def _quantile(self, q: float) -> float | None:
        """Upper bound of the histogram bin holding quantile ``q`` (live estimate; the summary's is exact)."""
        b, _, _ = self._bounds()
        c = self.status.get("latency_counts") or []
        n = sum(c)
        if not n:
            return None
        acc, need = 0, q * n
        for i, k in enumerate(c):
            acc += k
            if acc >= need:
                return b[i] if i < len(b) else None
        return None

    def position(self) -> dict[str, Any]:
        st, meta = self.status, self.meta
        pos = {"tick": st.get("tick")}
        if self.line == "poultry":
            pos["n_ticks"] = meta.get("n_ticks")
        return pos

    def frame(self) -> dict[str, Any]:
        """The JSON document the page renders (also ``/state.json``)."""
        assets = {k: dict(v) for k, v in self.assets.items()}
        if self.meta.get("model_sha256"):
            assets.setdefault("model", {})["sha256"] = self.meta["model_sha256"]
        if self.meta.get("rig_sha256"):
            assets.setdefault("calibration", {})["sha256"] = self.meta["rig_sha256"]
        return {
            "version": self.version, "line": self.line, "run_id": self.run_id, "state": self.state,
            "state_reason": self.state_reason, "finished": self.summary is not None,
            "figures": self.figures(),
            "labels": [[k, lab, kind] for k, lab, kind in FIGURES.get(self.line or "", [])],
            "latency": self.latency(), "position": self.position(),
            "rejects": list(self.rejects),
            "strip": f"strip.png?v={self.strip.version}" if self.strip.pieces else None,
            "assets": assets, "threshold": self.meta.get("threshold"),
            "channel": {"offered": self.channel.offered, "dropped": self.channel.dropped},
        }
