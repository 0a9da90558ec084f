"""Throughput of the walnut sorter with three live pages connected, against none.

Run:  python benchmarks/bench_web.py [--seconds 3] [--repeats 3] [--pages 3] [--browser]

In the same run, alternately (none, pages, none, pages, ...), on the default simulated
line (200 fragments/s, 1 m/s), with the same seed:

* **none**: ``simulate_sort`` with no observer;
* **pages**: ``simulate_sort`` with the live page of ``walnut sort --serve`` (a
  :class:`~foodvision.web.process.LivePage`: the server in a child process; ``--thread``: a
  :class:`~foodvision.web.server.LiveServer` in a thread of the line's process, as before)
  and ``--pages`` clients on the live stream.  A client does what the page does: it reads every frame of
  ``/events`` and fetches each new reject picture (``/img/...``); besides the pages, a
  Prometheus scrapes ``/metrics`` every 5 s.
  The clients run in a separate process at the lowest priority (a plant's browsers are on
  other machines);
  ``--browser`` uses headless chromium pages instead (on this machine: their CPU
  competes with the line).

Throughput is ``fragments_per_s`` of the run's summary (objects over the sorter's
processing seconds), the figure the line is judged by; the wall-clock rate is printed
too.  Prints the median of each, the ratio pages / none of the medians (goal: >= 0.95) and
the median of the paired ratios, the CPU time of the line's process with and without pages
and the server's CPU time (its child process, or its thread) (independent of the machine's
load).  Timings on a shared machine are noisy: the runs
alternate (in alternating order) so that both kinds see the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
import urllib.request

from _observer_cpu import LineCpu

_CLIENT = r"""
import json, sys, threading, time, urllib.request
base, n, t_end = sys.argv[1], int(sys.argv[2]), time.monotonic() + float(sys.argv[3])
def client():
    seen = set()
    try:
        r = urllib.request.urlopen(base + "events", timeout=30)
        buf = b""
        while time.monotonic() < t_end:
            line = r.readline()
            if not line:
                break
            if line.startswith(b"data: "):
                f = json.loads(line[6:])
                for rej in f.get("rejects", []):
                    if rej["image"] not in seen:
                        seen.add(rej["image"])
                        try:
                            urllib.request.urlopen(base + rej["image"], timeout=10).read()
                        except Exception:
                            pass
                if f.get("finished"):
                    break
    except Exception as exc:
        print("client:", exc, file=sys.stderr)
def prometheus():
    while time.monotonic() < t_end:        # scrapes every 5 s (a usual Prometheus: 15 s)
        try:
            body = urllib.request.urlopen(base + "metrics", timeout=10).read()
        except Exception:
            return
        if b'state="finished"} 1.0' in body:
            return
        time.sleep(5.0)
ts = [threading.Thread(target=client) for _ in range(n)] + [threading.Thread(target=prometheus)]
[t.start() for t in ts]
[t.join() for t in ts]
"""


def _cpu(live) -> float:
    """CPU seconds (user + system) used so far by the server: its child process, or its thread (Linux /proc)."""
    path = f"/proc/{live.pid}/stat" if hasattr(live, "pid") else f"/proc/self/task/{live._thread.native_id}/stat"
    with open(path) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _run(model, seconds: float, seed: int, observers=None) -> dict:
    from foodvision.sorter.simulate import simulate_sort

    return simulate_sort(seconds, seed, model, observers=observers)


def _browsers(url: str, n: int, tmp: str):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    drivers = []
    for i in range(n):
        o = webdriver.ChromeOptions()
        for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  f"--user-data-dir={tmp}/p{i}"):
            o.add_argument(a)
        d = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=o)
        d.get(url)
        drivers.append(d)
    return drivers


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="belt seconds per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each kind")
    ap.add_argument("--pages", type=int, default=3, help="connected pages")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--browser", action="store_true", help="headless chromium pages instead of stream clients")
    ap.add_argument("--thread", action="store_true",
                    help="the server in a thread of the line's process (LiveServer, before) instead of the child "
                         "process of walnut sort --serve")
    a = ap.parse_args(argv)

    import tempfile

    from foodvision.sorter.training import train_default_model
    from foodvision.web.process import LivePage
    from foodvision.web.server import LiveServer

    def page():
        return LiveServer() if a.thread else LivePage()

    model = train_default_model(n_fragments=120, seed=0)
    _run(model, 0.5, a.seed)                      # warm caches and compiled kernels
    rates: dict[str, list[float]] = {"none": [], "pages": []}
    walls: dict[str, list[float]] = {"none": [], "pages": []}
    dropped, web_cpu, proc_cpu, none_cpu, obs_cpu = [], [], [], [], []

    def plain():
        p0 = time.process_time()
        s = _run(model, a.seconds, a.seed)
        none_cpu.append(time.process_time() - p0)
        rates["none"].append(s["fragments_per_s"])
        walls["none"].append(s["fragments"] / s["wall_seconds"])

    for k in range(a.repeats):
        if k % 2 == 0:              # alternate the order: none, pages / pages, none / ...
            plain()
        with page() as live, tempfile.TemporaryDirectory() as tmp:
            procs, drivers = [], []
            if a.browser:
                drivers = _browsers(live.url, a.pages, tmp)
            else:
                # niced: on a plant the browsers are on other machines and take no CPU from the line
                procs.append(subprocess.Popen([sys.executable, "-c", _CLIENT, live.url, str(a.pages),
                                               str(a.seconds * 20 + 60)], preexec_fn=lambda: os.nice(19)))
            t_end = time.monotonic() + 30
            while live.clients < a.pages and time.monotonic() < t_end:
                time.sleep(0.05)
            clients = live.clients
            c0, p0 = _cpu(live), time.process_time()
            timed = LineCpu(live.observer)
            s = _run(model, a.seconds, a.seed, observers=[timed])
            proc_cpu.append(time.process_time() - p0)
            obs_cpu.append(timed.cpu_s / s["processing_seconds"])
            live.wait_finished(10)
            web_cpu.append(_cpu(live) - c0)
            for p in procs:
                try:
                    p.wait(60)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            for d in drivers:
                d.quit()
            m = urllib.request.urlopen(live.url + "state.json", timeout=10).read()
            dropped.append(json.loads(m)["channel"]["dropped"] + getattr(live.observer, "dropped", 0))
        rates["pages"].append(s["fragments_per_s"])
        walls["pages"].append(s["fragments"] / s["wall_seconds"])
        if k % 2 == 1:
            plain()
        print(f"run {k + 1}/{a.repeats}: none {rates['none'][-1]:.1f} fragments/s, {a.pages} pages "
              f"({clients} connected) {rates['pages'][-1]:.1f} fragments/s", flush=True)
    med = {k: statistics.median(v) for k, v in rates.items()}
    medw = {k: statistics.median(v) for k, v in walls.items()}
    ratio = med["pages"] / med["none"]
    print(f"throughput (fragments / processing s), median of {a.repeats}: none {med['none']:.1f}, "
          f"{a.pages} pages {med['pages']:.1f}")
    print(f"wall-clock rate (fragments / wall s, includes the simulator's rendering): none {medw['none']:.1f}, "
          f"{a.pages} pages {medw['pages']:.1f}")
    print(f"events the live view skipped per run: {dropped}")
    where = "thread" if a.thread else "child process"
    print(f"CPU seconds of the web server's {where} per run: " + ", ".join(f"{w:.2f}" for w in web_cpu) +
          "; of the line's process with pages: " + ", ".join(f"{p:.2f}" for p in proc_cpu) +
          ", without: " + ", ".join(f"{p:.2f}" for p in none_cpu) +
          f" (line process with / without, medians: {statistics.median(proc_cpu) / statistics.median(none_cpu):.3f}:"
          " the load-independent cost of the pages)")
    print(f"line thread's CPU time in the observer's calls, median: {100 * statistics.median(obs_cpu):.2f} % of the "
          "sorter's processing time (load-independent)")
    paired = statistics.median(p / n for p, n in zip(rates["pages"], rates["none"]))
    print(f"median of the paired ratios (each pages run over its neighbouring none run) = {paired:.3f}")
    print(f"ratio pages / none (of the medians) = {ratio:.3f} (goal >= 0.95)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
