#!/usr/bin/env bash
# Test the Debian package on this machine as an operator would use it: check it with lintian
# (no error but those packaging/debian/lintian-overrides accepts, with their reasons),
# install it with apt, run the installed gradientd (--version, check-config of the installed
# config, the daemon itself for a moment), verify the installed unit with systemd-analyze,
# enable it, then purge it and check that nothing of it is left. Needs root (apt-get, dpkg)
# and lintian (scripts/install-system-deps.sh installs both).
#
# Usage: scripts/test-deb.sh [DEB]   (default: build one with scripts/build-deb.sh)
# Refuses to run where gradientd is already installed as a package (it would remove it).
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."
step() { echo "test-deb: $*"; }
fail() { echo "test-deb: FAILED: $*" >&2; exit 1; }

[ "$(id -u)" = 0 ] || { echo "test-deb: needs root (apt-get install/purge)" >&2; exit 77; }
command -v lintian >/dev/null || { echo "test-deb: lintian not found (apt-get install lintian)" >&2; exit 69; }
if dpkg-query -W -f='${Status}' gradientd 2>/dev/null | grep -q "install ok installed"; then
	echo "test-deb: gradientd is installed as a package here already; not touching it" >&2
	exit 75
fi
DEB=${1:-}
if [ -z "$DEB" ]; then
	DEB=$(scripts/build-deb.sh "$(mktemp -d)" | tail -n 1)
fi
DEB=$(readlink -f "$DEB")
VERSION=$(dpkg-deb -f "$DEB" Version)   # 0.1.0-1+deb12: gradientd 0.1.0
UPSTREAM=${VERSION%-*}

step "lintian $(basename "$DEB") (any error fails; overrides only as packaging/debian/lintian-overrides gives them)"
# The verdict is read from the tags: with --show-overrides (O: lines, to count them),
# lintian's own --fail-on counts the overridden errors too. Exit 1 is lintian failing to run.
lintian_out=$(lintian --fail-on none --show-overrides "$DEB" 2>&1) || fail "lintian did not run"
count() { grep -c "^$1: " <<<"$lintian_out" || true; }
echo "  $(count E) errors, $(count W) warnings, $(count O) overridden (the venv in /opt)"
grep "^[EW]: " <<<"$lintian_out" | sed 's/^/  /' || true
[ "$(count E)" = 0 ] || fail "lintian: $(count E) errors (above)"

# What the package may touch, before: the same list must come back after the purge.
WATCH="/opt /etc /usr/bin /usr/lib/systemd /usr/share/gradientd /usr/share/doc/gradientd /var/lib/systemd
	/usr/share/man/man1 /usr/share/lintian/overrides"
snapshot() {
	# shellcheck disable=SC2086
	{ find $WATCH -xdev \( -path /etc/ld.so.cache -o -path '/var/lib/systemd/*timer*' \) -prune \
		-o -print 2>/dev/null || true; } | sort
}
before=$(mktemp)
after=$(mktemp)
# apt-get waits up to 10 min for another apt or dpkg's lock (unattended-upgrades on a
# freshly booted box) instead of failing at once, as scripts/install-system-deps.sh does
LOCK_WAIT=(-o DPkg::Lock::Timeout=600)
cleanup() {
	local rc=$?
	rm -f "$before" "$after"
	if [ -n "${pid:-}" ] && kill -0 "$pid" 2>/dev/null; then kill -KILL "$pid" || true; fi
	if dpkg -s gradientd >/dev/null 2>&1; then
		apt-get "${LOCK_WAIT[@]}" purge -y -q gradientd >/dev/null 2>&1 || true
	fi
	exit $rc
}
trap cleanup EXIT
snapshot >"$before"

step "apt-get install $DEB ..."
DEBIAN_FRONTEND=noninteractive apt-get "${LOCK_WAIT[@]}" install -y -q --no-install-recommends "$DEB" >/dev/null \
	|| fail "apt-get install"

step "installed gradientd --version"
got=$(/usr/bin/gradientd --version)
[ "$got" = "gradientd $UPSTREAM" ] || fail "--version said '$got', expected 'gradientd $UPSTREAM'"
echo "  $got"

step "bytecode compiled on install (postinst), none shipped"
ls /opt/gradientd/lib/python3.*/site-packages/gradientd/__pycache__/__init__.*.pyc >/dev/null 2>&1 \
	|| fail "no bytecode of gradientd after the install"
if dpkg-query -L gradientd | grep -q '\.pyc$'; then fail "the package ships bytecode"; fi

step "gradientd check-config (the installed /etc/gradientd/gradientd.yaml)"
(cd / && env -u GRADIENTD_CONFIG /usr/bin/gradientd check-config) | sed 's/^/  /' \
	|| fail "check-config of the installed config"
grep -q "AS INSTALLED THIS IS AN EXAMPLE" /etc/gradientd/gradientd.yaml || fail "config header"
# every bundled config, the real cars' on opendbc's DBC files included (the package pulls
# gradientd[cars]): one verdict line each
step "gradientd check-config of every bundled config"
(cd / && /usr/bin/gradientd check-config \
	$(/opt/gradientd/bin/python -B -c 'from gradientd import bundled; print(" ".join("gradientd:" + n for n in bundled.bundled_configs()))')) \
	| sed 's/^/  /' || fail "check-config of the bundled configs"
dpkg-query -W -f='${Conffiles}\n' gradientd | grep -q /etc/gradientd/gradientd.yaml \
	|| fail "/etc/gradientd/gradientd.yaml is not a conffile"

step "the installed daemon starts and stops (python-can's virtual bus)"
log=$(mktemp)
(cd / && exec env -u GRADIENTD_CONFIG /usr/bin/gradientd run --interface virtual \
	--channel test-deb --metrics-port 0 >/dev/null 2>"$log") &
pid=$!  # the daemon itself (exec), so that SIGTERM reaches it
for _ in $(seq 100); do grep -q "metrics on " "$log" && break; sleep 0.1; done
grep -q "metrics on " "$log" || { cat "$log"; fail "the daemon did not come up"; }
kill -TERM "$pid"
wait "$pid" || { cat "$log"; fail "the daemon did not exit 0 on SIGTERM"; }
rm -f "$log"

step "systemd-analyze verify /usr/lib/systemd/system/gradientd.service"
out=$(systemd-analyze verify --man=no /usr/lib/systemd/system/gradientd.service 2>&1) \
	|| fail "verify: $out"
[ -z "$out" ] || fail "verify warned: $out"
# Documentation=man:gradientd(1) resolves (verify --man=yes runs man on it), where this
# system keeps man pages (Docker images often tell dpkg to drop them).
if [ -e /usr/share/man/man1/gradientd.1.gz ] && command -v man >/dev/null; then
	out=$(systemd-analyze verify --man=yes /usr/lib/systemd/system/gradientd.service 2>&1) \
		|| fail "verify --man=yes: $out"
	[ -z "$out" ] || fail "verify --man=yes warned: $out"
	echo "  Documentation=: man:gradientd(1) found"
fi
grep -q '^ExecStart=/usr/bin/gradientd ' /usr/lib/systemd/system/gradientd.service \
	|| fail "ExecStart is not /usr/bin/gradientd"
score=$(systemd-analyze security --offline=true --no-pager /usr/lib/systemd/system/gradientd.service 2>&1 |
	sed -n 's/.*Overall exposure level.*: \([0-9.]*\) .*/\1/p')
echo "  OK (no warnings); exposure $score"

step "systemctl enable gradientd (enablement symlinks)"
systemctl enable gradientd.service >/dev/null 2>&1 || true
[ -L /etc/systemd/system/multi-user.target.wants/gradientd.service ] || fail "enable made no symlink"

step "apt-get purge gradientd ..."
DEBIAN_FRONTEND=noninteractive apt-get "${LOCK_WAIT[@]}" purge -y -q gradientd >/dev/null || fail "apt-get purge"
snapshot >"$after"
if ! diff -u "$before" "$after" >/dev/null; then
	diff -u "$before" "$after" | grep '^[+-]/' >&2 || true
	fail "the purge left these behind (+) or removed these (-)"
fi
for p in /opt/gradientd /etc/gradientd /usr/bin/gradientd /usr/share/gradientd; do
	[ ! -e "$p" ] || fail "$p is still there"
done
step "OK: installed, ran, verified, purged without a trace ($(basename "$DEB"))"
