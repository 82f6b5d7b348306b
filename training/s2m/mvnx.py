"""Xsens MVNX (MVN's XML export) -> segment positions per frame -> canonical :class:`~s2m.motion.MotionClip`.

Read with ``xml.etree`` (streamed line by line so that errors name the line): ``<subject frameRate=...>``,
``<segments><segment label=...>`` (file order = the order of every per-frame vector) and, per
``<frame type="normal">`` (the ``identity``/``tpose``/``tpose-isb`` frames are skipped), ``<position>``: 3
floats per segment, the segment origin in metres, Xsens world (Z up, X forward, Y left). Segment labels map to
the canonical 22 joints in :func:`s2m.mocap.canonical_spec` (Pelvis, L5, L3, T8, Neck, Head, arms, legs).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from s2m.bvh import BvhSkeleton
from s2m.mocap import canonical_spec, fit_floor, level_floor, to_canonical
from s2m.motion import MotionClip


class MvnxError(ValueError):
    """A malformed MVNX file: names the file, the line (when known) and what was expected."""

    def __init__(self, path: str | Path, line: int | None, message: str) -> None:
        super().__init__(f"{path}:{line}: {message}" if line is not None else f"{path}: {message}")
        self.path, self.line = str(path), line


@dataclass(frozen=True)
class MvnxTake:
    """Segment origins of the ``type="normal"`` frames.

    Attributes:
        fps: ``<subject frameRate>``, Hz.
        segments: ``<segment label>`` in file order.
        positions_m: (T, S, 3) float64, m, Xsens world (X fwd, Y left, Z up).
    """

    fps: float
    segments: tuple[str, ...]
    positions_m: np.ndarray


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]  # MVNX uses the default namespace http://www.xsens.com/mvn/mvnx


class _MvnxCollector:
    """Streams MVNX events: frame rate, segment labels, one position vector per normal frame."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fps: float | None = None
        self.segments: list[str] = []
        self.positions: list[np.ndarray] = []
        self.stack: list[ET.Element] = []
        self.frame_normal = False
        self.frame_has_position = False

    def start(self, elem: ET.Element, line: int) -> None:
        self.stack.append(elem)
        tag = _local(elem.tag)
        if tag == "subject" and self.fps is None:
            try:
                self.fps = float(elem.attrib["frameRate"])
            except (KeyError, ValueError):
                raise MvnxError(
                    self.path, line, f"<subject> frameRate is {elem.attrib.get('frameRate')!r}; expected Hz"
                ) from None
            if not self.fps > 0:
                raise MvnxError(self.path, line, f"<subject> frameRate {self.fps} must be > 0")
        elif tag == "frame":
            self.frame_normal = elem.attrib.get("type", "normal") == "normal"
            self.frame_has_position = False

    def end(self, elem: ET.Element, line: int) -> None:
        self.stack.pop()
        tag = _local(elem.tag)
        if tag == "segment":
            self.segments.append(elem.attrib.get("label", ""))
        elif tag == "position" and self.frame_normal and self.stack and _local(self.stack[-1].tag) == "frame":
            self.frame_has_position = True
            self.positions.append(self._vector(elem.text or "", line))
        elif tag == "frame":
            if self.frame_normal and not self.frame_has_position:
                raise MvnxError(self.path, line, "normal <frame> without <position>")
            elem.clear()
            if self.stack:
                self.stack[-1].remove(elem)  # keep memory flat on long takes

    def _vector(self, text: str, line: int) -> np.ndarray:
        try:
            values = np.array(text.split(), dtype=np.float64)
        except ValueError:
            raise MvnxError(self.path, line, f"<position> has a non-number: {text[:40]!r}") from None
        want = 3 * len(self.segments)
        if want == 0 or values.size != want:
            raise MvnxError(
                self.path,
                line,
                f"<position> has {values.size} values; expected {want} (3 per segment of <segments>)",
            )
        return values.reshape(-1, 3)


def read_mvnx(path: Path) -> MvnxTake:
    """Read segment positions of an Xsens MVNX file (xml.etree, streamed line by line for line numbers).

    Raises:
        MvnxError: not XML, no frame rate, wrong position count, no normal frames (file and line).
    """
    parser = ET.XMLPullParser(events=("start", "end"))
    collector = _MvnxCollector(path)
    line = 0
    try:
        with path.open("rb") as fh:
            for line, chunk in enumerate(fh, start=1):
                parser.feed(chunk)
                for event, elem in parser.read_events():
                    (collector.start if event == "start" else collector.end)(elem, line)
        parser.close()
    except ET.ParseError as e:
        raise MvnxError(path, e.position[0], f"not well-formed MVNX XML ({e})") from e
    if collector.fps is None:
        raise MvnxError(path, None, "no <subject frameRate=...>; expected an Xsens MVNX file")
    if not collector.positions:
        raise MvnxError(path, line, 'no <frame type="normal"> with <position>')
    return MvnxTake(collector.fps, tuple(collector.segments), np.stack(collector.positions))


def mvnx_clip(take: MvnxTake, name: str, source: str = "") -> MotionClip:
    """Canonical clip (Y-up, +Z fwd, X left, floor levelled as :func:`s2m.mocap.load_clip` does)."""
    n = len(take.segments)
    skel = BvhSkeleton(take.segments, (-1,) * n, np.zeros((n, 3)), ((),) * n)
    try:
        spec = canonical_spec(skel, source)
    except ValueError as e:
        raise MvnxError(source, None, f"segments {take.segments}: {e}") from e
    positions = to_canonical(take.positions_m[:, :, [1, 2, 0]], skel, spec)  # mocap (x,y,z) = xsens (y,z,x)
    for _ in range(2):
        positions = level_floor(positions, fit_floor(positions, take.fps))
    return MotionClip(name, "unknown", "unknown", take.fps, positions.astype(np.float32), source)
