#!/usr/bin/env bash
# Set up hybridnav on a fresh machine, then run the demo or the test suite.
#
#   ./bootstrap.sh demo [OUT]        set up, then `hybridnav demo [OUT]`
#   ./bootstrap.sh test [PYTEST...]  set up (plus Chromium), ruff check and format, then the
#                                    whole test suite
#
# Set-up: the Debian libraries the wheels need (open3d links libusb-1.0 and
# libGL/libEGL) via apt-get (with sudo when not root), a virtual environment in
# .venv (python3 -m venv, Python >= 3.11), and `pip install -e .[test]`.  Every
# step is skipped when already done: pip runs again only when pyproject.toml or
# setup.py changed (a stamp in .venv keyed on their hash), apt-get only for what
# is missing, so a second run takes a second or two.
set -euo pipefail

cd "$(dirname "$0")"
ROOT=$(pwd)
VENV="$ROOT/.venv"

usage() {
    echo "usage: $0 demo [OUT] | $0 test [PYTEST-ARGS...]" >&2
    exit 2
}

say() { echo "bootstrap: $*" >&2; }
die() { echo "bootstrap: error: $*" >&2; exit 1; }

# Shared libraries that wheels load at import time (soname:Debian package).
LIBRARIES=(
    "libusb-1.0.so.0:libusb-1.0-0"
    "libGL.so.1:libgl1"
    "libEGL.so.1:libegl1"
    "libX11.so.6:libx11-6"
    "libgomp.so.1:libgomp1"
)

apt_install() {
    # apt_install PACKAGE... : install Debian packages, as root or through sudo.
    local runner=()
    if [ "$(id -u)" -ne 0 ]; then
        if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
            runner=(sudo)
        else
            die "missing system packages: $*. Install them as root: apt-get install $*"
        fi
    fi
    command -v apt-get >/dev/null 2>&1 ||
        die "missing system packages: $* (Debian names; no apt-get here: install their equivalents)"
    say "installing system packages: $*"
    "${runner[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq ||
        die "apt-get update failed; install by hand: $*"
    "${runner[@]}" env DEBIAN_FRONTEND=noninteractive \
        apt-get install -y -qq --no-install-recommends "$@" >/dev/null ||
        die "apt-get install failed; install by hand: $*"
}

system_packages() {
    # system_packages WITH_BROWSER : install missing libraries (and Chromium for the tests).
    local missing=() entry known
    known=$({ command -v ldconfig >/dev/null && ldconfig -p || /sbin/ldconfig -p; } 2>/dev/null || true)
    for entry in "${LIBRARIES[@]}"; do
        grep -qF "${entry%%:*} " <<<"$known" || missing+=("${entry#*:}")
    done
    if [ "$1" = yes ] && ! command -v chromium >/dev/null 2>&1 &&
        ! command -v chromium-browser >/dev/null 2>&1; then
        missing+=(chromium)
    fi
    if ! python3 -c 'import ensurepip, venv' >/dev/null 2>&1; then
        missing+=(python3-venv)
    fi
    if [ ${#missing[@]} -gt 0 ]; then
        apt_install "${missing[@]}"
    fi
}

python_env() {
    command -v python3 >/dev/null 2>&1 || die "python3 not found: install Python 3.11 or newer"
    python3 -c 'import sys; sys.exit(sys.version_info < (3, 11))' ||
        die "python3 is $(python3 -V 2>&1 | cut -d' ' -f2); hybridnav needs Python 3.11 or newer"
    if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c '' >/dev/null 2>&1; then
        say "creating $VENV"
        rm -rf "$VENV"
        python3 -m venv "$VENV"
    fi
    local stamp
    stamp="$VENV/.installed-$(cat pyproject.toml setup.py | sha256sum | cut -c1-16)"
    if [ ! -f "$stamp" ]; then
        say "installing hybridnav and its test extras into .venv (first run: several minutes)"
        "$VENV/bin/python" -m pip install -q --disable-pip-version-check -e ".[test]"
        "$VENV/bin/python" -c 'import open3d, cv2, gtsam' ||
            die "the installed packages do not import (a missing system library? see above)"
        rm -f "$VENV"/.installed-*
        touch "$stamp"
    fi
}

[ $# -ge 1 ] || usage
command=$1
shift
case "$command" in
    demo)
        system_packages no
        python_env
        exec "$VENV/bin/hybridnav" demo "$@"
        ;;
    test)
        system_packages yes
        python_env
        # Lint and format are part of the test command (the import direction is a test).
        "$VENV/bin/ruff" check --quiet . || die "ruff check found problems (see above)"
        "$VENV/bin/ruff" format --check --quiet . || die "ruff format: files need formatting"
        exec "$VENV/bin/python" -m pytest "$@"
        ;;
    *) usage ;;
esac
