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
    # the re-thresholded table: the row of the threshold in use is the run's own accounting,
    # and a higher threshold never rejects more (escapes up, meat lost down)
    rows = s["operating_points"]
    used = [r for r in rows if r["in_use"]]
    assert len(used) == 1 and used[0]["shell_escapes"] == s["shell_escapes"] and used[0]["meat_lost"] == s["meat_lost"]
    th = [r["threshold"] for r in rows]
    assert th == sorted(th) and len(rows) >= 2
    assert all(a["shell_escapes"] <= b["shell_escapes"] and a["meat_lost"] >= b["meat_lost"]
               for a, b in zip(rows, rows[1:]))
    assert s["shell_escape_rate_95_upper"] >= s["shell_escape_rate"]
    assert "resort_accepts" in s["cascade"] or "note" in s["cascade"]
    # every meat piece lost has one cause
    assert sum(v["pieces"] for v in s["meat_lost_by_cause"].values()) == s["meat_lost"]


def _sprites(outcomes, shell):
    # {key: [looks, ejected looks, mass, is_shell]}
    return {f"{'s' if shell else 'm'}{i}": [len(o), int(sum(o)), 1.0, shell] for i, o in enumerate(outcomes)}


def test_cascade_of_perfectly_correlated_looks_gains_nothing():
    # every fragment is either always caught or never: a second pass on the accepts catches none
    shells = _sprites([[1] * 6] * 45 + [[0] * 6] * 5, True)        # 10 % of shells always escape
    meats = _sprites([[1] * 4] * 20 + [[0] * 4] * 80, False)       # 20 % of meat always lost
    from foodvision.sorter.simulate import cascade_estimates

    c = cascade_estimates({**shells, **meats}, n_shells=100, meat_g=1e6)
    assert abs(c["pass1"]["shell_escape_rate"] - 0.1) < 1e-12
    assert abs(c["second_look"]["p_escape_given_escaped"] - 1.0) < 1e-12
    assert abs(c["resort_accepts"]["measured"]["shell_escape_rate"] - 0.1) < 1e-12      # no gain
    assert abs(c["resort_accepts"]["independent"]["shell_escape_rate"] - 0.01) < 1e-12  # the naive product
    assert abs(c["resort_rejects"]["measured"]["meat_loss_mass_fraction"] - 0.2) < 1e-12
    assert c["correlated"]


def test_cascade_of_independent_looks_matches_the_product():
    rng = np.random.default_rng(0)
    shells = _sprites((rng.random((400, 8)) > 0.1).astype(int).tolist(), True)   # escape w.p. 0.1 each look
    meats = _sprites((rng.random((400, 8)) < 0.2).astype(int).tolist(), False)   # lost w.p. 0.2 each look
    from foodvision.sorter.simulate import cascade_estimates

    c = cascade_estimates({**shells, **meats}, n_shells=100, meat_g=1e6)
    tol = TOL["sorter.cascade_independent_abs"]
    assert abs(c["second_look"]["p_escape_given_escaped"] - c["pass1"]["shell_escape_rate"]) < tol
    assert abs(c["second_look"]["p_lost_given_lost"] - c["pass1"]["meat_loss_mass_fraction"]) < tol
    ind, mea = c["resort_accepts"]["independent"], c["resort_accepts"]["measured"]
    assert abs(ind["shell_escape_rate"] - mea["shell_escape_rate"]) < tol * 0.2
    assert not c["correlated"]


def test_line_truth_names_the_physical_fragment():
    from foodvision.sim.walnut_line import SimulatedLine

    line = SimulatedLine(LineConfig(sprite_bank=2, chip_fraction=0.0), seed=0)
    for _ in range(40):
        line.next_block()
    keys = [t.sprite for t in line.take_truth()]
    assert len(keys) > 20 and all(k.count(":") == 1 for k in keys)
    assert len(set(keys)) <= 8 < len(keys)            # 4 subtypes x a bank of 2: fragments seen again
    fresh = SimulatedLine(LineConfig(sprite_bank=0), seed=0)
    for _ in range(10):
        fresh.next_block()
    assert all(t.sprite == "" for t in fresh.take_truth())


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
