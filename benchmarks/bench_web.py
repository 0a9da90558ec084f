"""Throughput of the walnut sorter with three live pages connected, against none.

Run:  python benchmarks/bench_web.py [--seconds 3] [--repeats 3] [--pages 3] [--browser]

In the same run, alternately (none, pages, none, pages, ...), on the default simulated
line (200 fragments/s, 1 m/s), with the same seed:

* **none**: ``simulate_sort`` with no observer;
* **pages**: ``simulate_sort`` with the live server's observer and ``--pages`` clients on
  the live stream.  A client does what the page does: it reads every frame of
  ``/events`` and fetches each new reject picture (``/img/...``), and scrapes ``/metrics``
  once a second.
  The clients run in a separate process (a plant's browsers are on other machines);
  ``--browser`` uses headless chromium pages instead (on this machine: their CPU
  competes with the line).

Throughput is ``fragments_per_s`` of the run's summary (objects over the sorter's
processing seconds), the figure the line is judged by; the wall-clock rate is printed
too.  Prints the median of each and the ratio pages / none (goal: >= 0.95).  Timings on
a shared machine are noisy: the runs alternate so that both see the same load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
import urllib.request

_CLIENT = r"""
import json, sys, threading, time, urllib.request
base, n, t_end = sys.argv[1], int(sys.argv[2]), time.monotonic() + float(sys.argv[3])
def client():
    seen, last_scrape = set(), 0.0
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
                if time.monotonic() - last_scrape > 1.0:       # a (fast) Prometheus scrape
                    last_scrape = time.monotonic()
                    urllib.request.urlopen(base + "metrics", timeout=10).read()
                if f.get("finished"):
                    break
    except Exception as exc:
        print("client:", exc, file=sys.stderr)
ts = [threading.Thread(target=client) for _ in range(n)]
[t.start() for t in ts]
[t.join() for t in ts]
"""


def _thread_cpu(tid: int) -> float:
    """CPU seconds (user + system) used so far by this process's thread ``tid`` (native id; Linux /proc)."""
    import os

    with open(f"/proc/self/task/{tid}/stat") as f:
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
    a = ap.parse_args(argv)

    import tempfile

    from foodvision.sorter.training import train_default_model
    from foodvision.web.server import LiveServer

    model = train_default_model(n_fragments=120, seed=0)
    _run(model, 0.5, a.seed)                      # warm caches and compiled kernels
    rates: dict[str, list[float]] = {"none": [], "pages": []}
    walls: dict[str, list[float]] = {"none": [], "pages": []}
    dropped, web_cpu, proc_cpu = [], [], []
    for k in range(a.repeats):
        s = _run(model, a.seconds, a.seed)
        rates["none"].append(s["fragments_per_s"])
        walls["none"].append(s["fragments"] / s["wall_seconds"])
        with LiveServer() as live, tempfile.TemporaryDirectory() as tmp:
            procs, drivers = [], []
            if a.browser:
                drivers = _browsers(live.url, a.pages, tmp)
            else:
                procs.append(subprocess.Popen([sys.executable, "-c", _CLIENT, live.url, str(a.pages),
                                               str(a.seconds * 20 + 60)]))
            t_end = time.monotonic() + 30
            while live.clients < a.pages and time.monotonic() < t_end:
                time.sleep(0.05)
            clients = live.clients
            c0, p0 = _thread_cpu(live._thread.native_id), time.process_time()
            s = _run(model, a.seconds, a.seed, observers=[live.observer])
            live.wait_finished(10)
            web_cpu.append(_thread_cpu(live._thread.native_id) - c0)
            proc_cpu.append(time.process_time() - p0)
            for p in procs:
                try:
                    p.wait(60)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            for d in drivers:
                d.quit()
            m = urllib.request.urlopen(live.url + "state.json", timeout=10).read()
            dropped.append(json.loads(m)["channel"]["dropped"])
        rates["pages"].append(s["fragments_per_s"])
        walls["pages"].append(s["fragments"] / s["wall_seconds"])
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
    print("CPU seconds of the web server's thread per run: " + ", ".join(f"{w:.2f}" for w in web_cpu) +
          "; of the whole process: " + ", ".join(f"{p:.2f}" for p in proc_cpu) +
          f" (web share, median {statistics.median(w / p for w, p in zip(web_cpu, proc_cpu)):.3f}: the load-"
          "independent cost of the pages)")
    print(f"ratio pages / none = {ratio:.3f} (goal >= 0.95)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
