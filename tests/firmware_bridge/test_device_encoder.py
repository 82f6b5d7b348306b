"""The MicroPython reference encoder produces exactly the host codec's bytes, and parses host commands."""

from __future__ import annotations

import ast
import zlib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.samples import STEP_EVENT_CODES, Side
from firmware_bridge import device_encoder as dev
from firmware_bridge import protocol as p

u8, u16, u32 = st.integers(0, 255), st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF)
i16 = st.integers(-32768, 32767)
floats = st.floats(allow_nan=True, allow_infinity=True, width=32)


def test_device_encoder_imports_only_micropython_modules() -> None:
    tree = ast.parse(Path(dev.__file__).read_text(encoding="utf-8"))
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}  # type: ignore[misc]
    assert imported <= {"struct", "binascii"}
    assert not any(isinstance(n, (ast.JoinedStr, ast.AnnAssign)) for n in ast.walk(tree)), (
        "no f-strings/annotations"
    )
    assert not any(
        isinstance(n, ast.FunctionDef) and (n.returns or any(a.annotation for a in n.args.args))
        for n in ast.walk(tree)
    ), "no type annotations"


@settings(max_examples=400, deadline=None)
@given(
    st.sampled_from(Side),
    u32,
    u32,
    st.tuples(*[u16] * 16),
    st.tuples(i16, i16, i16),
    st.tuples(i16, i16, i16),
    u16,
    st.tuples(i16, i16),
    st.sampled_from((0, *STEP_EVENT_CODES)),
)
def test_encode_sample_equals_host_encoder(
    side: Side,
    seq: int,
    t_us: int,
    pressure: tuple[int, ...],
    acc: tuple[int, ...],
    gyro: tuple[int, ...],
    force: int,
    cop: tuple[int, ...],
    step: int,
) -> None:
    host = p.encode_frame(p.SamplePacket(side, seq, t_us, pressure, acc, gyro, force, cop, step))
    assert dev.encode_sample(side.index, seq, t_us, pressure, acc, gyro, force, cop, step) == host


@settings(max_examples=400, deadline=None)
@given(
    st.lists(floats, min_size=16, max_size=16),
    st.lists(floats, min_size=3, max_size=3),
    st.lists(floats, min_size=3, max_size=3),
    floats,
    st.lists(floats, min_size=2, max_size=2),
)
def test_encode_sample_physical_quantizes_like_host(
    pressure: list[float], acc: list[float], gyro: list[float], force: float, cop: list[float]
) -> None:
    host = p.encode_frame(p.SamplePacket.from_physical(Side.LEFT, 7, 9, pressure, acc, gyro, force, cop, 15))
    assert dev.encode_sample_physical(0, 7, 9, pressure, acc, gyro, force, cop, 15) == host


@settings(max_examples=200, deadline=None)
@given(st.tuples(u8, u8, u8), u16, u8, st.booleans(), u32, u32, u32, u32, u16, st.booleans())
def test_encode_control_packets_equal_host_encoder(
    fw: tuple[int, int, int],
    rate: int,
    size: int,
    streaming: bool,
    session: int,
    left: int,
    right: int,
    t_us: int,
    cid: int,
    flag: bool,
) -> None:
    assert dev.encode_hello(*fw, rate, size, streaming, session, left, right) == p.encode_frame(
        p.HelloPacket(1, fw, rate, size, streaming, session, left, right)
    )
    assert dev.encode_heartbeat(t_us, flag) == p.encode_frame(p.HeartbeatPacket(t_us, flag))
    assert dev.encode_status(t_us, fw[0], fw[1], fw[2], size, rate, cid, rate) == p.encode_frame(
        p.StatusPacket(t_us, (fw[0], fw[1]), (fw[2], size), p.StatusFlag(rate), (cid, rate))
    )
    for result in p.ConfigResult:
        assert dev.encode_config_ack(cid, int(result), rate, flag) == p.encode_frame(
            p.ConfigAckPacket(cid, result, rate, flag)
        )


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=700))
def test_device_cobs_and_crc_equal_host(data: bytes) -> None:
    assert dev.cobs_encode(data) == p.cobs_encode(data)
    assert dev.cobs_decode(p.cobs_encode(data)) == data
    assert dev.crc32_table(data) == dev.crc32(data) == zlib.crc32(data)


def test_command_reader_parses_host_commands_and_counts_garbage() -> None:
    reader = dev.CommandReader()
    stream = b"\x00" + p.encode_frame(p.HelloRequestPacket(1)) + b"\x17\x00" + b"\x09" * 300 + b"\x00"
    stream += p.encode_frame(p.ConfigPacket(513, 50, True)) + p.encode_frame(p.HeartbeatPacket(1, True))
    commands = reader.feed(stream[:7]) + reader.feed(stream[7:])
    assert commands == [("hello_request", 1), ("config", 513, 50, True)]
    assert reader.errors == 3  # the 1-byte junk frame, the oversize run, and a device-side packet type


@pytest.mark.parametrize(("change", "match"), [
    ({"force_raw": 70000}, r"field 27 = 70000: expected 0..65535"),  # MicroPython's struct sent 4464
    ({"acc_raw": [40000, 0, 0]}, r"field 21 = 40000: expected -32768..32767"),
    ({"pressure_raw": [0] * 15}, r"29 values, expected 30"),  # shifted acc[0] into cell 16 on MicroPython
    ({"pressure_raw": [0] * 17}, r"31 values, expected 30"),
    ({"side": 2}, r"SAMPLE side = 2: expected 0 \(left\) or 1 \(right\)"),
    ({"step_event": 7}, r"SAMPLE step_event = 7: expected 0 or 11/15/21/25"),  # the host rejects the sample
])  # fmt: skip
def test_encode_sample_refuses_what_micropython_struct_would_wrap_or_shift(change: dict, match: str) -> None:
    fields = {"side": 0, "seq": 1, "t_us": 2, "pressure_raw": [0] * 16, "acc_raw": [0, 0, 2048],
              "gyro_raw": [0, 0, 0], "force_raw": 500, "cop_raw": [0, 0]}  # fmt: skip
    dev.encode_sample(**fields)  # in range: fine
    with pytest.raises(ValueError, match=match):
        dev.encode_sample(**(fields | change))


def test_control_frames_refuse_out_of_range_values() -> None:
    with pytest.raises(ValueError, match=r"field 3 = 300: expected 0..255"):
        dev.encode_status(0, 87, 300, 255, 255, 0, 0, 0)  # a battery of 300 % was sent as 44 on MicroPython
