#!/usr/bin/env bash
# Reader benchmarks (issue: formats). In the same run, on the same files:
#  1. extended XYZ, 1M atoms: `mvis import` against `ase.io.read` (target >= 10x);
#  2. atom probe .pos, 10M ions ranged with an .rrng: ions/s with the store
#     written (target >= 10M ions/s), with peak RSS.
# Medians of RUNS runs. Appends to bench/RESULTS.md.
#
# Usage: bench/readers_bench.sh [--runs N] [--quick]
set -euo pipefail
cd "$(dirname "$0")/.."
source bench/common.sh
RUNS=3
XYZ_ATOMS=1000000
IONS=10000000
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) RUNS="$2"; shift 2 ;;
    --quick) XYZ_ATOMS=200000; IONS=2000000; shift ;;
    *) echo "usage: bench/readers_bench.sh [--runs N] [--quick]" >&2; exit 1 ;;
  esac
done
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)" >/dev/null
MVIS=build/release/tools/mvis
WORK=bench/work
mkdir -p "$WORK"

XYZ="$WORK/fcc_${XYZ_ATOMS}.extxyz"
if [ ! -f "$XYZ" ]; then
  $MVIS -q gen fcc -o "$WORK/xyz_src.dump" --atoms "$XYZ_ATOMS" --force
  $MVIS -q import "$WORK/xyz_src.dump" -o "$WORK/xyz_src.h5" --force
  $MVIS -q export "$WORK/xyz_src.h5" --to extxyz -o "$XYZ" --force
fi
POS="$WORK/ions_${IONS}.pos"
[ -f "$POS" ] || make_apt_tip "$POS" "$IONS" "$WORK/ions.rrng"

t() { /usr/bin/time -f "%e %M" -o "$WORK/time.txt" "$@" > /dev/null; cat "$WORK/time.txt"; }
ASE=() ; MX=() ; MXR=() ; PT=() ; PR=()
for r in $(seq "$RUNS"); do
  read -r a _ < <(t /usr/bin/python3 -c "import sys; from ase.io import read; read(sys.argv[1], format='extxyz')" "$XYZ")
  read -r m rss < <(t $MVIS -q import "$XYZ" -o "$WORK/xyz.h5" --force)
  read -r p prss < <(t $MVIS -q import "$POS" --ranges "$WORK/ions.rrng" -o "$WORK/pos.h5" --force)
  ASE+=("$a"); MX+=("$m"); MXR+=("$rss"); PT+=("$p"); PR+=("$prss")
  echo "run $r: ase.io.read $a s, mvis import extxyz $m s, mvis import pos $p s"
done
COMMIT=$(git rev-parse --short HEAD)$(git diff --quiet HEAD -- . ':!bench' || echo "+dirty")
/usr/bin/python3 - "$XYZ_ATOMS" "$IONS" "$COMMIT" "$(nproc)" "${ASE[*]}" "${MX[*]}" "${MXR[*]}" "${PT[*]}" "${PR[*]}" <<'PY'
import datetime, statistics as st, sys
na, ni, commit, cores = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
ase, mx, mxr, pt, pr = ([float(v) for v in s.split()] for s in sys.argv[5:10])
ma, mm, mp = st.median(ase), st.median(mx), st.median(pt)
rows = [
  (f"extxyz {na/1e6:g}M atoms: ase.io.read / mvis import", f"{ma/mm:.1f}x (ASE {ma:.2f} s, mvis {mm:.2f} s, min-max mvis {min(mx):.2f}-{max(mx):.2f})",
   ">= 10x", "meets target" if ma / mm >= 10 else "**below target**"),
  ("extxyz peak RSS (mvis)", f"{max(mxr)/1024:.0f} MiB", "-", "-"),
  (f".pos {ni/1e6:g}M ions, ranged, store written", f"{ni/mp/1e6:.1f} M ions/s ({mp:.2f} s, min-max {min(pt):.2f}-{max(pt):.2f})",
   ">= 10 M ions/s", "meets target" if ni / mp >= 10e6 else "**below target**"),
  (".pos peak RSS", f"{max(pr)/1024:.0f} MiB", "-", "-"),
]
with open("bench/RESULTS.md", "a") as f:
  f.write(f"\n### Readers, {datetime.date.today()}, {cores} cores, commit {commit}\n\n")
  f.write(f"Command: `bench/readers_bench.sh` (medians of {len(mx)} runs; ASE 3.22 from Debian, same file, same run)\n\n")
  f.write("| figure | measured | target | |\n|---|---|---|---|\n")
  for r in rows: f.write("| " + " | ".join(r) + " |\n")
for r in rows: print(" | ".join(r))
PY
