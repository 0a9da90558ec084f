"""``foodvision rig design``: the dose budget (detector and ideal observer against photons per pixel and line)."""

import json

from click.testing import CliRunner

from foodvision.cli import main


def test_rig_design_json_levels_and_table():
    runner = CliRunner()
    r = runner.invoke(main, ["rig", "design", "--fillets", "2", "--seed", "4", "--tube-currents", "2,4,8,16,32",
                             "--json"])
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
    assert ideal[0] is not None and all(b >= a - 1e-12 for a, b in zip(ideal, ideal[1:]))  # more dose, no worse
    assert d["reaches_0_99"] is None or d["reaches_0_99"] in levels
    from foodvision.rig.cli import _design_table

    text = "\n".join(_design_table(d))
    assert "reaches 0.99" in text and "32" in text


def test_rig_design_rejects_bad_currents():
    r = CliRunner().invoke(main, ["rig", "design", "--tube-currents", "4,x"])
    assert r.exit_code != 0 and "--tube-currents" in r.output
