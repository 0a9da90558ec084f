"""The link against real servers (OPC UA and Modbus TCP on 127.0.0.1): acknowledgements, idempotence,
deadlines, loss of the PLC, reconnection and a PLC restart."""

import time

from foodvision.plc.actions import AirJet, ProductReject
from foodvision.plc.link import PlcLink


def _wait(pred, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_actions_arrive_before_their_count_once_each(plc_sim, transport_for):
    core = plc_sim.core
    core.drive(1000)
    link = PlcLink(transport_for(plc_sim), count_fn=lambda: core.count, margin_ticks=50)
    try:
        acts = [AirJet(link.new_id(), i % 60, i % 60 + 2, 2000 + 10 * i, 2040 + 10 * i, i) for i in range(40)]
        acts.append(ProductReject(link.new_id(), 7, 3000, 3500, "bone"))
        for a in acts:
            assert link.submit(a)
        assert link.flush(30)
        recs = link.take_records()
    finally:
        link.close()
    arrivals = [r for r in core.arrivals if r.kind != 3]
    assert [r.action_id for r in arrivals] == [a.action_id for a in acts]      # in order, none lost, none twice
    assert all(r.status == "armed" and r.action_count - r.arrival_count >= 50 for r in arrivals)
    cmd = [r for r in recs if r["type"] == "plc_command"]
    assert [(r["action"]["action_id"], r["arrival_count"], r["status"]) for r in cmd] == \
           [(r.action_id, r.arrival_count, r.status) for r in arrivals]          # the audit = what the PLC saw
    s = link.summary()
    assert s["sent"] == s["acknowledged"] == 41 and s["failed_safe"] == 0 and s["protocol"] == plc_sim.protocol
    core.drive(4000)
    assert sorted(r.action.action_id for r in core.actuated) == sorted(a.action_id for a in acts)
    assert all(r.action_count == r.action.action_count for r in core.actuated)


def test_resend_of_a_known_id_is_a_duplicate_not_a_second_execution(plc_sim, transport_for):
    core = plc_sim.core
    t = transport_for(plc_sim)
    t.connect()
    try:
        a = AirJet(42, 1, 2, 500, 600)
        assert t.send(a)[0] == 1
        assert t.send(a)[0] == 2            # duplicate
        core.drive(700)
        assert [r.action.action_id for r in core.actuated] == [42]
        late = AirJet(43, 1, 2, 600, 650)
        assert t.send(late)[0] == 3          # its count has passed: refused as late
        core.drive(800)
        assert len(core.actuated) == 1
    finally:
        t.close()


def test_late_actions_are_not_sent_and_fail_safe(plc_sim, transport_for):
    core = plc_sim.core
    core.drive(10_000)
    link = PlcLink(transport_for(plc_sim), count_fn=lambda: core.count, margin_ticks=100)
    try:
        late = [AirJet(link.new_id(), 0, 1, 9_000 + i, 9_050 + i) for i in range(3)]
        tight = AirJet(link.new_id(), 0, 1, 10_050, 10_100)             # ahead, but inside the margin
        ok = AirJet(link.new_id(), 0, 1, 12_000, 12_050)
        for a in (*late, tight, ok):
            link.submit(a)
        assert link.flush(30)
        failed = link.take_failed()
    finally:
        link.close()
    assert [a.action_id for a, _ in failed] == [a.action_id for a in (*late, tight)]
    assert {why for _, why in failed} == {"late"}
    assert [r.action_id for r in core.arrivals if r.kind == 1] == [ok.action_id]
    s = link.summary()
    assert s["late"] == 4 and s["failed_safe"] == 4 and s["acknowledged"] == 1
    assert any(c["state"] == "fail_safe" and c["reason"] == "late" for c in s["status_changes"])
    assert s["line_status"]["state"] == "running"       # the last action went through


def test_plc_restart_resends_what_was_armed_and_fails_safe_what_passed(plc_sim, transport_for):
    """The PLC stops with actions armed; while it is down the belt moves on; it restarts (new epoch)."""
    core = plc_sim.core
    core.drive(0)
    link = PlcLink(transport_for(plc_sim, timeout_s=0.5), count_fn=lambda: core.count, margin_ticks=10,
                   backoff_s=0.05, backoff_max_s=0.2)
    try:
        early = AirJet(link.new_id(), 0, 1, 500, 520)         # armed; its count passes while the PLC is down
        later = AirJet(link.new_id(), 0, 1, 5_000, 5_020)     # armed; still ahead at the restart
        for a in (early, later):
            link.submit(a)
        assert link.flush(30)
        assert core.pending == 2
        plc_sim.stop()                                        # armed actions are lost with the PLC
        queued = AirJet(link.new_id(), 0, 1, 800, 820)        # submitted while down; expires before the restart
        ahead = AirJet(link.new_id(), 0, 1, 6_000, 6_020)     # submitted while down; still ahead
        link.submit(queued)
        link.submit(ahead)
        assert _wait(lambda: not link.connected)
        core.drive(1_000)                                     # the belt runs on while the PLC is down
        assert _wait(lambda: link.stats["lost"] >= 1)         # 'queued' expired while down
        assert link.line_status == {"state": "fail_safe", "reason": "lost"}
        plc_sim.start()
        assert _wait(lambda: link.stats["reconnects"] >= 1 and link.connected, 60)
        assert link.flush(30)
        failed = {a.action_id: why for a, why in link.take_failed()}
        core.drive(7_000)
    finally:
        link.close()
    s = link.summary()
    assert s["plc_restarts"] == 1 and s["reconnects"] >= 1
    assert failed == {early.action_id: "lost", queued.action_id: "lost"}
    # after the restart: 'later' re-sent with its id, 'ahead' sent; each executed exactly once
    ids = [r.action.action_id for r in core.actuated]
    assert sorted(ids) == sorted([later.action_id, ahead.action_id]) and len(ids) == len(set(ids))
    assert all(r.epoch == 2 for r in core.actuated)
    assert s["line_status"]["state"] == "running"


def test_a_restarted_vision_side_never_reuses_ids_the_plc_has_seen(plc_sim, transport_for):
    core = plc_sim.core
    core.drive(0)
    ids = []
    for _ in range(2):                       # the vision computer starts, sends, stops; starts again
        link = PlcLink(transport_for(plc_sim), count_fn=lambda: core.count)
        try:
            a = AirJet(link.new_id(), 0, 1, 1_000, 1_020)
            ids.append(a.action_id)
            link.submit(a)
            assert link.flush(30)
        finally:
            link.close()
    assert ids[0] != ids[1]
    assert [r.status for r in core.arrivals if r.kind == 1] == ["armed", "armed"]
