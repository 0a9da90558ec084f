"""The PLC in the loop: decision-to-PLC-arrival latency, encoder margin at arrival, sorter throughput.

Run:  python benchmarks/bench_plc.py [--seconds 3] [--seed 0] [--protocols modbus opcua] [--threads]

On loopback, at the default walnut line (1 m/s = 5000 ticks/s, 200 fragments/s,
10 ms valves = 50 ticks), in the same run:

1. **Throughput.**  The sorter on the simulated line with its own valves (the
   plain line: ``SimulatedLine.execute``) and then with every fire command
   going through the link, the real protocol stack and the PLC simulator, whose
   actuations the accounting uses.  The PLC simulator (its protocol server)
   and the link run in child processes, as a PLC and its network stack cost
   the vision computer nothing (``PlcSession(isolate=True)``); ``--threads``
   adds the same runs with both as threads of the sorter's process
   (``isolate=False``).  Prints fragments/s of the sorter's processing (what
   the PLC side costs it shows as contention) and end to end (fragments over
   the wall time of the whole loop, including the lockstep waits for
   acknowledgements), the ratios with / without (goal >= 0.9), and the CPU
   time of the sorter's process per fragment (``time.process_time``, all its
   threads: independent of other load on the machine) and of the PLC side's
   child processes.  The accounting must be identical.
2. **Latency.**  Decision (the command handed to the link) to arrival at the
   PLC simulator's server, wall ms, p50 / p99, from the whole-loop runs.
3. **Encoder margin at arrival, real time.**  A free-running PLC simulator
   (a child process) whose encoder advances at 5000 ticks/s of wall time; the fire commands of
   run 1 are replayed at their decision times, each stamped with its action
   count = encoder now + the slack the sorter left it (open tick - decision
   tick).  The margin is the action count minus the PLC's own count at
   arrival; p99 is the margin that 99 % of commands exceed (goal >= 2 x the
   valve latency = 100 ticks).

Wall times on a shared machine are noisy; figures measured under load say so.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--protocols", nargs="+", default=["modbus", "opcua"], choices=["modbus", "opcua"])
    ap.add_argument("--repeats", type=int, default=3,
                    help="Rounds; each runs every configuration once, in a rotated order (after one warm-up run).")
    ap.add_argument("--threads", action="store_true",
                    help="Also run the PLC simulator and the link as threads of the sorter's process.")
    args = ap.parse_args(argv)

    from foodvision.io.observers import LineObserver
    from foodvision.plc._proc import SimulatorProcess
    from foodvision.plc.actions import AirJet
    from foodvision.plc.link import PlcLink, connect_transport
    from foodvision.plc.loop import PlcSession, WalnutPlcActuator
    from foodvision.sim.walnut_line import LineConfig
    from foodvision.sorter.simulate import simulate_sort
    from foodvision.sorter.training import default_model

    cfg = LineConfig()
    rate = cfg.line_rate_hz
    valve_ticks = cfg.valve_latency_s * rate
    model, _ = default_model(seed=0)

    class Commands(LineObserver):
        def __init__(self):
            self.cmds = []

        def commands(self, commands):
            self.cmds.extend(commands)

    keys = ("fragments", "shells", "shell_escapes", "meats", "meat_lost", "jets", "mistimed_rejects")
    col = Commands()
    runs: dict = {"plain": []}
    simulate_sort(min(args.seconds, 1.0), args.seed, model, line_config=cfg)      # warm-up, not measured
    variants = [*args.protocols, *([f"{p}-threads" for p in args.protocols] if args.threads else [])]
    configs = ["plain", *variants]

    class TimedActuator(WalnutPlcActuator):
        """The actuator, with the main thread's CPU time spent in it (pipe round trips, bookkeeping)."""

        cpu = 0.0

        def execute(self, cmds):
            t = time.thread_time()
            try:
                return super().execute(cmds)
            finally:
                self.cpu += time.thread_time() - t

        def finish(self):
            t = time.thread_time()
            try:
                return super().finish()
            finally:
                self.cpu += time.thread_time() - t

    for rep in range(args.repeats):
        order = configs[rep % len(configs):] + configs[:rep % len(configs)]
        for name in order:
            if name == "plain":
                cpu0, th0 = time.process_time(), time.thread_time()
                s = simulate_sort(args.seconds, args.seed, model, line_config=cfg,
                                  observers=[col] if rep == 0 else None)
                s["_cpu"], s["_child_cpu"] = time.process_time() - cpu0, 0.0
                s["_main"], s["_act"] = time.thread_time() - th0, 0.0
                runs["plain"].append(s)
                continue
            proto = name.split("-")[0]
            scheme = "opc.tcp" if proto == "opcua" else "modbus+tcp"
            sess = PlcSession(f"{scheme}://127.0.0.1:0", simulate=True, isolate=not name.endswith("-threads"))
            iso = sess.isolated

            def child_cpu(sess=sess, iso=iso) -> float:
                return sess.simulator.cpu_seconds() + sess.link.cpu_seconds() if iso else 0.0

            try:
                ch0 = child_cpu()
                acts = []
                cpu0, th0 = time.process_time(), time.thread_time()
                s = simulate_sort(args.seconds, args.seed, model, line_config=cfg,
                                  actuator=lambda line, sess=sess, acts=acts: acts.append(
                                      TimedActuator(sess, line)) or acts[-1])
                s["_cpu"], s["_main"], s["_act"] = time.process_time() - cpu0, time.thread_time() - th0, acts[0].cpu
                s["_child_cpu"] = child_cpu() - ch0      # the simulator's and the link's processes, during the run
                sub = sess.link.submit_times
                arrivals = sess.core.arrivals
                s["_lat"] = [(r.wall_s - sub[r.action_id]) * 1e3 for r in arrivals
                             if r.kind == 1 and r.action_id in sub]
                s["_stepped"] = [r.action_count - r.arrival_count for r in arrivals if r.kind == 1]
            finally:
                sess.close()
            runs.setdefault(name, []).append(s)
    plain = runs["plain"][0]
    f_plain = float(np.median([s["fragments_per_s"] for s in runs["plain"]]))
    e_plain = float(np.median([s["fragments"] / s["wall_seconds"] for s in runs["plain"]]))
    print(f"default walnut line: {cfg.belt_speed_m_s} m/s = {rate:.0f} ticks/s, {cfg.arrival_rate_hz:.0f} fragments/s, "
          f"valve latency {cfg.valve_latency_s * 1e3:.0f} ms = {valve_ticks:.0f} ticks; {args.seconds} s of belt")
    print(f"plain line : {plain['fragments']} fragments, {plain['jets']} jets; sorter {f_plain:.0f} fragments/s, "
          f"end to end {e_plain:.0f} fragments/s (medians of {args.repeats} runs, interleaved with the PLC runs)")
    def per_frag(rs, key):
        return float(np.median([r[key] / r["fragments"] for r in rs])) * 1e3

    cpu_plain = per_frag(runs["plain"], "_cpu")
    main_plain = per_frag(runs["plain"], "_main")
    print(f"           sorter process CPU {cpu_plain:.3f} ms per fragment (median), main thread {main_plain:.3f}")
    out: dict = {"plain": {"fragments_per_s": f_plain, "end_to_end_fragments_per_s": e_plain,
                           "cpu_ms_per_fragment": cpu_plain, "main_thread_cpu_ms_per_fragment": main_plain}}
    for proto in variants:
        s = runs[proto][0]
        lat = np.concatenate([np.asarray(r["_lat"]) for r in runs[proto]])
        stepped = np.concatenate([np.asarray(r["_stepped"]) for r in runs[proto]])
        # the accounting of a seed is the plain line's unless the sorter itself was late (its timing is measured)
        same = all(any(all(r[k] == q[k] for k in keys) for q in runs["plain"]) for r in runs[proto])
        late = [r["late_decisions"] for r in runs[proto]]
        f = float(np.median([r["fragments_per_s"] for r in runs[proto]]))
        e = float(np.median([r["fragments"] / r["wall_seconds"] for r in runs[proto]]))
        # paired ratios (run i with the PLC over plain run i of the same round)
        pr = [r["fragments_per_s"] / q["fragments_per_s"] for r, q in zip(runs[proto], runs["plain"])]
        print(f"{proto:7s} PLC: {s['plc']['acknowledged']}/{s['plc']['submitted']} acknowledged, "
              f"{s['plc']['actuated']} actuated, {s['plc']['failed_safe']} failed safe; accounting "
              f"{'identical to a plain run' if same else 'not identical to any plain run'} (sorter's late decisions "
              f"{late}, plain {[q['late_decisions'] for q in runs['plain']]}); sorter {f:.0f} fragments/s "
              f"(ratio of medians {f / f_plain:.3f}; per round {', '.join(f'{x:.2f}' for x in pr)}), "
              f"end to end {e:.0f} fragments/s (ratio {e / e_plain:.3f})")
        cpu, child = per_frag(runs[proto], "_cpu"), per_frag(runs[proto], "_child_cpu")
        main, act = per_frag(runs[proto], "_main"), per_frag(runs[proto], "_act")
        print(f"         CPU ms per fragment: sorter process {cpu:.3f} ({cpu / cpu_plain:.3f} x plain), "
              f"its main thread {main:.3f} ({main / main_plain:.3f} x), of which in the PLC actuator {act:.3f}, "
              f"the rest {(main - act) / main_plain:.3f} x plain; PLC side's child processes {child:.3f}")
        print(f"         decision -> PLC arrival: p50 {np.percentile(lat, 50):.2f} ms, "
              f"p99 {np.percentile(lat, 99):.2f} ms"
              f" (n={lat.size}); margin at arrival on the simulated belt's encoder: p99 "
              f"{np.percentile(stepped, 1):.0f} ticks")
        out[proto] = {"fragments_per_s": f, "throughput_ratio": f / f_plain, "end_to_end_ratio": e / e_plain,
                      "throughput_ratio_per_round": pr,
                      "accounting_identical": same, "latency_ms_p50": float(np.percentile(lat, 50)),
                      "latency_ms_p99": float(np.percentile(lat, 99)),
                      "stepped_margin_ticks_p99": float(np.percentile(stepped, 1)),
                      "cpu_ms_per_fragment": cpu, "cpu_over_plain": cpu / cpu_plain,
                      "main_thread_cpu_ms_per_fragment": main, "actuator_cpu_ms_per_fragment": act,
                      "child_cpu_ms_per_fragment": child}

    # ---- 3. real-time encoder: replay the commands at their decision times
    cmds = sorted(col.cmds, key=lambda c: c.issued_tick)
    for proto in args.protocols:
        at_submit: dict = {}
        with SimulatorProcess(proto, line_rate=rate) as sim:
            core = sim.core                           # its encoder read over the simulator process's side channel
            link = PlcLink(connect_transport(sim.uri), count_fn=lambda core=core: core.count)
            try:
                link.flush(10)
                time.sleep(0.5)                       # connected before the belt starts
                t0 = time.perf_counter()
                c0 = core.count
                for c in cmds:
                    due = t0 + (c.issued_tick - cmds[0].issued_tick) / rate
                    while time.perf_counter() < due:
                        time.sleep(max(0.0, min(0.002, due - time.perf_counter())))
                    slack = int(c.open_tick - c.issued_tick)
                    now = core.count
                    a = AirJet(link.new_id(), int(c.nozzle0), int(c.nozzle1), now + slack,
                               now + slack + int(c.close_tick - c.open_tick))
                    at_submit[a.action_id] = (now, slack)
                    link.submit(a)
                link.flush(30)
            finally:
                link.close()
        arr = [r for r in core.arrivals if r.kind == 1]
        m = np.array([r.action_count - r.arrival_count for r in arr])
        slack = np.array([at_submit[r.action_id][1] for r in arr])
        cost = np.array([r.arrival_count - at_submit[r.action_id][0] for r in arr])   # encoder ticks in transit
        late = int(np.sum(m < 0))
        p99 = float(np.percentile(m, 1))
        print(f"{proto:7s} real-time encoder ({(core.count - c0) / rate:.1f} s, n={m.size}): margin at decision (the "
              f"sorter's slack) p50 {np.percentile(slack, 50):.0f}, p99 {np.percentile(slack, 1):.0f}; ticks in "
              f"transit p50 {np.percentile(cost, 50):.0f}, p99 {np.percentile(cost, 99):.0f}; margin at arrival p50 "
              f"{np.percentile(m, 50):.0f}, p99 {p99:.0f} ticks (goal >= 2 x valve latency = {2 * valve_ticks:.0f}: "
              f"{'met' if p99 >= 2 * valve_ticks else 'NOT met'}; {p99 / valve_ticks:.1f} x valve latency); "
              f"late {late}")
        out[proto].update(realtime_margin_ticks_p50=float(np.percentile(m, 50)), realtime_margin_ticks_p99=p99,
                          margin_over_valve_latency=p99 / valve_ticks, realtime_late=late,
                          slack_ticks_p99=float(np.percentile(slack, 1)),
                          transit_ticks_p99=float(np.percentile(cost, 99)))
    return out


if __name__ == "__main__":
    main()
