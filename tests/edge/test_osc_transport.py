"""Our OSC encoder is byte-identical to python-osc's builder (the oracle) and parses with python-osc."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from edge.sinks.osc_transport import OscMessage, encode_bundle, floats, ints, ntp_timetag


def _oracle(messages: list[OscMessage], timetag_s: float) -> bytes:
    bundle = OscBundleBuilder(timetag_s)  # type: ignore[arg-type]
    for m in messages:
        b = OscMessageBuilder(address=m.address)
        for tag, value in m.args:
            b.add_arg(value, tag)
        bundle.add_content(b.build())
    return bundle.build().dgram


def test_encode_bundle_golden_bytes() -> None:
    got = encode_bundle([ints("/a", [1]), floats("/bc", [0.5])], 0)
    assert got == (
        b"#bundle\x00" + b"\x00" * 7 + b"\x01"
        + b"\x00\x00\x00\x0c" + b"/a\x00\x00" + b",i\x00\x00" + b"\x00\x00\x00\x01"
        + b"\x00\x00\x00\x0c" + b"/bc\x00" + b",f\x00\x00" + b"\x3f\x00\x00\x00"
    )  # fmt: skip


def test_timetag_wraps_into_ntp_era_1_in_2036() -> None:
    era0_end_unix_s = 2085978496.0  # 2036-02-07 06:28:16 UTC: NTP seconds pass 2**32
    assert ntp_timetag(era0_end_unix_s - 1.0) == struct.pack(">Q", (2**32 - 1) << 32)
    assert ntp_timetag(era0_end_unix_s + 1.5) == struct.pack(">Q", (1 << 32) + (1 << 31))  # 1.5 s into era 1
    assert encode_bundle([ints("/a", [1])], era0_end_unix_s + 3600.0).startswith(b"#bundle\x00")


_args = st.lists(
    st.one_of(
        st.tuples(st.just("f"), st.floats(-1e6, 1e6, width=32)),
        st.tuples(st.just("i"), st.integers(-(2**31), 2**31 - 1)),
        st.tuples(st.just("s"), st.text(alphabet="abcXYZ_09", max_size=9)),
    ),
    max_size=20,
)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(st.from_regex(r"/[a-z]{1,8}(/[a-z0-9]{1,6}){0,3}", fullmatch=True), _args), min_size=1, max_size=5),
    st.floats(1.6e9, 2.0e9),
)
def test_encode_bundle_matches_python_osc(msgs: list, timetag_s: float) -> None:
    messages = [OscMessage(a, tuple(args)) for a, args in msgs]
    ours = encode_bundle(messages, timetag_s)
    assert ours == _oracle(messages, timetag_s)
    parsed = OscBundle(ours)
    assert parsed.num_contents == len(messages)
    for m, content in zip(messages, parsed, strict=True):
        assert content.address == m.address
        for (tag, value), got in zip(m.args, content.params, strict=True):
            assert got == value if tag != "f" else np.float32(got) == np.float32(value)


def test_sender_resolves_a_name_once_off_the_sending_thread_and_counts_refused_ports() -> None:
    import socket as _socket
    import time as _time

    from edge.sinks.osc_transport import OscSender

    rx = _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    named = OscSender("localhost", rx.getsockname()[1])
    deadline = _time.monotonic() + 5.0
    while not named.send(b"/x\x00\x00,\x00\x00\x00") and _time.monotonic() < deadline:
        _time.sleep(0.01)  # the background lookup has not finished yet: counted, never blocking
    assert named.datagrams_sent == 1 and rx.recv(64) == b"/x\x00\x00,\x00\x00\x00"
    named.close()
    port = rx.getsockname()[1]
    rx.close()
    refused = OscSender("127.0.0.1", port)  # nobody listens any more
    t0 = _time.perf_counter()
    for _ in range(20):
        refused.send(b"/x\x00\x00,\x00\x00\x00")
        _time.sleep(0.005)
    assert _time.perf_counter() - t0 < 1.0 and refused.send_errors > 0
    refused.close()


def test_sender_whose_connect_failed_at_boot_sends_once_the_network_is_up(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """At boot the route may not exist yet (ENETUNREACH from connect): once it does, datagrams must go out
    (an unconnected UDP socket's send() fails with EDESTADDRREQ forever)."""
    import errno
    import socket as _socket

    from edge.sinks import osc_transport
    from edge.sinks.osc_transport import OscSender

    rx = _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    network_up = [False]

    class BootSocket(_socket.socket):
        def connect(self, address: object) -> None:  # type: ignore[override]
            if not network_up[0]:
                raise OSError(errno.ENETUNREACH, "Network is unreachable")
            super().connect(address)

    monkeypatch.setattr(osc_transport.socket, "socket", BootSocket)
    sender = OscSender("127.0.0.1", rx.getsockname()[1])
    assert not sender.send(b"/x\x00\x00,\x00\x00\x00") and sender.send_errors == 1  # no route yet: counted
    network_up[0] = True
    assert sender.send(b"/y\x00\x00,\x00\x00\x00")
    assert rx.recv(64) == b"/y\x00\x00,\x00\x00\x00"
    sender.close()
    rx.close()
