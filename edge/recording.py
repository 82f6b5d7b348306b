"""Session recording that can be switched on and off while the run goes on (OSC control, edge/control.py).

Each take is a BVH with its PNG summary (edge/sinks/bvh_sink.py) and, once finished, ``<take>.gait.json`` and
``<take>.strides.csv``: the gait report (edge/gait_report.py) of the strides within the take's pose times, and
those strides one per row.

:class:`RecordingControl` is the pose sink the worker sees for ``--record DIR``: it forwards poses to the
current :class:`~edge.sinks.bvh_sink.BvhSink` take, if any. ``start``/``stop`` come from the I/O thread while
the worker thread sends, so the take is swapped under a lock; a stopped take is closed (BVH finished, PNG
written) outside it, so live output never waits on the disk.

A take that cannot be created (a read-only or full SD card, a folder that cannot be made, a card that stopped
answering) stops the recording, never the runtime: at start-up (``record.autostart``) as on an OSC
``record/start``, as a write error mid-take does (edge/sinks/bvh_sink.py). It is logged (ERROR, naming the
folder and the OS error), counted in :attr:`RecordingControl.write_errors` (the summary's ``recording.errors``,
the status's DEGRADED until a take writes again) and kept in :attr:`RecordingControl.last_error`; live output
goes on, and a later ``record/start`` (after the card was freed) can begin a take. Only ``required`` (the
recording is the run's only output, an offline job: edge.run.recording_required) makes a failed start-up take
raise :class:`~edge.errors.ConfigError` (edge-run exits 2 at once: running on would produce nothing).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import os
import threading
import time
from pathlib import Path

from edge.config import RecordConfig
from edge.errors import ConfigError
from edge.gait_report import GaitReportBuilder
from edge.pose import PoseFrame
from edge.samples import CLOCK_RESET_S
from edge.sinks.bvh_sink import BvhSink

log = logging.getLogger(__name__)


class RecordingControl:
    """The ``--record`` pose sink: one take at a time, started at once unless ``autostart`` is False.

    Raises:
        ConfigError: only with ``required`` and ``autostart``: the first take cannot be created (module doc).
    """

    def __init__(self, cfg: RecordConfig, frame_rate_hz: float, autostart: bool = True,
                 required: bool = False) -> None:  # fmt: skip
        self.cfg = cfg
        self.frame_rate_hz = frame_rate_hz
        self._lock = threading.Lock()
        self._take: BvhSink | None = None
        self.takes: list[Path] = []  # every take started, oldest first (not those that got no frame)
        self.start_errors = 0
        self._finished_write_errors = 0  # write errors of takes already stopped
        self.last_error: str | None = None  # the newest recording error, for the summary
        # The run's gait report (edge.run sets the pipeline's): each finished take also gets <take>.gait.json,
        # the strides within the take's pose times.
        self.gait: GaitReportBuilder | None = None
        # The current take's first and last pose time, s, per device time base (a clock restart mid-take begins
        # another), and the gait report's time base at its start.
        self._spans: list[list[float]] = []
        self._base = 0
        if autostart:
            self._take = self._open(None, raise_errors=required)

    def _unique_name(self, name: str | None) -> str:
        """``name`` (default ``take-YYYYmmdd-HHMMSS``), suffixed ``-2``, ``-3``... if that take exists: a new
        take never overwrites an earlier one (two starts in one second, or a reused name)."""
        base = name or time.strftime("take-%Y%m%d-%H%M%S")
        candidate, n = base, 1
        try:
            while (Path(self.cfg.dir) / f"{candidate}.bvh").exists():
                n += 1
                candidate = f"{base}-{n}"
        except OSError as e:  # EIO from a card that stopped answering, EACCES: a failed start, not a crash
            raise ConfigError(
                f"config record.dir = {self.cfg.dir!r}: cannot check {candidate}.bvh: {e.strerror}"
            ) from e
        return candidate

    def _open(self, name: str | None, raise_errors: bool) -> BvhSink | None:
        try:
            take = BvhSink(self.cfg, self.frame_rate_hz, name=self._unique_name(name))
        except ConfigError as e:
            if raise_errors:  # the run's only output cannot be written: a config error (exit 2; module doc)
                raise
            self.start_errors += 1
            self.last_error = str(e)
            log.error("recording not started (live output goes on without it): %s", e)
            return None
        self.takes.append(take.path)
        log.info("recording to %s", take.path)
        return take

    @property
    def active(self) -> BvhSink | None:
        """The take being written, or None (also once a write error stopped it: it is not being written)."""
        take = self._take
        return take if take is not None and not take.error else None

    @property
    def write_errors(self) -> int:
        """Failed starts plus the write errors of every take of the run (stopped ones included)."""
        take = self._take
        return self.start_errors + self._finished_write_errors + (take.write_errors if take is not None else 0)

    def start(self, name: str | None = None) -> bool:
        """Begin a new take (finishing the current one first); False when it could not be created."""
        self.stop()
        take = self._open(name, raise_errors=False)
        base = self.gait.time_base() if self.gait is not None else 0
        with self._lock:
            self._take, self._spans, self._base = take, [], base
        return take is not None

    def stop(self) -> None:
        """Finish the current take (no-op without one)."""
        with self._lock:
            take, self._take = self._take, None
            spans, self._spans, base = self._spans, [], self._base
        if take is not None:
            take.close()
            if not take.path.exists():  # it got no frame: BvhSink removed the empty file
                self.takes = [p for p in self.takes if p != take.path]
            elif self.gait is not None:
                self._write_gait(take.path.with_suffix(".gait.json"), spans, base)
            self._finished_write_errors += take.write_errors
            if take.error:
                self.last_error = take.error

    def _write_gait(self, path: Path, spans: list[list[float]], base: int) -> None:
        """The take's gait report as JSON and its strides as CSV (``<take>.strides.csv``), each written whole
        or not at all (a failure is logged and counted)."""
        assert self.gait is not None
        if not spans:
            return
        report = self.gait.report(spans=[(base + k, a, b) for k, (a, b) in enumerate(spans)])
        summary = {"take": path.name.removesuffix(".gait.json"), "start_s": spans[0][0], "end_s": spans[-1][1],
                   **report.as_dict()}  # fmt: skip
        table = io.StringIO()
        writer = csv.writer(table, lineterminator="\n")
        writer.writerow(report.STRIDE_COLUMNS)
        writer.writerows(report.stride_rows())
        for out, text in ((path, json.dumps(summary, indent=1) + "\n"),
                          (path.with_name(path.name.replace(".gait.json", ".strides.csv")), table.getvalue())):  # fmt: skip
            tmp = out.with_name(out.name + ".tmp")
            try:
                tmp.write_text(text, encoding="utf-8")
                os.replace(tmp, out)
            except OSError as e:
                self.start_errors += 1  # a recording error like a failed start: counted, the run goes on
                self.last_error = f"cannot write {out}: {e.strerror}"
                log.error("gait report not written: %s", self.last_error)
                tmp.unlink(missing_ok=True)
                return

    def send(self, pose: PoseFrame, timetag_s: float) -> None:
        with self._lock:
            take = self._take
            if take is not None:
                take.send(pose, timetag_s)
                spans, t = self._spans, float(pose.t_s)
                if not spans or t < spans[-1][1] - CLOCK_RESET_S:  # the first pose, or the device clock restarted
                    spans.append([t, t])
                else:
                    spans[-1] = [min(spans[-1][0], t), max(spans[-1][1], t)]

    def close(self) -> None:
        self.stop()
