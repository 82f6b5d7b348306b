"""Fuzzing the wire decoder and the Moticon text-export reader with random and mutated inputs (issue 6).

    .venv/bin/python -m tests.fuzz.fuzz_inputs --n 1000000 --seed 0      # JSON summary on the last line

Two targets, at least ``--n`` inputs each:

``wire``: :class:`firmware_bridge.protocol.FrameDecoder`, the decoder :class:`~firmware_bridge.host_driver.
BridgeDriver` feeds its serial bytes to, plus the host's handling of every packet it yields (sample
conversion, plausibility, sequence tracker, clock unwrap). An input is one frame: an intact frame of any packet
type with random field values, a mutation of one (bit flips, byte overwrites, inserts, deletes, truncation, a
splice of two frames, a dropped or doubled delimiter, stray zeros), a CRC-valid payload of random type and
length, random junk or an oversize run. A batch of inputs, each followed by a delimiter, is one byte stream fed
in random chunk sizes. Checks besides "no exception": every intact frame comes out, in order; nothing comes out
that an independent reference framing check (COBS, CRC, type, length) rejects; for samples, the fast raw
plausibility check equals ``InsoleSample.is_plausible``.

``reader``: :func:`edge.moticon_export.parse_moticon_lines` / ``parse_moticon_bytes`` (the text the file reader
decodes). Inputs are rows and files. Rows: lines of the bundled recording (made by our ``s2m-synth``) mutated
cell-wise and character-wise (junk, huge numbers, NaN/inf, other digit scripts, truncation, missing/extra
cells, times out of order or out of range), batched behind a valid header, each row one input. Files: header
and column-line mutations (both header variants), byte-level mutations (non-UTF-8, BOM, NUL, line endings),
empty and degenerate files, a few through ``read_moticon_export`` on disk. Allowed: ``FormatError`` for an
unusable file, :class:`FormatWarning` for bad rows; anything else (any other exception, a Python warning, a
non-finite or out-of-order value in the result) is a finding. Python warnings are turned into errors.
"""

from __future__ import annotations

import argparse
import json
import logging
import random
import struct
import sys
import tempfile
import time
import traceback
import warnings
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edge.errors import FormatError
from edge.moticon_export import parse_moticon_bytes, parse_moticon_lines, read_moticon_export
from edge.samples import STEP_EVENT_CODES, InsoleSample
from edge.sources import bundled_recording
from firmware_bridge import protocol as p
from firmware_bridge.host_driver import DeviceClock, SequenceTracker, packet_is_plausible, sample_from_packet

MAX_FINDINGS = 20


@dataclass
class TargetReport:
    """Counters of one target (JSON in the summary)."""

    inputs: int = 0
    uncaught: int = 0  # exceptions other than the documented ones
    invariant_violations: int = 0
    seconds: float = 0.0
    detail: dict[str, int] = field(default_factory=dict)

    def count(self, key: str, n: int = 1) -> None:
        self.detail[key] = self.detail.get(key, 0) + n


@dataclass
class Findings:
    """Distinct problems (by target, kind, exception type and raising line), each with its first input."""

    items: list[dict[str, Any]] = field(default_factory=list)
    _index: dict[tuple[str, ...], int] = field(default_factory=dict)

    def add(self, target: str, kind: str, data: object, exc: BaseException | None = None) -> None:
        where = ""
        if exc is not None:
            tb = traceback.extract_tb(exc.__traceback__)
            where = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
        key = (target, kind.split(":")[0], type(exc).__name__ if exc else "", where)
        if key in self._index:
            self.items[self._index[key]]["count"] += 1
            return
        if len(self.items) >= MAX_FINDINGS:
            return
        item: dict[str, Any] = {"target": target, "kind": kind, "count": 1, "input": repr(data)[:400]}
        if exc is not None:
            item["error"] = f"{type(exc).__name__}: {exc}"[:300]
            item["where"] = "".join(traceback.format_tb(exc.__traceback__)[-2:])[-600:]
        self._index[key] = len(self.items)
        self.items.append(item)


# -- wire ------------------------------------------------------------------------------------------------------

_BODY_SIZES = {int(t): cls.FORMAT.size for t, cls in p._PACKET_CLASSES.items()}  # type -> body bytes


def _frame_of_payload(payload: bytes) -> bytes:
    return p.cobs_encode(payload + struct.pack("<I", zlib.crc32(payload) & 0xFFFFFFFF)) + b"\x00"


def _valid_body(rng: random.Random, ptype: int) -> bytes:
    """Random body bytes for ``ptype`` with the fields that have undefined values forced into range."""
    body = bytearray(rng.randbytes(_BODY_SIZES[ptype]))
    if ptype == p.PacketType.SAMPLE:
        body[0] &= 1  # side
        body[1] = (0, *STEP_EVENT_CODES)[body[1] % 5]  # step_event: a Moticon step code or 0
        if rng.random() < 0.5:  # realistic pressures/force too, so both plausibility outcomes are common
            for k in range(10, 42, 2):
                body[k + 1] = 0
            body[54 + 1] &= 0x1F
    elif ptype == p.PacketType.HELLO:
        body[0] = p.PROTOCOL_VERSION
    elif ptype == p.PacketType.CONFIG_ACK:
        body[2] %= 3
    elif ptype == p.PacketType.CONFIG:
        body[2] |= 1
    return bytes(body)


def _intact_pool(rng: random.Random, size: int) -> list[tuple[bytes, p.Packet]]:
    """``size`` intact frames of every packet type with random fields, and the packet each decodes to."""
    pool: list[tuple[bytes, p.Packet]] = []
    types = list(_BODY_SIZES)
    while len(pool) < size:
        ptype = rng.choice(types + [p.PacketType.SAMPLE] * 6)  # mostly samples, as on the real link
        payload = bytes([ptype]) + _valid_body(rng, ptype)
        frame = _frame_of_payload(payload)
        packet = p.decode_frame(frame[:-1])
        if isinstance(packet, p.Reject | p.IncompatibleHello):
            continue
        pool.append((frame, packet))
    return pool


def _junk(rng: random.Random) -> bytes:
    kind = rng.randrange(4)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 80))
    if kind == 1:  # no zero byte: a long run goes oversize
        return bytes(rng.randrange(1, 256) for _ in range(rng.randrange(250, 600)))
    if (
        kind == 2
    ):  # CRC-valid payload of random type and length (unknown type, wrong length, bad fields, v2 HELLO)
        ptype = rng.randrange(256)
        n = _BODY_SIZES.get(ptype, rng.randrange(0, 70)) + rng.choice([0, 0, 0, -1, 1, rng.randrange(-5, 6)])
        return _frame_of_payload(bytes([ptype]) + rng.randbytes(max(0, n)))
    return b"\x00" * rng.randrange(1, 4)  # empty frames


def _mutate(rng: random.Random, frame: bytes, other: bytes) -> bytes:
    """One to three random mutations of ``frame`` (``other``: a second frame for splices)."""
    data = bytearray(frame)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        op = rng.randrange(8)
        n = len(data)
        if n == 0:
            data += rng.randbytes(3)
            continue
        k = rng.randrange(n)
        if op == 0:
            data[k] ^= 1 << rng.randrange(8)  # bit flip
        elif op == 1:
            data[k] = rng.randrange(256)  # overwrite
        elif op == 2:
            data[k:k] = rng.randbytes(rng.randrange(1, 4))  # insert
        elif op == 3:
            del data[k : k + rng.randrange(1, 4)]  # delete
        elif op == 4:
            del data[k:]  # truncate
        elif op == 5:
            cut = rng.randrange(len(other))
            data = data[:k] + bytearray(other[cut:])  # splice two frames
        elif op == 6:
            data[k] = 0  # stray delimiter inside the frame
        else:
            if data and data[-1] == 0:
                del data[-1]  # lose the delimiter (the next frame's damage is ours)
            else:
                data += b"\x00\x00"
    return bytes(data)


def _reference_valid(segment: bytes) -> bool:
    """Independent framing check of one delimiter-free segment: COBS, CRC, known type, body length."""
    if not segment or len(segment) > p.MAX_ENCODED_BYTES:
        return False
    out, i = bytearray(), 0
    while i < len(segment):
        code = segment[i]
        block = segment[i + 1 : i + code]
        if code == 0 or len(block) != code - 1:
            return False
        out += block
        i += code
        if code < 0xFF and i < len(segment):
            out.append(0)
    if len(out) < 5 or zlib.crc32(bytes(out[:-4])) & 0xFFFFFFFF != int.from_bytes(out[-4:], "little"):
        return False
    if out[0] == p.PacketType.HELLO and len(out) > 5 and out[1] != p.PROTOCOL_VERSION:
        return True  # another version's HELLO: delivered as IncompatibleHello whatever its length (PROTOCOL.md §3)
    return _BODY_SIZES.get(out[0]) == len(out) - 5


def fuzz_wire(n: int, rng: random.Random, findings: Findings, batch: int = 2000) -> TargetReport:
    """Feed >= ``n`` random/mutated frames through one FrameDecoder and the host's per-packet logic."""
    rep = TargetReport()
    start = time.perf_counter()
    pool = _intact_pool(rng, 4096)
    decoder = p.FrameDecoder()
    trackers, clock = (SequenceTracker(), SequenceTracker()), DeviceClock()
    packets_total = 0
    while rep.inputs < n:
        parts: list[bytes] = []
        expected: list[p.Packet] = []
        for _ in range(min(batch, n - rep.inputs)):
            r = rng.random()
            frame, packet = pool[rng.randrange(len(pool))]
            if r < 0.35:
                parts.append(frame)
                expected.append(packet)
                rep.count("intact")
            elif r < 0.9:
                parts.append(_mutate(rng, frame, pool[rng.randrange(len(pool))][0]) + b"\x00")
                rep.count("mutated")
            else:
                parts.append(_junk(rng) + b"\x00")
                rep.count("random")
            rep.inputs += 1
        stream = b"".join(parts)
        rep.count("bytes", len(stream))
        got: list[p.Packet] = []
        try:
            pos = 0
            while pos < len(stream):
                step = rng.choice((1, 7, 64, 300, 4096, 65536))
                got += decoder.feed(stream[pos : pos + step])
                pos += step
            for packet in got:
                _host_side(packet, trackers, clock, rep, findings)
        except Exception as e:  # noqa: BLE001 - a finding
            rep.uncaught += 1
            findings.add("wire", "exception", stream[:200], e)
            decoder = p.FrameDecoder()
            continue
        packets_total += len(got)
        j = 0
        for packet in got:  # every intact frame, in order (mutants may decode in between)
            if j < len(expected) and packet == expected[j]:
                j += 1
        if j != len(expected):
            rep.invariant_violations += 1
            findings.add("wire", f"intact frame {j} of {len(expected)} not recovered", expected[j])
        valid = sum(1 for seg in stream.split(b"\x00") if _reference_valid(seg))
        if len(got) > valid:
            rep.invariant_violations += 1
            findings.add("wire", f"{len(got)} packets from {valid} framing-valid segments", stream[:200])
    c = decoder.counts
    if c.frames_ok < packets_total:
        rep.invariant_violations += 1
        findings.add("wire", "frames_ok below the packets delivered", c)
    rep.detail.update(
        packets=packets_total,
        frames_ok=c.frames_ok,
        crc_errors=c.crc_errors,
        cobs_errors=c.cobs_errors,
        oversize=c.oversize,
        malformed=c.malformed,
        unknown_type=c.unknown_type,
        resyncs=c.resyncs,
    )
    rep.seconds = round(time.perf_counter() - start, 2)
    return rep


def _host_side(
    packet: p.Packet,
    trackers: tuple[SequenceTracker, SequenceTracker],
    clock: DeviceClock,
    rep: TargetReport,
    findings: Findings,
) -> None:
    """What BridgeDriver does with a decoded packet, minus the port."""
    if isinstance(packet, p.SamplePacket):
        sample = sample_from_packet(packet, clock.unwrap_us(packet.t_us) * 1e-6)
        trackers[packet.side.index].classify(packet.seq)
        fast, full = packet_is_plausible(packet, sample), sample.is_plausible()
        rep.count("samples")
        rep.count("plausible", int(full))
        if fast != full:
            rep.invariant_violations += 1
            findings.add("wire", f"packet_is_plausible {fast} != is_plausible {full}", packet)
    elif isinstance(packet, p.HeartbeatPacket | p.StatusPacket):
        clock.unwrap_us(packet.t_us)


# -- reader ----------------------------------------------------------------------------------------------------

_JUNK_CELLS = (
    "",
    " ",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "+inf",
    "1e309",
    "-1e309",
    "1e39",
    "-3.5e38",
    "3.4e38",
    "1e-400",
    "1e308",
    "-1e308",
    "9" * 400,
    "0x1F",
    "1_000",
    "١٢٣",
    "１２",
    "²",
    "½",
    "--1",
    "1..2",
    "1,5",
    "1e",
    "e5",
    ".",
    "-",
    "+",
    "\x00",
    "\ufffd",
    "Ω",
    "0" * 50 + "1",
    "1" * 30,
    "-0",
    "+0.0",
    "1e-45",
    "   12.5   ",
)
_JUNK_TIMES = ("1e308", "-1e308", "1e300", "-1e300", "1e20", "-5", "0", "nan", "inf", "1e15", "4294.967296")
_JUNK_HEADER_VALUES = (
    "",
    "²",
    "³",
    "1e20",
    "-1",
    "99999999999999999999999",
    "9" * 5000,
    "nan",
    "1e309:1",
    ":",
    "::::",
    "1:2:3:4",
    "Left",
    "Left SN, Right",
    "Left SN1,Right SN2,Middle SN3",
    "\ufffd\ufffd",
    "\x00",
    "01.01.2024",
    "12:00",
    "inf:inf",
    "-1e308:1e308",
)
_HEADER_KEYS = (
    "Start time",
    "Start timestamp",
    "Duration",
    "Sensor insoles",
    "Size",
    "Recording type",
    "Name",
    "Notes",
    "Tag",
    "Measurement",
    "",
    "time",
)
_EXTRA_COLUMNS = (
    "left COP velocity[1]",
    "Event label[]",
    "Event[]",
    "right steps[]",
    "left steps[]",
    "x",
    "",
)


@dataclass(frozen=True)
class Corpus:
    """The seed export: header lines, column line, data rows (our own synthetic recording)."""

    header: list[str]
    columns: str
    rows: list[str]


def load_corpus() -> Corpus:
    lines = bundled_recording().read_text(encoding="utf-8").splitlines()
    header = [line for line in lines if line.startswith("#")]
    return Corpus(header[:-1], header[-1], [line for line in lines if line and not line.startswith("#")])


def _mutate_cell(rng: random.Random, cell: str) -> str:
    r = rng.random()
    if r < 0.4:
        return rng.choice(_JUNK_CELLS)
    if r < 0.55 and cell:  # character-level
        k = rng.randrange(len(cell))
        return (
            cell[:k] + chr(rng.choice((rng.randrange(32, 127), rng.randrange(0x80, 0x3000)))) + cell[k + 1 :]
        )
    if r < 0.7:
        return f"{rng.uniform(-1, 1) * 10 ** rng.randrange(-5, 40):g}"
    if r < 0.8:
        return cell + rng.choice(("e5", "e-5", "0000", ".5", "e"))
    if r < 0.9:
        return "-" + cell
    return "".join(chr(rng.randrange(1, 0x800)) for _ in range(rng.randrange(1, 8)))


def mutate_row(rng: random.Random, row: str) -> str:
    """One to four cell-, character- or structure-level mutations of a data row."""
    for _ in range(rng.choice((1, 1, 2, 2, 3, 4))):
        cells = row.split("\t")
        op = rng.randrange(11)
        k = rng.randrange(len(cells))
        if op <= 3:
            cells[k] = _mutate_cell(rng, cells[k])
        elif op == 4:
            cells[0] = rng.choice(_JUNK_TIMES + _JUNK_CELLS)
        elif op == 5:
            del cells[k : k + rng.randrange(1, 30)]  # missing cells (a truncated row)
        elif op == 6:
            cells[k:k] = [rng.choice(_JUNK_CELLS)] * rng.randrange(1, 5)  # extra cells
        elif op == 7:
            side = rng.choice((slice(1, 26), slice(26, 51), slice(1, 51)))
            cells[side] = [""] * len(cells[side])  # a one-sided (or empty) row
        elif op == 8:
            row = row[: rng.randrange(len(row) + 1)]  # cut anywhere, mid-number included
            continue
        elif op == 9:
            row = row.replace("\t", rng.choice((" ", "\t\t", ",", "\x00")), rng.randrange(1, 5))
            continue
        else:
            return rng.choice(("", "#", "# comment\tx", "\r", " " * 5, "\t" * 60, row + "\r", "\x00" * 3))
        row = "\t".join(cells)
    return row


def _mutate_header(rng: random.Random, corpus: Corpus) -> list[str]:
    header = list(corpus.header)
    if rng.random() < 0.3:  # the older single-line variant
        header = [
            rng.choice(
                (
                    "# Measurement Friday, 01 Sep 2023 - 10:21:14.000 (00:17.50) Size 7, left SN5968 right SN9171",
                    "# Measurement Mon, 99 Xyz 0000 - 99:99:99.9 (99:99.99) Size 99999999999999999999999",
                    "# Measurement "
                    + "".join(chr(rng.randrange(32, 0x3000)) for _ in range(rng.randrange(0, 60))),
                )
            )
        ]
    for i in range(len(header)):
        if rng.random() < 0.35:
            key = rng.choice(_HEADER_KEYS) if rng.random() < 0.5 else header[i][2:].partition(":")[0]
            header[i] = f"# {key}: {rng.choice(_JUNK_HEADER_VALUES)}"
    columns = corpus.columns[2:].split("\t")
    for _ in range(rng.choice((0, 0, 1, 2, 3))):
        op = rng.randrange(6)
        k = rng.randrange(len(columns))
        if op == 0:
            del columns[k]  # a core column missing: FormatError
        elif op == 1:
            columns.insert(k, rng.choice(_EXTRA_COLUMNS))  # shifts everything after, 'time' included
        elif op == 2:
            columns.append(columns[k])  # duplicate
        elif op == 3:
            rng.shuffle(columns)
        elif op == 4:
            columns[k] = columns[k][:-1]  # a typo
        else:
            columns.insert(0, rng.choice(_EXTRA_COLUMNS))  # 'time' not first
    header.append("# " + "\t".join(columns) if rng.random() < 0.95 else "\t".join(columns))
    return header


def _mutate_bytes(rng: random.Random, data: bytes) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randrange(1, 6)):
        op = rng.randrange(7)
        k = rng.randrange(len(b) + 1)
        if op == 0 and b:
            b[min(k, len(b) - 1)] ^= 1 << rng.randrange(8)
        elif op == 1:
            b[k:k] = rng.randbytes(rng.randrange(1, 8))  # non-UTF-8 bytes
        elif op == 2:
            del b[k:]
        elif op == 3:
            b[0:0] = b"\xef\xbb\xbf"  # BOM
        elif op == 4:
            b = bytearray(bytes(b).replace("²".encode(), b"\xb2"))  # latin-1 column names
        elif op == 5:
            b = bytearray(bytes(b).replace(b"\n", rng.choice((b"\r\n", b"\r", b"\n\n"))))
        else:
            b[k:k] = b"\x00"
    return bytes(b)


def _degenerate_file(rng: random.Random, corpus: Corpus) -> bytes:
    return rng.choice(
        (
            b"",
            b"\n",
            b"#",
            b"# \n",
            b"\xef\xbb\xbf",
            b"\x00" * 100,
            b"\t" * 10000,
            b"time\n",
            (corpus.columns + "\n").encode(),
            ("\n".join(corpus.header) + "\n").encode(),
            ("# time\t" + "\t".join(["x"] * 5000) + "\n").encode(),
            b"9" * 100000,
            ("\n".join([corpus.columns] + corpus.rows[:3]) + "\n").encode(),
            ("\n".join([*corpus.header, corpus.columns, *corpus.rows[:5]])).encode("utf-16"),
            ("\n".join([*corpus.header, corpus.columns, corpus.rows[0], corpus.rows[0]])).encode(),
        )
    )


def _check_recording(rec: Any) -> str:
    """'' when the parse result keeps the reader's contract, else what is wrong."""
    last = -np.inf
    for frame in rec.frames:
        if not np.isfinite(frame.t_s) or frame.t_s <= last:
            return f"frame time {frame.t_s} after {last}"
        last = frame.t_s
        for s in frame.samples():
            if not isinstance(s, InsoleSample) or not np.all(np.isfinite(s.channels())) or s.seq < 0:
                return f"sample at {frame.t_s} s with non-finite values or seq {s.seq}"
    if not np.isfinite(rec.rate_hz) or rec.rate_hz <= 0:
        return f"rate_hz {rec.rate_hz}"
    return ""


def _parse(
    kind: str,
    data: Any,
    rep: TargetReport,
    findings: Findings,
    parse: Callable[[Any], Any],
    expect_format_ok: bool,
) -> bool:
    """One parse; True when it raised something other than the documented errors (recorded)."""
    try:
        rec = parse(data)
    except FormatError:
        rep.count("format_errors")
        if expect_format_ok:
            rep.invariant_violations += 1
            findings.add("reader", f"{kind}: FormatError for rows behind a valid header", data)
        return False
    except OSError:
        rep.count("os_errors")  # documented for read_moticon_export of unreadable paths
        return False
    except Exception as e:  # noqa: BLE001 - a finding (Python warnings are errors here too)
        rep.uncaught += 1
        findings.add("reader", kind, data, e)
        return True
    rep.count("row_warnings", len(rec.warnings))
    problem = _check_recording(rec)
    if problem:
        rep.invariant_violations += 1
        findings.add("reader", f"{kind}: {problem}", data)
    return False


def fuzz_reader(n: int, rng: random.Random, findings: Findings, batch: int = 400) -> TargetReport:
    """>= ``n`` reader inputs: mostly mutated rows behind a valid header (batched), plus whole files."""
    rep = TargetReport()
    start = time.perf_counter()
    corpus = load_corpus()
    head = [*corpus.header, corpus.columns]
    with tempfile.TemporaryDirectory(prefix="fuzz-reader-") as tmp:
        files_done = 0
        while rep.inputs < n:
            if rng.random() < 0.9:  # a batch of mutated rows, each one input
                k = rng.randrange(len(corpus.rows) - batch)
                rows = [mutate_row(rng, r) if rng.random() < 0.7 else r for r in corpus.rows[k : k + batch]]
                rows = rows[: n - rep.inputs] or rows[:1]
                rep.inputs += len(rows)
                rep.count("rows", len(rows))
                if _parse("rows", head + rows, rep, findings, parse_moticon_lines, _header_stays(rows)):
                    _isolate(rows, head, rep, findings)
                continue
            for _ in range(min(50, n - rep.inputs)):  # whole files, each one input
                rep.inputs += 1
                rep.count("files")
                files_done += 1
                kind = rng.randrange(4)
                rows = [
                    mutate_row(rng, r) if rng.random() < 0.3 else r
                    for r in corpus.rows[: rng.randrange(0, 30)]
                ]
                if kind == 0:
                    _parse(
                        "header",
                        _mutate_header(rng, corpus) + rows,
                        rep,
                        findings,
                        parse_moticon_lines,
                        False,
                    )
                elif kind == 1:
                    data = _mutate_bytes(rng, "\n".join(head + rows).encode("utf-8"))
                    _parse("bytes", data, rep, findings, parse_moticon_bytes, False)
                elif kind == 2:
                    _parse(
                        "degenerate", _degenerate_file(rng, corpus), rep, findings, parse_moticon_bytes, False
                    )
                else:
                    path = Path(tmp) / f"f{files_done % 16}.txt"
                    data = _mutate_bytes(rng, "\n".join(_mutate_header(rng, corpus) + rows).encode("utf-8"))
                    if rng.random() < 0.5:
                        path.write_bytes(data)
                    elif rng.random() < 0.5:
                        path = Path(tmp) / "missing.txt"
                    else:
                        path = Path(tmp)  # a directory
                    _parse("disk", path, rep, findings, read_moticon_export, False)
    rep.seconds = round(time.perf_counter() - start, 2)
    return rep


def _header_stays(rows: list[str]) -> bool:
    """False when a mutated row became a '#' line before the first data row: the last '#' line before the
    data is the column line by the format's definition, so that file may rightly be unusable."""
    for row in rows:
        text = row.rstrip("\r\n")
        if text.startswith("#"):
            return False
        if text.strip():
            return True
    return True


def _isolate(rows: list[str], head: list[str], rep: TargetReport, findings: Findings) -> None:
    """A row batch raised: find the rows that do on their own (each is counted as an uncaught input)."""
    bad = 0
    for row in rows:
        try:
            parse_moticon_lines(head + [row])
        except FormatError:
            pass
        except Exception as e:  # noqa: BLE001 - a finding
            bad += 1
            findings.add("reader", "row", row, e)
    rep.uncaught += max(0, bad - 1)  # the batch itself was counted once


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tests.fuzz.fuzz_inputs", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--n", type=int, default=1_000_000, help="inputs per target (default 1,000,000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--targets", default="wire,reader", help="comma-separated: wire, reader")
    args = ap.parse_args(argv)
    logging.getLogger("edge.moticon_export").setLevel(
        logging.CRITICAL
    )  # row warnings are counted, not logged
    findings = Findings()
    reports: dict[str, TargetReport] = {}
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (e.g. float overflow) inside a target is a finding
        for target in args.targets.split(","):
            rng = random.Random(f"{args.seed}:{target}")
            if target == "wire":
                reports[target] = fuzz_wire(args.n, rng, findings)
            elif target == "reader":
                reports[target] = fuzz_reader(args.n, rng, findings)
            else:
                ap.error(f"--targets {target!r}: expected wire or reader")
    summary = {
        "n": args.n,
        "seed": args.seed,
        "seconds": round(time.perf_counter() - start, 2),
        "targets": {
            name: {
                "inputs": r.inputs,
                "uncaught_exceptions": r.uncaught,
                "invariant_violations": r.invariant_violations,
                "seconds": r.seconds,
                **r.detail,
            }
            for name, r in reports.items()
        },
        "uncaught_exceptions": sum(r.uncaught for r in reports.values()),
        "invariant_violations": sum(r.invariant_violations for r in reports.values()),
        "findings": findings.items,
    }
    print(json.dumps(summary))
    return 0 if summary["uncaught_exceptions"] == 0 and summary["invariant_violations"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
