#!/usr/bin/env bash
# One-command set-up: creates .venv/ with bpy 5.0.1 (Blender as a Python
# module, Cycles included), numpy and pytest, then builds the native core.
# Safe to re-run; on a fresh Debian machine it installs the C compiler too.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
if ! "$PYTHON" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null; then
    echo "setup.sh: bpy 5.0.1 needs Python 3.11; set PYTHON=/path/to/python3.11" >&2
    exit 1
fi
if ! command -v cc >/dev/null 2>&1 || ! command -v make >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq && apt-get install -y -qq --no-install-recommends gcc make libc6-dev
    else
        echo "setup.sh: needs a C compiler (cc) and make" >&2
        exit 1
    fi
fi

if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check -r tools/requirements.txt

make -s -C addon/core PYTHON="$PWD/.venv/bin/python"
.venv/bin/python -c "import sys; sys.path.insert(0, 'addon'); import _core; print('kajiya core built:', _core.__file__)"
