#!/usr/bin/env bash
# The whole test suite once against a build of the core with
# AddressSanitizer and UndefinedBehaviorSanitizer; exits non-zero on any
# test failure or sanitizer report.
#
#   ./tools/dev/sanitize.sh                 # tests/ (core, bpy and native tests)
#   ./tools/dev/sanitize.sh tests/core -x   # any pytest arguments instead
#
# Measured (2 cores, gcc 12, bpy 5.0.1): the whole of tests/ in ~4 min 50 s
# (the plain suite takes ~66 s); tests/core alone in ~80 s.
#
# How the tests pick up the sanitized binary without any change to them: the
# extension is built into build/asan/, the repository (without .venv, .git
# and build) is copied to a temporary directory with that binary in place of
# addon/_core.abi3.so, and pytest runs there with the repository's venv. The
# tests find addon/ relative to their own files, so both `import _core`
# (tests/core) and `from . import _core` (the add-on under bpy) load the
# sanitized core, in subprocesses too.
#
# Python is not built with ASan, so the runtimes are preloaded. Leak checking
# is off: CPython and bpy "leak" by design at exit. (The core's C code is
# leak-checked on its own by tests/c/run.sh, which tests/test_native.py runs.)
# For the same reason the RSS-based leak tests (tests/core/test_extremes.py,
# "..._not_leak") are deselected, with explicit arguments too (a -k of the
# caller's replaces that one): ASan's quarantine holds freed memory back, so
# the process grows by design.
# bpy (Blender as a module) works under the preload, and the bpy tests run
# here too.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
PY="$ROOT/.venv/bin/python"
CC="${CC:-gcc}"
BUILD="$ROOT/build/asan"
# float-cast-overflow is not part of GCC's -fsanitize=undefined; the core
# range-checks every float it turns into an int. EXTRA_SAN adds more checks.
SAN="-fsanitize=address,undefined,float-cast-overflow -fno-omit-frame-pointer -fno-sanitize-recover=all ${EXTRA_SAN:-}"

[ -x "$PY" ] || { echo "sanitize.sh: no $PY; run ./tools/setup.sh first" >&2; exit 1; }
mkdir -p "$BUILD"

# The Makefile's own rule, with the sanitizer flags and a separate output
# (-B: always rebuild, the flags are not part of make's dependencies).
make -s -B -C "$ROOT/addon/core" PYTHON="$PY" CC="$CC" OUT="$BUILD/_core.abi3.so" \
    CFLAGS="-O1 -g -std=c11 -Wall -Wextra -Wno-missing-field-initializers -fPIC -fvisibility=hidden -fno-math-errno -D_DEFAULT_SOURCE $SAN" \
    LDFLAGS="$SAN"

PRELOAD="$("$CC" -print-file-name=libasan.so) $("$CC" -print-file-name=libubsan.so)"
for lib in $PRELOAD; do
    [ -e "$lib" ] || { echo "sanitize.sh: $lib not found (apt-get install libasan8 libubsan1)" >&2; exit 1; }
done

TREE="$(mktemp -d "${TMPDIR:-/tmp}/kajiya-asan.XXXXXX")"
trap 'rm -rf "$TREE"' EXIT
tar -C "$ROOT" --exclude=./.venv --exclude=./.git --exclude=./build --exclude='*.so' \
    --exclude=__pycache__ --exclude=.pytest_cache -cf - . | tar -C "$TREE" -xf -
cp "$BUILD/_core.abi3.so" "$TREE/addon/_core.abi3.so"

# The real-Blender tests (tests/binary) run Blender's own build of the
# extension, not this core: nothing to sanitize there.
if [ "$#" -gt 0 ]; then ARGS=(-k "not _not_leak" "$@"); else ARGS=(-k "not _not_leak" tests --ignore=tests/binary); fi
LOG="$BUILD/pytest.log"
cd "$TREE"
set +e
LD_PRELOAD="$PRELOAD" \
ASAN_OPTIONS="detect_leaks=0:abort_on_error=1:halt_on_error=1" \
UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1" \
PYTHONMALLOC=malloc \
PYTHONDONTWRITEBYTECODE=1 \
    "$PY" -m pytest -q -p no:cacheprovider "${ARGS[@]}" 2>&1 | tee "$LOG"
rc=${PIPESTATUS[0]}
set -e

# A report in a subprocess (tests/blender/test_engine.py renders in one) is
# caught here even if that test tolerated the child's failure.
if grep -qE "ERROR: AddressSanitizer|runtime error:|ERROR: LeakSanitizer|UndefinedBehaviorSanitizer" "$LOG"; then
    echo "sanitize.sh: sanitizer report(s) above (log: $LOG)" >&2
    [ "$rc" -ne 0 ] || rc=1
fi
[ "$rc" -eq 0 ] && echo "sanitize.sh: clean (ASan + UBSan)" >&2
exit "$rc"
