"""The poultry rig through cameras and shift stores (no mocks: pylon's emulated devices, real Zarr stores).

A short twin run (2 fillets) is inspected from its TIFF recording, from a rig shift store of
the same twin run (`record --simulate rig`), and through five emulated devices (one per role)
fed with its ticks: the decisions are the same.  A frame lost by one device makes the
products it touches rejected; a store whose writer was killed is replayed up to its last
complete chunk.
"""

import json
import textwrap

import numpy as np
import pytest
from click.testing import CliRunner
from procs import kill_when_ready

from foodvision.io.audit import data_records

FILLETS, SEED = 2, 0


@pytest.fixture(scope="session")
def rig_recording(tmp_path_factory):
    from threadpoolctl import threadpool_limits

    from foodvision.sim.twin import simulate_recording

    rec = tmp_path_factory.mktemp("rig") / "rec"
    with threadpool_limits(1):
        simulate_recording(rec, seed=SEED, fillets=FILLETS)
    return rec


@pytest.fixture(scope="session")
def rig_store(tmp_path_factory):
    from foodvision.acquire.cli import record

    store = tmp_path_factory.mktemp("rigstore") / "shift"
    res = CliRunner().invoke(record, ["--simulate", "rig", "--fillets", str(FILLETS), "--seed", str(SEED),
                                      "--out", str(store), "--chunk-lines", "256", "--json"])
    assert res.exit_code == 0, res.output
    return store


def _inspect(args):
    from foodvision.xray.cli import inspect

    res = CliRunner().invoke(inspect, [*args, "--no-report", "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.output[res.output.index("{"):])


def _decisions(out):
    """Every product's decision (with reasons, detections, bad ticks) and the audit log's data records."""
    prods = json.loads((out / "products.json").read_text())
    return prods, data_records(out / "audit.jsonl")  # the run markers (pid, host, times) differ by run


@pytest.fixture(scope="session")
def from_tiff(rig_recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("insp") / "tiff"
    s = _inspect([str(rig_recording), "--rig", str(rig_recording / "truth.json"), "--out", str(out)])
    prods, audit = _decisions(out)
    assert len(prods) >= FILLETS and s["bad_ticks"] == 0
    return s, prods, audit


def test_store_of_the_twin_run_holds_its_ticks_and_decides_as_the_tiff_recording(rig_recording, rig_store,
                                                                                 from_tiff, tmp_path):
    from foodvision.acquire.cli import record
    from foodvision.io.store import RigStore
    from foodvision.xray.source import open_fillet_pass

    res = CliRunner().invoke(record, ["info", str(rig_store), "--json"])
    d = json.loads(res.output)
    seg = open_fillet_pass(rig_recording)
    assert d["complete"] and d["lines"] == seg.n_ticks and d["format"].startswith("foodvision-rig-store/1")
    st = RigStore(rig_store)
    assert np.array_equal(np.asarray(st.arrays["xray"][:]), np.asarray(seg.xray_lines()))
    assert np.array_equal(np.asarray(st.arrays["profile_B2_row"][:]), np.asarray(seg.profiles()["B2"][0]))
    assert np.array_equal(np.asarray(st.arrays["ticks"][:]), np.arange(seg.first_tick, seg.first_tick + seg.n_ticks))
    out = tmp_path / "store"
    s = _inspect([str(rig_store), "--rig", str(rig_store / "truth.json"), "--out", str(out)])
    assert _decisions(out) == from_tiff[1:]
    assert s["n_ticks"] == from_tiff[0]["n_ticks"] and s["detection"] == from_tiff[0]["detection"]


def test_rig_through_five_emulated_cameras_decides_as_the_recording(rig_recording, from_tiff, tmp_path):
    out = tmp_path / "cams"
    s = _inspect([str(rig_recording), "--rig", str(rig_recording / "truth.json"), "--out", str(out),
                  "--camera", "emulator"])
    roles = s["cameras"]["roles"]
    assert sorted(roles) == ["A1", "A2", "B1", "B2", "xray"]
    assert len({r["uri"] for r in roles.values()}) == 5
    assert all(r["gaps"] == 0 and r["frames"] >= 4 and r["acquisition"] == "process" for r in roles.values())
    assert s["cameras"]["bad_frames"] == 0 and s["bad_ticks"] == 0
    assert _decisions(out) == from_tiff[1:]


def test_roles_from_the_line_config_and_options(tmp_path):
    from foodvision.acquire.rig import camera_roles, parse_roles
    from foodvision.io.lineconfig import load_line_config

    p = tmp_path / "line.toml"
    p.write_text(textwrap.dedent("""
        [line]
        id = "poultry-1"
        kind = "poultry"
        [encoder]
        mm_per_count = 0.4
        """) + "".join(f'[cameras.{r}]\nuri = "pylon://emulator/{i}"\nwidth = 1280\n'
                       for i, r in enumerate(["xray", "A1", "A2", "B1"])))
    lf = load_line_config(p)
    with pytest.raises(ValueError, match="missing B2"):
        camera_roles((), lf)
    roles = camera_roles(["B2=pylon://emulator/4", "A1=pylon://emulator/7"], lf)
    assert roles["B2"] == "pylon://emulator/4" and roles["A1"] == "pylon://emulator/7"
    assert roles["xray"] == "pylon://emulator/0"
    with pytest.raises(ValueError, match="role 'C3' is not one of"):
        parse_roles(["C3=pylon://emulator/0"])
    with pytest.raises(ValueError, match="ROLE=URI"):
        parse_roles(["pylon://emulator/0"])
    with pytest.raises(ValueError, match="given twice"):
        parse_roles(["A1=pylon://emulator/0", "A1=pylon://emulator/1"])


def test_a_frame_lost_by_one_device_rejects_the_products_it_touches(rig_recording, from_tiff, tmp_path):
    from threadpoolctl import threadpool_limits

    from foodvision.acquire.rig import emulated_rig
    from foodvision.xray.run import inspect_recording
    from foodvision.xray.source import open_fillet_pass

    prods = from_tiff[1]
    block = 256
    lost = int(prods[0]["ticks"][0]) // block + 1          # a frame inside the first product
    lo, hi = lost * block, (lost + 1) * block - 1
    assert prods[0]["ticks"][1] >= lo, "the first product must reach into the lost frame"
    with threadpool_limits(1), emulated_rig(open_fillet_pass(rig_recording), block=block,
                                            lose_frames={"A1": {lost}}) as src:
        s = inspect_recording(rig_recording, rig_recording / "truth.json", tmp_path / "gap", report=False,
                              source=src)
        summ = src.summary()
    assert summ["roles"]["A1"]["gaps"] == 1 and summ["roles"]["A1"]["lost_lines"] == block
    assert summ["bad_frames"] == 1 and s["bad_ticks"] >= block
    got = json.loads((tmp_path / "gap" / "products.json").read_text())
    touching = [p for p in got if p["ticks"][0] <= hi and p["ticks"][1] >= lo]
    assert touching and all(p["decision"] == "reject" and p["bad_ticks"] for p in touching)


_SLOW_WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from foodvision.io.store import RigStore, RigStoreWriter
    src = RigStore(sys.argv[1])
    a = src.arrays
    cams = dict(src.cameras)
    dark, bright = src.xray_references()
    w = RigStoreWriter(sys.argv[2], int(src.info["n_pixels"]), cams, dark=dark, bright=bright, rig=src.rig,
                       chunk_ticks=128)
    for k0 in range(0, src.lines, 32):
        k1 = min(src.lines, k0 + 32)
        w.append(np.asarray(a["xray"][k0:k1]),
                 {c: (np.asarray(a[f"profile_{c}_row"][k0:k1]), np.asarray(a[f"profile_{c}_amp"][k0:k1]))
                  for c in cams}, np.arange(k0, k1))
        time.sleep(0.05)
    time.sleep(600)
""")


def test_a_store_whose_writer_was_killed_is_replayed_up_to_its_last_chunk(rig_store, tmp_path):
    from foodvision.acquire.cli import record
    from foodvision.io.store import RigStore

    part = tmp_path / "killed"
    script = tmp_path / "writer.py"
    script.write_text(_SLOW_WRITER)
    kill_when_ready([script, rig_store, part], lambda: RigStore(part).lines >= 3 * 128)
    st = RigStore(part)
    assert not st.complete and st.lines >= 384 and st.lines % 128 == 0
    full = RigStore(rig_store)
    assert np.array_equal(np.asarray(st.arrays["xray"][:st.lines]), np.asarray(full.arrays["xray"][:st.lines]))
    d = json.loads(CliRunner().invoke(record, ["info", str(part), "--json"]).output)
    assert d["complete"] is False and d["lines"] == st.lines
    s = _inspect([str(part), "--rig", str(rig_store / "truth.json"), "--out", str(tmp_path / "insp")])
    assert s["n_ticks"] == st.lines


def test_rig_inspect_refuses_incomplete_or_live_roles_naming_them(tmp_path):
    from foodvision.xray.cli import inspect

    rig = tmp_path / "RIG.json"
    rig.write_text("{}")
    base = [str(tmp_path), "--rig", str(rig), "--no-report", "--json"]
    res = CliRunner().invoke(inspect, [*base, "--camera", "xray=pylon://emulator/0"])
    assert res.exit_code == 2 and "missing A1, A2, B1, B2" in res.output
    res = CliRunner().invoke(inspect, [*base, "--camera", "emulator", "--camera", "A1=pylon://21345678"])
    assert res.exit_code == 2 and "pylon://21345678" in res.output and "references" in res.output
    res = CliRunner().invoke(inspect, [*base, "--camera", "C9=pylon://emulator/0"])
    assert res.exit_code == 2 and "role 'C9'" in res.output
