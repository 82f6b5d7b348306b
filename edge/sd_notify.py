"""systemd service notifications (sd_notify(3)) without libsystemd: READY, WATCHDOG, STATUS, STOPPING.

Under ``Type=notify`` systemd passes ``NOTIFY_SOCKET``, the path of an AF_UNIX datagram socket (``@name``
for an abstract one), and with ``WatchdogSec=`` also ``WATCHDOG_USEC`` / ``WATCHDOG_PID``. Outside systemd
(a terminal, the tests, CI) nothing is set and every call is a no-op. Sending never raises and never
blocks: a notification is best effort, and the real-time loop must not stall on it.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger("edge.sd_notify")


def watchdog_interval_s(environ: Mapping[str, str]) -> float | None:
    """How often to send ``WATCHDOG=1``: half of ``WATCHDOG_USEC`` (the margin sd_watchdog_enabled(3)
    recommends), or None when the watchdog is off, malformed, or meant for another process (``WATCHDOG_PID``).
    """
    usec = environ.get("WATCHDOG_USEC", "")
    pid = environ.get("WATCHDOG_PID", "")
    if not (usec.isascii() and usec.isdigit()) or int(usec) == 0:  # ("²".isdigit() is True)
        return None
    if pid and (not (pid.isascii() and pid.isdigit()) or int(pid) != os.getpid()):
        return None
    return int(usec) / 2e6


class SystemdNotifier:
    """Sends notifications to the service manager named by ``NOTIFY_SOCKET`` in ``environ``.

    ``send_errors`` counts failed sends; the first failure is logged as a warning, the rest only counted.
    """

    def __init__(self, environ: Mapping[str, str] = os.environ) -> None:
        self._environ = environ
        path = environ.get("NOTIFY_SOCKET", "")
        # "@name" is Linux's abstract namespace: the kernel wants a leading NUL byte instead.
        self._address: str | None = "\0" + path[1:] if path.startswith("@") else path or None
        if self._address is not None and not self._address.startswith(("/", "\0")):
            log.warning("NOTIFY_SOCKET=%r is not a unix socket path: notifications disabled", path)
            self._address = None
        self._sock: socket.socket | None = None
        self.send_errors = 0

    @property
    def enabled(self) -> bool:
        """True when running under a service manager that listens for notifications."""
        return self._address is not None

    def ready(self) -> None:
        """Start-up is complete (``Type=notify`` units count as started from here)."""
        self._send("READY=1")

    def watchdog(self) -> None:
        """Keep-alive ping; call every ``watchdog_interval_s()`` seconds from the loop that must stay alive."""
        self._send("WATCHDOG=1")

    def status(self, text: str) -> None:
        """One-line free-form status, shown by ``systemctl status``."""
        self._send("STATUS=" + " ".join(text.split("\n")))  # a newline would start a new assignment

    def stopping(self) -> None:
        """Shutdown has begun."""
        self._send("STOPPING=1")

    def watchdog_interval_s(self) -> float | None:
        """The ping period for this process (see the module-level ``watchdog_interval_s``)."""
        return watchdog_interval_s(self._environ) if self.enabled else None

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _send(self, message: str) -> None:
        if self._address is None:
            return
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)  # a full receive queue must not stall the caller
            self._sock.sendto(message.encode("utf-8", "replace"), self._address)
        except OSError as e:
            self.send_errors += 1
            if self.send_errors == 1:
                log.warning(
                    "systemd notification %r failed (%s); further failures are only counted", message, e
                )
