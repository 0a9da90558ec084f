"""End to end on the simulated line: accounting, CLI keys, memory flat over a long run."""

import json
import tracemalloc

import numpy as np
from click.testing import CliRunner
from tolerances import TOL

from foodvision.cli import main
from foodvision.io.audit import verify_audit_log
from foodvision.sim.walnut_line import LineConfig
from foodvision.sorter.simulate import simulate_sort

KEYS = ("fragments", "fragments_per_s", "realtime_factor", "shells", "shell_escapes", "meats", "meat_lost",
        "latency_ms_p99", "decisions_logged", "mistimed_rejects", "shell_pieces_per_ton_meat")


def test_accounting_is_consistent(model):
    s = simulate_sort(0.6, 2, model, line_config=LineConfig(sprite_bank=8, bad_block_rate=0.05))
    for k in KEYS:
        assert k in s
    assert s["shells"] + s["meats"] == s["truth_fragments"] > 50
    assert s["shells_ejected"] + s["shell_escapes"] == s["shells"]
    assert s["meat_lost"] + s["meat_kept"] == s["meats"]
    assert s["mistimed_rejects"] == 0
    assert s["decisions_logged"] == 0            # no audit log given
    assert s["rejected"] + s["accepted"] + s["unejectable"] == s["fragments"]
    assert s["realtime_factor"] > 0 and s["fragments_per_s"] > 0
    json.dumps(s, allow_nan=False)


def test_misconfigured_latency_gives_mistimed_rejects(model):
    # the sorter believes the valves are instant, they take 40 ms: the air comes 200 ticks late
    cfg = LineConfig(sprite_bank=8, valve_latency_s=0.040, shell_fraction=0.6)
    good = simulate_sort(0.5, 3, model, line_config=cfg)
    bad = simulate_sort(0.5, 3, model, line_config=cfg, bank_overrides={"valve_latency_s": 0.0})
    assert good["mistimed_rejects"] == 0
    assert bad["mistimed_rejects"] > 0 and bad["shell_escapes"] > good["shell_escapes"]


def test_cli_sort_json_and_audit(model_path, tmp_path):
    r = CliRunner().invoke(main, ["walnut", "sort", "--simulate", "--seconds", "0.3", "--seed", "1", "--model",
                                  str(model_path), "--json", "--out", str(tmp_path / "runs")])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    for k in KEYS:
        assert k in s
    assert verify_audit_log(s["audit_log"]).ok
    assert s["decisions_logged"] == s["fragments"]
    # an existing audit log is never overwritten silently
    a = tmp_path / "a.jsonl"
    a.write_text("")
    r = CliRunner().invoke(main, ["walnut", "sort", "--simulate", "--seconds", "0.1", "--model", str(model_path),
                                  "--audit", str(a), "--json", "--out", str(tmp_path / "runs")])
    assert r.exit_code != 0 and "--force" in r.output
    r = CliRunner().invoke(main, ["walnut", "sort", "--seconds", "0.1", "--model", str(model_path)])
    assert r.exit_code != 0 and "--simulate" in r.output


def test_memory_is_flat_over_a_long_run(model):
    cfg = LineConfig(belt_width_mm=120, arrival_rate_hz=80, sprite_bank=2, touching_fraction=0.05)
    samples = []

    def sample(sorter, counts):
        if sorter.blocks % 10 == 0:
            samples.append(tracemalloc.get_traced_memory()[0])

    tracemalloc.start()
    try:
        simulate_sort(12.0, 4, model, line_config=cfg, on_block=sample)   # ~470 blocks
    finally:
        tracemalloc.stop()
    n = len(samples)
    assert n > 40
    first, second = np.mean(samples[n // 4: n // 2]), np.mean(samples[3 * n // 4:])
    assert second - first < TOL["sorter.memory_growth_bytes"], (first, second)
