"""Config tree: defaults, TOML overrides, CLI overrides, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.config import EdgeConfig, load_config
from edge.errors import ConfigError


def test_load_config_defaults_run_bundled_recording() -> None:
    cfg = load_config()
    assert cfg == EdgeConfig() and cfg.source.url == "" and cfg.window.rate_hz == 30.0


def test_load_config_toml_and_overrides(tmp_path: Path) -> None:
    p = tmp_path / "edge.toml"
    p.write_text('[window]\nrate_hz = 25\n[osc]\nhost = "10.0.0.2"\n', encoding="utf-8")
    cfg = load_config(p, ["window.window_frames=30", "source.url=replay:/tmp/x.txt", "osc.telemetry=true"])
    assert cfg.window.rate_hz == 25.0 and isinstance(cfg.window.rate_hz, float)
    assert cfg.window.window_frames == 30 and cfg.osc.host == "10.0.0.2" and cfg.osc.telemetry is True
    assert cfg.source.url == "replay:/tmp/x.txt"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[window]\nrate = 30\n", r"edge.toml: unknown key window.rate \(known:"),
        ("[nope]\nx = 1\n", r"unknown section \[nope\]"),
        ("[window]\nrate_hz = \"fast\"\n", r"window.rate_hz = 'fast': expected a float"),
        ("[window]\nrate_hz = -3\n", r"window.rate_hz = -3.0: expected 0 < rate <= 200"),
        ("[window\n", r"edge.toml: .*line 1"),
        ("[osc]\ntelemetry = 1\n", r"osc.telemetry = 1: expected true or false"),
        ("[osc]\nport = true\n", r"osc.port = True: expected an integer"),
        ("[source]\nudp_rate_hz = nan\n", r"source.udp_rate_hz = nan: expected a finite number"),
        ("[source]\nudp_rate_hz = 0\n", r"source.udp_rate_hz = 0.0: expected 0 < Hz <= 1000"),
        ("[run]\nduration_s = -5\n", r"run.duration_s = -5.0: expected >= 0"),
        ("[run]\nlog_level = \"loud\"\n", r"run.log_level = 'loud': expected DEBUG / INFO"),
        ("[serial]\nread_chunk_bytes = 0\n", r"serial.read_chunk_bytes = 0: expected > 0"),
        ("[orientation]\nstance_gyro_dps = -1\n", r"orientation.stance_gyro_dps = -1.0: expected > 0"),
        ("[control]\nallow = [1]\n", r"control.allow\[0\] = 1: expected a str"),
    ],
)
def test_load_config_bad_file_names_key_value_and_expectation(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "edge.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=match):
        load_config(p)


def test_a_config_file_that_is_not_utf8_names_its_line(tmp_path: Path) -> None:
    p = tmp_path / "edge.toml"
    p.write_bytes(b"[run]\n# 20\xb0C in the backpack\nduration_s = 5\n")  # Latin-1 degree sign
    with pytest.raises(ConfigError, match=r"edge.toml:2: not UTF-8 \(byte 0xb0\)"):
        load_config(p)


def test_a_bare_number_on_the_command_line_is_text_for_a_text_key() -> None:
    assert load_config(None, ["record.dir=2024", "run.log_level=debug"]).record.dir == "2024"


def test_load_config_bad_override_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_config(None, ["rate_hz=3"])
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path / "missing.toml")


@pytest.mark.parametrize(("text", "expected"), [
    ("192.168.1.30", ("192.168.1.30", 9000)), ("pc.local:9001", ("pc.local", 9001)), ("::1", ("::1", 9000)),
    ("[::1]:9002", ("::1", 9002)), ("[fe80::1%wlan0]", ("fe80::1%wlan0", 9000)),
])  # fmt: skip
def test_command_line_hosts_take_ipv6_with_or_without_a_port(text: str, expected: tuple[str, int]) -> None:
    from edge.run import _host_port

    assert _host_port(text, 9000, "--vrchat") == expected


@pytest.mark.parametrize("text", ["[::1", "[::1]9000", "host:0", "host:x", ":9000"])
def test_command_line_hosts_that_are_not_host_port_are_config_errors(text: str) -> None:
    from edge.run import _host_port

    with pytest.raises(ConfigError, match=r"expected HOST:PORT \(or \[IPv6\]:PORT\)"):
        _host_port(text, 9000, "--osc")


@pytest.mark.parametrize("section", ["osc", "vrchat", "vmc"])
@pytest.mark.parametrize("host", ["127.0.0.1:9000", "pc.local:9001", "[::1]", "[::1]:9000", " 10.0.0.2"])
def test_an_output_host_with_a_port_brackets_or_spaces_is_a_config_error(section: str, host: str) -> None:
    """The port is its own key: "HOST:PORT" passed validation and then never resolved (no output at all)."""
    with pytest.raises(ConfigError, match=rf"{section}.host = .*: expected a host name or IP address"):
        load_config(None, [f'{section}.host="{host}"'])


@pytest.mark.parametrize("host", ["", "127.0.0.1", "pc.local", "::1", "fe80::1%wlan0", "192.168.4.255"])
def test_output_hosts_take_names_and_ip_addresses_ipv6_included(host: str) -> None:
    cfg = load_config(None, [f'osc.host="{host}"', f'vrchat.host="{host}"', f'vmc.host="{host}"'])
    assert cfg.osc.host == cfg.vrchat.host == cfg.vmc.host == host


def test_recording_that_waits_for_a_command_needs_the_control_input(tmp_path: Path) -> None:
    """record.autostart = false waits for /loco/control/record/start: with control off, nothing records."""
    p = tmp_path / "edge.toml"
    p.write_text('[record]\ndir = "takes"\nautostart = false\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"edge.toml: config record.autostart = False: .*control.enabled"):
        load_config(p)
    with pytest.raises(ConfigError, match=r"override 'record.autostart=false': .*control.enabled"):
        load_config(None, ["record.dir=takes", "record.autostart=false"])
    cfg = load_config(p, ["control.enabled=true"])  # order of the overrides does not matter
    assert cfg.record.autostart is False and cfg.control.enabled is True
    assert load_config(None, ["record.autostart=false", "control.enabled=true"]).control.enabled


@pytest.mark.parametrize(("text", "match"), [
    ("window = 30\n", r"edge.toml: \[window\] is a section: expected a \[window\] table of keys, not window"),
    ("rate_hz = 30\n[window]\n", r"edge.toml: key rate_hz = 30 is outside any \[section\] \(sections:"),
])  # fmt: skip
def test_a_value_where_a_section_belongs_is_named_as_such(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "edge.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=match):
        load_config(p)
