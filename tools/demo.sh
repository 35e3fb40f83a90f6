#!/usr/bin/env bash
# Set-up + build + the main job on a built-in sample: generate a sample,
# import it into a brick store, summarise it. Results go to out/ (the
# demo's own folder: its files are replaced on every run).
#
# Usage: tools/demo.sh [--atoms N]
set -euo pipefail
cd "$(dirname "$0")/.."

ATOMS=500000
while [ $# -gt 0 ]; do
  case "$1" in
    --atoms) ATOMS="$2"; shift 2 ;;
    *) echo "usage: tools/demo.sh [--atoms N]" >&2; exit 1 ;;
  esac
done

tools/setup-deps.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)"
MVIS=build/release/tools/mvis

mkdir -p out
echo "== generate: fcc Cu, $ATOMS atoms"
$MVIS gen fcc -o out/sample.dump.gz --atoms "$ATOMS" --force
echo "== import into the brick store, with its crystal spec"
$MVIS import out/sample.dump.gz -o out/sample.h5 --brick-atoms 65536 --crystal out/sample.dump.crystal.toml --force
echo "== export for other tools (extended XYZ, as ASE and OVITO read it)"
$MVIS export out/sample.h5 --to extxyz -o out/sample.extxyz --force
echo "== summary"
$MVIS info out/sample.h5 | tee out/summary.txt
$MVIS info --json out/sample.h5 > out/summary.json
echo "== done: out/sample.dump.gz, out/sample.dump.crystal.toml, out/sample.h5, out/sample.extxyz, out/summary.txt, out/summary.json"
