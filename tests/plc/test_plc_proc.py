"""The PLC simulator and the link in child processes: same results as in the process, pipelined waits,
and no child process left behind (closed, or its owner killed)."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from foodvision.plc._proc import LinkProcess, SimulatorProcess
from foodvision.plc.actions import AirJet
from foodvision.plc.link import PlcLink, connect_transport
from foodvision.plc.simulator import free_port


def _gone(pid, timeout=30.0):
    """True once process ``pid`` has ended (no such process, or a zombie nobody reaped yet)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with open(f"/proc/{pid}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.1)
    return False


def test_simulator_and_link_processes_carry_the_loop_and_end(protocol):
    with SimulatorProcess(protocol) as sim:
        core = sim.core
        core.drive(1000)
        link = LinkProcess(sim.uri, margin_ticks=50)
        pids = [sim.pid, link.pid]
        assert os.getpid() not in pids and all(p is not None for p in pids)
        try:
            link.set_count(1000)
            acts = [AirJet(link.new_id(), i, i + 1, 2000 + 100 * i, 2050 + 100 * i) for i in range(5)]
            late = AirJet(link.new_id(), 0, 1, 1020, 1040)            # inside the margin: not sent, fail-safe
            for a in (*acts, late):
                link.submit(a)
            assert link.wait_due(2000 + 100 * 4, 30)                  # every one settled
            assert [a.action_id for a, _ in link.take_failed()] == [late.action_id]
            recs = [r for r in link.take_records() if r["type"] == "plc_command"]
            assert sorted(r["action"]["action_id"] for r in recs) == sorted(a.action_id for a in (*acts, late))
            assert link.stats["acknowledged"] == 5 and link.stats["late"] == 1
            arrivals = [r for r in core.arrivals if r.kind == 1]
            assert [r.action_id for r in arrivals] == [a.action_id for a in acts]
            core.drive(2250)                                          # the belt passes three of them
            assert sorted(r.action.action_id for r in core.take_actuated_driven()) == \
                   sorted(a.action_id for a in acts[:3])
        finally:
            link.close()
        assert link.summary()["acknowledged"] == 5                   # kept after the process ended
        sim.stop()                                                    # the PLC halts; start() reboots it
        sim.start()
        assert core.epoch == 2
    assert core.epoch == 2 and len(core.arrivals) >= 5               # the last snapshot, after the process ended
    assert all(_gone(p) for p in pids)


def test_wait_due_waits_only_for_what_the_belt_is_about_to_pass():
    """With the PLC unreachable, an action far ahead does not hold the belt back; one about to be passed does
    until the link is known to be down."""
    port = free_port()
    link = PlcLink(connect_transport(f"modbus+tcp://127.0.0.1:{port}", timeout_s=0.2), count_fn=lambda: 0,
                   margin_ticks=10, backoff_s=0.05, backoff_max_s=0.1)
    try:
        far = AirJet(link.new_id(), 0, 1, 100_000, 100_050)
        link.submit(far)
        assert link.wait_due(50_000, timeout=0.0)             # not due: no wait, even though it is unsent
        assert not link.wait_due(99_995, timeout=20)          # due: waits, and gives up once the link is down
        assert link.stats["acknowledged"] == 0
    finally:
        link.close(1.0)
    assert [a.action_id for a, why in link.take_failed()] == [far.action_id]


def test_wait_due_returns_once_the_due_actions_are_acknowledged(plc_sim, transport_for):
    core = plc_sim.core
    link = PlcLink(transport_for(plc_sim), count_fn=lambda: core.count)
    try:
        acts = [AirJet(link.new_id(), 0, 1, 1000 + i, 1010 + i) for i in range(20)]
        for a in acts:
            link.submit(a)
        assert link.wait_due(1000, 30)
        got = {r.action_id for r in core.arrivals}
        assert acts[0].action_id in got                        # the due one has reached the PLC
    finally:
        link.close()


def test_threads_and_processes_give_the_same_accounting(model):
    from foodvision.plc.loop import PlcSession, WalnutPlcActuator
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.simulate import simulate_sort

    far = LineConfig(nozzle_distance_mm=600.0)
    keys = ("fragments", "shell_escapes", "meat_lost", "jets", "mistimed_rejects", "commands_not_executed")
    out = {}
    for isolate in (True, False):
        sess = PlcSession("modbus+tcp://127.0.0.1:0", simulate=True, isolate=isolate)
        try:
            s = simulate_sort(0.6, 3, model, line_config=far,
                              actuator=lambda line, sess=sess: WalnutPlcActuator(sess, line))
        finally:
            sess.close()
        assert s["plc"]["actuated"] == s["plc"]["submitted"] == s["jets"] > 0
        out[isolate] = {k: s[k] for k in keys}
    assert out[True] == out[False]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_children_end_when_their_owner_is_killed(tmp_path):
    code = textwrap.dedent("""
        import sys, time
        from foodvision.plc.loop import PlcSession
        s = PlcSession("modbus+tcp://127.0.0.1:0", simulate=True)
        print(s.simulator.pid, s.link.pid, flush=True)
        time.sleep(120)
    """)
    env = dict(os.environ)
    owner = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env,
                             start_new_session=True)
    try:
        line = owner.stdout.readline()
        pids = [int(x) for x in line.split()]
        assert len(pids) == 2, line
        assert not any(_gone(p, 0.5) for p in pids)            # both serving
        owner.send_signal(signal.SIGKILL)                      # no cleanup runs in the owner
        owner.wait(30)
        assert all(_gone(p) for p in pids)
    finally:
        if owner.poll() is None:
            owner.kill()
            owner.wait(30)


def test_the_run_goes_on_fail_safe_when_the_link_process_dies(model):
    """The link's process is killed mid-run: what it owed and everything after is dumped and counted."""
    from foodvision.plc.loop import PlcSession, WalnutPlcActuator
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.simulate import simulate_sort

    state = {"block": 0, "killed": None}

    def on_block(sorter, counts):
        state["block"] += 1
        if state["killed"] is None and state["block"] >= 5 and sess.link.stats["acknowledged"] > 0:
            state["killed"] = sess.link.pid
            os.kill(sess.link.pid, signal.SIGKILL)

    sess = PlcSession("modbus+tcp://127.0.0.1:0", simulate=True)
    try:
        s = simulate_sort(0.8, 4, model, line_config=LineConfig(nozzle_distance_mm=600.0), on_block=on_block,
                          actuator=lambda line: WalnutPlcActuator(sess, line))
    finally:
        sess.close()
    p = s["plc"]
    assert state["killed"] is not None and _gone(state["killed"])
    assert p["acknowledged"] >= 1 and p["lost"] >= 1 and p["fallback_region_rejects"] >= 1
    assert p["actuated"] + p["fallback_region_rejects"] == p["submitted"] == s["jets"] and p["unaccounted"] == 0
    assert p["line_status"] == {"state": "fail_safe", "reason": "lost"} and "link process" in p["last_error"]


def test_a_script_without_a_main_guard_can_make_a_session(tmp_path):
    """The children do not run the owner's script again (multiprocessing's spawn would, and refuse)."""
    script = tmp_path / "line.py"
    script.write_text(textwrap.dedent("""
        from foodvision.plc.loop import PlcSession
        s = PlcSession("modbus+tcp://127.0.0.1:0", simulate=True)
        s.drive(100)
        print("count", s.core.count, flush=True)
        s.close()
    """))
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["count", "100"]
