#!/bin/sh
# Install the Debian packages the tests need, idempotently: apt runs only when one is missing.
#   user-mode-linux  a Linux kernel as a process, with the vcan/can modules (scripts/vcan-run)
#   kmod             modprobe/insmod for those modules
#   can-utils        candump, canplayer, cangen, cansend (HIL tests)
#   iproute2         ip link add ... type vcan
#   prometheus       the real Prometheus server of the end-to-end metrics test
#   systemd          systemd-analyze verify/security for the unit test
#   python3-venv     to create .venv
#   dpkg-dev         dpkg-shlibdeps (the package's library Depends) and strip (binutils), for
#                    scripts/build-deb.sh
#   lintian          the package's policy check in scripts/test-deb.sh
# Usage: scripts/install-system-deps.sh [--check]   (--check: only report, exit 1 if missing)
set -eu

PACKAGES="user-mode-linux kmod can-utils iproute2 prometheus systemd python3-venv procps dpkg-dev lintian"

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

# apt-get, waiting for another apt or dpkg (unattended-upgrades, apt-daily on a freshly
# booted box) to let go of its locks instead of failing at once. DPkg::Lock::Timeout makes
# apt wait for the dpkg lock; apt-get update takes the lists lock and the download the
# archives lock, which that option does not cover (apt 2.6), so those are retried here.
LOCK_WAIT_S=600
apt_get() {
	err=$(mktemp)
	deadline=$(($(date +%s) + LOCK_WAIT_S))
	while :; do
		if $SUDO apt-get -o DPkg::Lock::Timeout=$LOCK_WAIT_S "$@" 2>"$err"; then
			cat "$err" >&2
			rm -f "$err"
			return 0
		fi
		now=$(date +%s)
		if grep -q "Could not get lock" "$err" && [ "$now" -lt "$deadline" ]; then
			if [ $(((deadline - now) % 60)) -lt 5 ] || [ $((deadline - now)) -gt $((LOCK_WAIT_S - 5)) ]; then
				echo "install-system-deps: $(grep -m 1 "Could not get lock" "$err" | sed 's/^E: //');" \
					"waiting (at most $((deadline - now)) s more) ..."
			fi
			sleep 5
			continue
		fi
		cat "$err" >&2
		rm -f "$err"
		return 1
	done
}
apt_get update -q
# --no-install-recommends keeps prometheus from pulling in its node exporter and friends;
# shellcheck disable=SC2086
apt_get install -y -q --no-install-recommends $missing
echo "install-system-deps: done"
