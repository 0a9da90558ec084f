"""Fixtures of the PLC tests: real OPC UA / Modbus TCP simulator servers on 127.0.0.1, and a small sorter model."""

import pytest

pytest.importorskip("asyncua")
pytest.importorskip("pymodbus")


@pytest.fixture(scope="session")
def model():
    from foodvision.sorter.training import train_default_model

    # the same small model as the sorter tests: the tests check the loop, not the accuracy
    return train_default_model(n_fragments=120, seed=0)


@pytest.fixture(params=["modbus", "opcua"])
def protocol(request):
    return request.param


@pytest.fixture
def plc_sim(protocol):
    """A PLC simulator server of the parametrised protocol on a free loopback port; stopped after the test."""
    from foodvision.plc.simulator import PlcSimulator

    sim = PlcSimulator(protocol, "127.0.0.1", 0).start()
    yield sim
    sim.stop()


@pytest.fixture
def transport_for():
    """Make a (not connected) transport for a simulator."""
    from foodvision.plc.link import connect_transport

    def make(sim, timeout_s=1.0):
        return connect_transport(sim.uri, timeout_s=timeout_s)

    return make
