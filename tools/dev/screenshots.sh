#!/usr/bin/env bash
# The README's screenshots, taken from Blender's real interface: Debian's
# Blender 4.3.2 in the chroot of tools/dev/provision_blender.sh, its full GUI
# under Xvfb with Mesa's software OpenGL, captured with `xwd -root`.
#
#   tools/dev/screenshots.sh [OUTDIR [STATES]]
#
# OUTDIR defaults to docs/images; STATES is a comma-separated subset of
# output,mesh,properties,render,viewport (tools/dev/gui_screenshots.py says
# what each shows).
# Writes OUTDIR/gui_<state>.png. Steps: build the extension zip
# (tools/build_extension.sh), install it with `blender --command extension
# install-file -r user_default -e` for a HOME of its own inside the chroot
# (the GUI then loads those preferences, the extension enabled), build the
# Cornell box with scenes/cornell_box.py in `blender -b` (a .blend saved by
# the bpy module 5.0 does not open in 4.3), then open it in the GUI
# (tools/dev/provision_blender.sh run-gui, a 1600x900 screen) with
# tools/dev/gui_screenshots.py. A Python traceback in Blender's console (a panel
# that fails to draw, an engine error) fails the run, and the console is
# printed.
#
# Takes minutes: the render state renders 448x448 at 24 samples and the
# viewport refines to 16 samples while the interface redraws with software
# OpenGL; the Properties states alone are quick. Not run by CI;
# tests/binary/test_gui.py runs the properties, output and mesh states. Needs root for the chroot, or $BLENDER (then xvfb-run and xwd must
# be on the host). KAJIYA_KEEP_WORK=1 keeps the work directory (the
# whole-screen captures, shots.json, console.txt); KAJIYA_EXTENSION_ZIP=FILE
# installs that extension zip instead of building one.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
OUT=$(realpath -m "${1:-docs/images}")
STATES=${2:-output,mesh,properties,render,viewport}
PROVISION="$ROOT/tools/dev/provision_blender.sh"

LOCATION=$(bash "$PROVISION" gui | tail -1)
ZIP=${KAJIYA_EXTENSION_ZIP:-$(bash tools/build_extension.sh | tail -1)}
if [ -n "${BLENDER:-}" ]; then
    WORK=$(mktemp -d "${TMPDIR:-/tmp}/kajiya-gui-XXXXXX")
    inner() { echo "$1"; }
    export HOME=$WORK/home
else
    WORK=$(mktemp -d "$LOCATION/tmp/kajiya-gui-XXXXXX")
    inner() { echo "/${1#"$LOCATION"/}"; }
fi
[ -n "${KAJIYA_KEEP_WORK:-}" ] || trap 'rm -rf "$WORK"' EXIT
mkdir -p "$WORK/home" "$WORK/out" "$OUT"
cp "$ZIP" scenes/cornell_box.py tools/dev/gui_screenshots.py tools/dev/xwd.py "$WORK/"
export KAJIYA_BLENDER_HOME; KAJIYA_BLENDER_HOME=$(inner "$WORK/home")
W=$(inner "$WORK")

bash "$PROVISION" run -noaudio --command extension install-file -r user_default -e "$W/$(basename "$ZIP")" \
    | grep -q 'Installed "kajiya"' || { echo "screenshots.sh: installing the extension failed" >&2; exit 1; }
bash "$PROVISION" run -b --factory-startup -noaudio --python "$W/cornell_box.py" -- "$W/cornell.blend" >/dev/null

t0=$SECONDS
status=0
timeout 900 bash "$PROVISION" run-gui -noaudio "$W/cornell.blend" \
    --python "$W/gui_screenshots.py" -- "$W/out" "$STATES" >"$WORK/console.txt" 2>&1 || status=$?
if [ $status != 0 ] || ! grep -q KAJIYA_GUI_DONE "$WORK/console.txt" || grep -q Traceback "$WORK/console.txt"; then
    cat "$WORK/console.txt" >&2
    trap - EXIT
    echo "screenshots.sh: the GUI run failed (exit $status; Blender's console above; kept $WORK)" >&2
    exit 1
fi
grep KAJIYA_GUI_STATE "$WORK/console.txt" >&2 || true
for state in ${STATES//,/ }; do
    cp "$WORK/out/$state.png" "$OUT/gui_$state.png"
    echo "$OUT/gui_$state.png"
done
echo "screenshots.sh: GUI run took $((SECONDS - t0)) s${KAJIYA_KEEP_WORK:+; kept $WORK}" >&2
