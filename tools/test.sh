#!/usr/bin/env bash
# Set-up + build + all tests (ctest). Usage: tools/test.sh [ctest args...]
# Builds the "ci" preset (Release, -Werror) into build/ci, then runs each
# fuzz target briefly (tools/fuzz.sh, the "fuzz" preset in build/fuzz).
set -euo pipefail
cd "$(dirname "$0")/.."

tools/setup-deps.sh
cmake --preset ci >/dev/null
cmake --build --preset ci -j "$(nproc)"
ctest --preset ci -j "$(nproc)" "$@"
# Every libFuzzer target for a few seconds from its seed corpus (issue 24).
tools/fuzz.sh "${MVIS_FUZZ_SECONDS:-5}"
