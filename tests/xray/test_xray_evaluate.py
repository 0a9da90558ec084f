"""Scoring against truth: recall by size and by kind (calcified / partly calcified bone), false-positive fillets."""

from foodvision.xray.evaluate import evaluate


def _truth():
    def bone(kind, size, tick, u):
        return {"category": "bone", "kind": kind, "size_mm": size, "tick": tick, "u": u}

    return {"fillets": [
        {"index": 0, "ticks": [0, 100], "contaminants": [bone("bone_calcified", 2.5, 20, 50),
                                                         bone("bone_partial", 2.2, 60, 80)]},
        {"index": 1, "ticks": [200, 300], "contaminants": [bone("bone_partial", 1.5, 250, 40),
                                                           bone("bone_calcified", 4.0, 230, 90)]},
        {"index": 2, "ticks": [400, 500], "contaminants": []},
    ]}


def _product(t0, t1, dets, decision):
    return {"ticks": [t0, t1], "detections": dets, "decision": decision}


def test_recall_by_kind_and_false_positive_fillets():
    def box(t, u):
        return {"bbox": [t - 1, t + 1, u - 1, u + 1]}

    products = [_product(0, 100, [box(20, 50)], "reject"),                  # calcified hit, partial missed
                _product(200, 300, [box(250, 40), box(230, 90)], "reject"),  # both hit
                _product(400, 500, [box(450, 10)], "reject")]                # clean fillet rejected
    ev = evaluate(_truth(), products)
    bone = ev["detection"]["bone"]
    assert bone["by_kind"]["bone_calcified"] == {"n": 2, "detected": 2, "n_ge_2mm": 2, "detected_ge_2mm": 2}
    assert bone["by_kind"]["bone_partial"] == {"n": 2, "detected": 1, "n_ge_2mm": 1, "detected_ge_2mm": 0}
    assert bone["recall_ge_2mm"] == 2 / 3
    assert ev["false_positive_indices"] == [2] and ev["false_positive_fillets"] == 1.0
    assert [m["kind"] for m in ev["missed"]] == ["bone_partial"]
    assert ev["detection"]["metal"]["by_kind"] == {}
