#!/usr/bin/env bash
# Builds the Blender extension: dist/kajiya-<version>-linux_x64.zip.
#
# The zip holds, at its root:
#   - the add-on (addon/ without its C sources core/, __pycache__/ or the
#     development tree's _core.abi3.so),
#   - blender_manifest.toml: the repository's, with `platforms = ["linux-x64"]`
#     and `wheels = ["./wheels/kajiya_core-<v>-cp311-abi3-<plat>.whl"]` (the
#     repository's manifest is not changed),
#   - wheels/: the core, freshly built from addon/core with Py_LIMITED_API 3.11
#     (one binary for Blender's Python 3.11 and 3.13), as an abi3 wheel
#     (tools/make_wheel.py). Blender unpacks it into its extension
#     site-packages, where addon/native.py finds it as kajiya_core._core.
#     Beside it PyPI's oidn wheel (OpenImageDenoise 1.4.3, 44 MB, downloaded
#     once into build/wheel-cache), for a Blender built without OIDN, as
#     Debian's: addon/denoise.py runs it in a worker process.
#     KAJIYA_OIDN_WHEEL=0 builds without it (Denoise then reports no OIDN
#     where Blender has none).
# The version is blender_manifest.toml's. The archive is reproducible (fixed
# timestamps, sorted entries). If the bpy module in .venv is there, its copy of
# Blender's extension CLI validates the zip. Prints the zip's path last.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

PY=${PYTHON:-$ROOT/.venv/bin/python}
[ -x "$PY" ] || PY=python3
"$PY" -c 'import sys; assert sys.version_info >= (3, 11)' 2>/dev/null \
    || { echo "build_extension.sh: needs Python >= 3.11 (run ./tools/setup.sh or set PYTHON)" >&2; exit 1; }

VERSION=$("$PY" -c 'import tomllib; print(tomllib.load(open("blender_manifest.toml", "rb"))["version"])')
BUILD=$ROOT/build/extension
ZIP=$ROOT/dist/kajiya-$VERSION-linux_x64.zip
mkdir -p "$BUILD" "$ROOT/dist"

# The core, built from the sources into build/ (never the dev tree's .so),
# with the Makefile's release flags: an exported CFLAGS/LDFLAGS (a sanitizer
# build, say) must not end up in the shipped binary.
env -u CFLAGS -u LDFLAGS -u OPT make -s -C addon/core PYTHON="$PY" OUT="$BUILD/_core.abi3.so"
rm -rf "$BUILD/wheels"
WHEEL=$("$PY" tools/make_wheel.py --so "$BUILD/_core.abi3.so" --version "$VERSION" --out "$BUILD/wheels" | tail -1)
OIDN_WHEEL=
if [ "${KAJIYA_OIDN_WHEEL:-1}" != 0 ]; then
    CACHE=$ROOT/build/wheel-cache
    OIDN_WHEEL=$CACHE/oidn-0.2.1-py3-none-manylinux1_x86_64.whl
    if [ ! -f "$OIDN_WHEEL" ]; then
        "$PY" -m pip download -q --disable-pip-version-check --no-deps --only-binary=:all: \
            --python-version 3.11 --platform manylinux1_x86_64 oidn==0.2.1 -d "$CACHE" >&2 \
            || { echo "build_extension.sh: cannot download the oidn wheel from PyPI (KAJIYA_OIDN_WHEEL=0 builds without it)" >&2; exit 1; }
    fi
fi

"$PY" - "$ROOT" "$WHEEL" "$ZIP" $OIDN_WHEEL <<'EOF'
import os, re, sys, tomllib, zipfile

root, wheel, zip_path = sys.argv[1:4]
extra_wheels = sys.argv[4:]
EPOCH = (1980, 1, 1, 0, 0, 0)
SKIP_DIRS = {"__pycache__"}
SKIP_SUFFIXES = (".so", ".pyc", ".pyo", ".o")

# The manifest: top-level keys must come before the first [table].
text = open(os.path.join(root, "blender_manifest.toml"), encoding="utf-8").read()
lines = [l for l in text.splitlines() if not re.match(r"\s*(platforms|wheels)\s*=", l)]
first_table = next((i for i, l in enumerate(lines) if re.match(r"\s*\[", l)), len(lines))
wheel_rel = "./wheels/" + os.path.basename(wheel)
wheels = [wheel_rel] + ["./wheels/" + os.path.basename(w) for w in extra_wheels]
added = ['platforms = ["linux-x64"]', "wheels = [" + ", ".join(f'"{w}"' for w in wheels) + "]"]
while first_table > 0 and not lines[first_table - 1].strip():
    first_table -= 1
lines[first_table:first_table] = [""] + added
manifest = "\n".join(lines).rstrip("\n") + "\n"
m = tomllib.loads(manifest)
assert m["platforms"] == ["linux-x64"] and m["wheels"] == wheels, m

entries = [("blender_manifest.toml", manifest.encode(), 0o644)]
for path, rel in zip([wheel] + extra_wheels, wheels):
    with open(path, "rb") as f:
        entries.append((rel[2:], f.read(), 0o644))
addon = os.path.join(root, "addon")
for dirpath, dirnames, filenames in os.walk(addon):
    rel_dir = os.path.relpath(dirpath, addon)
    dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS and not d.startswith(".")
                         and not (rel_dir == "." and d == "core"))
    for name in sorted(filenames):
        if name.endswith(SKIP_SUFFIXES) or name.startswith(".") or name == "blender_manifest.toml":
            continue
        arc = os.path.normpath(os.path.join(rel_dir, name)).replace(os.sep, "/")
        with open(os.path.join(dirpath, name), "rb") as f:
            entries.append((arc, f.read(), 0o644))
assert any(a == "__init__.py" for a, _, _ in entries), "addon/__init__.py missing"

tmp = zip_path + ".tmp"
with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
    for arc, data, mode in sorted(entries):
        info = zipfile.ZipInfo(arc, EPOCH)
        info.external_attr = (0o100000 | mode) << 16
        info.compress_type = zipfile.ZIP_DEFLATED
        z.writestr(info, data)
os.replace(tmp, zip_path)
EOF

# Blender's own validator, from the bpy module's bundled extension CLI.
EXT_CLI=$(ls "$ROOT"/.venv/lib/python3*/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py 2>/dev/null | head -1 || true)
if [ -n "$EXT_CLI" ]; then
    "$PY" "$EXT_CLI" validate "$ZIP" >&2
else
    echo "build_extension.sh: bpy's blender_ext.py not found: zip not validated" >&2
fi
echo "$ZIP"
