"""edge/sd_notify.py against real AF_UNIX datagram sockets (path and abstract), and the watchdog env parsing."""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from edge.sd_notify import SystemdNotifier, watchdog_interval_s


def _receiver(address: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(2.0)
    return sock


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    """NOTIFY_SOCKET value and the bound receiver, as systemd would pass it."""
    address = str(tmp_path / "notify.sock")
    sock = _receiver(address)
    yield address, sock
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"s2m-test-{uuid.uuid4().hex}"
    sock = _receiver("\0" + name)
    yield "@" + name, sock
    sock.close()


def _received(sock: socket.socket, n: int) -> list[bytes]:
    return [sock.recv(4096) for _ in range(n)]


@pytest.mark.parametrize("kind", ["path_socket", "abstract_socket"])
def test_each_call_sends_its_assignment(kind: str, request: pytest.FixtureRequest) -> None:
    address, sock = request.getfixturevalue(kind)
    notifier = SystemdNotifier({"NOTIFY_SOCKET": address})
    assert notifier.enabled
    notifier.ready()
    notifier.watchdog()
    notifier.status("in L/R 100.0/99.8 Hz")
    notifier.stopping()
    assert _received(sock, 4) == [b"READY=1", b"WATCHDOG=1", b"STATUS=in L/R 100.0/99.8 Hz", b"STOPPING=1"]
    assert notifier.send_errors == 0
    notifier.close()


def test_status_stays_one_assignment(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    SystemdNotifier({"NOTIFY_SOCKET": address}).status("line one\nWATCHDOG=1")
    assert sock.recv(4096) == b"STATUS=line one WATCHDOG=1"


def test_no_socket_means_no_op() -> None:
    notifier = SystemdNotifier({})
    assert not notifier.enabled
    notifier.ready()
    notifier.watchdog()
    notifier.status("x")
    notifier.stopping()
    assert notifier.send_errors == 0
    assert notifier._sock is None  # not even a socket was created
    assert notifier.watchdog_interval_s() is None


@pytest.mark.parametrize("value", ["vsock:2:1234", "relative/path.sock"])
def test_unsupported_socket_address_disables(value: str) -> None:
    notifier = SystemdNotifier({"NOTIFY_SOCKET": value})
    assert not notifier.enabled
    notifier.ready()
    assert notifier.send_errors == 0


def test_send_errors_are_counted_and_logged_once(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    notifier = SystemdNotifier({"NOTIFY_SOCKET": str(tmp_path / "nobody-listens.sock")})
    with caplog.at_level(logging.WARNING, logger="edge.sd_notify"):
        notifier.ready()
        notifier.watchdog()
        notifier.status("x")
    assert notifier.send_errors == 3
    assert len([r for r in caplog.records if r.name == "edge.sd_notify"]) == 1


def test_a_full_receiver_never_blocks_the_sender(path_socket: tuple[str, socket.socket]) -> None:
    address, _ = path_socket  # never read: its queue fills after a few datagrams
    notifier = SystemdNotifier({"NOTIFY_SOCKET": address})
    sender = threading.Thread(target=lambda: [notifier.watchdog() for _ in range(5000)], daemon=True)
    sender.start()
    sender.join(timeout=10.0)
    assert not sender.is_alive(), "watchdog() blocked on a full notify socket"
    assert notifier.send_errors > 0


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({"WATCHDOG_USEC": "10000000"}, 5.0),
        ({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": str(os.getpid())}, 5.0),
        (
            {"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": str(os.getpid() + 1)},
            None,
        ),  # meant for another process
        ({"WATCHDOG_USEC": "3000000", "WATCHDOG_PID": "x"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "ten"}, None),
        ({"WATCHDOG_USEC": "-5"}, None),
        ({"WATCHDOG_USEC": "\u00b2"}, None),  # a digit to str.isdigit, not to int()
        ({}, None),
    ],
)
def test_watchdog_interval_is_half_of_watchdog_usec(env: dict[str, str], expected: float | None) -> None:
    assert watchdog_interval_s(env) == expected
    notifier = SystemdNotifier({"NOTIFY_SOCKET": "@s2m-unused", **env})
    assert notifier.watchdog_interval_s() == expected


def test_watchdog_interval_needs_a_notify_socket() -> None:
    assert SystemdNotifier({"WATCHDOG_USEC": "10000000"}).watchdog_interval_s() is None
