#!/usr/bin/env bash
# One-command set-up of the Step2Motion Edge backpack box (Raspberry Pi OS Bookworm, aarch64).
#
#   sudo deploy/setup.sh                          # install / update on the Pi (idempotent: rerun after git pull)
#   deploy/setup.sh --root /tmp/fake --skip-venv  # install into a fake root; privileged commands are only logged
#   deploy/setup.sh --dry-run                     # print what would be done, write nothing
#
# Never overwrites /etc/step2motion/edge.toml once it exists. See deploy/README.md.
set -euo pipefail

readonly SERVICE_USER=step2motion
readonly UNIT=step2motion-edge.service
readonly PREFIX=/opt/step2motion
readonly VENV=$PREFIX/venv
readonly STATE_DIR=/var/lib/step2motion
readonly CONFIG=/etc/step2motion/edge.toml
# python3-venv: the venv itself (Debian splits ensurepip out of python3).
# python3-dev: headers for a C extension built from an sdist when no aarch64 wheel matches (imufusion).
# libopenblas0: piwheels' numpy builds (Raspberry Pi OS' pip.conf adds piwheels) link against it; PyPI's
#   manylinux wheels bundle their own, so it is only a safety net. onnxruntime's aarch64 wheel is self-contained.
# i2c-tools: i2cdetect for checking wiring, and its package creates the `i2c` group the unit asks for.
readonly APT_PACKAGES=(python3-venv python3-dev libopenblas0 i2c-tools)

ROOT=""
DRY_RUN=0
SKIP_VENV=0
SOURCE_DIR=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

usage() {
    cat <<EOF
Usage: $(basename "$0") [--root DIR] [--dry-run] [--skip-venv] [--source-dir DIR] [--help]

Installs Step2Motion Edge as the systemd service $UNIT.

  --root DIR        install into DIR as a fake root: every written path is prefixed by DIR, and apt-get,
                    raspi-config, useradd/usermod, chown, udevadm and systemctl are only logged
                    ("would run: ...", also appended to DIR/var/log/step2motion-setup.log)
  --dry-run         print every action, write and run nothing
  --skip-venv       do not create the venv nor pip-install (fast fake-root tests)
  --source-dir DIR  the checkout to install from (default: $SOURCE_DIR)
  --help            this text
EOF
}

while (($#)); do
    case $1 in
        --root) ROOT=$(realpath -m "${2:?--root needs a directory}"); shift 2 ;;
        --dry-run) DRY_RUN=1; shift ;;
        --skip-venv) SKIP_VENV=1; shift ;;
        --source-dir) SOURCE_DIR=$(realpath -m "${2:?--source-dir needs a directory}"); shift 2 ;;
        -h | --help) usage; exit 0 ;;
        *) echo "setup.sh: unknown argument: $1 (see --help)" >&2; exit 2 ;;
    esac
done

LOG_FILE=""
[[ -n $ROOT && $DRY_RUN == 0 ]] && LOG_FILE=$ROOT/var/log/step2motion-setup.log

say() {
    echo "setup.sh: $*"
    if [[ -n $LOG_FILE ]]; then
        mkdir -p "$(dirname "$LOG_FILE")"
        echo "$*" >>"$LOG_FILE"
    fi
}

# A system-changing command: executed only on a real install; in --root / --dry-run mode it is logged.
priv() {
    if [[ -n $ROOT || $DRY_RUN == 1 ]]; then
        say "would run: $*"
    else
        say "run: $*"
        "$@"
    fi
}

# A file-system change inside the (possibly fake) root: skipped, but printed, with --dry-run.
write() {
    if ((DRY_RUN)); then
        say "would: $*"
    else
        "$@"
    fi
}

install_file() {  # MODE SRC DEST (DEST without the root prefix)
    say "install $2 -> $ROOT$3 (mode $1)"
    write install -D -m "$1" "$2" "$ROOT$3"
}

make_dir() {  # MODE DIR
    write install -d -m "$1" "$ROOT$2"
}

check_source() {
    local f
    for f in pyproject.toml deploy/edge.example.toml deploy/$UNIT deploy/99-insole-bridge.rules \
        deploy/README.md models/default/manifest.json; do
        [[ -f $SOURCE_DIR/$f ]] || { echo "setup.sh: $SOURCE_DIR is not a Step2Motion checkout ($f missing)" >&2; exit 2; }
    done
    if [[ -z $ROOT && $DRY_RUN == 0 && $EUID -ne 0 ]]; then
        echo "setup.sh: a real install needs root: sudo $0 (or use --root DIR / --dry-run)" >&2
        exit 1
    fi
}

install_packages() {
    priv apt-get update
    priv env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${APT_PACKAGES[@]}"
}

# raspi-config's non-interactive mode rather than editing /boot/firmware/config.txt by hand: besides
# enable_uart / dtparam=i2c_arm it also removes the serial console from cmdline.txt (or it would fight the
# bridge for the UART), loads i2c-dev, and knows each Pi model's UART quirks. 0 = enable, 1 = disable.
enable_interfaces() {
    if [[ -z $ROOT && $DRY_RUN == 0 ]] && ! command -v raspi-config >/dev/null; then
        say "raspi-config not found (not Raspberry Pi OS?): enable I2C and the UART yourself"
        return
    fi
    priv raspi-config nonint do_i2c 0
    priv raspi-config nonint do_serial_hw 0
    priv raspi-config nonint do_serial_cons 1
}

create_user() {
    local groups=() g
    for g in dialout i2c gpio; do  # only those the system has (gpio is Raspberry Pi OS only)
        getent group "$g" >/dev/null && groups+=("$g")
    done
    if id -u "$SERVICE_USER" >/dev/null 2>&1; then
        say "user $SERVICE_USER exists"
    else
        priv useradd --system --user-group --home-dir "$STATE_DIR" --no-create-home \
            --shell /usr/sbin/nologin "$SERVICE_USER"
    fi
    if ((${#groups[@]})); then
        priv usermod -a -G "$(IFS=,; echo "${groups[*]}")" "$SERVICE_USER"
    fi
}

make_dirs() {
    make_dir 0755 "$PREFIX"
    make_dir 0755 /etc/step2motion
    make_dir 0750 "$STATE_DIR"
    make_dir 0750 "$STATE_DIR/recordings"
    priv chown "$SERVICE_USER:$SERVICE_USER" "$ROOT$STATE_DIR" "$ROOT$STATE_DIR/recordings"
}

install_venv() {
    if ((SKIP_VENV)); then
        say "skipping the venv and pip install (--skip-venv)"
        return
    fi
    if [[ ! -x $ROOT$VENV/bin/python ]]; then
        say "create venv $ROOT$VENV"
        write python3 -m venv "$ROOT$VENV"
    fi
    # Non-editable: the service must not depend on the checkout staying where it is. pip rebuilds a local
    # directory on every run, so rerunning after `git pull` is the update path.
    say "pip install $SOURCE_DIR"
    write "$ROOT$VENV/bin/pip" install --no-cache-dir --disable-pip-version-check "$SOURCE_DIR"
}

# The model is not package data (it lives at the repo root), so a non-editable install needs its own copy.
# The README is the unit's Documentation=.
install_data() {
    local f
    for f in "$SOURCE_DIR"/models/default/*; do
        install_file 0644 "$f" "$PREFIX/models/default/$(basename "$f")"
    done
    install_file 0644 "$SOURCE_DIR/deploy/README.md" "$PREFIX/README.md"
}

# A fresh config is the documented example with what a service install needs filled in: the bridge's udev
# symlink, the installed model (the repo-relative default does not exist here), recording into the state
# directory (in the field nobody starts a recording by hand) and retrying the bridge forever (the box may
# boot before the insoles' bridge is plugged in).
# Fails if the example no longer has those lines, rather than silently installing a config that cannot work.
render_config() {
    awk -v model="$PREFIX/models/default" -v recordings="$STATE_DIR/recordings" '
        /^\[/ { section = $1 }
        section == "[source]" && /^url = ""/ { sub(/""/, "\"serial:/dev/insole-bridge\""); n++ }
        section == "[model]" && /^dir = ""/ { sub(/""/, "\"" model "\""); n++ }
        section == "[record]" && /^dir = ""/ { sub(/""/, "\"" recordings "\""); n++ }
        section == "[run]" && /^open_retry_s = 0.0/ { sub(/0.0/, "-1.0"); n++ }
        { print }
        END { exit n == 4 ? 0 : 1 }
    ' "$SOURCE_DIR/deploy/edge.example.toml" || {
        echo "setup.sh: edge.example.toml lacks a [source] url, [model] dir, [record] dir or [run] open_retry_s line" >&2
        return 1
    }
}

install_config() {
    if [[ -e $ROOT$CONFIG ]]; then
        say "keeping the existing $ROOT$CONFIG"
        return
    fi
    say "install deploy/edge.example.toml (bridge + model paths filled in) -> $ROOT$CONFIG (mode 0644)"
    if ((DRY_RUN)); then
        render_config >/dev/null
        return
    fi
    render_config >"$ROOT$CONFIG.new" || { rm -f "$ROOT$CONFIG.new"; exit 1; }
    chmod 0644 "$ROOT$CONFIG.new"
    mv -f "$ROOT$CONFIG.new" "$ROOT$CONFIG"
}

check_config() {
    priv "$VENV/bin/edge-run" --check-config --config "$CONFIG"
}

install_udev_rule() {
    install_file 0644 "$SOURCE_DIR/deploy/99-insole-bridge.rules" /etc/udev/rules.d/99-insole-bridge.rules
    priv udevadm control --reload-rules
    priv udevadm trigger --subsystem-match=tty
}

# enable + restart rather than `enable --now`: on an update the running service must pick up the new code
# and unit; on a first install restart simply starts it.
install_unit() {
    install_file 0644 "$SOURCE_DIR/deploy/$UNIT" "/etc/systemd/system/$UNIT"
    priv systemctl daemon-reload
    priv systemctl enable "$UNIT"
    priv systemctl restart "$UNIT"
}

main() {
    check_source
    local mode=""
    ((DRY_RUN)) && mode=" (dry run: nothing is written)"
    say "installing from $SOURCE_DIR into ${ROOT:-/}$mode"
    install_packages
    enable_interfaces
    create_user
    make_dirs
    install_venv
    install_data
    install_config
    check_config  # before the unit is (re)started: a broken config stops here with edge-run's message
    install_udev_rule
    install_unit
    say "done; logs: journalctl -u $UNIT -f  (reboot once if the UART/I2C were just enabled)"
}

main
