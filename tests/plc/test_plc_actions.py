"""Line actions: wire format, validation, URIs and the Modbus register layout."""

import pytest

from foodvision.plc.actions import FRAME_WORDS, AirJet, LineStatus, ProductReject, decode, encode, reason_code


@pytest.mark.parametrize("action", [
    AirJet((1 << 40) + 7, 3, 9, 123_456, 123_520, -1, "shell"),
    ProductReject(5, 17, 4000, 5200, "bone"),
    LineStatus(6, "fail_safe", "lost", 99),
])
def test_encode_decode_round_trip(action):
    words = encode(action)
    assert len(words) == FRAME_WORDS and all(0 <= w < 2 ** 32 for w in words)
    back = decode(words)
    assert type(back) is type(action) and back.action_id == action.action_id
    assert back.action_count == action.action_count and back.end_count == action.end_count
    assert back.reason == action.reason


def test_actions_validate_their_fields():
    with pytest.raises(ValueError, match="action_id"):
        AirJet(0, 1, 2, 10, 20)
    with pytest.raises(ValueError, match="close_count"):
        AirJet(1, 1, 2, 30, 20)
    with pytest.raises(ValueError, match="nozzle0 <= nozzle1"):
        AirJet(1, 5, 2, 10, 20)
    with pytest.raises(ValueError, match="encoder count"):
        ProductReject(1, 0, -5, 10)
    with pytest.raises(ValueError, match="state"):
        LineStatus(1, "dancing")
    with pytest.raises(ValueError, match="kind"):
        decode([0, 1, 9, 0, 0, 0, 0, 0])
    assert reason_code("region: dropped") == reason_code("region") and reason_code("whatever") == 0


def test_plc_uri():
    from foodvision.plc.link import parse_plc_uri

    assert parse_plc_uri("opc.tcp://127.0.0.1:4840") == ("opcua", "127.0.0.1", 4840)
    assert parse_plc_uri("modbus+tcp://localhost:502") == ("modbus", "localhost", 502)
    for bad in ("http://x:1", "opc.tcp://host", "modbus+tcp://:5"):
        with pytest.raises(ValueError, match="opc.tcp://HOST:PORT or modbus"):
            parse_plc_uri(bad)


def test_modbus_layout_rejects_overlaps():
    from foodvision.plc.modbus import ModbusLayout, registers_to_words, words_to_registers

    ModbusLayout()
    with pytest.raises(ValueError, match="overlaps"):
        ModbusLayout(ack=20)
    with pytest.raises(ValueError, match="inside"):
        ModbusLayout(ack=60)
    w = [0, 1, 0xFFFFFFFF, 0x12345678]
    assert registers_to_words(words_to_registers(w)) == w


def test_opcua_nodes_are_checked():
    from foodvision.plc.opcua import OpcUaNodes

    assert OpcUaNodes(submit="ns=3;s=Line.Submit").submit == "ns=3;s=Line.Submit"
    with pytest.raises(ValueError, match="OpcUaNodes.submit"):
        OpcUaNodes(submit="not a node id")


def test_a_missing_protocol_stack_names_the_extra(monkeypatch):
    import sys

    from click.testing import CliRunner

    from foodvision.cli import main
    from foodvision.plc.link import require_stack

    monkeypatch.setitem(sys.modules, "pymodbus", None)
    with pytest.raises(ImportError, match=r"foodvision\[plc\]"):
        require_stack("modbus")
    r = CliRunner().invoke(main, ["walnut", "sort", "--simulate", "--plc", "modbus+tcp://127.0.0.1:0"])
    assert r.exit_code != 0 and "foodvision[plc]" in r.output
