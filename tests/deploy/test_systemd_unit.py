"""deploy/step2motion-edge.service and deploy/99-insole-bridge.rules: the settings the box relies on."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "deploy" / "step2motion-edge.service"
RULES = REPO / "deploy" / "99-insole-bridge.rules"


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """systemd's unit syntax, minus line continuations (unused here): repeated keys keep every value."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        key, sep, value = line.partition("=")
        assert sep and current is not None, f"line {n}: not KEY=VALUE inside a section: {raw!r}"
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


@pytest.fixture(scope="module")
def unit() -> dict[str, dict[str, list[str]]]:
    return parse_unit(UNIT.read_text(encoding="utf-8"))


def _one(unit: dict[str, dict[str, list[str]]], section: str, key: str) -> str:
    values = unit[section].get(key, [])
    assert len(values) == 1, f"[{section}] {key}= set {len(values)} times"
    return values[0]


def test_notify_watchdog_and_restart_policy(unit: dict[str, dict[str, list[str]]]) -> None:
    assert _one(unit, "Service", "Type") == "notify"
    assert _one(unit, "Service", "NotifyAccess") == "main"
    assert _one(unit, "Service", "WatchdogSec") == "10"
    assert _one(unit, "Service", "Restart") in ("always", "on-failure")
    assert _one(unit, "Service", "RestartSec") == "2"
    assert "2" in _one(unit, "Service", "RestartPreventExitStatus").split()  # edge-run: config / model error
    assert 10 <= int(_one(unit, "Unit", "StartLimitIntervalSec")) <= 600
    assert 3 <= int(_one(unit, "Unit", "StartLimitBurst")) <= 50
    # edge-run shuts down cleanly on SIGINT (KeyboardInterrupt -> sinks closed) and then exits 130.
    assert _one(unit, "Service", "KillSignal") == "SIGINT"
    assert "130" in _one(unit, "Service", "SuccessExitStatus").split()
    assert _one(unit, "Install", "WantedBy") == "multi-user.target"


def test_runs_edge_run_as_the_unprivileged_service_user(unit: dict[str, dict[str, list[str]]]) -> None:
    assert _one(unit, "Service", "ExecStart") == (
        "/opt/step2motion/venv/bin/edge-run --config /etc/step2motion/edge.toml --quiet"
    )
    user, group = _one(unit, "Service", "User"), _one(unit, "Service", "Group")
    assert user == "step2motion" and user not in ("root", "0")
    assert group == "step2motion"
    assert set(_one(unit, "Service", "SupplementaryGroups").split()) >= {"dialout", "i2c"}


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("NoNewPrivileges", "yes"),
        ("ProtectSystem", "strict"),
        ("ReadWritePaths", "/var/lib/step2motion"),
        ("PrivateTmp", "yes"),
        ("ProtectHome", "yes"),
        ("ProtectKernelTunables", "yes"),
        ("ProtectKernelModules", "yes"),
        ("RestrictAddressFamilies", "AF_UNIX AF_INET AF_INET6"),
        ("DevicePolicy", "closed"),
        ("StandardOutput", "journal"),
        ("SyslogIdentifier", "step2motion-edge"),
        ("CapabilityBoundingSet", ""),
    ],
)
def test_hardening_setting(unit: dict[str, dict[str, list[str]]], key: str, value: str) -> None:
    assert _one(unit, "Service", key) == value


def test_device_access_is_the_bridge_and_i2c_classes_with_their_drivers_loaded(
    unit: dict[str, dict[str, list[str]]],
) -> None:
    assert set(unit["Service"]["DeviceAllow"]) == {"char-ttyACM rw", "char-i2c rw"}
    # char-* groups resolve only while their driver is loaded: the unit must load them before it starts.
    wants = " ".join(unit["Unit"]["Wants"]).split()
    after = " ".join(unit["Unit"]["After"]).split()
    for module in ("modprobe@cdc_acm.service", "modprobe@i2c_dev.service"):
        assert module in wants and module in after


def test_memory_cap_is_bounded(unit: dict[str, dict[str, list[str]]]) -> None:
    m = re.fullmatch(r"(\d+)([MG])", _one(unit, "Service", "MemoryMax"))
    assert m is not None
    megabytes = int(m[1]) * (1024 if m[2] == "G" else 1)
    assert 200 <= megabytes <= 1024  # above edge-run's ~100 MB peak, well under a small Pi's RAM


def _verifiable_copy(tmp_path: Path) -> Path:
    """The unit with ExecStart on an existing binary: verify checks that it exists, and /opt is not here."""
    text = UNIT.read_text(encoding="utf-8")
    text = re.sub(r"^ExecStart=\S+", "ExecStart=/bin/true", text, flags=re.MULTILINE)
    copy = tmp_path / UNIT.name
    copy.write_text(text, encoding="utf-8")
    return copy


def test_systemd_analyze_verify_is_clean(tmp_path: Path) -> None:
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip("systemd-analyze not installed")
    proc = subprocess.run([tool, "verify", str(_verifiable_copy(tmp_path))],
                          capture_output=True, text=True, timeout=60, check=False)  # fmt: skip
    # Unknown keys or bad values are only warnings (exit 0), so the output must be empty too.
    assert proc.returncode == 0 and proc.stdout + proc.stderr == "", proc.stdout + proc.stderr


def test_systemd_analyze_security_exposure_is_low(tmp_path: Path) -> None:
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip("systemd-analyze not installed")
    proc = subprocess.run([tool, "security", "--offline=yes", "--no-pager", str(_verifiable_copy(tmp_path))],
                          capture_output=True, text=True, timeout=60, check=False)  # fmt: skip
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d)", proc.stdout + proc.stderr)
    if m is None:
        pytest.skip(f"systemd-analyze security --offline unsupported here: {proc.stderr.strip()[:200]}")
    assert float(m[1]) <= 2.5  # 0 = fully locked down, 10 = none; a dropped sandbox setting shows up here


# KEY or KEY{attr}, an operator, a quoted value: the whole of udev's rule syntax that these lines use.
_UDEV_PAIR = re.compile(r'([A-Z_]+(?:\{[A-Za-z_]+\})?)(==|!=|\+=|:=|=)"([^"]*)"')


def _udev_rules(text: str) -> list[dict[str, tuple[str, str]]]:
    rules = []
    for line in text.splitlines():
        body = line.lstrip("#").strip() if line.startswith("#SUBSYSTEM") else line.strip()
        if not body or body.startswith("#"):
            continue
        pairs = [p.strip() for p in body.split(", ")]
        matches = [_UDEV_PAIR.fullmatch(p) for p in pairs]
        assert all(matches), f'not udev KEY op "value" pairs: {line!r}'
        rule = {m[1]: (m[2], m[3]) for m in matches if m}
        rule["_commented"] = ("", str(line.startswith("#")))
        rules.append(rule)
    return rules


def test_udev_rule_names_the_pico_bridge_for_the_service() -> None:
    rules = _udev_rules(RULES.read_text(encoding="utf-8"))
    active = [r for r in rules if r["_commented"][1] == "False"]
    assert len(active) == 1
    rule = active[0]
    assert rule["SUBSYSTEM"] == ("==", "tty")
    assert rule["ATTRS{idVendor}"] == ("==", "2e8a") and rule["ATTRS{idProduct}"] == ("==", "0005")
    assert rule["SYMLINK"] == ("+=", "insole-bridge")
    assert rule["MODE"] == ("=", "0660") and rule["GROUP"] == ("=", "dialout")
    assert rule["TAG"] == ("+=", "systemd")
    # The names the rest of the deploy relies on: the unit's group, setup.sh's config, the example.
    unit = parse_unit(UNIT.read_text(encoding="utf-8"))
    assert rule["GROUP"][1] in _one(unit, "Service", "SupplementaryGroups").split()
    assert "serial:/dev/insole-bridge" in (REPO / "deploy/setup.sh").read_text(encoding="utf-8")
    assert "serial:/dev/insole-bridge" in (REPO / "deploy/edge.example.toml").read_text(encoding="utf-8")


def test_udev_rule_has_the_gpio_uart_alternative_commented_out() -> None:
    rules = _udev_rules(RULES.read_text(encoding="utf-8"))
    uart = [r for r in rules if r.get("KERNEL") == ("==", "ttyAMA0")]
    assert len(uart) == 1 and uart[0]["_commented"][1] == "True"
    assert uart[0]["SYMLINK"] == ("+=", "insole-bridge")
