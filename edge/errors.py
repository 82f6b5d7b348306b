"""Exceptions of the runtime, one family per layer (STYLE R6).

Exceptions are for caller mistakes and environment failures. Per-sample data faults are values and counters
(e.g. :class:`edge.samples.IngestHealth`), never exceptions.
"""

from __future__ import annotations


class EdgeError(Exception):
    """Base of every error raised by the runtime on purpose."""


class ConfigError(EdgeError, ValueError):
    """A config file or CLI override is invalid (message names key, value and what was expected)."""


class SourceError(EdgeError, OSError):
    """A source could not be opened or read (message names the file, port or address)."""


class PortNotOpenError(SourceError):
    """A source was read before open() or after close()."""


class DeviceDisconnectedError(SourceError):
    """The device vanished (serial port unplugged); callers may reconnect."""


class FormatError(EdgeError, ValueError):
    """A file does not follow its documented format (message names file, line and what was expected)."""


class FrameError(EdgeError, ValueError):
    """A wire frame is malformed (used by encoders; decoders return rejects instead of raising)."""


class ModelArtifactError(EdgeError):
    """A model directory does not match its manifest or the config."""
