"""A stalled browser (a raw socket on the live stream that never reads) does not change the line's decisions."""

import fcntl
import json
import socket
import struct
import termios

from webtools import state, wait_for

from foodvision.web.server import LiveServer

# a light line (50 fragments/s) with a deadline of 1 s: even on a loaded machine the sorter keeps up and no
# decision is late, so the decisions depend only on the data
LINE = {"arrival_rate_hz": 50.0, "nozzle_distance_mm": 1000.0}
# the fields of a decision that do not depend on wall time
FIELDS = ("fragment_id", "tick0", "tick1", "position", "area_px", "parts", "score", "part_scores", "threshold",
          "decision", "reason", "nozzles", "open_tick", "close_tick", "late", "flags")


def _decisions(path):
    out = []
    for line in open(path):
        r = json.loads(line)
        if r.get("type") == "decision":
            out.append({k: r.get(k) for k in FIELDS})
    return out


def _run(model, audit_path, observers=None):
    from foodvision.io.audit import AuditLog
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.simulate import simulate_sort

    with AuditLog(audit_path) as audit:
        return simulate_sort(3.0, 5, model, line_config=LineConfig(**LINE), audit=audit, observers=observers)


def test_a_stalled_client_does_not_change_the_decisions(model, tmp_path):
    ref = _run(model, tmp_path / "ref.jsonl")
    with LiveServer() as live:
        stalled = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)      # a tiny window, never emptied
        stalled.settimeout(5)
        stalled.connect(("127.0.0.1", live.port))
        stalled.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: text/event-stream\r\n\r\n")
        try:
            assert wait_for(lambda: live.clients >= 1, 10)
            out = _run(model, tmp_path / "live.jsonl", observers=[live.observer])
            assert live.wait_finished(10)
            # the server kept serving everyone else, and the stalled stream is still open, unread
            assert state(live.url)["finished"]
            assert live.clients >= 1
            pending = struct.unpack("i", fcntl.ioctl(stalled.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0]
            assert pending > 0, "the stalled client was sent the stream (and never read it)"
        finally:
            stalled.close()
    a, b = _decisions(tmp_path / "ref.jsonl"), _decisions(tmp_path / "live.jsonl")
    assert len(a) == ref["fragments"] > 0 and not any(d["late"] for d in a)
    assert a == b
    for k in ("fragments", "rejected", "accepted", "reject_reasons", "shells", "shell_escapes", "meats", "meat_lost",
              "mistimed_rejects", "jets", "late_decisions"):
        assert out[k] == ref[k], k
