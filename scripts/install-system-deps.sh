#!/bin/sh
# Install the Debian packages the tests need, idempotently: apt runs only when one is missing.
#   user-mode-linux  a Linux kernel as a process, with the vcan/can modules (scripts/vcan-run)
#   kmod             modprobe/insmod for those modules
#   can-utils        candump, canplayer, cangen, cansend (HIL tests)
#   iproute2         ip link add ... type vcan
#   prometheus       the real Prometheus server of the end-to-end metrics test
#   systemd          systemd-analyze verify/security for the unit test
#   python3-venv     to create .venv
# Usage: scripts/install-system-deps.sh [--check]   (--check: only report, exit 1 if missing)
set -eu

PACKAGES="user-mode-linux kmod can-utils iproute2 prometheus systemd python3-venv procps"

missing=""
for p in $PACKAGES; do
	if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
		missing="$missing $p"
	fi
done

if [ -z "$missing" ]; then
	echo "install-system-deps: all present ($PACKAGES)"
	exit 0
fi
if [ "${1:-}" = "--check" ]; then
	echo "install-system-deps: missing:$missing"
	exit 1
fi
if ! command -v apt-get >/dev/null 2>&1; then
	echo "install-system-deps: apt-get not found; install these yourself:$missing" >&2
	exit 69
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then
	if command -v sudo >/dev/null 2>&1; then
		SUDO="sudo"
	else
		echo "install-system-deps: need root (or sudo) to install:$missing" >&2
		exit 77
	fi
fi
echo "install-system-deps: installing:$missing"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
# --no-install-recommends keeps prometheus from pulling in its node exporter and friends;
# shellcheck disable=SC2086
$SUDO apt-get install -y -q --no-install-recommends $missing
echo "install-system-deps: done"
