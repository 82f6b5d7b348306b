"""OpenGo live UDP stream: field order (§2.1 differs from the export), loopback reception, bad datagrams."""

from __future__ import annotations

import itertools
import socket

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.config import EdgeConfig
from edge.sources import open_source
from edge.sources.udp_source import UdpSource, parse_udp_datagram


def _golden_datagram() -> bytes:
    # Built by hand in the documented UDP order: ts, L acc(3) gyro(3) cop(2) p1..p16 F, R the same.
    left = [0.1, 0.2, 0.98, 1.5, -2.5, 3.5, 0.11, -0.12, *[i * 0.25 for i in range(1, 17)], 512.0]
    right = [-0.1, 0.3, 1.01, -1.5, 2.5, -3.5, -0.21, 0.22, *[i * 0.5 for i in range(1, 17)], 610.0]
    return " ".join(str(v) for v in [1234.0, *left, *right]).encode()


def test_parse_udp_datagram_maps_fields_to_export_order() -> None:
    parsed = parse_udp_datagram(_golden_datagram())
    assert parsed is not None
    stamp, ch = parsed
    assert stamp == 1234.0
    np.testing.assert_allclose(ch[0, 0:16], [i * 0.25 for i in range(1, 17)])
    np.testing.assert_allclose(ch[0, 16:19], [0.1, 0.2, 0.98], rtol=1e-6)
    np.testing.assert_allclose(ch[0, 19:22], [1.5, -2.5, 3.5])
    assert ch[0, 22] == 512.0 and ch[1, 22] == 610.0
    np.testing.assert_allclose(ch[0, 23:25], [0.11, -0.12], rtol=1e-6)
    np.testing.assert_allclose(ch[1, 0:16], [i * 0.5 for i in range(1, 17)])


def test_parse_udp_datagram_rejects_malformed() -> None:
    assert parse_udp_datagram(b"1 2 3") is None
    assert parse_udp_datagram(b"\xff" * 60) is None
    assert parse_udp_datagram(_golden_datagram().replace(b"512.0", b"nan")) is None
    assert parse_udp_datagram(_golden_datagram().replace(b"512.0", b"abc")) is None


def test_udp_source_receives_on_loopback_and_counts_rejects() -> None:
    src = open_source("udp:127.0.0.1:0", EdgeConfig())
    assert isinstance(src, UdpSource)
    with src:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        base = _golden_datagram().split(b" ", 1)[1]
        for k in (0, 10, 20, 40):  # timestamps in ms at 100 Hz; 30 is lost
            tx.sendto(f"{1000 + k}.0 ".encode() + base, src.address)
        tx.sendto(b"not a datagram", src.address)
        tx.sendto(b"1020.0 " + base, src.address)  # duplicate
        got = []
        for _ in range(50):
            got += src.read(0.05)
            if src.health.rejected and len(got) >= 8:
                break
        tx.close()
    assert len(got) == 8
    assert [s.seq for s in got if s.side.value == "l"] == [0, 1, 2, 4]
    assert abs(got[0].t_s - 1.0) < 1e-9
    h = src.health
    assert h.lost == [1, 1] and h.duplicates == [1, 1] and h.rejected == 1


def test_a_restarted_udp_stream_continues_after_the_newest_sample() -> None:
    """OpenGo's live stream stopped and started again counts from its new start: every later datagram used
    to be rejected (negative sample number) or dropped as a duplicate until its time passed the old."""
    src = open_source("udp:127.0.0.1:0", EdgeConfig())
    assert isinstance(src, UdpSource)
    with src:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        base = _golden_datagram().split(b" ", 1)[1]
        for stamp_ms in (5000, 5010, 5020, 0, 10, 20):  # restarted at 0
            tx.sendto(f"{stamp_ms}.0 ".encode() + base, src.address)
        got = []
        for _ in range(50):
            got += src.read(0.05)
            if len(got) >= 12:
                break
        tx.close()
    left = [s for s in got if s.side.value == "l"]
    assert len(left) == 6 and src.health.reconnects == 1 and src.health.rejected == 0
    t = np.array([s.t_s for s in left])
    assert np.all(np.diff(t) > 0) and t[3] - t[2] >= 0.01 - 1e-9  # after the newest, by the host's clock
    np.testing.assert_allclose(np.diff(t[3:]), 0.01, atol=1e-9)  # the new stream's own spacing
    assert [s.seq for s in left] == sorted({s.seq for s in left}) and src.health.duplicates == [0, 0]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-1e12, 1e12, allow_nan=False), st.floats(0.0, 5.0, allow_nan=False)), max_size=60
    )
)
def test_any_timestamp_sequence_delivers_increasing_times_and_numbers(stamps: list[tuple[float, float]]) -> None:
    """Whatever the sender's clock does (restarts, jumps, repeats), no exception, and each foot's delivered
    times and sample numbers only go up (what every later stage relies on)."""
    src = UdpSource("127.0.0.1", 0, EdgeConfig().source)
    base = _golden_datagram().split(b" ", 1)[1]
    got, rx_s = [], 0.0
    for stamp_ms, wait_s in stamps:
        rx_s += wait_s
        got += src._decode(f"{stamp_ms!r} ".encode() + base, rx_s)
    for side in ("l", "r"):
        mine = [s for s in got if s.side.value == side]
        assert all(b.t_s > a.t_s and b.seq > a.seq for a, b in itertools.pairwise(mine))
        assert all(np.isfinite(s.t_s) for s in mine)
