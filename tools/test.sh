#!/usr/bin/env bash
# The README's test command: the whole suite, then the whole suite once more
# against a build of the core with AddressSanitizer and UBSan
# (tools/dev/sanitize.sh). For a quick loop while developing:
#   .venv/bin/python -m pytest -q tests
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m pytest -q tests
./tools/dev/sanitize.sh
