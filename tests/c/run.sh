#!/usr/bin/env bash
# Builds and runs the native tests of the core's pure functions
# (tests/c/test_core.c, tests/c/test_curve.c) against every addon/core/*.c but the binding
# (module.c and testing.c, which need Python), with AddressSanitizer and UndefinedBehaviorSanitizer.
# Any sanitizer report aborts the run. The runner's last line is
# "N passed, M failed"; the exit status is non-zero on any failure.
#
#   tests/c/run.sh                     # build into build/ctest/ and run
#   CC=clang tests/c/run.sh            # another compiler
#   EXTRA_CFLAGS=-fsanitize=... tests/c/run.sh   # more checks
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
CORE="$ROOT/addon/core"
OUT_DIR="${CTEST_BUILD_DIR:-$ROOT/build/ctest}"
CC="${CC:-cc}"
mkdir -p "$OUT_DIR"

if ! command -v "$CC" >/dev/null 2>&1; then
    echo "tests/c/run.sh: no C compiler ($CC)" >&2
    exit 127
fi

SRC=()
for f in "$CORE"/*.c; do
    case "$(basename "$f")" in module.c|testing.c) ;; *) SRC+=("$f") ;; esac
done

CFLAGS=(-std=c11 -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined,float-cast-overflow
        -fno-sanitize-recover=all -Wall -Wextra -Wno-missing-field-initializers
        -fno-math-errno -D_DEFAULT_SOURCE)
# shellcheck disable=SC2206
EXTRA=(${EXTRA_CFLAGS:-})

BIN="$OUT_DIR/test_core"
"$CC" "${CFLAGS[@]}" "${EXTRA[@]}" -I"$CORE" -o "$BIN" "$ROOT/tests/c/test_core.c" "${SRC[@]}" -lm -pthread

# The binary links its own sanitizer runtimes: a preload inherited from
# tools/dev/sanitize.sh must not be applied twice. Leaks are checked here too
# (the core's C code alone, no CPython), where LeakSanitizer can run.
# The curve primitive's tests (tests/c/test_curve.c): a program of their own, of the files it needs.
"$CC" "${CFLAGS[@]}" "${EXTRA[@]}" -I"$CORE" -o "$OUT_DIR/test_curve" "$ROOT/tests/c/test_curve.c" \
    "$CORE/curve.c" "$CORE/bvh.c" "$CORE/bvh_build.c" -lm -pthread
for b in "$OUT_DIR/test_curve" "$BIN"; do
    env -u LD_PRELOAD \
        ASAN_OPTIONS="${CTEST_ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1:strict_string_checks=1:check_initialization_order=1}" \
        UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1" \
        "$b"
done
