"""``foodvision rig design``: the dose budget (detector and ideal observer against photons per pixel and line)."""

import json

from click.testing import CliRunner

from foodvision.cli import main


def test_rig_design_json_levels_table_and_report(tmp_path):
    runner = CliRunner()
    out = tmp_path / "design"
    r = runner.invoke(main, ["rig", "design", "--fillets", "2", "--seed", "4", "--tube-currents", "2,4,8,16,32",
                             "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    levels = d["levels"]
    assert len(levels) >= 5
    keys = {"all", "calcified", "partial", "elongated"}
    photons = [lv["photons_per_pixel_line"] for lv in levels]
    assert photons == sorted(photons) and photons[-1] > 15 * photons[0]
    assert [lv["tube_current_ma"] for lv in levels] == [2, 4, 8, 16, 32]
    for lv in levels:
        assert set(lv["recall_ge_2mm"]) == keys and set(lv["ideal_recall_ge_2mm"]) == keys
        assert lv["false_positive_fillets"] is None or 0.0 <= lv["false_positive_fillets"] <= 1.0
        for k in keys:
            v = lv["ideal_recall_ge_2mm"][k]
            assert v is None or 0.0 <= v <= 1.0
    ideal = [lv["ideal_recall_ge_2mm"]["all"] for lv in levels]
    assert ideal[0] is not None and ideal[-1] >= ideal[0]  # 16x the dose: the bound does not fall
    assert d["reaches_0_99"] is None or d["reaches_0_99"] in levels
    from foodvision.rig.cli import _design_table

    text = "\n".join(_design_table(d))
    assert "reaches 0.99" in text and "32" in text
    assert (out / "index.html").exists() and (out / "dose.png").stat().st_size > 1000
    assert json.loads((out / "design.json").read_text())["levels"] == levels
    # never overwrite a report silently
    r = runner.invoke(main, ["rig", "design", "--fillets", "1", "--out", str(out)])
    assert r.exit_code != 0 and "--force" in r.output


def test_rig_design_rejects_bad_currents():
    r = CliRunner().invoke(main, ["rig", "design", "--tube-currents", "4,x"])
    assert r.exit_code != 0 and "--tube-currents" in r.output
