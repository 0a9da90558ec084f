"""The lossy channel and the binding rule, without a server."""

import threading

import pytest

from foodvision.web.channel import LossyChannel
from foodvision.web.server import check_bind, parse_bind


def test_the_channel_drops_the_oldest_events_and_counts_them():
    ch = LossyChannel(4)
    for i in range(10):
        ch.put(i)
    assert ch.drain() == [6, 7, 8, 9]
    assert (ch.offered, ch.dropped) == (10, 6)
    assert ch.drain() == []


def test_latest_values_replace_each_other():
    ch = LossyChannel(2)
    assert ch.latest("status") is None
    ch.set("status", {"n": 1})
    ch.set("status", {"n": 2})
    assert ch.latest("status") == {"n": 2}


def test_the_writer_never_waits_for_a_reader_that_never_reads():
    ch = LossyChannel(8)
    done = threading.Event()

    def write():
        for i in range(100_000):
            ch.put(i)
        done.set()

    t = threading.Thread(target=write)
    t.start()
    t.join(60)
    assert done.is_set() and len(ch) == 8 and ch.dropped == 100_000 - 8


@pytest.mark.parametrize("bad", [0, -1, 2.5, None])
def test_the_channel_size_is_validated(bad):
    with pytest.raises(ValueError, match="maxlen"):
        LossyChannel(bad)


@pytest.mark.parametrize("text, host, port", [("127.0.0.1:8080", "127.0.0.1", 8080), ("8080", "127.0.0.1", 8080),
                                              ("[::1]:0", "::1", 0), ("0.0.0.0:9", "0.0.0.0", 9)])
def test_parse_bind(text, host, port):
    assert parse_bind(text) == (host, port)


@pytest.mark.parametrize("bad", ["", "host", "127.0.0.1:", "127.0.0.1:http", "1.2.3.4:70000"])
def test_parse_bind_names_the_option(bad):
    with pytest.raises(ValueError, match="--serve expects HOST:PORT"):
        parse_bind(bad)


def test_the_binding_rule():
    for local in ("127.0.0.1", "::1", "localhost"):
        assert check_bind(local) is False
    for other in ("0.0.0.0", "127.0.0.2", "192.168.1.5", "::"):
        with pytest.raises(ValueError, match="--serve-public"):
            check_bind(other)
        with pytest.raises(ValueError, match="access token"):
            check_bind(other, public=True)
        assert check_bind(other, public=True, token="t0k3n") is True
