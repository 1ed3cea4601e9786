#!/usr/bin/env bash
# Build the Debian package of gradientd: dist/gradientd_VERSION+RELEASE_ARCH.deb.
#
# What it installs (so that `apt install ./gradientd_*.deb && systemctl enable --now
# gradientd` is the whole install):
#   /opt/gradientd/                    a venv on Debian's python3.X with gradientd and its
#                                      dependencies (no pip, no compilers needed on the box);
#                                      its bytecode is compiled on install (postinst)
#   /usr/bin/gradientd                 -> /opt/gradientd/bin/gradientd
#   /usr/lib/systemd/system/gradientd.service   systemd/gradientd.service (DynamicUser)
#   /etc/gradientd/gradientd.yaml      conffile: the example car, marked as such, listen-only
#                                      where the daemon supports it (packaging/etc-config.py)
#   /usr/share/gradientd/              dashboards/, alerts/, networkd/ (systemd-networkd
#                                      examples for can0 and vcan0), configs/ (examples)
#   /usr/share/man/man1/gradientd.1.gz generated from `gradientd COMMAND --help`
#                                      (packaging/make-manpage.py)
#   /usr/share/doc/gradientd/          copyright (DEP-5: gradientd's and, generated, each
#                                      bundled distribution's: packaging/make-copyright.py),
#                                      changelog.Debian.gz (packaging/debian/changelog),
#                                      README.md
#   /usr/share/lintian/overrides/gradientd   what a venv in /opt brings, with the reasons
# Maintainer scripts: packaging/debian/ (not enabled on install; purge removes everything).
#
# One build is for one Debian release: the venv runs on the python3.X it was built with
# (its extension modules are built for that minor version), so Depends names exactly that
# python3.X and the version carries the release (0.1.0-1+deb12: Debian 12, python3.11;
# built on Debian 13, 0.1.0-1+deb13 with python3.13). Build on the release you install on.
# The Debian revision comes from packaging/debian/changelog, whose upstream version must be
# gradientd.__version__ (add an entry when that changes).
#
# Usage: scripts/build-deb.sh [OUTDIR]    (default dist/). Needs: python3 with venv
# (python3-venv), dpkg-dev (dpkg-shlibdeps, dpkg-parsechangelog; binutils' strip), network
# access to the Python package index (or its cache). GRADIENTD_DEB_PYTHON: another Debian
# python3.X to build with. Prints the path of the .deb on its last line.
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."
REPO=$PWD
OUT=$(readlink -f "${1:-dist}")
PY=${GRADIENTD_DEB_PYTHON:-/usr/bin/python3}   # Debian's interpreter (Depends)
# The build writes no bytecode anywhere (the package ships none: postinst compiles it).
export PYTHONDONTWRITEBYTECODE=1

step() { echo "build-deb: $*"; }
die() { echo "build-deb: $2" >&2; exit "$1"; }
for tool in dpkg-deb dpkg-shlibdeps dpkg-parsechangelog strip; do
	command -v "$tool" >/dev/null || die 69 "$tool not found (apt-get install dpkg-dev)"
done
"$PY" -c 'import ensurepip, venv' 2>/dev/null ||
	die 69 "$PY has no venv/ensurepip (apt-get install python3-venv)"

VERSION=$(sed -n 's/^__version__ = "\(.*\)"$/\1/p' gradientd/__init__.py)
[ -n "$VERSION" ] || die 65 "no __version__ in gradientd/__init__.py"
CHANGELOG=packaging/debian/changelog
DEBVERSION=$(dpkg-parsechangelog -l "$CHANGELOG" -S Version)
[ "${DEBVERSION%-*}" = "$VERSION" ] || die 65 "gradientd/__init__.py says $VERSION but the \
latest entry of $CHANGELOG is $DEBVERSION: add one for $VERSION (dch -c $CHANGELOG -v $VERSION-1)"
MAINTAINER=$(dpkg-parsechangelog -l "$CHANGELOG" -S Maintainer)
ARCH=$(dpkg --print-architecture)
PYVER=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')
# The venv is made with the versioned interpreter (/usr/bin/python3.11, not /usr/bin/python3,
# which a release upgrade points at another minor version), from the package Depends names.
PYX=$(readlink -f "$PY")
[ "$(basename "$PYX")" = "python$PYVER" ] || die 69 "$PY is $PYX, not a python$PYVER"
dpkg-query -S "$PYX" >/dev/null 2>&1 || die 69 "$PYX is not from a Debian package (Depends \
would name python$PYVER, which may not be that interpreter): build with Debian's python3"
# The release this build is for (see above): +deb12, +deb13 (+<id><version> elsewhere).
# shellcheck disable=SC1091
RELEASE=$(. /etc/os-release && case "$ID" in
	debian) echo "deb${VERSION_ID:-${VERSION_CODENAME:-unstable}}" ;;
	*) echo "$ID${VERSION_ID:-}" ;;
	esac)
# shellcheck disable=SC1091
CODENAME=$(. /etc/os-release && echo "${VERSION_CODENAME:-unstable}")
# shellcheck disable=SC1091
RELEASE_NAME=$(. /etc/os-release && case "$ID" in
	debian) echo "Debian ${VERSION_ID:-${VERSION_CODENAME:-unstable}} (${VERSION_CODENAME:-unstable})" ;;
	*) echo "${PRETTY_NAME:-$ID}" ;;
	esac)
PKGVERSION=$DEBVERSION+$RELEASE
# Reproducible dates (man page, changelog entry): the commit's, as Debian's tools do.
SOURCE_DATE_EPOCH=${SOURCE_DATE_EPOCH:-$(git log -1 --format=%ct 2>/dev/null || date +%s)}
export SOURCE_DATE_EPOCH

WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
# debian/<package>/ in a directory with a debian/control: where dpkg-shlibdeps expects it.
ROOT=$WORK/debian/gradientd
VENV=/opt/gradientd

# 1. The source as a clone has it (tracked and new files, not ignored): an in-tree
#    build/ of earlier builds must not leak into the wheel.
step "staging the source ..."
mkdir -p "$WORK/src"
if git -C "$REPO" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
	git -C "$REPO" ls-files -z --cached --others --exclude-standard |
		while IFS= read -r -d '' f; do [ -f "$f" ] && printf '%s\0' "$f"; done |
		tar -C "$REPO" --null -T - -cf - | tar -C "$WORK/src" -xf -
else
	cp -a "$REPO/." "$WORK/src/"
fi

# 2. The venv at its final path inside the package root, then made to believe it lives
#    in /opt/gradientd (shebangs, pyvenv.cfg): venvs are not relocatable otherwise.
step "creating the venv on python$PYVER, installing gradientd[cars] $VERSION and its dependencies (about a minute) ..."
"$PYX" -m venv "$ROOT$VENV"
# (this machine's pip config may warn about index folders it cannot see: not ours)
"$ROOT$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-compile \
	--no-warn-script-location "$WORK/src[cars]" 2> >(grep -v "^WARNING: Location" >&2)
"$ROOT$VENV/bin/python" -m pip uninstall --quiet --yes pip setuptools >/dev/null 2>&1 || true
rm -f "$ROOT$VENV"/bin/pip* "$ROOT$VENV"/bin/Activate.ps1 "$ROOT$VENV"/bin/activate*
grep -rlI --null "$ROOT$VENV" "$ROOT$VENV/bin" "$ROOT$VENV/pyvenv.cfg" |
	xargs -0 -r sed -i "s#$ROOT$VENV#$VENV#g"
if grep -rqI "$ROOT" "$ROOT$VENV/bin" "$ROOT$VENV/pyvenv.cfg"; then
	die 70 "the staging path is still in the venv"
fi

# 3. The venv's shared objects without their symbol tables (strip --strip-unneeded, as
#    dh_strip does: they are loaded, never linked against) and not executable. Not the
#    libraries auditwheel vendored into a wheel (numpy.libs/): patchelf rewrote their
#    program headers, and strip then misaligns their segments (numpy's import fails with
#    "libscipy_openblas64_...so: ELF load command address/offset not page-aligned"; tried,
#    binutils 2.40); the lintian overrides say so. Safe only if all still load: every
#    extension module that imported before must import after, and numpy must still compute
#    through its bundled BLAS (packaging/check-extensions.py).
step "stripping the shared objects ..."
sharedobjects() { find "$ROOT$VENV" -type f \( -name '*.so' -o -name '*.so.*' \) -print0; }
loads() { (cd / && "$ROOT$VENV/bin/python" "$REPO/packaging/check-extensions.py"); }
loads >"$WORK/loads-before" || die 70 "before strip: the check above failed"
sharedobjects | grep -zv '\.libs/[^/]*$' | xargs -0 -r strip --remove-section=.comment \
	--remove-section=.note --strip-unneeded
sharedobjects | xargs -0 -r chmod 0644
loads >"$WORK/loads-after" || die 70 "after strip: the check above failed"
diff -u "$WORK/loads-before" "$WORK/loads-after" >&2 ||
	die 70 "stripping changed what imports (above)"
step "  $(grep -c '^ok ' "$WORK/loads-after") extension modules import as before"
# (venv makes include/python3.X for headers a pip install might add: none here)
rmdir "$ROOT$VENV/include/python$PYVER" "$ROOT$VENV/include" 2>/dev/null || true

# 4. Everything else.
step "adding the unit, the config, the man page, the dashboard and alert rules ..."
install -d "$ROOT/usr/bin" "$ROOT/usr/lib/systemd/system" "$ROOT/etc/gradientd" \
	"$ROOT/usr/share/gradientd/dashboards" "$ROOT/usr/share/gradientd/alerts" \
	"$ROOT/usr/share/gradientd/networkd" "$ROOT/usr/share/gradientd/configs" \
	"$ROOT/usr/share/doc/gradientd" "$ROOT/usr/share/man/man1" \
	"$ROOT/usr/share/lintian/overrides" "$ROOT/DEBIAN"
ln -s "$VENV/bin/gradientd" "$ROOT/usr/bin/gradientd"
install -m 644 systemd/gradientd.service "$ROOT/usr/lib/systemd/system/"
install -m 644 systemd/80-can0.network systemd/80-vcan0.netdev systemd/80-vcan0.network \
	"$ROOT/usr/share/gradientd/networkd/"
install -m 644 dashboards/*.json "$ROOT/usr/share/gradientd/dashboards/"
install -m 644 alerts/*.yml "$ROOT/usr/share/gradientd/alerts/"
install -m 644 configs/*.yaml "$ROOT/usr/share/gradientd/configs/"
install -m 644 README.md "$ROOT/usr/share/doc/gradientd/"
install -m 644 packaging/debian/lintian-overrides "$ROOT/usr/share/lintian/overrides/gradientd"
# The conffile: the example car with a header that says what it is, listen-only
# (packaging/etc-config.py; it must pass the packaged gradientd's check-config; run from /,
# since `python -m gradientd` in the checkout would run the checkout's gradientd).
"$ROOT$VENV/bin/python" packaging/etc-config.py configs/jaguar-xkr.yaml \
	>"$ROOT/etc/gradientd/gradientd.yaml"
chmod 644 "$ROOT/etc/gradientd/gradientd.yaml"
(cd / && "$ROOT$VENV/bin/python" -m gradientd check-config -q "$ROOT/etc/gradientd/gradientd.yaml") \
	>/dev/null
echo /etc/gradientd/gradientd.yaml >"$ROOT/DEBIAN/conffiles"
install -m 755 packaging/debian/postinst packaging/debian/prerm packaging/debian/postrm \
	"$ROOT/DEBIAN/"
# gradientd(1), from the packaged program's own --help of every command.
"$PY" packaging/make-manpage.py --out "$WORK/gradientd.1" -- "$ROOT$VENV/bin/python" -m gradientd
gzip -9n -c "$WORK/gradientd.1" >"$ROOT/usr/share/man/man1/gradientd.1.gz"
# copyright: gradientd's, and a paragraph per distribution in the venv (from its metadata).
"$ROOT$VENV/bin/python" packaging/make-copyright.py packaging/debian/copyright "$ROOT" \
	>"$ROOT/usr/share/doc/gradientd/copyright"
# changelog.Debian: packaging/debian/changelog under an entry for this build (as a binNMU
# adds one): the release and the python3.X it is for.
{
	printf 'gradientd (%s) %s; urgency=medium\n\n' "$PKGVERSION" "$CODENAME"
	printf '  * Built for %s: the environment in /opt/gradientd\n' "$RELEASE_NAME"
	printf '    runs on python%s.\n\n' "$PYVER"
	printf ' -- %s  %s\n\n' "$MAINTAINER" "$(date -u -R -d "@$SOURCE_DATE_EPOCH")"
	cat "$CHANGELOG"
} | gzip -9n >"$ROOT/usr/share/doc/gradientd/changelog.Debian.gz"
# No bytecode in the package (postinst compiles it where it runs); none may be left.
find "$ROOT" -name __pycache__ -type d -prune -exec rm -rf {} +
if find "$ROOT" -name '*.py[co]' | grep -q .; then die 70 "bytecode left in the package"; fi

# 5. Depends: the venv's python3.X, and the libraries its shared objects link to
#    (dpkg-shlibdeps: libc6, and libgcc-s1, libstdc++6, zlib1g for numpy's bundled ones).
printf 'Source: gradientd\n\nPackage: gradientd\nArchitecture: any\n' >"$WORK/debian/control"
mapfile -d '' objects < <(sharedobjects)
shlibs=$(cd "$WORK" && dpkg-shlibdeps -O --ignore-missing-info "${objects[@]}" \
	2> >(grep -v "could avoid a useless dependency" >&2) | sed -n 's/^shlibs:Depends=//p')
[ -n "$shlibs" ] || die 70 "dpkg-shlibdeps found no library dependencies"

# md5sums: what `dpkg --verify gradientd` checks the installed files against (conffiles
# not: dpkg keeps their sums itself, as dh_md5sums leaves them out).
(cd "$ROOT" && find . -path ./DEBIAN -prune -o -type f -printf '%P\n' |
	grep -vxF -f <(sed 's#^/##' DEBIAN/conffiles) | LC_ALL=C sort | tr '\n' '\0' |
	xargs -0 md5sum) >"$ROOT/DEBIAN/md5sums"
SIZE=$(du -sk --exclude=DEBIAN "$ROOT" | cut -f1)
cat >"$ROOT/DEBIAN/control" <<EOF
Package: gradientd
Version: $PKGVERSION
Architecture: $ARCH
Maintainer: $MAINTAINER
Installed-Size: $SIZE
Depends: python$PYVER, $shlibs
Recommends: can-utils, iproute2
Suggests: prometheus, prometheus-alertmanager
Section: net
Priority: optional
Homepage: https://github.com/gradientd/gradientd
Description: real-time road-gradient estimator on the vehicle CAN bus
 gradientd runs as a systemd service on an in-vehicle Linux box: it reads engine
 torque, gear, brake pressure and wheel speeds from SocketCAN through a DBC,
 estimates the road gradient sample by sample (Mangan & Wang 2007) and publishes
 it as a CAN frame, with Prometheus metrics on 127.0.0.1:29108.
 .
 The package ships its Python environment in /opt/gradientd, the unit (not
 enabled on install), an example config in /etc/gradientd/, and a Grafana
 dashboard and Prometheus alert rules in /usr/share/gradientd/.
 .
 This build is for $RELEASE_NAME, its environment runs on python$PYVER.
EOF

mkdir -p "$OUT"
DEB=$OUT/gradientd_${PKGVERSION}_${ARCH}.deb
step "packing ..."
dpkg-deb --root-owner-group -Zxz --build "$ROOT" "$DEB" >/dev/null
step "$(du -h "$DEB" | cut -f1), $(dpkg-deb -c "$DEB" | wc -l) files; Depends: python$PYVER, $shlibs"
echo "$DEB"
