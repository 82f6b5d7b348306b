"""OSC control input: a performer's tablet or the VR operator can calibrate and start/stop recording.

Security (the box runs unattended on shared networks): off unless ``control.enabled``; the socket binds to one
configured interface address (``control.bind``, never a wildcard by default); a datagram is read only if its
sender is in ``control.allow``; only the fixed addresses below are understood, with at most one argument, a
take name restricted to ``[A-Za-z0-9_-]{1,64}`` (it becomes a file name, so no path or shell characters); a
flood beyond ``control.max_commands_per_s`` is dropped. Commands are returned as values for the run loop to
act on; nothing received is ever executed, evaluated or passed to a shell. Every drop is counted by reason.

    /loco/control/calibrate            standing calibration now (stand still, feet forward)
    /loco/control/record/start [s]     start a new take (optional name)
    /loco/control/record/stop          finish the current take (BVH + PNG)
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import re
import socket
import time
from collections import Counter
from dataclasses import dataclass

from edge.config import ControlConfig
from edge.errors import ConfigError
from edge.sinks.osc_transport import decode_message

log = logging.getLogger(__name__)

COMMANDS = {
    "/loco/control/calibrate": "calibrate",
    "/loco/control/record/start": "record_start",
    "/loco/control/record/stop": "record_stop",
}
TAKE_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
MAX_DATAGRAM_BYTES = 512  # a command is < 100 bytes; anything bigger is not ours
MAX_READS_PER_POLL = 32  # bounded work per I/O-loop turn, whatever arrives


@dataclass(frozen=True)
class ControlCommand:
    """One accepted command: ``name`` is a value of :data:`COMMANDS`; ``take`` only for record_start."""

    name: str
    take: str | None
    sender: str  # sender IP address


BIND_RETRY_S = 5.0  # an address not (yet) on this machine is tried again this often


class ControlServer:
    """Non-blocking UDP listener; :meth:`poll` from the I/O loop returns the commands that passed every check.

    A bind address that is not on this machine yet (the backpack's Wi-Fi comes up after the service) is logged
    and tried again every :data:`BIND_RETRY_S` from :meth:`poll`: exiting would stop the unit for good (exit 2
    is RestartPreventExitStatus), although the address appears a few seconds later.

    Raises (at :meth:`open`):
        ConfigError: the port is taken, or the address cannot be listened on for another reason.
    """

    def __init__(self, cfg: ControlConfig) -> None:
        self.cfg = cfg
        self._allow = [ipaddress.ip_network(a, strict=False) for a in cfg.allow]
        self._sock: socket.socket | None = None
        self._tokens = max(cfg.max_commands_per_s, 1.0)  # the first command always passes
        self._refill_t = time.monotonic()
        self._bind_retry_at: float | None = None  # monotonic s of the next bind attempt, while not bound
        self.bind_attempts = 0
        self.accepted = 0
        self.dropped: Counter[str] = Counter()  # reason -> count

    def open(self) -> None:
        self._bind()

    def _bind(self) -> None:
        family = socket.AF_INET6 if ipaddress.ip_address(self.cfg.bind).version == 6 else socket.AF_INET
        self.bind_attempts += 1
        sock: socket.socket | None = None
        try:  # socket() too: an IPv6 bind on a machine booted without IPv6 fails there (EAFNOSUPPORT)
            sock = socket.socket(family, socket.SOCK_DGRAM)
            sock.bind((self.cfg.bind, self.cfg.port))
        except OSError as e:
            if sock is not None:
                sock.close()
            if e.errno == errno.EADDRNOTAVAIL:  # not on this machine (yet): try again later
                self._bind_retry_at = time.monotonic() + BIND_RETRY_S
                if self.bind_attempts in (1, 12) or self.bind_attempts % 120 == 0:
                    log.warning("OSC control: %s is not an address of this machine (yet); trying again every "
                                "%.0f s (control.bind)", self.cfg.bind, BIND_RETRY_S)  # fmt: skip
                return
            raise ConfigError(
                f"config control.bind/port = {self.cfg.bind}:{self.cfg.port}: cannot listen there: {e.strerror}"
            ) from e
        self._bind_retry_at = None
        sock.setblocking(False)
        self._sock = sock
        if ipaddress.ip_address(self.cfg.bind).is_unspecified:
            log.warning("OSC control listens on every interface (control.bind = %s)", self.cfg.bind)
        log.info("OSC control on %s:%d, senders allowed: %s", self.cfg.bind, self.cfg.port, self.cfg.allow)

    @property
    def port(self) -> int:
        """The bound port (useful with ``control.port`` taken from the OS in tests)."""
        return self._sock.getsockname()[1] if self._sock is not None else self.cfg.port

    def poll(self) -> list[ControlCommand]:
        """Read what has arrived (at most :data:`MAX_READS_PER_POLL` datagrams); never blocks or raises."""
        out: list[ControlCommand] = []
        if self._sock is None and self._bind_retry_at is not None and time.monotonic() >= self._bind_retry_at:
            try:
                self._bind()
            except ConfigError as e:  # the address appeared but the port is taken: keep trying, say so
                self._bind_retry_at = time.monotonic() + BIND_RETRY_S
                log.warning("OSC control: %s", e)
        if self._sock is None:
            return out
        for _ in range(MAX_READS_PER_POLL):
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM_BYTES + 1)
            except BlockingIOError:
                break
            except OSError as e:  # e.g. ICMP errors surfacing on the socket: count and go on
                self._drop("socket_error", str(e))
                continue
            command = self._check(data, addr[0])
            if command is not None:
                out.append(command)
        return out

    def _check(self, data: bytes, sender: str) -> ControlCommand | None:
        try:
            ip = ipaddress.ip_address(sender.split("%")[0])
        except ValueError:
            return self._drop("not_allowed", sender)
        if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped  # an IPv4 sender on a dual-stack socket (bind "::") is checked as itself
        if not any(ip in net for net in self._allow):
            return self._drop("not_allowed", sender)
        if len(data) > MAX_DATAGRAM_BYTES:
            return self._drop("too_large", sender)
        try:
            address, params = decode_message(data)
        except ValueError:
            return self._drop("malformed", sender)
        name = COMMANDS.get(address)
        if name is None:
            return self._drop("unknown_address", sender)
        take = None
        if name == "record_start" and params:
            if len(params) != 1 or not isinstance(params[0], str) or not TAKE_NAME.fullmatch(params[0]):
                return self._drop("bad_argument", sender)
            take = params[0]
        elif params and name != "record_start":
            return self._drop("bad_argument", sender)
        if not self._take_token():
            return self._drop("rate_limited", sender)
        self.accepted += 1
        log.info("OSC control from %s: %s%s", sender, name, f" {take}" if take else "")
        return ControlCommand(name, take, sender)

    def _take_token(self) -> bool:
        now = time.monotonic()
        rate = self.cfg.max_commands_per_s
        # a bucket of at least one command: with a rate below 1/s a smaller one never held a whole command
        self._tokens = min(max(rate, 1.0), self._tokens + (now - self._refill_t) * rate)
        self._refill_t = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def _drop(self, reason: str, sender: str) -> None:
        self.dropped[reason] += 1
        total = sum(self.dropped.values())
        if total in (1, 10, 100) or total % 1000 == 0:
            log.warning(
                "OSC control: dropped a datagram from %s (%s; %d dropped so far)", sender, reason, total
            )
        return None

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
