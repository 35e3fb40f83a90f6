#!/usr/bin/env bash
# Set-up + build + all tests (ctest). Usage: tools/test.sh [ctest args...]
# Builds the "ci" preset (Release, -Werror) into build/ci.
set -euo pipefail
cd "$(dirname "$0")/.."

tools/setup-deps.sh
cmake --preset ci >/dev/null
cmake --build --preset ci -j "$(nproc)"
ctest --preset ci -j "$(nproc)" "$@"
