"""OSC control input: off by default, allow-list, fixed addresses, argument checks, flood limit, and the run
loop acting on calibrate / record start / stop while live output goes on."""

from __future__ import annotations

import ast
import socket
import threading
import time
from pathlib import Path

import pytest
from pythonosc.osc_message_builder import OscMessageBuilder

from edge import control
from edge.config import ControlConfig, EdgeConfig, load_config
from edge.control import ControlServer
from edge.errors import ConfigError
from edge.run import build_outputs, run
from edge.sources import open_source


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def osc(address: str, *args: object) -> bytes:
    b = OscMessageBuilder(address)
    for a in args:
        b.add_arg(a)
    return b.build().dgram


def send(port: int, *datagrams: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for d in datagrams:
            s.sendto(d, ("127.0.0.1", port))


def poll_until(server: ControlServer, n: int, timeout_s: float = 2.0) -> list:
    got: list = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and len(got) + sum(server.dropped.values()) < n:
        got += server.poll()
        time.sleep(0.01)
    return got


def test_control_is_off_by_default_and_config_rejects_names_and_bad_networks() -> None:
    assert EdgeConfig().control.enabled is False
    with pytest.raises(ConfigError, match="control.bind"):
        load_config(None, ["control.bind=pi.local"])
    with pytest.raises(ConfigError, match="control.allow"):
        load_config(None, ['control.allow=["192.168.4.0/33"]'])


def test_allowed_sender_gets_its_commands_through_and_everything_else_is_dropped_by_reason() -> None:
    server = ControlServer(ControlConfig(enabled=True, port=free_port(), max_commands_per_s=100))
    server.open()
    try:
        send(server.port, osc("/loco/control/calibrate"), osc("/loco/control/record/start", "take_2"),
             osc("/loco/control/record/stop"), b"\x00\xffjunk", osc("/loco/other"),
             osc("/loco/control/record/start", "../../etc/passwd; rm -rf /"), osc("/loco/control/calibrate", 1),
             osc("/loco/control/record/start", "x" * 600))  # fmt: skip
        got = poll_until(server, 8)
    finally:
        server.close()
    assert [(c.name, c.take) for c in got] == [("calibrate", None), ("record_start", "take_2"), ("record_stop", None)]
    assert all(c.sender == "127.0.0.1" for c in got)
    assert server.dropped == {"malformed": 1, "unknown_address": 1, "bad_argument": 2, "too_large": 1}


def test_a_sender_outside_the_allow_list_is_ignored() -> None:
    server = ControlServer(ControlConfig(enabled=True, port=free_port(), allow=["10.0.0.0/8", "::1"]))
    server.open()
    try:
        send(server.port, osc("/loco/control/calibrate"))
        got = poll_until(server, 1)
    finally:
        server.close()
    assert got == [] and server.dropped == {"not_allowed": 1}


def test_a_flood_is_rate_limited() -> None:
    server = ControlServer(ControlConfig(enabled=True, port=free_port(), max_commands_per_s=5))
    server.open()
    try:
        send(server.port, *[osc("/loco/control/calibrate")] * 30)
        got = poll_until(server, 30)
    finally:
        server.close()
    assert 5 <= len(got) <= 6 and server.dropped["rate_limited"] == 30 - len(got)


def test_a_rate_below_one_per_second_still_lets_a_command_through() -> None:
    server = ControlServer(ControlConfig(enabled=True, port=free_port(), max_commands_per_s=0.5))
    server.open()
    try:
        send(server.port, osc("/loco/control/calibrate"), osc("/loco/control/calibrate"))
        got = poll_until(server, 2)
    finally:
        server.close()
    assert len(got) == 1 and server.dropped["rate_limited"] == 1  # one now, the next in 2 s


def test_an_ipv4_sender_on_a_dual_stack_socket_is_checked_as_ipv4() -> None:
    server = ControlServer(ControlConfig(enabled=True, port=free_port(), allow=["127.0.0.1"]))
    assert server._check(osc("/loco/control/calibrate"), "::ffff:127.0.0.1") is not None  # bind "::"
    assert server._check(osc("/loco/control/calibrate"), "::ffff:10.0.0.1") is None


def test_an_address_not_on_this_machine_yet_is_tried_again_and_a_taken_port_is_an_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    server = ControlServer(ControlConfig(enabled=True, bind="192.0.2.77", port=free_port()))
    server.open()  # the Wi-Fi is not up yet: no error, nothing bound
    assert server.poll() == [] and server.bind_attempts == 1
    monkeypatch.setattr(control, "BIND_RETRY_S", 0.0)
    server._bind_retry_at = 0.0
    server.poll()
    assert server.bind_attempts == 2  # tried again from poll()
    server.close()
    taken = ControlServer(ControlConfig(enabled=True, port=free_port()))
    taken.open()
    try:
        with pytest.raises(ConfigError, match="cannot listen there"):
            ControlServer(ControlConfig(enabled=True, port=taken.port)).open()
    finally:
        taken.close()


def test_an_address_family_this_machine_lacks_is_a_config_error_naming_the_bind(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """control.bind = "::1" on a Pi booted with ipv6.disable=1: socket() itself fails (EAFNOSUPPORT)."""
    import errno

    real = socket.socket

    def no_ipv6(family: int = socket.AF_INET, *args: object) -> socket.socket:
        if family == socket.AF_INET6:
            raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")
        return real(family, *args)

    monkeypatch.setattr(control.socket, "socket", no_ipv6)
    with pytest.raises(ConfigError, match=r"control.bind/port = ::1:\d+: cannot listen there: Address fam"):
        ControlServer(ControlConfig(enabled=True, bind="::1", allow=["::1"], port=free_port())).open()


def test_control_module_cannot_run_anything() -> None:
    """Nothing received may reach a shell or an interpreter: the module imports no process/exec machinery."""
    tree = ast.parse(Path(__file__).resolve().parents[2].joinpath("edge/control.py").read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)
                for a in (n.names if isinstance(n, ast.Import) else [ast.alias(n.module or "")])}  # fmt: skip
    assert not imported & {"os", "subprocess", "shlex", "pty", "importlib", "pickle"}
    calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert not calls & {"eval", "exec", "compile", "__import__", "open"}


def test_run_loop_calibrates_and_switches_recording_takes_on_command(tmp_path: Path,
                                                                     caplog: pytest.LogCaptureFixture) -> None:  # fmt: skip
    port = free_port()
    cfg = load_config(None, [f"control.port={port}", "control.enabled=true", "source.speed=4",
                             f'record.dir="{tmp_path}"', "run.duration_s=19"])  # fmt: skip
    outputs = build_outputs(cfg)
    source = open_source(cfg.source.url, cfg)

    def operator() -> None:
        # stop the first take once it has frames (a fixed sleep raced the model's start on a loaded box)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            take = outputs.recording.active if outputs.recording else None
            if take is not None and take.frames_written > 0:
                break
            time.sleep(0.02)
        send(port, osc("/loco/control/record/stop"))
        time.sleep(0.5)
        send(port, osc("/loco/control/record/start", "second"), osc("/loco/control/calibrate"))

    t = threading.Thread(target=operator)
    t.start()
    try:
        with caplog.at_level("INFO", logger="edge.orientation"):
            stats = run(cfg, source, outputs)
    finally:
        t.join()
        outputs.close()
    assert stats.frames_out > 300
    calibrations = [r for r in caplog.records if r.getMessage().startswith("standing calibration")]
    assert len(calibrations) == 1  # the command's: the bundled walk never stands quiet long enough for the auto one
    takes = outputs.recording.takes if outputs.recording else []
    assert [p.name for p in takes][1:] == ["second.bvh"] and len(takes) == 2
    for take in takes:
        text = take.read_text()
        frames = int(text.split("Frames:")[1].split()[0])
        assert frames > 0 and len(text.split("Frame Time:")[1].strip().splitlines()) - 1 >= frames
    assert (tmp_path / "second.png").is_file()
