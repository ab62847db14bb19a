#!/usr/bin/env bash
# A real Blender binary for the binary tests: Debian trixie's Blender 4.3.2
# (Python 3.13) in a chroot, created once and cached.
#
#   tools/dev/provision_blender.sh            # create (or reuse) the chroot; prints its path
#   tools/dev/provision_blender.sh run ARGS   # run `blender ARGS` inside it
#   tools/dev/provision_blender.sh gui        # the same chroot, plus an X server
#   tools/dev/provision_blender.sh run-gui ARGS  # `blender ARGS` with its interface, under Xvfb
#
# `run` sets HOME=${KAJIYA_BLENDER_HOME:-/root} (a path inside the chroot), so
# a test can keep its Blender preferences and extensions apart from /root's.
#
# The chroot is ${KAJIYA_BLENDER_CHROOT:-/var/cache/kajiya/trixie}: debootstrap
# --variant=minbase trixie, then `apt-get install --no-install-recommends
# blender python3-numpy` (about 2-3 minutes and 1.4 GB the first time; Debian's
# Blender uses the system Python 3.13 and, unlike Blender's own builds, has no
# numpy of its own nor depends on one, and Kajiya needs it). A marker file
# inside it names the packages it holds, so re-runs return at once; an
# incomplete chroot (a run that was stopped) is removed and made again, and one
# whose marker names other packages gets them installed. /proc, /dev and /sys are
# mounted only inside a private mount namespace (unshare -m), so nothing stays
# mounted on the host, even when a run is killed. Runs are serialised by a
# lock, so concurrent test sessions cannot provision the same chroot twice.
#
# `gui` adds what Blender's full interface needs without a display (Debian's
# xvfb and xauth for xvfb-run, libgl1-mesa-dri: Mesa's llvmpipe, a software
# OpenGL 4.5, enough for Blender; x11-apps for `xwd -root`, because Blender's
# own screenshot operator returns a black image there): 23 packages, 18 MB
# and 5 s here (Blender already pulls in Mesa); tools/dev/screenshots.sh uses it. Its own marker file keeps the base marker
# (and scripts that read it) as they were. `run-gui` runs Blender under
# `xvfb-run -a` with a screen of ${KAJIYA_SCREEN:-1600x900x24} (WxHxDEPTH);
# DISPLAY is set inside, so the Blender process can run `xwd -root` itself.
#
# $BLENDER overrides everything: set to a Blender >= 4.2 executable, it is
# used as it is (no chroot); the first form prints it, `run` executes it.
# Needs root (debootstrap, chroot) unless $BLENDER is set.
set -euo pipefail

DIR=${KAJIYA_BLENDER_CHROOT:-/var/cache/kajiya/trixie}
SUITE=trixie
MIRROR=${KAJIYA_DEBIAN_MIRROR:-http://deb.debian.org/debian}
MARKER="$DIR/.kajiya-blender-ready"
PACKAGES="blender python3-numpy"
GUI_MARKER="$DIR/.kajiya-blender-gui-ready"
GUI_PACKAGES="xvfb xauth libgl1-mesa-dri x11-apps"

die() { echo "provision_blender.sh: $*" >&2; exit 1; }

blender_version_ok() {  # "$@" = command that runs blender; checks >= 4.2
    local v
    v=$("$@" --version 2>/dev/null | sed -n 's/^Blender \([0-9][0-9]*\.[0-9][0-9]*\).*/\1/p' | head -1)
    [ -n "$v" ] || return 1
    awk -v v="$v" 'BEGIN { split(v, a, "."); exit !((a[1] > 4) || (a[1] == 4 && a[2] >= 2)) }'
}

# Runs "$@" chrooted in $DIR with /proc, /dev, /sys mounted in a private
# mount namespace (they vanish with the process).
in_chroot() {
    unshare --mount --propagation private -- /bin/sh -ec '
        d=$1; home=$2; shift 2
        mount -t proc proc "$d/proc"
        mount --rbind /dev "$d/dev"
        mount --rbind /sys "$d/sys"
        exec chroot "$d" /usr/bin/env -i HOME="$home" PATH=/usr/sbin:/usr/bin:/sbin:/bin \
            LANG=C.UTF-8 DEBIAN_FRONTEND=noninteractive "$@"
    ' in_chroot "$DIR" "${KAJIYA_BLENDER_HOME:-/root}" "$@"
}

ready() { [ -f "$MARKER" ] && [ "$(head -1 "$MARKER")" = "packages: $PACKAGES" ]; }
gui_ready() { ready && [ -f "$GUI_MARKER" ] && [ "$(head -1 "$GUI_MARKER")" = "packages: $GUI_PACKAGES" ]; }

# apt-get install "$@" in the chroot; retried: a mirror hiccup, or apt's
# "Failed to fork" seen once right after debootstrap.
apt_install() {
    local try
    for try in 1 2 3; do
        if in_chroot apt-get update -qq >&2 &&
           in_chroot apt-get install -y -qq --no-install-recommends "$@" >&2; then
            in_chroot apt-get clean >&2
            return 0
        fi
        [ "$try" = 3 ] && die "apt-get install $* failed in $DIR (3 tries)"
        echo "provision_blender.sh: apt-get failed (try $try), retrying in 10 s" >&2
        sleep 10
    done
}

provision() {
    if ready; then
        # Blender lists mounts from /etc/mtab, which minbase lacks (chroots made before this line).
        [ -L "$DIR/etc/mtab" ] || [ -e "$DIR/etc/mtab" ] || ln -s ../proc/self/mounts "$DIR/etc/mtab" 2>/dev/null || true
        return 0
    fi
    [ "$(id -u)" = 0 ] || die "needs root to create the chroot at $DIR (or set BLENDER=/path/to/blender)"
    for tool in chroot unshare; do
        command -v "$tool" >/dev/null 2>&1 || die "needs $tool"
    done
    if ! command -v debootstrap >/dev/null 2>&1; then
        command -v apt-get >/dev/null 2>&1 || die "needs debootstrap"
        echo "provision_blender.sh: installing debootstrap" >&2
        apt-get update -qq >&2
        apt-get install -y -qq --no-install-recommends debootstrap >&2
    fi
    mkdir -p "$(dirname "$DIR")"
    exec 9>"$DIR.lock"
    flock 9
    ready && return 0  # another run finished it while we waited

    if [ -e "$DIR" ] && [ ! -f "$DIR/.kajiya-debootstrap-done" ]; then
        echo "provision_blender.sh: removing the incomplete chroot $DIR" >&2
        # A private namespace never leaks mounts, but an old run may have; refuse to rm through them.
        if grep -q " $DIR/" /proc/mounts; then die "$DIR has mounts under it; unmount them first"; fi
        rm -rf --one-file-system "$DIR"
    fi
    local t0=$SECONDS
    if [ ! -f "$DIR/.kajiya-debootstrap-done" ]; then
        echo "provision_blender.sh: debootstrap $SUITE into $DIR" >&2
        debootstrap --variant=minbase "$SUITE" "$DIR" "$MIRROR" >&2
        touch "$DIR/.kajiya-debootstrap-done"
    fi
    cp -L /etc/resolv.conf "$DIR/etc/resolv.conf" 2>/dev/null || true
    [ -L "$DIR/etc/mtab" ] || [ -e "$DIR/etc/mtab" ] || ln -s ../proc/self/mounts "$DIR/etc/mtab"
    # No daemons may start inside the chroot.
    printf '#!/bin/sh\nexit 101\n' >"$DIR/usr/sbin/policy-rc.d"
    chmod +x "$DIR/usr/sbin/policy-rc.d"
    echo "provision_blender.sh: apt-get install $PACKAGES in the chroot" >&2
    # shellcheck disable=SC2086
    apt_install $PACKAGES
    blender_version_ok in_chroot blender -b --factory-startup -noaudio \
        || die "Blender in $DIR does not run or is older than 4.2"
    in_chroot python3 -c 'import numpy' || die "numpy does not import in $DIR"
    { echo "packages: $PACKAGES"; in_chroot blender --version 2>/dev/null | head -1; } >"$MARKER.tmp"
    mv "$MARKER.tmp" "$MARKER"
    echo "provision_blender.sh: chroot ready in $((SECONDS - t0)) s" >&2
}

provision_gui() {
    provision
    gui_ready && return 0
    [ "$(id -u)" = 0 ] || die "needs root to add the X server to the chroot at $DIR"
    exec 9>"$DIR.lock"
    flock 9
    gui_ready && return 0
    local t0=$SECONDS
    echo "provision_blender.sh: apt-get install $GUI_PACKAGES in the chroot" >&2
    # shellcheck disable=SC2086
    apt_install $GUI_PACKAGES
    in_chroot sh -c 'command -v xvfb-run && command -v xwd' >/dev/null \
        || die "xvfb-run or xwd missing in $DIR after apt-get install"
    echo "packages: $GUI_PACKAGES" >"$GUI_MARKER.tmp"
    mv "$GUI_MARKER.tmp" "$GUI_MARKER"
    echo "provision_blender.sh: X server ready in $((SECONDS - t0)) s" >&2
}

if [ -n "${BLENDER:-}" ]; then
    [ -x "$BLENDER" ] || die "BLENDER=$BLENDER is not an executable"
    blender_version_ok "$BLENDER" || die "BLENDER=$BLENDER is not Blender >= 4.2"
    if [ "${1:-}" = run ]; then shift; exec "$BLENDER" "$@"; fi
    if [ "${1:-}" = run-gui ]; then
        shift
        command -v xvfb-run >/dev/null 2>&1 || die "run-gui with \$BLENDER needs xvfb-run on the host"
        exec xvfb-run -a -s "-screen 0 ${KAJIYA_SCREEN:-1600x900x24}" "$BLENDER" "$@"
    fi
    echo "$BLENDER"
    exit 0
fi

if [ "${1:-}" = run ]; then
    shift
    ready || die "no Blender chroot at $DIR: run tools/dev/provision_blender.sh first"
    in_chroot blender "$@"
    exit $?
fi
if [ "${1:-}" = run-gui ]; then
    shift
    gui_ready || die "no X server in the chroot at $DIR: run tools/dev/provision_blender.sh gui first"
    in_chroot xvfb-run -a -s "-screen 0 ${KAJIYA_SCREEN:-1600x900x24} -nolisten tcp" blender "$@"
    exit $?
fi
if [ "${1:-}" = gui ] && [ $# -eq 1 ]; then
    provision_gui
    echo "$DIR"
    exit 0
fi
[ $# -eq 0 ] || die "usage: $0 [gui | run BLENDER-ARGS... | run-gui BLENDER-ARGS...]"
provision
echo "$DIR"
