"""A session summary picture, drawn with numpy and written by a 40-line PNG encoder (zlib + crc32).

No matplotlib on purpose: on a Raspberry Pi it adds ~40 MB of dependencies and seconds of import time to a
runtime that needs one picture per session. The picture (1000 x 760 px, RGB) has three panels:

1. top view of the root trajectory (runtime X forward to the right, Y left up, equal scale, 1 m grid), with
   left/right footfalls (ankle at each contact onset) as red/blue dots;
2. foot contacts over time (left row red, right row blue);
3. heights over time: Hips (black), left ankle (red), right ankle (blue), m.

Labels use a built-in 3x5 pixel font.
"""

from __future__ import annotations

import logging
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

Color = tuple[int, int, int]
BLACK, GREY, LIGHT, WHITE = (0, 0, 0), (150, 150, 150), (225, 225, 225), (255, 255, 255)
RED, BLUE = (210, 40, 40), (40, 80, 210)

_GLYPHS: dict[str, str] = dict(zip(
    "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789.-:/(),= ",
    ["010101111101101", "110101110101110", "011100100100011", "110101101101110", "111100110100111", "111100110100100", "011100101101011", "101101111101101", "111010010010111", "001001001101010", "101101110101101", "100100100100111", "101111111101101", "110101101101101", "010101101101010", "110101110100100", "010101101110011", "110101110101101", "011100010001110", "111010010010010", "101101101101111", "101101101101010", "101101111111101", "101101010101101", "101101010010010", "111001010100111", "111101101101111", "010110010010111", "110001010100111", "110001010001110", "101101111001001", "111100110001110", "011100111101111", "111001010010010", "111101111101111", "111101111001110", "000000000000010", "000000111000000", "000010000010000", "001001010100100", "010100100100010", "010001001001010", "000000000010100", "000111000111000", "000000000000000"],
))  # fmt: skip


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 image (8-bit truecolour, no interlace, filter 0 on every row)."""
    h, w, _ = rgb.shape

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + kind
            + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        )

    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1).tobytes()
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )


class Canvas:
    """An RGB raster (``pixels`` (H, W, 3) uint8) with clipped drawing primitives in pixel coordinates."""

    def __init__(self, width: int, height: int) -> None:
        self.pixels = np.full((height, width, 3), 255, np.uint8)

    def _plot(self, x: np.ndarray, y: np.ndarray, color: Color) -> None:
        h, w, _ = self.pixels.shape
        xi, yi = np.round(x).astype(np.int64), np.round(y).astype(np.int64)
        ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        self.pixels[yi[ok], xi[ok]] = color

    def rect(self, x0: float, y0: float, x1: float, y1: float, color: Color) -> None:
        h, w, _ = self.pixels.shape
        xa, xb = sorted((round(x0), round(x1)))
        ya, yb = sorted((round(y0), round(y1)))
        self.pixels[max(ya, 0) : min(yb + 1, h), max(xa, 0) : min(xb + 1, w)] = color

    def polyline(self, x: np.ndarray, y: np.ndarray, color: Color) -> None:
        """Connected segments through the points (vectorised: every segment sampled once per pixel)."""
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        if x.size == 1:
            self._plot(x, y, color)
        if x.size < 2:
            return
        steps = np.ceil(np.maximum(np.abs(np.diff(x)), np.abs(np.diff(y)))).astype(np.int64) + 1
        seg = np.repeat(np.arange(steps.size), steps)
        frac = (np.arange(seg.size) - np.repeat(np.cumsum(steps) - steps, steps)) / np.repeat(steps, steps)
        self._plot(x[seg] + frac * np.diff(x)[seg], y[seg] + frac * np.diff(y)[seg], color)

    def dots(self, x: np.ndarray, y: np.ndarray, color: Color, radius: int = 2) -> None:
        for dx in range(-radius, radius + 1):
            for dy in range(-radius, radius + 1):
                if dx * dx + dy * dy <= radius * radius:
                    self._plot(np.asarray(x) + dx, np.asarray(y) + dy, color)

    def text(self, x: int, y: int, text: str, color: Color = BLACK, scale: int = 2) -> None:
        """Upper-case text, top-left at (x, y); unknown characters draw as spaces."""
        for n, ch in enumerate(text.upper()):
            bits = _GLYPHS.get(ch, _GLYPHS[" "])
            for k, bit in enumerate(bits):
                if bit == "1":
                    cx, cy = x + n * 4 * scale + (k % 3) * scale, y + (k // 3) * scale
                    self.rect(cx, cy, cx + scale - 1, cy + scale - 1, color)


@dataclass(frozen=True)
class Panel:
    """A plot area: pixel box and the data range it maps (y up)."""

    x0: int
    y0: int
    x1: int
    y1: int
    lo: tuple[float, float]
    hi: tuple[float, float]

    def map(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        su = (self.x1 - self.x0) / max(self.hi[0] - self.lo[0], 1e-9)
        sv = (self.y1 - self.y0) / max(self.hi[1] - self.lo[1], 1e-9)
        return self.x0 + (np.asarray(u) - self.lo[0]) * su, self.y1 - (np.asarray(v) - self.lo[1]) * sv


def _frame(c: Canvas, p: Panel, title: str) -> None:
    c.rect(p.x0, p.y0, p.x1, p.y1, WHITE)
    for x0, y0, x1, y1 in ((p.x0, p.y0, p.x1, p.y0), (p.x0, p.y1, p.x1, p.y1),
                           (p.x0, p.y0, p.x0, p.y1), (p.x1, p.y0, p.x1, p.y1)):  # fmt: skip
        c.rect(x0, y0, x1, y1, GREY)
    c.text(p.x0, p.y0 - 16, title)


def _envelope(c: Canvas, p: Panel, t: np.ndarray, v: np.ndarray, color: Color) -> None:
    """A time series as its per-pixel-column min/max envelope (any length draws in O(width))."""
    if t.size == 0:
        return
    col = np.clip(np.round(p.map(t, v)[0]).astype(np.int64), p.x0, p.x1)
    _, py = p.map(t, v)
    lo, hi = np.full(p.x1 + 1, np.inf), np.full(p.x1 + 1, -np.inf)
    np.minimum.at(lo, col, py)
    np.maximum.at(hi, col, py)
    used = np.nonzero(np.isfinite(lo))[0]
    c.polyline(used, (lo[used] + hi[used]) / 2, color)
    for x in used[hi[used] - lo[used] > 1]:
        c.polyline(np.array([x, x]), np.array([lo[x], hi[x]]), color)


def render_summary(
    t_s: np.ndarray,
    root_xy: np.ndarray,
    contact: np.ndarray,
    heights: np.ndarray,
    ankle_xy: np.ndarray,
    title: str,
) -> np.ndarray:
    """The summary image (760, 1000, 3) uint8.

    Args:
        t_s: (T,) frame times, s. root_xy: (T, 2) root x, y, m, runtime frame. contact: (T, 2) bool.
        heights: (T, 3) hips, left ankle, right ankle z, m. ankle_xy: (T, 2, 2) ankle x, y per foot, m.
    """  # fmt: skip
    c = Canvas(1000, 760)
    c.text(20, 10, title[:110], BLACK, 2)
    t = t_s - t_s[0] if t_s.size else t_s
    span = np.ptp(root_xy, axis=0) if len(root_xy) else np.zeros(2)
    mid = root_xy.min(axis=0) + span / 2 if len(root_xy) else np.zeros(2)
    box = (40, 50, 960, 390)
    aspect = (box[2] - box[0]) / (box[3] - box[1])
    half = max(float(span[0]) / aspect, float(span[1])) / 2 * 1.1 if len(root_xy) else 0.0
    half = max(half, 0.5)
    top = Panel(*box, (mid[0] - half * aspect, mid[1] - half), (mid[0] + half * aspect, mid[1] + half))
    _frame(c, top, f"TOP VIEW: ROOT, FOOTFALLS (X FWD, Y LEFT), GRID 1 M, {span[0]:.1f} X {span[1]:.1f} M")
    # Lines closer than 2 px would fill the panel (and a runaway root spanning 1e5+ m took minutes): none then
    grid = top.hi[0] - top.lo[0] <= (box[2] - box[0]) / 2
    for g in np.arange(np.ceil(top.lo[0]), top.hi[0]) if grid else ():
        c.polyline(*top.map(np.array([g, g]), np.array(top.lo[1:] + top.hi[1:])), LIGHT)
    for g in np.arange(np.ceil(top.lo[1]), top.hi[1]) if grid else ():
        c.polyline(*top.map(np.array([top.lo[0], top.hi[0]]), np.array([g, g])), LIGHT)
    c.polyline(*top.map(root_xy[:, 0], root_xy[:, 1]), BLACK)
    for side, color in ((0, RED), (1, BLUE)):
        onset = (
            np.nonzero(contact[1:, side] & ~contact[:-1, side])[0] + 1
            if len(contact) > 1
            else np.array([], int)
        )
        c.dots(*top.map(ankle_xy[onset, side, 0], ankle_xy[onset, side, 1]), color)
    t_end = float(t[-1]) if t.size else 1.0
    bars = Panel(40, 430, 960, 480, (0.0, 0.0), (max(t_end, 1e-3), 2.0))
    _frame(c, bars, f"CONTACT L (RED) / R (BLUE), {t_end:.1f} S")
    col = np.clip(np.round(bars.map(t, np.zeros_like(t))[0]).astype(np.int64), bars.x0, bars.x1)
    seen = np.zeros(bars.x1 + 1, bool)
    seen[col] = True
    last = np.maximum.accumulate(np.where(seen, np.arange(seen.size), 0))  # a column without frames: previous
    for side, color in ((0, RED), (1, BLUE)):
        on = np.zeros(bars.x1 + 1, bool)
        np.logical_or.at(on, col, np.asarray(contact[:, side], bool))
        for xi in np.nonzero(on[last] & (np.arange(seen.size) >= bars.x0))[0]:
            c.rect(xi, bars.y0 + 4 + side * 23, xi, bars.y0 + 22 + side * 23, color)
    h_lo = float(np.nanmin(heights)) if heights.size else 0.0
    h_hi = float(np.nanmax(heights)) if heights.size else 1.0
    curves = Panel(40, 520, 960, 730, (0.0, h_lo - 0.02), (max(t_end, 1e-3), h_hi + 0.02))
    _frame(c, curves, f"HEIGHT (M): HIPS (BLACK), L/R ANKLE (RED/BLUE), {h_lo:.2f} TO {h_hi:.2f}")
    for k, color in ((0, BLACK), (1, RED), (2, BLUE)):
        _envelope(c, curves, t, heights[:, k], color)
    c.text(40, 738, f"0 S{'':>10}TIME{'':>10}{t_end:.1f} S")
    return c.pixels


def write_summary_png(path: str | Path, **series: np.ndarray | str) -> None:
    """Render (:func:`render_summary` keywords) and write ``path``."""
    Path(path).write_bytes(encode_png(render_summary(**series)))  # type: ignore[arg-type]
    log.info("wrote %s", path)
